"""`wtp batch`: teach -> replay -> report --check for each scenario, in parallel processes.

Each scenario (a teach program with `[expect]` thresholds) runs in a process of its own, forked
for it: `TeachSession(...).run(OUT/NAME)`, `run_replay(OUT/NAME)` (the program's [replay] timing,
toppra by default), then the report and its check against the program's thresholds. The batch prints a line per finished
scenario (a live progress display on a terminal), a summary table, optionally JUnit XML, and
exits 1 when any scenario falls short or fails to run.

Before anything runs, the programs are resolved (a bare NAME is programs/NAME.toml, as for
`wtp teach`) and their names compared: two programs of one name would write into one folder,
so the batch refuses. OUT is locked for the batch (a second batch into it refuses).

Signals: SIGINT, SIGTERM or SIGHUP to the batch stop it. Scenarios not started are not started;
running ones get SIGTERM, which ends their teach or replay cleanly (they are marked
interrupted), and SIGKILL after `STOP_GRACE_S`. The results of those that finished, the table
and the JUnit file are still written. A worker also gets SIGTERM if the batch process dies
(Linux's parent-death signal), so no worker is left behind.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
import traceback
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path

from wtp.config import resolve_named_file
from wtp.errors import WtpError
from wtp.files import FolderLock, file_problem, output_folder, write_text_atomic
from wtp.paths import NOT_PROGRAMS, PROGRAMS_DIR
from wtp.signals import ENDING_SIGNALS, Interrupted, die_with_parent, signal_name

STOP_GRACE_S = 15.0  # how long stopped workers may take to close their outputs before SIGKILL
_POLL_S = 0.2


@dataclass
class ScenarioResult:
    """The outcome of one scenario: passed, the figures that fell short, the error that stopped it, or interrupted."""

    name: str
    program: str
    out_dir: str
    passed: bool
    seconds: float
    failures: list[str] = field(default_factory=list)
    error: str | None = None
    figures: dict = field(default_factory=dict)
    interrupted: bool = False

    @property
    def status(self) -> str:
        return "passed" if self.passed else "interrupted" if self.interrupted else "FAILED"


def default_programs() -> list[Path]:
    """Every programs/*.toml, sorted by name."""
    return sorted(PROGRAMS_DIR.glob("*.toml"))


def run_scenario(program: str, out_root: str) -> ScenarioResult:
    """Teach, replay, report and check one program (runs in a worker process)."""
    from wtp.replay.session import run_replay
    from wtp.report.build import write_report
    from wtp.report.checks import check_expect_keys, check_report, lookup
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

    start = time.perf_counter()
    name = Path(program).stem
    out_dir = Path(out_root) / name

    def interrupted(why: str) -> ScenarioResult:
        return ScenarioResult(name, str(program), str(out_dir), False, time.perf_counter() - start, [], why,
                              interrupted=True)

    try:
        scenario = load_scenario(program)
        check_expect_keys(scenario.expect, scenario.source)
        name = scenario.name
        out_dir = Path(out_root) / name
        taught = TeachSession(scenario).run(out_dir, replace=True)  # the batch owns its folders
        if taught.ended_by == "interrupt":
            return interrupted(f"interrupted ({signal_name(taught.signum)}) while teaching; what was taught is "
                               f"in {out_dir}")
        run_replay(out_dir, timing=scenario.replay.timing, speed=scenario.replay.speed,
                   jerk_limited=scenario.replay.jerk_limited)
        report = write_report(out_dir)
        failures = check_report(report, scenario.expect)
        figures = {key: lookup(report, key, None) for key in scenario.expect}
        return ScenarioResult(name, str(program), str(out_dir), not failures, time.perf_counter() - start,
                              failures, None, figures)
    except Interrupted as stop:
        return interrupted(str(stop))
    except Exception as error:  # a scenario that cannot run is a failed scenario, with its reason
        detail = f"{type(error).__name__}: {' '.join(str(error).split())}"  # the table's and JUnit's one line
        if not isinstance(error, WtpError):  # a bug: where it happened, below that line (JUnit's text)
            detail += "\n" + traceback.format_exc(limit=6)
        return ScenarioResult(name, str(program), str(out_dir), False, time.perf_counter() - start, [], detail)


def resolve_programs(programs: list[Path | str]) -> list[Path]:
    """Each program as a file (a bare NAME is programs/NAME.toml); refuses missing files, programs that do not
    load, with their tools (a ConfigError naming the file and the key: nothing runs) and shared names."""
    from wtp.report.checks import check_expect_keys
    from wtp.teach.scenario import load_program_tools, load_scenario

    if not programs:
        raise WtpError(f"no programs to run (none given, and none in {PROGRAMS_DIR})")
    paths = []
    for program in programs:
        path = resolve_named_file(program, PROGRAMS_DIR, "program", NOT_PROGRAMS)
        if (problem := file_problem(path)) is not None:
            raise WtpError(f"{program}: " + ("no such program file" if problem == "missing" else problem))
        paths.append(path)
    owners: dict[str, Path] = {}
    for path in paths:
        scenario = load_scenario(path)
        check_expect_keys(scenario.expect, scenario.source)
        load_program_tools(scenario)  # its tool file (and [true_tool]) too: a missing tool ran the others first
        name = scenario.name
        if name in owners:
            raise WtpError(f"{owners[name]} and {path} are both named {name!r}: their outputs would share one folder; "
                           f"rename one")
        owners[name] = path
    return paths


def run_batch(programs: list[Path], out_root: Path, jobs: int, on_result=None,
              stop: list[int] | None = None, on_start=None) -> list[ScenarioResult]:
    """Run every program, `jobs` at a time, a forked process each; `on_start()` once the output folder is
    made and locked (a header: a bad or busy --out is refused before it), `on_result(result)` as each finishes.

    `stop` is a list that a signal handler fills (`wtp.signals.deferred_interrupts`): once it is
    not empty, the batch stops as the module docstring says. Results are in program order.
    """
    programs = resolve_programs(programs)
    if jobs < 1:
        raise WtpError(f"--jobs must be at least 1, got {jobs}")
    stop = [] if stop is None else stop
    with FolderLock(output_folder(out_root), "batch"):
        if on_start is not None:
            on_start()
        results = _schedule([str(p) for p in programs], str(out_root), jobs, on_result, stop)
    return [results[str(p)] for p in programs]


@dataclass
class _Worker:
    program: str
    process: multiprocessing.Process
    connection: object
    started: float


def _schedule(programs: list[str], out_root: str, jobs: int, on_result, stop: list[int]) -> dict[str, ScenarioResult]:
    context = multiprocessing.get_context("fork")
    waiting, running, results = list(programs), [], {}

    def finish(worker: _Worker, result: ScenarioResult) -> None:
        running.remove(worker)
        worker.process.join()
        worker.connection.close()
        results[worker.program] = result
        if on_result is not None:
            on_result(result)

    def collect(timeout: float) -> None:
        ready = wait([w.connection for w in running] + [w.process.sentinel for w in running], timeout=timeout)
        for worker in list(running):
            if worker.connection in ready or worker.process.sentinel in ready:
                finish(worker, _receive(worker, out_root, stopped=stop[0] if stop else None))

    while (waiting or running) and not stop:
        while waiting and len(running) < jobs and not stop:
            program = waiting.pop(0)
            receiver, sender = context.Pipe(duplex=False)
            process = context.Process(target=_worker_main, args=(program, out_root, sender), daemon=True)
            process.start()
            sender.close()
            running.append(_Worker(program, process, receiver, time.perf_counter()))
        collect(_POLL_S)
    if stop:
        for worker in running:
            if worker.process.is_alive():
                os.kill(worker.process.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        while running and time.monotonic() < deadline:
            collect(min(_POLL_S, max(deadline - time.monotonic(), 0.0)))
        for worker in list(running):
            worker.process.kill()
            finish(worker, _interrupted(worker.program, out_root, time.perf_counter() - worker.started,
                                        f"stopped ({signal_name(stop[0])}): it did not end within {STOP_GRACE_S:g} s"))
        for program in waiting:
            results[program] = _interrupted(program, out_root, 0.0, f"not started: the batch was stopped "
                                                                    f"({signal_name(stop[0])})")
    return results


def _receive(worker: _Worker, out_root: str, stopped: int | None = None) -> ScenarioResult:
    """The worker's result, or an error result if it died without one (an interrupted one if the batch was
    stopped by signal `stopped` and had sent the worker its SIGTERM: replay and report end at once on it)."""
    try:
        if worker.connection.poll():
            return worker.connection.recv()
    except (EOFError, OSError):
        pass
    worker.process.join()
    code = worker.process.exitcode
    how = f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
    if stopped is not None and code == -signal.SIGTERM:
        return _interrupted(worker.program, out_root, time.perf_counter() - worker.started,
                            f"stopped ({signal_name(stopped)}) before it finished")
    name = _program_name(worker.program)
    return ScenarioResult(name, worker.program, str(Path(out_root) / name), False, time.perf_counter() - worker.started,
                          [], f"the worker process ended without a result ({how})")


def _interrupted(program: str, out_root: str, seconds: float, why: str) -> ScenarioResult:
    name = _program_name(program)
    return ScenarioResult(name, program, str(Path(out_root) / name), False, seconds, [], why, interrupted=True)


def _program_name(program: str) -> str:
    """The program's `name`, which names its folder and row (its file's stem if it no longer loads): for a
    scenario whose worker gave no result."""
    from wtp.teach.scenario import load_scenario

    try:
        return load_scenario(program).name
    except WtpError:
        return Path(program).stem


def _worker_main(program: str, out_root: str, connection) -> None:
    """A worker: the batch decides about Ctrl-C (it forwards SIGTERM); it dies with the batch."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # a hang-up ends it with the batch, unless the batch runs under nohup (wtp.signals.ENDING_SIGNALS)
    signal.signal(signal.SIGHUP, signal.SIG_DFL if signal.SIGHUP in ENDING_SIGNALS else signal.SIG_IGN)
    die_with_parent()
    result = run_scenario(program, out_root)
    connection.send(result)
    connection.close()


def junit_xml(results: list[ScenarioResult]) -> str:
    """JUnit XML: one test case per scenario; a shortfall is a <failure>, a crash or an interruption an <error>."""
    suite = ET.Element("testsuite", name="wtp batch", tests=str(len(results)),
                       failures=str(sum(1 for r in results if r.failures)),
                       errors=str(sum(1 for r in results if r.error)),
                       time=f"{sum(r.seconds for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="wtp.batch", name=r.name, time=f"{r.seconds:.3f}")
        if r.error:
            ET.SubElement(case, "error", message=r.error.splitlines()[0],
                          type="interrupted" if r.interrupted else "error").text = r.error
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
