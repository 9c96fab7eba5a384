"""`wtp recover DIR`: a teach session killed before it finished becomes a readable session again.

A session that could not end cleanly (SIGKILL, a power cut, the machine out of memory) leaves
DIR/teach.mcap.part: every chunk flushed so far (one second of ticks each) but no summary, and
no program.json. Recovery keeps the complete chunks (`recover_recording`), then extracts the
significant poses from the recorded joints, TCP poses and marks the way a session does
(`extract_significant_poses`, from the end of the settling time), and writes program.json and
a teach.json marked `ended_by = "recovered"`, all with the recording's run id. The session can
then be replayed and reported as any other.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wtp.errors import WtpError
from wtp.files import FolderLock, signals_held, write_json_atomic
from wtp.teach.outputs import INTERRUPTED_TEACH, no_session_folder


@dataclass
class Recovered:
    """What `recover_session` wrote."""

    recording: Path
    program: Path
    poses: int
    duration_s: float
    run_id: str | None


def recover_session(directory: Path) -> Recovered:
    """Turns DIR/teach.mcap.part into DIR/teach.mcap, DIR/program.json and DIR/teach.json (see the module docstring)."""
    from wtp.model.robot import Kinematics
    from wtp.names import JOINT_NAMES
    from wtp.model.tool import load_tool
    from wtp.recording.reader import read_recording
    from wtp.recording.recovery import NothingRecorded, recover_recording
    from wtp.teach.keyframes import PathBounds, extract_significant_poses
    from wtp.teach.program import TaughtProgram, write_program
    from wtp.teach.scenario import load_scenario

    directory = Path(directory)
    if not directory.is_dir():
        raise no_session_folder(directory)
    with FolderLock(directory, "recover"):
        part = directory / INTERRUPTED_TEACH
        if not part.is_file():
            done = (directory / "teach.mcap").is_file() and (directory / "program.json").is_file()
            raise WtpError(f"{part}: not there; " + ("the session in this folder is complete, nothing to recover"
                                                     if done else "no interrupted teach session to recover"))
        if (directory / "teach.mcap").exists():
            raise WtpError(f"{directory} holds both teach.mcap and {INTERRUPTED_TEACH}: they are of different "
                           f"sessions; move one away first")
        # the summary is written in place and the .part renamed last, once program.json and teach.json are
        # written: a failure on the way (a full disk) leaves the .part, and `wtp recover` can be run again
        teach_again = f"teach again: `wtp teach PROGRAM --out {directory} --force`"
        try:
            recording = read_recording(recover_recording(part, rename=False))
        except NothingRecorded as error:
            raise WtpError(f"{part}: nothing was recorded before the teach was killed ({error.found}); "
                           f"{teach_again}") from None
        meta = recording.metadata
        if recording.n_ticks < 2:
            raise WtpError(f"{part}: fewer than two ticks were recorded before the teach was killed; {teach_again}")
        try:
            tool = load_tool(meta.get("tool", ""))
        except WtpError as error:
            raise WtpError(f"{directory / 'teach.mcap'}: its tool file cannot be read ({error})") from None
        settle_s, name, true_mass_kg, safety = 0.0, meta.get("name"), tool.mass_kg, None
        try:
            scenario = load_scenario(meta["program"])
            settle_s, name, safety = scenario.teach.settle_s, scenario.name, scenario.safety
            true_mass_kg = tool.mass_kg * scenario.true_mass_scale
        except (KeyError, WtpError):
            tares = [e["time_s"] for e in recording.events if e["kind"] == "tare"]
            settle_s = tares[0] if tares else 0.0
        t = recording.time_s
        start = min(int(np.searchsorted(t, settle_s - 1e-9)), t.shape[0] - 1)
        marks = [(k["time_s"], k["label"] or None) for k in recording.keyframes
                 if k["kind"] == "mark" and t[start] <= k["time_s"] <= t[-1]]
        kinematics = Kinematics(tool)
        limits = kinematics.limits
        poses, extraction = extract_significant_poses(
            t[start:], recording.q[start:], recording.tcp_position[start:], recording.tcp_quaternion_xyzw[start:],
            marks, fk=lambda q: kinematics.frame_pose(q, "tcp")[1],
            bounds=None if safety is None else PathBounds.of(safety, limits.position_lower, limits.position_upper))
        run_id = meta.get("run_id") or None
        dt = float(meta.get("control_dt_s", t[1] - t[0]))
        program = TaughtProgram(
            poses=tuple(poses), joint_names=JOINT_NAMES, teach_duration_s=float(t[-1] - t[start]),
            tool={"name": tool.name, "file": str(Path(tool.source).resolve()), "mass_kg": tool.mass_kg,
                  "true_mass_kg": true_mass_kg, **({"toml": tool.text} if tool.text else {})},
            settings={"program": meta.get("program"), "program_name": name, "compensation": meta.get("compensation"),
                      "motion": meta.get("motion"), "seed": meta.get("seed"), "control_dt_s": dt,
                      **_start_q(meta), "ended_by": "recovered"},
            extraction=extraction, run_id=run_id)
        program_path, summary_path = directory / "program.json", directory / "teach.json"
        written: list[Path] = []
        with signals_held():  # a signal ends the command once the three are in place, never between them
            try:
                write_program(program_path, program)
                written.append(program_path)
                write_json_atomic(summary_path, {
                    "run_id": run_id, "ended_by": "recovered", "duration_s": float(t[-1] - t[0]) + dt,
                    "marks": len(marks), "poses": len(poses), "compensation": meta.get("compensation"),
                    "motion": meta.get("motion"), "events": recording.events})
                written.append(summary_path)
                final = directory / "teach.mcap"
                os.replace(part, final)
            except BaseException:
                for path in written:  # neither is left beside the .part without its recording
                    path.unlink(missing_ok=True)
                raise
        return Recovered(recording=final, program=program_path, poses=len(poses),
                         duration_s=float(t[-1] - t[0]), run_id=run_id)


def _start_q(meta: dict) -> dict:
    """{"start_q": where the session started [rad]} from the recording's metadata, when it says (the replay
    starts there); {} for a recording made before it did, or one whose value does not read."""
    from wtp.names import JOINT_NAMES

    try:
        start_q = [float(v) for v in json.loads(meta["start_q"])]
    except (KeyError, TypeError, ValueError):
        return {}
    return {"start_q": start_q} if len(start_q) == len(JOINT_NAMES) and all(map(math.isfinite, start_q)) else {}
