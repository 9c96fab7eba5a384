"""`wtp replay`: the taught program, re-timed, replayed on the position-controlled arm and recorded.

Reads DIR/program.json (the significant poses), builds the joint trajectory with the chosen
timing (`toppra` time-optimal along the C2 path through the poses, optionally jerk-limited,
`ruckig` jerk-limited through every pose close to that path, or `recorded`, the taught pace),
prepends a soft start (a reduced-speed Ruckig move from where the arm rests to the first pose),
and plays it on the same simulated cell and joint position servo as teaching, without
admittance, the tool attached (the true tool, if teaching had one that differed from its file).
Writes DIR/replay.mcap (/tf, /tcp, /joint_states with the simulator's joint velocities (no
estimator runs in a replay), /wrench/raw, /tcp_reference, /joint_reference) and
DIR/trajectory.json (`JointTrajectory.to_dict`, plus "soft_start", "speed",
"time_optimal_duration_s": TOPP-RA's duration on the same path under the same velocity and
acceleration limits, and "jerk_limits_rad_s3": the robot's jerk limits times speed^3, what the
report measures every timing against). Everything is checked before anything is written: a
bad program leaves no output behind.

The folder is locked while replaying (wtp.files.FolderLock); program.json, teach.json and
teach.mcap must be of one teach session (their run ids); both outputs carry that run id and a
replay id of their own. Ctrl-C, SIGTERM or SIGHUP end the replay at a tick's end: its partial
recording is kept as DIR/replay.interrupted.mcap, and replay.mcap and trajectory.json stay as
they were (an earlier complete replay, or none). A replay that fails (a full disk) leaves them so
too and nothing half written beside them: the recording is finished under a temporary name and
renamed with trajectory.json once both are written; a complete replay removes an earlier
interrupted one's replay.interrupted.mcap.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wtp.files import FolderLock, new_run_id, write_all_atomic
from wtp.errors import RecordingError, WtpError
from wtp.signals import Interrupted, deferred_interrupts, signal_name
from wtp.teach.outputs import (REPLAY_FILES, TEACH_FILES, check_same_run, interrupted_teach_hint,
                               leftover_temporaries, made_from_replay, no_session_folder)
from wtp.jit import compile_seconds, quaternion_xyzw
from wtp.teach.program import TaughtProgram, load_program
from wtp.model.robot import Kinematics
from wtp.cell.sim import Cell, SimParams
from wtp.cell.plant import Reference
from wtp.config import as_given, parse_toml
from wtp.model.tool import Tool, load_tool, tool_from_dict, with_mass_scaled
from wtp.names import TIMING_METHODS
from wtp.replay.planned_motion import check_planned_motion, tcp_positions
from wtp.replay.trajectory import check_joint_vector, check_taught_poses

SETTLE_S = 0.3          # the arm rests this long after the last sample, for the servo to settle
SOFT_START_SPEED = 0.25  # fraction of the joint limits for the move to the first pose


def soft_start_speed(speed: float) -> float:
    """The soft start's fraction of the joint limits: SOFT_START_SPEED, or the program's --speed when that is
    lower (a replay at --speed 0.1 moved to its first pose at 25 %, faster than the program it started)."""
    return min(SOFT_START_SPEED, float(speed))
MIN_SPEED = 0.01        # --speed: below 1 % of the joint limits a program would last for ever
INTERRUPTED_NAME = "replay.interrupted.mcap"
PROGRESS_EVERY_TICKS = 25  # progress callbacks every 50 ms of simulation


@dataclass
class ReplayResult:
    """What the replay produced: the trajectory and the replayed motion (for reports and tests)."""

    out_dir: Path
    timing: str
    duration_s: float           # of the program's trajectory, without soft start and settling
    soft_start_s: float
    time_s: np.ndarray          # (N,) replay clock [s]
    q: np.ndarray               # (N, 7) measured joints
    q_reference: np.ndarray     # (N, 7)
    tcp_position: np.ndarray    # (N, 3) replayed TCP [m], world
    tcp_quaternion_xyzw: np.ndarray
    program_start_s: float      # when the program's trajectory begins on the replay clock
    pose_times_s: np.ndarray    # (K,) when the trajectory passes each pose, replay clock (NaN: skipped)
    realtime_factor: float


def tools_of(program: TaughtProgram, source: Path) -> tuple[Tool, Tool]:
    """The tool as taught (program.json's copy of its file; a program.json of an earlier wtp: the file), and the
    true tool (its mass as taught, if it differed)."""
    text = program.tool.get("toml")
    try:
        if text is not None:
            tool = tool_from_dict(parse_toml(text, f"{source}: tool.toml"), f"{source}: tool.toml", text=text)
            said = (program.tool.get("name"), program.tool.get("mass_kg", tool.mass_kg))
            if (tool.name, tool.mass_kg) != said:  # edited by hand: not the tool the poses were taught with
                raise WtpError(f"{source}: tool.toml: a tool named {tool.name!r} of {tool.mass_kg:g} kg, but tool.name "
                               f"and tool.mass_kg say {said[0]!r}, {said[1]:g} kg: program.json was edited; teach "
                               f"again")
        else:
            tool = load_tool(program.tool["file"])
    except WtpError as error:
        raise WtpError(f"{source}: tool.file: {error}" if text is None else str(error)) from None
    true_mass = program.tool.get("true_mass_kg", tool.mass_kg)
    true_tool = tool if true_mass == tool.mass_kg else with_mass_scaled(tool, true_mass / tool.mass_kg)
    return tool, true_tool


def plan(program: TaughtProgram, kinematics: Kinematics, timing: str, speed: float, torque: bool = False,
         jerk_limited: bool = False):
    """The program's joint trajectory under the chosen timing (raises WtpError on a bad program).

    `jerk_limited` adds the jerk bound to toppra (ruckig always has it; recorded ignores it)."""
    import wtp.replay.timing as timing_module

    if timing not in TIMING_METHODS:
        raise WtpError(f"unknown timing {timing!r}; choose one of {', '.join(TIMING_METHODS)}")
    if not MIN_SPEED <= speed <= 1:
        raise WtpError(f"--speed must be between {MIN_SPEED:g} and 1 (a fraction of the joint limits), got {as_given(speed)}")
    if torque and timing != "toppra":
        raise WtpError(f"--torque-limits applies to the toppra timing only, not to {timing}")
    Q = np.array([pose.q for pose in program.poses])
    kinds = [pose.kind for pose in program.poses]
    limits = kinematics.limits
    if timing == "toppra":
        model = timing_module.TorqueModel(kinematics) if torque else None
        return timing_module.time_toppra(Q, kinds, limits, speed=speed, torque=model, jerk_limited=jerk_limited)
    if timing == "ruckig":
        return timing_module.time_ruckig(Q, kinds, limits, speed=speed, tcp=tcp_positions(kinematics))
    times = np.array([pose.time_s for pose in program.poses])
    rests = timing_module.rests_from_extraction(program.extraction, len(program.poses))
    return timing_module.time_recorded(times - times[0], Q, kinds, limits, speed=speed, rests_s=rests)


def run_replay(directory: Path, timing: str = "toppra", speed: float = 1.0, torque: bool = False,
               seed: int = 0, record: bool = True, on_tick=None, jerk_limited: bool = False) -> ReplayResult:
    """Plan, replay and record; see the module docstring."""
    directory = Path(directory)
    if not directory.is_dir():
        raise no_session_folder(directory, f"run `wtp teach PROGRAM --out {directory}` first")
    with FolderLock(directory, "replay"), deferred_interrupts() as interrupts:
        return _replay(directory, timing, speed, torque, seed, record, on_tick, interrupts, jerk_limited)


def _replay(directory: Path, timing: str, speed: float, torque: bool, seed: int, record: bool, on_tick,
            interrupts: list[int], jerk_limited: bool) -> ReplayResult:
    import wtp.replay.timing as timing_module

    source = directory / "program.json"
    hint = interrupted_teach_hint(directory)
    if hint is not None:
        raise WtpError(hint)
    program = load_program(source)
    run_id = check_same_run(directory, TEACH_FILES, advice=f"teach again into {directory} with --force")
    tool, true_tool = tools_of(program, source)
    kinematics = Kinematics(tool)
    check_taught_poses(program.poses, kinematics.limits, source)
    trajectory = plan(program, kinematics, timing, speed, torque, jerk_limited)
    # What the timing costs: TOPP-RA's time-optimal duration on the same path under the same
    # (kinematic) limits (trajectory.json time_optimal_duration_s).
    optimal = trajectory if timing == "toppra" and not (torque or jerk_limited) else plan(
        program, kinematics, "toppra", speed)
    if interrupts:  # a signal while re-timing (seconds, for a long program): the arm never moved
        raise Interrupted(f"replay interrupted ({signal_name(interrupts[0])}) while the program was re-timed, before "
                          f"the arm moved: nothing was written; replay.mcap and trajectory.json are as before",
                          interrupts[0])
    cell = Cell(true_tool, SimParams(seed=seed))
    from_q = teach_start(program, source, kinematics)
    if not np.array_equal(from_q, cell.home):  # a new cell is at rest at home already
        cell.reset(from_q)  # where the teach started: the home keyframe may put a long tool's TCP through the floor
    start_speed = soft_start_speed(speed)
    start = timing_module.soft_start(from_q, trajectory.q[0], kinematics.limits, speed_fraction=start_speed)
    q_ref = np.concatenate([start.q, trajectory.q[1:]])
    check_planned_motion(program, source, kinematics, q_ref, kinematics.limits.position_lower,
                         kinematics.limits.position_upper, cell.params.control_dt)
    qd_ref = np.concatenate([start.qd, trajectory.qd[1:]])
    qdd_ref = np.concatenate([start.qdd, trajectory.qdd[1:]])
    program_start_s = start.duration_s
    n_settle = int(round(SETTLE_S / cell.params.control_dt))
    n = q_ref.shape[0] + n_settle
    log_q, log_ref = np.zeros((n, 7)), np.zeros((n, 7))
    log_p, log_quat, log_t = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros(n)
    identity = {"run_id": run_id or "", "replay_id": new_run_id()}
    recorder = _open_recorder(directory, program, timing, identity) if record else None
    if recorder is not None:
        recorder.scene(cell, kinematics, trajectory.q, program.poses)
    wall_start, compiled_before = time.perf_counter(), compile_seconds()
    measurement, at_rest = cell.read(), np.zeros(7)
    failed = True
    try:
        for k in range(n):  # the replay drives the arm through the Plant protocol (wtp.cell.plant)
            j = min(k, q_ref.shape[0] - 1)
            nxt = min(k + 1, q_ref.shape[0] - 1)
            R, p = kinematics.frame_pose(measurement.q, "tcp")
            log_t[k], log_q[k], log_ref[k] = measurement.time_s, measurement.q, q_ref[j]
            log_p[k] = p
            quaternion_xyzw(R, log_quat[k])
            if recorder is not None:
                recorder.tick(cell, kinematics, R, p, log_quat[k], q_ref[j], qd_ref[j], qdd_ref[j])
            hold = k + 1 >= q_ref.shape[0]
            cell.write(Reference(q_ref[nxt], at_rest if hold else qd_ref[nxt]))
            cell.advance()
            measurement = cell.read()
            if on_tick is not None and k % PROGRESS_EVERY_TICKS == 0:
                on_tick(measurement.time_s)
            if interrupts:
                break
        failed = False
    finally:
        if recorder is not None:
            recorder.finish(interrupted=bool(interrupts), failed=failed)
    if interrupts:
        kept = f"its partial recording is {directory / INTERRUPTED_NAME}" if record else "nothing was written"
        raise Interrupted(f"replay interrupted ({signal_name(interrupts[0])}) at {cell.time:.2f} s of the replay: "
                          f"{kept}; replay.mcap and trajectory.json are as before", interrupts[0])
    wall = time.perf_counter() - wall_start - (compile_seconds() - compiled_before)  # a first run's compile left out
    summary = {**identity, **trajectory.to_dict()}
    summary["soft_start"] = {"duration_s": start.duration_s, "speed_fraction": start_speed,
                             "from_q": from_q.tolist()}
    summary["speed"] = speed
    summary["time_optimal_duration_s"] = optimal.duration_s
    summary["jerk_limits_rad_s3"] = (np.asarray(kinematics.limits.jerk) * speed ** 3).tolist()
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    # replay.mcap and trajectory.json replace the earlier ones together, or neither does (a full disk); the report
    # and the exports of the earlier replay go with them
    write_all_atomic([(directory / "trajectory.json", text.encode())],
                     staged=[(recorder.staged, directory / "replay.mcap")] if recorder is not None else [],
                     superseded=made_from_replay(directory) + [
                         path for path in leftover_temporaries(directory, REPLAY_FILES)
                         if recorder is None or path != recorder.staged])  # a killed replay's
    (directory / INTERRUPTED_NAME).unlink(missing_ok=True)  # an earlier, interrupted replay's: superseded now
    return ReplayResult(out_dir=directory, timing=timing, duration_s=trajectory.duration_s,
                        soft_start_s=start.duration_s, time_s=log_t, q=log_q, q_reference=log_ref,
                        tcp_position=log_p, tcp_quaternion_xyzw=log_quat, program_start_s=program_start_s,
                        pose_times_s=trajectory.pose_times_s + program_start_s,
                        realtime_factor=log_t[-1] / wall if wall > 0 else float("nan"))


class ReplayRecorder:
    """DIR/replay.mcap: the teach channels (the raw wrench only: no compensation runs) plus the references."""

    def __init__(self, path: Path, program: TaughtProgram, timing: str, control_dt: float, identity: dict):
        from wtp.names import TF_FRAMES
        from wtp.recording.channels import PART_SUFFIX, RecordingParams, replay_channels
        from wtp.recording.writer import Recorder

        channels = tuple(c for c in replay_channels() if not c.topic.startswith("/wrench/") or c.topic == "/wrench/raw")
        path.with_name(path.name + PART_SUFFIX).unlink(missing_ok=True)  # a killed replay's (or a planted link)
        self.staged = path.with_name(f".{path.name}.{identity['replay_id'][:12]}.part")  # complete, not yet in place
        self.recorder = Recorder(path, channels, RecordingParams(tick_rate_hz=1.0 / control_dt),
                                 metadata={"program": str(program.settings.get("program", "")), "timing": timing,
                                           **identity})
        self.frames = TF_FRAMES
        self.frame_ids: list[int] | None = None
        self.link_poses = np.zeros((len(TF_FRAMES), 7))
        self.wrench = np.zeros((1, 6))

    def scene(self, cell: Cell, kinematics: Kinematics, q_path: np.ndarray, poses) -> None:
        """/scene at the start: the cell, and the program (its path: the TCP along the trajectory, at most 2000
        points; its poses), since the replay knows both before it moves."""
        from wtp.recording.scene import PATH_POINTS_MAX, cell_scene, program_scene

        rows = np.unique(np.linspace(0, len(q_path) - 1, min(len(q_path), PATH_POINTS_MAX)).round().astype(int))
        path = np.array([kinematics.frame_pose(q_path[i], "tcp")[1] for i in rows])
        self.recorder.scene(cell_scene(cell.model), t=0.0)
        self.recorder.scene(program_scene(path, poses, "program path: the TCP along the replayed trajectory"), t=0.0)
        kinematics.prepare_fill_poses(self.link_poses)  # the /tf kernel, loaded before the loop

    def tick(self, cell: Cell, kinematics: Kinematics, R: np.ndarray, p: np.ndarray, quaternion: np.ndarray,
             q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> None:
        """One tick; `kinematics` has just been updated at the measured joints."""
        rec = self.recorder
        link_poses = None
        if rec.tf_due:
            if self.frame_ids is None:
                self.frame_ids = [kinematics.model.getFrameId(name) for name in self.frames]
            link_poses = kinematics.fill_poses(self.frame_ids, self.link_poses)
        R_ref, p_ref = kinematics.frame_pose(q_ref, "tcp")
        self.wrench[0] = cell.ft_reading
        rec.record(cell.time, cell.q_measured, cell.truth.qd, cell.actuator_torques(), (p, quaternion),
                   self.wrench, link_poses, q_reference=q_ref, qd_reference=qd_ref, qdd_reference=qdd_ref,
                   tcp_reference=(p_ref, quaternion_xyzw(R_ref, np.empty(4))))

    def finish(self, interrupted: bool = False, failed: bool = False) -> None:
        """Finish the recording under `staged` (the caller renames it to replay.mcap with trajectory.json), or,
        when interrupted, as replay.interrupted.mcap; when the replay failed (or this fails: a full disk), remove it:
        nothing half written is left, replay.mcap is as before."""
        self.recorder.path = self.recorder.path.with_name(INTERRUPTED_NAME) if interrupted else self.staged
        if failed:
            try:
                self.recorder.close()
            except (OSError, WtpError):
                pass  # the replay's own error says more
            self.discard()
            return
        try:
            self.recorder.close()
        except BaseException as error:
            self.discard()
            if isinstance(error, OSError):  # the recorder's writer thread's, without a file name
                raise RecordingError(self.recorder.part_path, f"cannot write: {error.strerror or error}") from None
            raise

    def discard(self) -> None:
        for path in (self.recorder.part_path, self.staged):
            path.unlink(missing_ok=True)


def teach_start(program, source: Path, kinematics: Kinematics) -> np.ndarray:
    """Where the teach session started [rad] (program.json `settings.start_q`; the home keyframe for a
    program.json written before it was kept), checked against the joint limits."""
    start_q = program.settings.get("start_q")
    if start_q is None:
        return kinematics.home.copy()
    start_q = check_joint_vector(start_q, f"{source}: settings.start_q", kinematics.limits)
    away = np.degrees(np.max(np.abs(start_q - program.poses[0].q)))
    if away > START_TO_FIRST_POSE_MAX_DEG:  # the arm rests at the start until the first pose: a hand edit
        raise WtpError(f"{source}: settings.start_q: {away:.2f} deg from the first taught pose, where the teach "
                       f"rested after starting (at most {START_TO_FIRST_POSE_MAX_DEG:g}): the soft start would move "
                       f"the arm where nobody taught it; put back the start the teach wrote")
    return start_q


START_TO_FIRST_POSE_MAX_DEG = 1.0
"""How far the teach's start may be from its first significant pose [deg, any joint]: the arm rests at the start
through the settling time, and the first pose is taken as it ends."""


def _open_recorder(directory: Path, program: TaughtProgram, timing: str, identity: dict) -> ReplayRecorder:
    from wtp.recording.channels import PART_SUFFIX

    path = directory / "replay.mcap"
    try:
        return ReplayRecorder(path, program, timing, SimParams().control_dt, identity)
    except OSError as error:  # its header did not fit on the disk: nothing of it is left
        part = path.with_name(path.name + PART_SUFFIX)
        part.unlink(missing_ok=True)
        raise RecordingError(part, f"cannot write: {error.strerror or error}") from None
