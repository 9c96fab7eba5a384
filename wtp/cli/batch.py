"""`wtp batch` on the terminal: live progress (plain lines when not a terminal), then a summary table."""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from wtp.batch.runner import ScenarioResult, default_jobs, default_programs, run_batch, write_junit


def run_batch_cli(programs: list[Path] | None, out: Path, jobs: int | None, junit: Path | None,
                  console: Console | None = None) -> bool:
    """Run the batch; True when every scenario passed."""
    console = console or Console()
    programs = programs or default_programs()
    jobs = jobs or default_jobs()
    start = time.perf_counter()

    def line(result: ScenarioResult) -> str:
        verdict = "[green]passed[/green]" if result.passed else "[red]FAILED[/red]"
        return f"{result.name}: {verdict} in {result.seconds:.1f} s"

    if console.is_terminal:
        with Progress(TextColumn("[bold]batch[/bold]"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console) as progress:
            task = progress.add_task("scenarios", total=len(programs))

            def on_result(result: ScenarioResult) -> None:
                progress.console.print(line(result))
                progress.advance(task)

            results = run_batch(programs, out, jobs, on_result)
    else:
        console.print(f"batch: {len(programs)} scenarios, {jobs} at a time, outputs in {out}")
        results = run_batch(programs, out, jobs, lambda r: console.print(line(r)))
    elapsed = time.perf_counter() - start
    table = Table(title=f"wtp batch: {sum(r.passed for r in results)}/{len(results)} passed in {elapsed:.1f} s")
    table.add_column("scenario")
    table.add_column("result")
    table.add_column("time", justify="right")
    table.add_column("figures that fell short / error")
    for r in results:
        problem = r.error.splitlines()[0] if r.error else "; ".join(r.failures)
        table.add_row(r.name, "passed" if r.passed else "FAILED", f"{r.seconds:.1f} s", problem)
    console.print(table)
    if junit is not None:
        write_junit(junit, results)
        console.print(f"JUnit XML: {junit}")
    return all(r.passed for r in results)
