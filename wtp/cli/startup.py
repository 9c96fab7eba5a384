"""Signals while `wtp` starts: one line, not a KeyboardInterrupt traceback or a silent end.

Importing typer and the commands and building the command line take 0.1-0.3 s after the process
starts, before any command has set its own handling of signals. `main` installs these handlers
first; when a command's body begins (`command_started`) they give way to one that says the command
was stopped where it was, which every part of a command with handling of its own (a session's
deferred signals, `wtp.cli.app._ends_on_signals`) replaces while it runs and gives back after: no
moment of a command is left to the default handler's silent end.
"""

import os
import signal
import threading

_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM", signal.SIGHUP: "SIGHUP"}
_handlers_before_start: dict = {}  # the handlers replaced until a command takes over


def standard_streams_open() -> None:
    """A standard stream closed when wtp started (`wtp teach P 2>&-`) becomes /dev/null: else the first file wtp
    opens takes its descriptor (and a message goes into it), and with Python's sys.stderr None a failure's message
    failed in turn and the exit code with it (1, not 2)."""
    import sys

    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
            continue
        except OSError:
            pass
        devnull = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: fd itself, the lower ones open
        if devnull != fd:
            os.dup2(devnull, fd)
            os.close(devnull)
        setattr(sys, name, open(fd, mode, closefd=False))


def lines_on_signals_while_starting() -> None:
    """Until `command_started`: SIGINT, SIGTERM and SIGHUP end the process with one line, exit 128 + its number."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in _NAMES:  # nohup's SIGHUP stays ignored, as every later handler leaves it (wtp.signals)
        if not (signum == signal.SIGHUP and signal.getsignal(signum) is signal.SIG_IGN):
            _handlers_before_start[signum] = signal.signal(signum, _end)


def command_started() -> None:
    """A command's body begins: in the `wtp` process (`lines_on_signals_while_starting` ran) the signals end it
    with one line saying it was stopped where it was; elsewhere (a test's CliRunner) nothing changes."""
    if not _handlers_before_start or threading.current_thread() is not threading.main_thread():
        return
    for signum in list(_handlers_before_start):
        del _handlers_before_start[signum]
        signal.signal(signum, _end_running)


def _end(signum, frame):
    os.write(2, f"wtp: interrupted ({_NAMES[signum]}) while starting: nothing was done\n".encode())
    os._exit(128 + signum)


def _end_running(signum, frame):
    os.write(2, f"wtp: interrupted ({_NAMES[signum]}): the command stopped where it was; each output it wrote is "
                f"whole (written whole or not at all)\n".encode())
    os._exit(128 + signum)
