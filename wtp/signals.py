"""Signals that end a run cleanly: Ctrl-C (SIGINT), SIGTERM (a service manager, `kill`), SIGHUP (the terminal closed).

Inside `deferred_interrupts()` each of them only appends its number to a list, which the run
checks between whole steps (a control tick): the run then ends as if its script had ended, its
outputs complete. The command exits with `exit_code(signum)`: 130 for Ctrl-C, 128 + the signal's
number otherwise (143 for SIGTERM, 129 for SIGHUP), as a shell reports a process the signal ended.
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
from contextlib import contextmanager

from wtp.errors import Interrupted

__all__ = ["ENDING_SIGNALS", "Interrupted", "deferred_interrupts", "die_with_parent", "exit_code", "signal_name"]

ENDING_SIGNALS = tuple(signum for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
                       if not (signum == signal.SIGHUP and signal.getsignal(signum) is signal.SIG_IGN))
"""The signals every handler of wtp takes. A SIGHUP ignored when wtp started (`nohup wtp teach ...`) stays
ignored: the run goes on when the terminal closes. Ctrl-C ignored (a background job of a script) is still
taken, as SIGTERM: `kill -INT` stops the command with its one line."""


def exit_code(signum: int) -> int:
    """128 + the signal's number (130 for SIGINT), the shell's convention."""
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


@contextmanager
def deferred_interrupts(signals: tuple[int, ...] = ENDING_SIGNALS):
    """SIGINT, SIGTERM and SIGHUP inside the block only append to the yielded list (main thread only;
    elsewhere the list stays empty and the signals keep their handlers).

    The block decides what an interrupt means; nothing is raised after it, so a second signal
    while the outputs are written cannot cut them short.
    """
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {signum: signal.signal(signum, lambda signum, frame: received.append(signum)) for signum in signals}
    try:
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def die_with_parent() -> None:
    """Ask Linux to send SIGTERM to this (worker) process when its parent ends (prctl PR_SET_PDEATHSIG);
    end now if the parent has ended already."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent's own stop still ends its workers
        pass
    if os.getppid() == 1:  # the parent ended before the request
        os._exit(1)
