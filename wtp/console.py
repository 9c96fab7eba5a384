"""The terminal output of every command: a rich Console that survives a closed pipe.

`wtp batch ... | head -1` (or `| true`) closes standard output while the command runs. rich's
default then exits the program (exit 1, silently, before a batch ran anything); here the
console goes quiet instead, says so once on standard error, and the command carries on to its
end and its exit code: its files (recordings, reports, JUnit) are what matters.
"""

from __future__ import annotations

import os
import sys

from rich.console import Console
from rich.markup import escape

__all__ = ["PipeSafeConsole", "echo", "escape", "stdout_closed"]


class PipeSafeConsole(Console):
    """A Console that, when standard output turns into a broken pipe, stops printing and goes on."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        stdout_closed()


def stdout_closed() -> None:
    """Standard output turned out a broken pipe: later writes (and the interpreter's final flush) go nowhere
    instead of failing again, and standard error says so once."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    except OSError:
        pass
    try:
        sys.stderr.write("wtp: standard output was closed (broken pipe); carrying on without printing\n")
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):
        pass


_plain: PipeSafeConsole | None = None


def echo(text: str) -> None:
    """A line on standard output as written (no markup, not wrapped), through a `PipeSafeConsole`: a closed pipe
    is said once and the command goes on; a full device raises the OSError."""
    global _plain
    if _plain is None:
        _plain = PipeSafeConsole(soft_wrap=True, highlight=False, markup=False, emoji=False)
    _plain.print(text)
