"""`wtp batch`: teach -> replay -> report --check for each scenario, in parallel processes.

Each scenario (a teach program with `[expect]` thresholds) runs in its own process:
`TeachSession(...).run(OUT/NAME)`, `run_replay(OUT/NAME)` (the program's [replay] timing, toppra by default), then the report and its
check against the program's thresholds. The batch prints a line per finished scenario (a live
progress display on a terminal), a summary table, optionally JUnit XML, and exits 1 when any
scenario falls short or fails to run.
"""

from __future__ import annotations

import os
import time
import traceback
import xml.etree.ElementTree as ET
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from wtp.errors import WtpError
from wtp.files import write_text_atomic
from wtp.paths import PROGRAMS_DIR


@dataclass
class ScenarioResult:
    """The outcome of one scenario: passed, the figures that fell short, or the error that stopped it."""

    name: str
    program: str
    out_dir: str
    passed: bool
    seconds: float
    failures: list[str] = field(default_factory=list)
    error: str | None = None
    figures: dict = field(default_factory=dict)


def default_programs() -> list[Path]:
    """Every programs/*.toml, sorted by name."""
    return sorted(PROGRAMS_DIR.glob("*.toml"))


def run_scenario(program: str, out_root: str) -> ScenarioResult:
    """Teach, replay, report and check one program (runs in a worker process)."""
    from wtp.replay.session import run_replay
    from wtp.report.build import write_report
    from wtp.report.checks import check_report, lookup
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

    start = time.perf_counter()
    name = Path(program).stem
    out_dir = Path(out_root) / name
    try:
        scenario = load_scenario(program)
        name = scenario.name
        out_dir = Path(out_root) / name
        TeachSession(scenario).run(out_dir)
        run_replay(out_dir, timing=scenario.replay.timing, speed=scenario.replay.speed,
                   jerk_limited=scenario.replay.jerk_limited)
        report = write_report(out_dir)
        failures = check_report(report, scenario.expect)
        figures = {key: lookup(report, key, None) for key in scenario.expect}
        return ScenarioResult(name, str(program), str(out_dir), not failures, time.perf_counter() - start,
                              failures, None, figures)
    except Exception as error:  # a scenario that cannot run is a failed scenario, with its reason
        detail = str(error) if isinstance(error, WtpError) else traceback.format_exc(limit=6)
        return ScenarioResult(name, str(program), str(out_dir), False, time.perf_counter() - start,
                              [], f"{type(error).__name__}: {detail}")


def run_batch(programs: list[Path], out_root: Path, jobs: int, on_result=None) -> list[ScenarioResult]:
    """Run every program, `jobs` at a time; `on_result(result)` as each finishes. Results in program order."""
    if not programs:
        raise WtpError(f"no programs to run (none given, and none in {PROGRAMS_DIR})")
    for program in programs:
        if not Path(program).is_file():
            raise WtpError(f"{program}: no such program file")
    out_root.mkdir(parents=True, exist_ok=True)
    results: dict[str, ScenarioResult] = {}
    # a worker per scenario at most: each gets a fresh interpreter state (fork of this one)
    with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(programs)))) as pool:
        futures = {pool.submit(run_scenario, str(p), str(out_root)): str(p) for p in programs}
        for future in as_completed(futures):
            result = future.result()
            results[futures[future]] = result
            if on_result is not None:
                on_result(result)
    return [results[str(p)] for p in programs]


def junit_xml(results: list[ScenarioResult]) -> str:
    """JUnit XML: one test case per scenario; a shortfall is a <failure>, a crash an <error>."""
    suite = ET.Element("testsuite", name="wtp batch", tests=str(len(results)),
                       failures=str(sum(1 for r in results if r.failures)),
                       errors=str(sum(1 for r in results if r.error)),
                       time=f"{sum(r.seconds for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="wtp.batch", name=r.name, time=f"{r.seconds:.3f}")
        if r.error:
            ET.SubElement(case, "error", message=r.error.splitlines()[0]).text = r.error
        elif r.failures:
            ET.SubElement(case, "failure", message=f"{len(r.failures)} figure(s) fell short").text = \
                "\n".join(r.failures)
        out = ET.SubElement(case, "system-out")
        out.text = "\n".join(f"{k} = {v}" for k, v in r.figures.items()) + f"\noutputs: {r.out_dir}"
    return ET.tostring(suite, encoding="unicode", xml_declaration=True) + "\n"


def write_junit(path: Path, results: list[ScenarioResult]) -> None:
    write_text_atomic(path, junit_xml(results))


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)))
