"""What a report is made from: the teach (and replay) folder's files, read and checked together."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wtp.errors import ConfigError, WtpError
from wtp.files import file_problem, read_input_text
from wtp.teach.program import teach_program_file

__all__ = ["Inputs", "event_times", "load_inputs"]


@dataclass
class Inputs:
    """What a report is made from (loaded and checked by `load_inputs`)."""

    directory: Path
    program: Any                 # wtp.teach.program.TaughtProgram
    teach_summary: dict
    teach: Any                   # wtp.recording.reader.Recording of teach.mcap
    replay: Any | None = None    # of replay.mcap
    trajectory: dict | None = None
    scenario: Any | None = None  # wtp.teach.scenario.Scenario of the teach program, if it could be read
    scenario_problem: str | None = None
    notes: list[str] = field(default_factory=list)
    run_id: str | None = None    # the teach session's, shared by every input


def load_inputs(directory: Path) -> Inputs:
    """Reads the folder; a missing program.json, teach.json or teach.mcap is a WtpError naming it."""
    from wtp.teach.program import load_program, tool_file_changed
    from wtp.recording.reader import read_recording
    from wtp.teach.scenario import load_scenario

    from wtp.teach.outputs import TEACH_FILES, check_same_run, interrupted_teach_hint, no_session_folder

    directory = Path(directory)
    if not directory.is_dir():
        raise no_session_folder(directory, f"run `wtp teach PROGRAM --out {directory}` first")
    hint = interrupted_teach_hint(directory)
    if hint is not None:
        raise WtpError(hint)
    for name in ("program.json", "teach.json", "teach.mcap"):
        if (problem := file_problem(directory / name)) is not None:
            raise WtpError(f"{directory / name}: {problem} (run `wtp teach PROGRAM --out {directory}` first)")
    program = load_program(directory / "program.json")
    changed = tool_file_changed(program)
    run_id = check_same_run(directory, TEACH_FILES, advice=f"teach again into {directory} with --force")
    try:
        teach_summary = json.loads(read_input_text(directory / "teach.json"))
    except ConfigError as e:
        raise WtpError(f"{directory / 'teach.json'}: cannot read ({e.problem})") from None
    except json.JSONDecodeError as e:
        raise WtpError(f"{directory / 'teach.json'}: cannot read ({e})") from None
    check_teach_summary(teach_summary, directory / "teach.json")
    inputs = Inputs(directory=directory, program=program, teach_summary=teach_summary,
                    teach=read_recording(directory / "teach.mcap"))
    if changed is not None:
        inputs.notes.append(changed)
    if inputs.teach.n_ticks < 2:
        raise WtpError(f"{directory / 'teach.mcap'}: fewer than two ticks recorded")
    inputs.run_id = run_id
    program_file = teach_program_file(program)
    try:
        if not program_file:
            raise WtpError("program.json has no settings.program")
        inputs.scenario = load_scenario(program_file)
    except WtpError as error:
        inputs.scenario_problem = str(error)
        inputs.notes.append(f"the teach program cannot be read ({error}): the offline comparison uses the default "
                            f"encoder model and leaves out mode none")
    replay_path, trajectory_path = directory / "replay.mcap", directory / "trajectory.json"
    if not any(map(os.path.lexists, (replay_path, trajectory_path))):
        inputs.notes.append("no replay yet: run `wtp replay DIR` for the tracking and replay sections")
        return inputs
    # a replay writes both together (wtp.files.write_all_atomic): one without the other was deleted or damaged since
    for path, what, other in ((replay_path, "recording", trajectory_path), (trajectory_path, "trajectory", replay_path)):
        if (problem := file_problem(path)) is not None:
            problem = f"missing beside {other.name}: the replay's {what} was deleted or moved" if problem == "missing" \
                else f"{problem} (the replay's {what})"
            raise WtpError(f"{path}: {problem}; run `wtp replay {directory}` again")
    again = f"run `wtp replay {directory}` again"
    check_same_run(directory, (*TEACH_FILES, "replay.mcap", "trajectory.json"), advice=again)
    check_same_run(directory, ("replay.mcap", "trajectory.json"), key="replay_id", advice=again)
    from wtp.replay.trajectory_file import read_trajectory_file

    checked = read_trajectory_file(trajectory_path, len(program.poses))  # one check, the exports' too
    inputs.trajectory = checked.data
    try:
        inputs.trajectory["pose_times_s"] = checked.pose_times_s.tolist()
        inputs.trajectory["samples"].update(q=checked.q, qd=checked.qd, qdd=checked.qdd)
        float(inputs.trajectory["duration_s"]), float(inputs.trajectory["soft_start"]["duration_s"])
    except (KeyError, TypeError, ValueError) as e:
        raise WtpError(f"{trajectory_path}: not a trajectory file ({type(e).__name__}: {e})") from None
    _check_same_program(inputs.trajectory, program, trajectory_path)
    inputs.replay = read_recording(replay_path)
    timing = inputs.replay.metadata.get("timing")
    if timing is not None and timing != inputs.trajectory["method"]:
        raise WtpError(f"{replay_path} was replayed with {timing} timing but {trajectory_path} says "
                       f"{inputs.trajectory['method']}: run `wtp replay {directory}` again")
    return inputs


def check_teach_summary(summary: object, path: Path) -> None:
    """What the report reads of teach.json has the types a session writes, or a WtpError naming the file and the
    key: every figure a number (or null), the strings strings, the events a list of {time_s, kind, message}, the
    stability and script sections objects (or null)."""
    from wtp.report.checks import NUMERIC_KEYS

    if not isinstance(summary, dict):
        raise WtpError(f"{path}: expected a JSON object")
    for key in ("stability", "script", "threshold_force_N", "threshold_torque_Nm"):
        if summary.get(key) is not None and not isinstance(summary[key], dict):
            raise WtpError(f"{path}: {key}: expected an object or null, got {summary[key]!r:.40}")
    for key in sorted(k.split(".", 1)[1] for k in NUMERIC_KEYS if k.startswith("teach.")):  # "stability.x" too
        *sections, name = key.split(".")
        table = summary
        for section in sections:
            table = table.get(section) or {}
        value = table.get(name)
        if not (value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))):
            raise WtpError(f"{path}: {key}: expected a number or null, got {value!r:.40}")
    for key in ("ended_by", "compensation", "motion", "run_id"):
        if key in summary and not isinstance(summary[key], str):
            raise WtpError(f"{path}: {key}: expected a string, got {summary[key]!r:.40}")
    events = summary.get("events", [])
    if not isinstance(events, list):
        raise WtpError(f"{path}: events: expected a list of events, got {events!r:.40}")
    for i, event in enumerate(events):
        if not (isinstance(event, dict) and isinstance(event.get("kind"), str) and isinstance(event.get("message"), str)
                and isinstance(event.get("time_s"), (int, float)) and not isinstance(event.get("time_s"), bool)):
            raise WtpError(f"{path}: events[{i}]: expected {{time_s: number, kind: string, message: string}}, "
                           f"got {event!r:.60}")


def _check_same_program(trajectory: dict, program, path: Path) -> None:
    """trajectory.json must pass the poses of program.json (else it is a replay of another teach)."""
    times = np.array(trajectory["pose_times_s"], dtype=float)
    q, qd = trajectory["samples"]["q"], trajectory["samples"]["qd"]
    dt = float(trajectory["dt_s"])
    mismatch = times.shape[0] != len(program.poses)
    if not mismatch and q.shape[0] > 1:
        # A pose may be passed between two samples (toppra's vias): the samples' cubic Hermite curve there.
        known = np.isfinite(times)
        passed = _hermite(q, qd, dt, np.clip(times[known], 0.0, (q.shape[0] - 1) * dt))
        taught = np.array([pose.q for pose in program.poses])[known]
        mismatch = bool(np.any(np.max(np.abs(passed - taught), axis=1) > 1e-4))
    elif not mismatch:
        mismatch = any(np.max(np.abs(q[0] - pose.q)) > 1e-4 for pose in program.poses)
    if mismatch:
        raise WtpError(f"{path} does not pass the poses of program.json (a replay of an earlier teach?): run "
                       f"`wtp replay {path.parent}` again")


def _hermite(q: np.ndarray, qd: np.ndarray, dt: float, t: np.ndarray) -> np.ndarray:
    """The cubic Hermite curve through samples q (n, 7) with slopes qd every dt [s], at times t in [0, (n-1) dt]."""
    k = np.clip(np.floor(t / dt).astype(int), 0, q.shape[0] - 2)
    s = (t - k * dt)[:, None] / dt
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, 3 * s**2 - 2 * s**3, s**3 - s**2
    return h00 * q[k] + h10 * dt * qd[k] + h01 * q[k + 1] + h11 * dt * qd[k + 1]


def event_times(recording, kind: str) -> list[float]:
    return [float(e["time_s"]) for e in recording.events if e["kind"] == kind]
