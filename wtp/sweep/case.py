"""One case of a study on a worker: its program and tool text written out, teach -> replay -> report, its row.

`run_case` is what every engine calls, in a local process or on a cluster worker. It needs nothing
of the submitting machine: the spec carries the program and the tool as text. Where the outputs go:

- `outputs="here"`: into `case_dir` (the local engine: the study's own folder);
- `outputs="pack"`: into a temporary folder, returned zipped in the row (`_outputs_zip`) for the
  client to unpack (a cluster engine: the worker may be another machine);
- `outputs="none"` (--figures-only): a temporary folder, removed; the report's figures are computed
  without its plots and page.

The row: the case's figures, `status` ("ok" or "failed"), `error` (one line) and `traceback`, the
seed, the wtp version of the worker, `ended_by` (how the teach session ended) and `seconds`.
A session interrupted by SIGINT raises `CaseInterrupted` instead: the case is incomplete, no row.
"""

from __future__ import annotations

import io
import json
import math
import shutil
import tempfile
import threading
import time
import traceback
import zipfile
from pathlib import Path
from typing import Any

from wtp import __version__
from wtp.errors import WtpError
from wtp.files import write_json_atomic, write_text_atomic
from wtp.sweep.study import CASE_FILE_PROGRAM, CASE_FILE_TOOL

INPUTS = "inputs"
"""The case folder's sub-folder with the program and tool files it was taught from."""
OUTPUT_MODES = ("here", "pack", "none")
_ONE_CASE_AT_A_TIME = threading.Lock()
"""A worker with several threads (dask's --nthreads) still runs one case at a time: pyplot's state is global."""


class CaseInterrupted(WtpError):
    """The case's teach session was interrupted (SIGINT): it is incomplete and leaves no row."""


def run_case(spec: dict, figures: tuple[str, ...], outputs: str = "none", case_dir: str | None = None) -> dict:
    """Teach, replay and report one case; its row (see the module docstring). Never raises but CaseInterrupted."""
    if outputs not in OUTPUT_MODES:
        raise ValueError(f"outputs must be one of {OUTPUT_MODES}, got {outputs!r}")
    with _ONE_CASE_AT_A_TIME:
        return _run_case(spec, figures, outputs, case_dir)


def _run_case(spec: dict, figures: tuple[str, ...], outputs: str, case_dir: str | None) -> dict:
    start = time.perf_counter()
    row: dict[str, Any] = {"seed": spec["seed"], "wtp_version": __version__, "status": "failed", "error": None,
                           "traceback": None, "ended_by": None}
    temporary = None
    try:
        if outputs == "here":
            directory = Path(case_dir)
            if directory.exists():  # what an interrupted run left: never mixed with this run's outputs
                shutil.rmtree(directory)
        else:
            temporary = tempfile.mkdtemp(prefix="wtp-case-")
            directory = Path(temporary) / "case"
        report, ended_by = _teach_replay_report(spec, directory, figures_only=outputs == "none")
        row["ended_by"] = ended_by
        row.update(collect_figures(report, figures))
        row["status"] = "ok"
        if outputs == "pack":
            row["_outputs_zip"], row["_outputs_root"] = zip_folder(directory), str(directory)
    except CaseInterrupted:
        raise
    except Exception as error:  # a failed case is a row with its error, whatever it was
        row["error"] = one_line(error)
        row["traceback"] = traceback.format_exc()
        for figure in figures:
            row.setdefault(figure, None)
    finally:
        if temporary is not None:
            shutil.rmtree(temporary, ignore_errors=True)
    row["seconds"] = time.perf_counter() - start
    return row


def _teach_replay_report(spec: dict, directory: Path, figures_only: bool) -> tuple[dict, str]:
    from wtp.replay.session import run_replay
    from wtp.report.build import build_report, write_report
    from wtp.report.figures import clean
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

    inputs = directory / INPUTS
    inputs.mkdir(parents=True)
    write_text_atomic(inputs / CASE_FILE_TOOL, spec["tool_text"])
    write_text_atomic(inputs / CASE_FILE_PROGRAM, spec["program_text"])
    scenario = load_scenario(inputs / CASE_FILE_PROGRAM)
    result = TeachSession(scenario).run(directory)
    if result.ended_by == "interrupt":
        raise CaseInterrupted("interrupted while teaching")
    replay = scenario.replay
    run_replay(directory, timing=replay.timing, speed=replay.speed, jerk_limited=replay.jerk_limited, seed=spec["seed"])
    report = clean(build_report(directory).figures) if figures_only else write_report(directory)
    return report, result.ended_by


def collect_figures(report: dict, figures: tuple[str, ...]) -> dict:
    """{figure: value} from report.json's content; a figure the report does not have is an error."""
    from wtp.report.checks import lookup

    out = {}
    for figure in figures:
        try:
            value = lookup(report, figure)
        except KeyError:
            raise WtpError(f"the report has no figure {figure!r}") from None
        if not _is_figure(value):
            raise WtpError(f"report figure {figure!r} is not a number, string or list of numbers: "
                           f"{str(value)[:60]}")
        out[figure] = value
    return out


def _is_figure(value: object) -> bool:
    if value is None or isinstance(value, (bool, int, str)):
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    # a list of numbers, some of them null where the report could not say (a hands-off case's per-axis errors)
    return isinstance(value, list) and all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                                           for v in value)


def one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    message = text[0] if text else ""
    return message if isinstance(error, WtpError) else f"{type(error).__name__}: {message}"


def zip_folder(directory: Path) -> bytes:
    """The folder's files as a zip (stored: recordings and PNGs are compressed already)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for path in sorted(directory.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(directory).as_posix())
    return buffer.getvalue()


def unzip_folder(data: bytes, directory: Path, worker_root: str) -> None:
    """Unpack a `zip_folder` archive into `directory` (made whole under a .part name, then renamed).

    The paths that program.json and report.json hold (the program, its tool file, the folder) named the
    worker's folder `worker_root`; they are rewritten to name `directory`, so that `wtp replay` and
    `wtp report` work on the unpacked case as on one taught here.
    """
    part = directory.with_name(directory.name + ".part")
    shutil.rmtree(part, ignore_errors=True)
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        for name in archive.namelist():
            target = (part / name).resolve()
            if part.resolve() not in target.parents:
                raise WtpError(f"case archive names a file outside its folder: {name!r}")
        archive.extractall(part)
    for name in ("program.json", "report.json"):
        if (part / name).is_file():
            data = json.loads((part / name).read_text(encoding="utf-8"))
            write_json_atomic(part / name, _relocated(data, worker_root, str(directory.resolve())))
    if directory.exists():
        shutil.rmtree(directory)
    part.rename(directory)


def _relocated(value: Any, old: str, new: str) -> Any:
    if isinstance(value, str):
        return new + value[len(old):] if value == old or value.startswith(old + "/") else value
    if isinstance(value, list):
        return [_relocated(v, old, new) for v in value]
    if isinstance(value, dict):
        return {k: _relocated(v, old, new) for k, v in value.items()}
    return value
