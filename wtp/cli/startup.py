"""Signals while `wtp` starts: one line, not a KeyboardInterrupt traceback or a silent end.

Importing typer and the commands and building the command line take 0.1-0.3 s after the process
starts, before any command has set its own handling of signals. `main` installs these handlers
first; each command's body gives the signals their earlier handlers back (`command_started`).
"""

import os
import signal
import threading

_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM", signal.SIGHUP: "SIGHUP"}
_handlers_before_start: dict = {}  # the handlers replaced until a command takes over


def lines_on_signals_while_starting() -> None:
    """Until `command_started`: SIGINT, SIGTERM and SIGHUP end the process with one line, exit 128 + its number."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in _NAMES:
        if signal.getsignal(signum) is not signal.SIG_IGN:  # nohup's SIGHUP stays ignored
            _handlers_before_start[signum] = signal.signal(signum, _end)


def command_started() -> None:
    """A command's body begins: the signals get the handlers they had before (the command sets its own)."""
    while _handlers_before_start:
        signum, handler = _handlers_before_start.popitem()
        signal.signal(signum, handler)


def _end(signum, frame):
    os.write(2, f"wtp: interrupted ({_NAMES[signum]}) while starting: nothing was done\n".encode())
    os._exit(128 + signum)
