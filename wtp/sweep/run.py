"""`wtp sweep`: every case of a study through an engine, its row saved as it finishes, then the tables and the page.

Resumable: a case whose complete row is in OUT/rows is not run again (`retry_failed` also re-runs the
failed ones). Interrupted (KeyboardInterrupt, which the CLI also raises on SIGTERM): the engine stops its
workers, the rows of the finished cases stay, the tables are written for them, and the interrupt goes on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from wtp.sweep.case import unzip_folder
from wtp.sweep.engines import check_engine, open_engine
from wtp.sweep.results import ResultStore, write_tables
from wtp.sweep.study import Study, check_study


@dataclass
class SweepResult:
    """What a sweep did: every case's row (study order), how many ran now, the shortfalls of [expect]."""

    rows: list[dict]
    ran: int
    skipped: int
    seconds: float
    engine: str
    shortfalls: list[str] = field(default_factory=list)
    tables: tuple[Path, Path] | None = None
    summary: Path | None = None


def run_sweep(study: Study, out: Path, engine: str = "local", jobs: int = 1, address: str | None = None,
              figures_only: bool = False, retry_failed: bool = False, summary: bool = True,
              on_start: Callable[[int, int, str], None] | None = None,
              on_row: Callable[[dict], None] | None = None) -> SweepResult:
    """Run the study's missing cases; `on_start(to run, already done, engine)` once, `on_row(row)` per finished case."""
    out = Path(out)
    start = time.perf_counter()
    check_engine(engine, address)  # before the folder is made: options that cannot work leave nothing behind
    store = ResultStore(out, study)
    try:
        rows: dict[str, dict] = {}
        todo = []
        for case in study.cases:
            row = store.finished(case, figures_only)
            if row is not None and not (retry_failed and row["status"] == "failed"):
                rows[case.id] = row
            else:
                todo.append(case)
        runner = open_engine(engine, jobs, address) if todo else None
        description = runner.describe() if runner else "nothing to run"
        if on_start is not None:
            on_start(len(todo), len(rows), description)
        by_id = {case.id: case for case in todo}
        ran, interrupted = 0, True
        try:
            if runner is not None:
                tasks = [(case.id, case.spec, store.case_folder(case)) for case in todo]
                for case_id, result in runner.run(tasks, study.figures, figures_only):
                    case = by_id[case_id]
                    outputs = result.pop("_outputs_zip", None)
                    if outputs is not None:
                        unzip_folder(outputs, store.case_folder(case), result.pop("_outputs_root"))
                    rows[case_id] = store.save(case, result, figures_only)
                    ran += 1
                    if on_row is not None:
                        on_row(rows[case_id])
            interrupted = False
        finally:
            if runner is not None:
                runner.close(interrupted)
            ordered = [rows[case.id] for case in study.cases if case.id in rows]
            tables = write_tables(out, study, ordered)
        result = SweepResult(rows=ordered, ran=ran, skipped=len(study.cases) - len(todo),
                             seconds=time.perf_counter() - start, engine=description, tables=tables)
        if len(ordered) == len(study.cases):
            result.shortfalls = check_study(study, ordered)
        if summary:
            from wtp.sweep.summary import write_summary

            result.summary = write_summary(out, study, ordered, result.shortfalls)
        return result
    finally:
        store.close()
