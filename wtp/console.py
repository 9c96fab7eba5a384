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

__all__ = ["PipeSafeConsole", "escape"]


class PipeSafeConsole(Console):
    """A Console that, when standard output turns into a broken pipe, stops printing and goes on."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        try:  # later writes (and the interpreter's final flush) go nowhere instead of failing again
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass
        try:
            sys.stderr.write("wtp: standard output was closed (broken pipe); carrying on without printing\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
