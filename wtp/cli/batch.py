"""`wtp batch` on the terminal: live progress (plain lines when not a terminal), then a summary table.

Everything that could stop the batch late is checked before it starts: `--jobs` at least 1, the programs
(each loads, its [expect] keys exist) and their names, the `--junit` file's folder (made if missing), the
`--out` folder. Ctrl-C, SIGTERM or SIGHUP stop the scenarios (wtp.batch.runner); the table and the
JUnit file are still written, the stopped scenarios marked interrupted, and the command exits 128 +
the signal's number.
"""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from wtp.batch.runner import ScenarioResult, default_jobs, default_programs, resolve_programs, run_batch, write_junit
from wtp.console import PipeSafeConsole, escape
from wtp.errors import WtpError
from wtp.teach.outputs import prepare_user_output_file
from wtp.names import MAX_JOBS
from wtp.signals import Interrupted, deferred_interrupts, signal_name

_VERDICT = {"passed": "[green]passed[/green]", "FAILED": "[red]FAILED[/red]", "interrupted": "[yellow]interrupted[/yellow]"}


def run_batch_cli(programs: list[Path] | None, out: Path, jobs: int | None, junit: Path | None,
                  console: Console | None = None) -> bool:
    """Run the batch; True when every scenario passed (Interrupted when a signal stopped it)."""
    console = console or PipeSafeConsole()
    if jobs is not None and not 1 <= jobs <= MAX_JOBS:
        raise WtpError(f"--jobs must be between 1 and {MAX_JOBS}, got {jobs}")
    programs = resolve_programs(programs or default_programs())  # a bad name or file is refused before the header
    if junit is not None:  # its folder made now (CI writes it into --out): a bad path fails before the batch runs
        prepare_user_output_file(junit, "--junit")
    jobs = jobs or default_jobs()
    start = time.perf_counter()

    def line(result: ScenarioResult) -> str:
        return f"{escape(result.name)}: {_VERDICT[result.status]} in {result.seconds:.1f} s"

    with deferred_interrupts() as stop:
        if console.is_terminal:
            with Progress(TextColumn("[bold]batch[/bold]"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          console=console) as progress:
                task = progress.add_task("scenarios", total=len(programs))

                def on_result(result: ScenarioResult) -> None:
                    progress.console.print(line(result))
                    progress.advance(task)

                results = run_batch(programs, out, jobs, on_result, stop)
        else:
            header = (f"batch: {len(programs)} scenario{'s' if len(programs) != 1 else ''}, {jobs} at a time, "
                      f"outputs in {escape(str(out))}")
            results = run_batch(programs, out, jobs, lambda r: console.print(line(r)), stop,
                                on_start=lambda: console.print(header))
        elapsed = time.perf_counter() - start
        passed = sum(r.passed for r in results)
        stopped = f", stopped by {signal_name(stop[0])}" if stop else ""
        table = Table(title=f"wtp batch: {passed}/{len(results)} passed in {elapsed:.1f} s{stopped}")
        table.add_column("scenario")
        table.add_column("result")
        table.add_column("time", justify="right")
        table.add_column("figures that fell short / error")
        for r in results:
            problem = r.error.splitlines()[0] if r.error else "; ".join(r.failures)
            table.add_row(escape(r.name), r.status, f"{r.seconds:.1f} s", escape(problem))
        console.print(table)
        if junit is not None:
            write_junit(junit, results)
            console.print(f"JUnit XML: {escape(str(junit))}")
    if stop:
        raise Interrupted(f"batch stopped ({signal_name(stop[0])}): {passed} passed, "
                          f"{sum(r.interrupted for r in results)} interrupted; the table and JUnit show what finished",
                          stop[0])
    return all(r.passed for r in results)
