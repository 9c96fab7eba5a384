"""`wtp sweep` on the terminal: a live progress bar with ETA (a line per case when not a terminal), then a summary."""

from __future__ import annotations

import signal
from contextlib import contextmanager
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)

from wtp.console import PipeSafeConsole
from wtp.signals import ENDING_SIGNALS
from wtp.sweep.run import SweepResult, run_sweep
from wtp.sweep.study import load_study


class Terminated(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP (`signum`): the workers are stopped and the finished rows kept; exit 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def ending_signals_as_interrupt():
    """Inside the block, SIGINT, SIGTERM and SIGHUP raise `Terminated` in the main thread, as they end wtp teach
    and batch: also when the sweep was started with SIGINT ignored (a background job of a script), where Python
    installs no KeyboardInterrupt of its own."""
    def handler(signum, frame):
        raise Terminated(signum)

    previous = {signum: signal.signal(signum, handler) for signum in ENDING_SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def run_sweep_cli(study_path: Path, out: Path, jobs: int, engine: str, address: str | None, figures_only: bool,
                  retry_failed: bool, console: Console | None = None) -> SweepResult:
    """Load (and validate) the study, run it, print where the results are and the [expect] verdict."""
    console = console or PipeSafeConsole(soft_wrap=True)  # paths and case lines stay whole, to copy
    study = load_study(study_path)
    name = escape(study.name)

    def line(row: dict) -> str:
        what = ", ".join(f"{k}={v}" for k, v in row.items() if k in study.axes)
        if row["status"] == "ok":
            return f"{row['case']} ok in {row['seconds']:.1f} s ({escape(what)})"
        return f"[red]{row['case']} failed[/red] ({escape(what)}): {escape(str(row['error']))}"

    with ending_signals_as_interrupt():
        if console.is_terminal:
            with Progress(TextColumn(f"[bold]sweep[/bold] {name}"), BarColumn(), MofNCompleteColumn(),
                          TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console) as progress:
                task = progress.add_task("cases", total=None)

                def on_start(todo: int, done: int, engine_text: str) -> None:
                    progress.console.print(f"{len(study.cases)} cases: {done} done before, {_to_run(todo, engine_text)}; "
                                           f"outputs in {escape(str(out))}")
                    progress.update(task, total=todo)

                def on_row(row: dict) -> None:
                    if row["status"] != "ok":
                        progress.console.print(line(row))
                    progress.advance(task)

                result = run_sweep(study, out, engine, jobs, address, figures_only, retry_failed,
                                   on_start=on_start, on_row=on_row)
        else:
            result = run_sweep(study, out, engine, jobs, address, figures_only, retry_failed,
                               on_start=lambda todo, done, e: console.print(
                                   f"sweep {name}: {len(study.cases)} cases, {done} done before, {_to_run(todo, e)}; "
                                   f"outputs in {escape(str(out))}"),
                               on_row=lambda row: console.print(line(row)))
    failed = sum(1 for r in result.rows if r["status"] != "ok")
    console.print(f"sweep {name}: {result.ran} cases run, {result.skipped} done before, {failed} failed, "
                  f"in {result.seconds:.1f} s")
    if result.tables:
        console.print(f"results: {escape(str(result.tables[0]))}, {escape(str(result.tables[1]))}")
    if result.summary:
        console.print(f"summary: {escape(str(result.summary))}")
    if study.expect:
        if result.shortfalls:
            console.print("[red]the study's \\[expect] fell short:[/red]")
            for shortfall in result.shortfalls:
                console.print(f"  {escape(shortfall)}")
        else:
            console.print("the study's \\[expect] held")
    return result


def _to_run(todo: int, engine_text: str) -> str:
    """'N to run on the ENGINE', or 'none to run' when every case is done (the engine's text is then 'nothing to
    run': it read "0 to run on the nothing to run")."""
    return f"{todo} to run on the {escape(engine_text)}" if todo else "none to run"
