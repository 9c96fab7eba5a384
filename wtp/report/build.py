"""`wtp report DIR`: how well a teach/replay folder did, as figures, plots and a self-contained page.

Reads DIR/program.json, DIR/teach.json, DIR/teach.mcap and, when a replay was run,
DIR/replay.mcap and DIR/trajectory.json. Writes DIR/report.json (the figures), DIR/plots/*.png and
DIR/report.html (the plots embedded as data URIs: it opens from disk, refers to nothing outside
itself). Everything is computed and rendered in memory first; then each file is written whole
(NAME.part beside it, renamed into place), report.json last.

Sections of report.json (every number finite or null; `DEFINITIONS` says how each is measured):

- `tracking` (paper Fig. 6; null until a replay exists): the replayed TCP against the taught
  one. `alignment` "time" for the `recorded` timing (the replay's program clock mapped onto the
  teach clock, piecewise linearly between the significant poses), "path" otherwise (each
  replayed sample against the nearest point of the taught TCP polyline). Position error [mm]
  (norm, and per world axis), orientation error [deg], keyframe reach [mm].
- `compensation` (Figs. 3-5): the contact wrench the controller estimated against the operator's
  true wrench, over the samples "while guided"; and `offline`, the errors every compensation
  mode would have made on the SAME recorded motion (Kalman estimate re-run on the recorded
  joint positions, `Compensator` on the recorded raw wrench), with `full_vs_static_ratio`.
- `teach`: every figure of DIR/teach.json, plus `keyframes` (poses in program.json) etc.
- `replay` (null until a replay exists): the timing, its duration against the taught one, the
  per-joint peak velocity and acceleration of the planned trajectory as a fraction of the
  limits it was planned with.
- `performance`: the teach session's real-time factor and control-tick cost.

API: `write_report(directory) -> dict` (the report.json content), `check_report(report,
expect) -> list[str]` (one line per figure that falls short), `print_summary(report, console)`,
`run_report_cli(directory, check, program)` for the command line.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wtp.errors import WtpError
from wtp.files import write_bytes_atomic, write_json_atomic, write_text_atomic
from wtp.report.checks import (DEFINITIONS, GUIDED_FORCE_N, OFFLINE_MODES, PATH_CHUNK, PLOT_NAMES,
                               REPORT_FORMAT, REPORT_VERSION, check_report, lookup)

__all__ = [
    "DEFINITIONS", "GUIDED_FORCE_N", "OFFLINE_MODES", "PLOT_NAMES", "REPORT_FORMAT", "REPORT_VERSION",
    "build_report", "check_report", "lookup", "print_summary", "run_report_cli", "write_report",
]


@dataclass
class Inputs:
    """What a report is made from (loaded and checked by `load_inputs`)."""

    directory: Path
    program: Any                 # wtp.teach.keyframes.TaughtProgram
    teach_summary: dict
    teach: Any                   # wtp.recording.reader.Recording of teach.mcap
    replay: Any | None = None    # of replay.mcap
    trajectory: dict | None = None
    scenario: Any | None = None  # wtp.teach.scenario.Scenario of the teach program, if it could be read
    scenario_problem: str | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class Report:
    """The report.json content and the arrays the plots are drawn from."""

    figures: dict
    series: dict


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

def load_inputs(directory: Path) -> Inputs:
    """Reads the folder; a missing program.json, teach.json or teach.mcap is a WtpError naming it."""
    from wtp.teach.keyframes import load_program
    from wtp.recording.reader import read_recording
    from wtp.teach.scenario import load_scenario

    directory = Path(directory)
    if not directory.is_dir():
        raise WtpError(f"{directory}: no such folder (run `wtp teach PROGRAM --out {directory}` first)")
    for name in ("program.json", "teach.json", "teach.mcap"):
        if not (directory / name).is_file():
            raise WtpError(f"{directory / name}: missing (run `wtp teach PROGRAM --out {directory}` first)")
    program = load_program(directory / "program.json")
    try:
        teach_summary = json.loads((directory / "teach.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WtpError(f"{directory / 'teach.json'}: cannot read ({e})") from None
    if not isinstance(teach_summary, dict):
        raise WtpError(f"{directory / 'teach.json'}: expected a JSON object")
    inputs = Inputs(directory=directory, program=program, teach_summary=teach_summary,
                    teach=read_recording(directory / "teach.mcap"))
    if inputs.teach.n_ticks < 2:
        raise WtpError(f"{directory / 'teach.mcap'}: fewer than two ticks recorded")
    program_file = program.settings.get("program")
    try:
        if not program_file:
            raise WtpError("program.json has no settings.program")
        inputs.scenario = load_scenario(program_file)
    except WtpError as error:
        inputs.scenario_problem = str(error)
        inputs.notes.append(f"the teach program cannot be read ({error}): the offline comparison uses the default "
                            f"encoder model and leaves out mode none")
    replay_path, trajectory_path = directory / "replay.mcap", directory / "trajectory.json"
    if not replay_path.is_file():
        inputs.notes.append("no replay yet: run `wtp replay DIR` for the tracking and replay sections")
        return inputs
    if not trajectory_path.is_file():
        raise WtpError(f"{trajectory_path}: missing beside replay.mcap (an interrupted replay?); run "
                       f"`wtp replay {directory}` again")
    try:
        inputs.trajectory = json.loads(trajectory_path.read_text(encoding="utf-8"))
        samples = inputs.trajectory["samples"]
        inputs.trajectory["pose_times_s"] = [math.nan if t is None else float(t)
                                             for t in inputs.trajectory["pose_times_s"]]
        for key in ("q", "qd", "qdd"):
            samples[key] = np.array(samples[key], dtype=float).reshape(-1, 7)
        float(inputs.trajectory["duration_s"]), float(inputs.trajectory["soft_start"]["duration_s"])
        inputs.trajectory["method"] = str(inputs.trajectory["method"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise WtpError(f"{trajectory_path}: not a trajectory file ({type(e).__name__}: {e})") from None
    _check_same_program(inputs.trajectory, program, trajectory_path)
    inputs.replay = read_recording(replay_path)
    timing = inputs.replay.metadata.get("timing")
    if timing is not None and timing != inputs.trajectory["method"]:
        raise WtpError(f"{replay_path} was replayed with {timing} timing but {trajectory_path} says "
                       f"{inputs.trajectory['method']}: run `wtp replay {directory}` again")
    return inputs


def _check_same_program(trajectory: dict, program, path: Path) -> None:
    """trajectory.json must pass the poses of program.json (else it is a replay of another teach)."""
    times = np.array(trajectory["pose_times_s"], dtype=float)
    q = trajectory["samples"]["q"]
    dt = float(trajectory["dt_s"])
    mismatch = times.shape[0] != len(program.poses)
    if not mismatch:
        for t, pose in zip(times, program.poses):
            if np.isfinite(t):
                k = min(int(round(t / dt)), q.shape[0] - 1)
                if np.max(np.abs(q[k] - pose.q)) > 1e-4:
                    mismatch = True
                    break
    if mismatch:
        raise WtpError(f"{path} does not pass the poses of program.json (a replay of an earlier teach?): run "
                       f"`wtp replay {path.parent}` again")


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else None


def _max(x: np.ndarray) -> float | None:
    return float(np.max(x)) if x.size else None


def _clean(value: Any) -> Any:
    """JSON-able copy: numpy to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_clean(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _to_world(R: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """(N, 6) sensor-axes wrenches into world axes with R (N, 3, 3) world <- sensor."""
    return np.concatenate([np.einsum("nij,nj->ni", R, wrench[:, :3]),
                           np.einsum("nij,nj->ni", R, wrench[:, 3:])], axis=1)


def _error_figures(error: np.ndarray, mask: np.ndarray, R: np.ndarray | None = None) -> dict:
    """RMS and max of the force and torque error norms over `mask`; per world axis RMS when R is given."""
    e = error[mask]
    e = e[np.all(np.isfinite(e), axis=1)]
    force, torque = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    figures = {"samples": int(e.shape[0]), "force_error_rms_N": _rms(force), "force_error_max_N": _max(force),
               "torque_error_rms_Nm": _rms(torque), "torque_error_max_Nm": _max(torque)}
    if R is not None:
        world = _to_world(R[mask], error[mask])
        world = world[np.all(np.isfinite(world), axis=1)]
        figures["force_error_axis_rms_N"] = [_rms(world[:, i]) for i in range(3)]
        figures["torque_error_axis_rms_Nm"] = [_rms(world[:, i]) for i in range(3, 6)]
    return figures


def _events(recording, kind: str) -> list[float]:
    return [float(e["time_s"]) for e in recording.events if e["kind"] == kind]


# --------------------------------------------------------------------------------------------
# Compensation (Figs. 3-5)
# --------------------------------------------------------------------------------------------

def _sensor_motion(recording, kinematics, dt: float, encoder) -> dict:
    """Kalman estimate of the sensor motion from the recorded joints, and the sensor orientation by FK."""
    from wtp.control.estimation import KalmanMotionEstimator

    n = recording.n_ticks
    estimator = KalmanMotionEstimator(kinematics, dt, encoder)
    q_all = recording.q
    estimator.reset(q_all[0])
    out = {name: np.zeros((n, 3)) for name in ("a", "alpha", "omega", "g")}
    R = np.zeros((n, 3, 3))
    a, alpha, omega, g = out["a"], out["alpha"], out["omega"], out["g"]
    for k in range(n):
        q = q_all[k]
        estimator.update(q)
        a[k], alpha[k], omega[k], g[k] = estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S
        R[k] = kinematics.frame_pose(q, "ft_sensor")[0]
    out["R"] = R
    return out


def _tare_plan(t: np.ndarray, tare_times: list[float], start_s: float,
               window_s: float) -> list[tuple[int, np.ndarray, bool]]:
    """(tick, reading indices, before_update) per tare: the initial one on the window before it, re-tares up to it."""
    eps = 1e-6
    plan = []
    first = tare_times[0] if tare_times else start_s
    k0 = int(np.searchsorted(t, first - eps))
    window = np.nonzero((t >= first - window_s - eps) & (t < first - eps))[0]
    plan.append((min(k0, t.shape[0] - 1), window if window.size else np.arange(min(k0, t.shape[0] - 1) + 1), True))
    for when in tare_times[1:]:
        k = min(int(np.searchsorted(t, when - eps)), t.shape[0] - 1)
        plan.append((k, np.nonzero((t > when - window_s + eps) & (t <= when + eps))[0], False))
    return plan


def offline_compensation(recording, motion: dict, phi: np.ndarray, delta_phi: np.ndarray, f_min: np.ndarray,
                         plan: list, modes: dict[str, np.ndarray | None]) -> dict[str, np.ndarray]:
    """mode -> (N, 6) unthresholded contact estimate on the recorded motion (NaN before the first tare).

    `modes`: mode name -> sensor bias (mode none; None for the others).
    """
    from wtp.control.compensation import CompensationMode, Compensator, CompensatorParams

    raw = recording.wrenches["raw"]
    n = raw.shape[0]
    a, alpha, omega, g = motion["a"], motion["alpha"], motion["omega"], motion["g"]
    tares = {k: (window, before) for k, window, before in plan}
    start = plan[0][0]
    finite = np.all(np.isfinite(raw), axis=1)
    results = {}
    for name, bias in modes.items():
        compensator = Compensator(CompensatorParams(mode=CompensationMode(name), phi=phi, delta_phi=delta_phi,
                                                    f_min=f_min, sensor_bias=np.zeros(6) if bias is None else bias))
        estimate = np.full((n, 6), np.nan)
        for k in range(start, n):
            tare = tares.get(k)
            if tare is not None and tare[1]:
                _zero(compensator, raw, g, tare[0])
            if finite[k] and compensator.is_zeroed:
                compensator.update(raw[k], a[k], alpha[k], omega[k], g[k])
                estimate[k] = compensator.F_c_unthresholded
            if tare is not None and not tare[1]:
                _zero(compensator, raw, g, tare[0])
        results[name] = estimate
    return results


def _zero(compensator, raw: np.ndarray, g: np.ndarray, window: np.ndarray) -> None:
    readings = raw[window]
    readings = readings[np.all(np.isfinite(readings), axis=1)]
    if readings.shape[0]:
        compensator.zero(readings.mean(axis=0), g[window].mean(axis=0))


def compensation_section(inputs: Inputs) -> tuple[dict, dict]:
    from wtp.control.compensation import inertial_vector, parameter_uncertainty
    from wtp.replay.session import tools_of
    from wtp.model.robot import Kinematics
    from wtp.teach.scenario import TeachSettings
    from wtp.cell.sensor import EncoderParams
    from wtp.teach.session import TARE_WINDOW_S

    rec, program = inputs.teach, inputs.program
    missing = [name for name in ("raw", "contact", "contact_unthresholded", "noncontact", "operator_truth")
               if name not in rec.wrenches]
    if missing:
        raise WtpError(f"{rec.path}: no /wrench/{missing[0]} channel (not a teach recording?)")
    t = rec.time_s
    dt = float(program.settings.get("control_dt_s") or np.median(np.diff(t)))
    tool, _ = tools_of(program, inputs.directory / "program.json")
    kinematics = Kinematics(tool)
    scenario = inputs.scenario
    encoder = scenario.encoder if scenario is not None else EncoderParams()
    teach_settings = scenario.teach if scenario is not None else TeachSettings()
    motion = _sensor_motion(rec, kinematics, dt, encoder)
    R = motion["R"]

    tare_times = _events(rec, "tare")
    first_pose_s = float(program.poses[0].time_s)
    active_s = tare_times[0] if tare_times else first_pose_s
    faults = _events(rec, "fault")
    fault_s = faults[0] if faults else math.inf
    truth = rec.wrenches["operator_truth"]
    recorded = rec.wrenches["contact_unthresholded"]
    guided = ((t >= active_s - 1e-6) & (t < fault_s) & (np.linalg.norm(truth[:, :3], axis=1) > GUIDED_FORCE_N)
              & np.all(np.isfinite(truth), axis=1) & np.all(np.isfinite(recorded), axis=1))

    phi = inertial_vector(tool)
    delta_phi = parameter_uncertainty(tool) if teach_settings.adaptive_threshold else np.zeros(10)
    modes: dict[str, np.ndarray | None] = {"none": None, "tare": None, "static": None, "full": None}
    if scenario is not None:
        modes["none"] = np.asarray(scenario.sensor.offset, dtype=float).copy()  # bias_at(0) of the sensor model
    else:
        del modes["none"]
    plan = _tare_plan(t, tare_times, first_pose_s, TARE_WINDOW_S)
    estimates = offline_compensation(rec, motion, phi, delta_phi, np.asarray(teach_settings.f_min, float), plan, modes)

    mode = str(inputs.teach_summary.get("compensation") or program.settings.get("compensation"))
    headline = _error_figures(recorded - truth, guided, R)
    resting = ((t >= active_s - 1e-6) & (t < fault_s) & ~guided & np.all(np.isfinite(truth), axis=1)
               & np.all(np.isfinite(recorded), axis=1))
    resting_thresholded = _error_figures(rec.wrenches["contact"] - truth, resting)
    hands_off = {"samples": int(resting.sum()),
                 **{k: v for k, v in _error_figures(recorded - truth, resting).items() if k != "samples"},
                 "thresholded_force_error_rms_N": resting_thresholded["force_error_rms_N"],
                 "thresholded_torque_error_rms_Nm": resting_thresholded["torque_error_rms_Nm"]}
    thresholded = _error_figures(rec.wrenches["contact"] - truth, guided)
    offline = {}
    for name in OFFLINE_MODES:
        if name not in estimates:
            offline[name] = None
            continue
        offline[name] = _error_figures(estimates[name] - truth, guided, R)
        off = _error_figures(estimates[name] - truth, resting)
        offline[name]["hands_off"] = {k: v for k, v in off.items() if k != "samples"}
    static_rms = (offline["static"] or {}).get("force_error_rms_N")
    full_rms = (offline["full"] or {}).get("force_error_rms_N")
    ratio = static_rms / full_rms if static_rms is not None and full_rms else None
    reproduced = None
    motion_source = str(inputs.teach_summary.get("motion") or program.settings.get("motion"))
    if mode in estimates:
        # the ticks where the session's compensator ran: controller active, before a fault, and the recorded
        # estimate changed since the previous tick (while the arm holds for a re-tare it is not updated)
        updated = np.concatenate([[False], np.any(np.diff(recorded, axis=0) != 0.0, axis=1)])
        after = ((t >= active_s - 1e-6) & (t < fault_s) & updated & np.all(np.isfinite(recorded), axis=1)
                 & np.all(np.isfinite(estimates[mode]), axis=1))
        if after.any():
            reproduced = float(np.max(np.abs(estimates[mode][after] - recorded[after])))
    section = {
        "mode": mode,
        "motion": motion_source,
        "frame": "world axes, at the ft_sensor origin",
        "guided_samples": int(guided.sum()),
        "guided_fraction": float(guided.mean()),
        "guided_force_threshold_N": GUIDED_FORCE_N,
        "active_from_s": active_s,
        "force_error_rms_N": headline["force_error_rms_N"],
        "torque_error_rms_Nm": headline["torque_error_rms_Nm"],
        "force_error_max_N": headline["force_error_max_N"],
        "torque_error_max_Nm": headline["torque_error_max_Nm"],
        "force_error_axis_rms_N": headline["force_error_axis_rms_N"],
        "torque_error_axis_rms_Nm": headline["torque_error_axis_rms_Nm"],
        "thresholded": {k: thresholded[k] for k in ("force_error_rms_N", "force_error_max_N", "torque_error_rms_Nm",
                                                    "torque_error_max_Nm")},
        "hands_off": hands_off,
        "offline": offline,
        "offline_none_omitted": None if "none" in estimates else inputs.scenario_problem,
        "offline_reproduces_recorded_max": reproduced,
        "tare_times_s": tare_times,
        "full_vs_static_ratio": ratio,
    }
    series = {
        "t": t, "guided": guided, "resting": resting, "active_from_s": active_s,
        "raw": _to_world(R, rec.wrenches["raw"]),
        "noncontact": _to_world(R, rec.wrenches["noncontact"]),
        "contact": _to_world(R, recorded),
        "truth": _to_world(R, truth),
        "offline": {name: _to_world(R, est) for name, est in estimates.items()},
        "mode": mode,
    }
    return section, series


# --------------------------------------------------------------------------------------------
# Tracking (Fig. 6)
# --------------------------------------------------------------------------------------------

def _angle_deg(qa_xyzw: np.ndarray, qb_xyzw: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions, row by row [deg] (as wtp.report.tracking)."""
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(qa_xyzw * qb_xyzw, axis=-1)), -1.0, 1.0)))


def _slerp(qa: np.ndarray, qb: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Row-wise spherical interpolation of unit quaternions (x, y, z, w) at fractions s in [0, 1]."""
    dot = np.sum(qa * qb, axis=1)
    qb = np.where(dot[:, None] < 0.0, -qb, qb)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin = np.where(small, 1.0, np.sin(theta))
    wa = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / sin)
    wb = np.where(small, s, np.sin(s * theta) / sin)
    q = wa[:, None] * qa + wb[:, None] * qb
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _closest_on_path(points: np.ndarray, path: np.ndarray, quaternions: np.ndarray, replay_quaternions: np.ndarray):
    """Per point: the nearest point of the polyline, its arc length along it, the distance and the orientation error.

    The distance is wtp.report.tracking.distance_to_path's (in chunks of PATH_CHUNK points, which bounds its
    temporary arrays); the orientation error is against the taught orientation interpolated (slerp)
    at the nearest point, not the orientation of the segment's first sample as in
    wtp.report.tracking.path_errors, which adds up to the taught rotation of one tick to the error.
    """
    from wtp.report.tracking import distance_to_path

    n = points.shape[0]
    closest, arc, distance, angle = np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n)
    cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    for start in range(0, n, PATH_CHUNK):
        chunk = slice(start, start + PATH_CHUNK)
        distance[chunk], segment = distance_to_path(points[chunk], path)
        if path.shape[0] == 1:
            closest[chunk] = path[0]
            angle[chunk] = _angle_deg(replay_quaternions[chunk], quaternions[segment])
            continue
        a, b = path[segment], path[segment + 1]
        ab = b - a
        s = np.clip(np.sum((points[chunk] - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-30), 0.0, 1.0)
        closest[chunk] = a + s[:, None] * ab
        arc[chunk] = cumulative[segment] + s * np.linalg.norm(ab, axis=1)
        taught = _slerp(quaternions[segment], quaternions[segment + 1], s)
        angle[chunk] = _angle_deg(replay_quaternions[chunk], taught)
    return closest, arc, distance, angle, cumulative


def tracking_section(inputs: Inputs) -> tuple[dict | None, dict]:
    from wtp.report.tracking import keyframe_reach_m, time_errors

    if inputs.replay is None:
        return None, {}
    teach, replay, trajectory, program = inputs.teach, inputs.replay, inputs.trajectory, inputs.program
    poses = program.poses
    t0, t1 = float(poses[0].time_s), float(poses[-1].time_s)
    eps = 1e-6
    taught = (teach.time_s >= t0 - eps) & (teach.time_s <= t1 + eps)
    if not taught.any():
        taught = np.zeros(teach.n_ticks, dtype=bool)
        taught[np.argmin(np.abs(teach.time_s - t0))] = True
    tt = teach.time_s[taught]
    tp, tq = teach.tcp_position[taught], teach.tcp_quaternion_xyzw[taught]
    program_start = float(trajectory["soft_start"]["duration_s"])
    duration = float(trajectory["duration_s"])
    rt = replay.time_s - program_start
    inside = (rt >= -eps) & (rt <= duration + eps)
    rp, rq, rt_in = replay.tcp_position[inside], replay.tcp_quaternion_xyzw[inside], rt[inside]
    timing = trajectory["method"]
    pose_times = np.array(trajectory["pose_times_s"], dtype=float)
    series: dict = {"alignment": None}
    if timing == "recorded":
        alignment = "time"
        known = np.isfinite(pose_times)
        teach_times = np.array([p.time_s for p in poses])[known]
        mapped = np.interp(rt_in, pose_times[known], teach_times) if known.sum() > 1 else t0 + rt_in
        error, _, kept = time_errors(mapped, rp, rq, tt, tp, tq)
        distance = np.linalg.norm(error, axis=1)
        # orientation: the taught one interpolated (slerp) at the mapped time (time_errors takes the next sample)
        when = mapped[kept]
        k = np.clip(np.searchsorted(tt, when, side="right") - 1, 0, max(tt.shape[0] - 2, 0))
        k1 = np.minimum(k + 1, tt.shape[0] - 1)
        span = np.where(k1 > k, tt[k1] - tt[k], 1.0)
        taught_q = _slerp(tq[k], tq[k1], np.clip((when - tt[k]) / span, 0.0, 1.0))
        angle = _angle_deg(rq[kept], taught_q)
        series.update(x_taught=tt - t0, taught=tp, x_replay=mapped[kept] - t0, replay=rp[kept],
                      x_label="program time on the teach clock [s]",
                      x_poses=np.array([p.time_s for p in poses]) - t0, taught_label="taught")
    else:
        alignment = "path"
        closest, _, distance, angle, _ = _closest_on_path(rp, tp, tq, rq)
        error = rp - closest
        # plotted on the replay clock, against the taught path's point nearest each reproduced sample
        series.update(x_taught=rt_in, taught=closest, x_replay=rt_in, replay=rp,
                      x_label="program time on the replay clock [s]", x_poses=pose_times,
                      taught_label="taught (its point nearest the reproduced TCP)")
    series.update(alignment=alignment, error_mm=1e3 * error, distance_mm=1e3 * distance, angle_deg=angle)
    positions = np.array([p.tcp_position_m for p in poses])
    reach_mm = 1e3 * keyframe_reach_m(rt, replay.tcp_position, pose_times, positions)
    kinds = np.array([p.kind for p in poses])
    passed = np.isfinite(reach_mm)
    stops, vias = reach_mm[(kinds == "stop") & passed], reach_mm[(kinds == "via") & passed]
    section = {
        "alignment": alignment,
        "samples": int(distance.shape[0]),
        "position_rms_mm": _rms(1e3 * distance),
        "position_max_mm": _max(1e3 * distance),
        "position_axis_rms_mm": [_rms(1e3 * error[:, i]) for i in range(3)],
        "position_axis_max_mm": [_max(np.abs(1e3 * error[:, i])) for i in range(3)],
        "orientation_rms_deg": _rms(angle),
        "orientation_max_deg": _max(angle),
        "keyframe_error_max_mm": _max(stops),
        "keyframe_error_rms_mm": _rms(stops),
        "via_error_max_mm": _max(vias),
        "keyframes": [{"index": p.index, "kind": p.kind, "label": p.label, "error_mm": r}
                      for p, r in zip(poses, reach_mm)],
    }
    series.update(reach_mm=reach_mm, kinds=kinds, labels=[p.label for p in poses])
    return section, series


# --------------------------------------------------------------------------------------------
# Replay timing, teach, performance
# --------------------------------------------------------------------------------------------

def replay_section(inputs: Inputs) -> tuple[dict | None, dict]:
    if inputs.trajectory is None:
        return None, {}
    trajectory, program = inputs.trajectory, inputs.program
    samples, limits = trajectory["samples"], trajectory.get("limits", {})
    names = list(trajectory.get("joint_names") or [f"joint{i}" for i in range(1, 8)])
    v_limit = np.array(limits.get("velocity", [np.nan] * 7), dtype=float)
    a_limit = np.array(limits.get("acceleration", [np.nan] * 7), dtype=float)
    qd, qdd = samples["qd"], samples["qdd"]
    v_peak = np.max(np.abs(qd), axis=0) if qd.shape[0] else np.zeros(7)
    a_peak = np.max(np.abs(qdd), axis=0) if qdd.shape[0] else np.zeros(7)
    v_ratio, a_ratio = v_peak / v_limit, a_peak / a_limit
    taught = float(program.poses[-1].time_s - program.poses[0].time_s)
    duration = float(trajectory["duration_s"])
    measured = None
    if inputs.replay is not None and inputs.replay.qd.size:
        measured = float(np.nanmax(np.abs(inputs.replay.qd) / v_limit))
    section = {
        "timing": trajectory["method"],
        "speed": trajectory.get("speed"),
        "duration_s": duration,
        "taught_duration_s": taught,
        "duration_ratio": duration / taught if taught > 0 else None,
        "soft_start_s": float(trajectory["soft_start"]["duration_s"]),
        "max_velocity_ratio": float(np.nanmax(v_ratio)) if np.isfinite(v_ratio).any() else None,
        "max_acceleration_ratio": float(np.nanmax(a_ratio)) if np.isfinite(a_ratio).any() else None,
        "joints": [{"name": name, "peak_velocity_rad_s": v_peak[j], "velocity_limit_rad_s": v_limit[j],
                    "velocity_ratio": v_ratio[j], "peak_acceleration_rad_s2": a_peak[j],
                    "acceleration_limit_rad_s2": a_limit[j], "acceleration_ratio": a_ratio[j]}
                   for j, name in enumerate(names)],
        "measured_max_velocity_ratio": measured,
    }
    series = {"names": names, "velocity_ratio": v_ratio, "acceleration_ratio": a_ratio,
              "t": np.arange(qd.shape[0]) * float(trajectory["dt_s"]),
              "qd_ratio": np.abs(qd) / v_limit, "qdd_ratio": np.abs(qdd) / a_limit, "timing": trajectory["method"]}
    return section, series


def teach_section(inputs: Inputs) -> dict:
    summary = dict(inputs.teach_summary)
    program = inputs.program
    kinds = [p.kind for p in program.poses]
    section = dict(summary)
    section.setdefault("duration_s", inputs.teach.duration_s)
    section["hold_drift_mm"] = summary.get("hold_drift_mm")
    section.update(keyframes=len(program.poses), stops=kinds.count("stop"), vias=kinds.count("via"),
                   program_duration_s=float(program.poses[-1].time_s - program.poses[0].time_s),
                   program=program.settings.get("program"), program_name=program.settings.get("program_name"),
                   tool=program.tool.get("name"))
    return section


def performance_section(inputs: Inputs) -> dict:
    s = inputs.teach_summary
    return {"teach_realtime_factor": s.get("realtime_factor"), "tick_median_us": s.get("tick_median_us"),
            "tick_p99_us": s.get("tick_p99_us")}


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------

def build_report(directory: Path) -> Report:
    """Every figure and the plots' arrays, from the folder (nothing is written)."""
    from wtp import __version__

    start = time.perf_counter()
    inputs = load_inputs(Path(directory))
    compensation, compensation_series = compensation_section(inputs)
    tracking, tracking_series = tracking_section(inputs)
    replay, replay_series = replay_section(inputs)
    figures = {
        "format": REPORT_FORMAT,
        "version": REPORT_VERSION,
        "wtp_version": __version__,
        "directory": str(inputs.directory),
        "program": inputs.program.settings.get("program"),
        "program_name": inputs.program.settings.get("program_name"),
        "notes": list(inputs.notes),
        "tracking": tracking,
        "compensation": compensation,
        "teach": teach_section(inputs),
        "replay": replay,
        "performance": performance_section(inputs),
        "plots": [],
        "definitions": DEFINITIONS,
    }
    figures["performance"]["report_s"] = time.perf_counter() - start
    series = {"compensation": compensation_series, "tracking": tracking_series, "replay": replay_series,
              "expect": inputs.scenario.expect if inputs.scenario is not None else None}
    return Report(figures=figures, series=series)


def write_report(directory: Path) -> dict:
    """Builds the report, renders the plots and the page, writes them (report.json last); returns its content."""
    from wtp.report.plots import render_plots
    from wtp.report.html import render_html

    directory = Path(directory)
    start = time.perf_counter()
    report = build_report(directory)
    plots = render_plots(report.figures, report.series)
    report.figures["plots"] = [f"plots/{name}.png" for name in plots]
    report.figures["performance"]["report_s"] = time.perf_counter() - start
    figures = _clean(report.figures)
    html = render_html(figures, plots, report.series.get("expect"))
    json.dumps(figures, allow_nan=False)  # fails here, before anything is written, if something slipped through
    plot_dir = directory / "plots"
    plot_dir.mkdir(exist_ok=True)
    for name, png in plots.items():
        write_bytes_atomic(plot_dir / f"{name}.png", png)
    for name in PLOT_NAMES:  # a plot of an earlier report that this one has not drawn (e.g. no replay now)
        if name not in plots:
            (plot_dir / f"{name}.png").unlink(missing_ok=True)
    write_text_atomic(directory / "report.html", html)
    write_json_atomic(directory / "report.json", figures)
    return figures


# --------------------------------------------------------------------------------------------
# Terminal
# --------------------------------------------------------------------------------------------

def _fmt(value, unit: str = "", fmt: str = "{:.3f}") -> str:
    if value is None:
        return "-"
    return fmt.format(value) + (f" {unit}" if unit else "")


def print_summary(report: dict, console=None) -> None:
    """The headline figures as a table."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(title=f"wtp report {report.get('program_name') or report['directory']}", show_header=False)
    table.add_column("figure")
    table.add_column("value", justify="right")
    tr, comp, rep, perf, teach = (report.get(k) for k in ("tracking", "compensation", "replay", "performance", "teach"))
    if tr is None:
        table.add_row("tracking", "no replay yet")
    else:
        table.add_row(f"TCP position error RMS / max ({tr['alignment']}-aligned)",
                      f"{_fmt(tr['position_rms_mm'])} / {_fmt(tr['position_max_mm'], 'mm')}")
        table.add_row("TCP orientation error RMS / max",
                      f"{_fmt(tr['orientation_rms_deg'])} / {_fmt(tr['orientation_max_deg'], 'deg')}")
        table.add_row("stop pose reach max / via max",
                      f"{_fmt(tr['keyframe_error_max_mm'])} / {_fmt(tr['via_error_max_mm'], 'mm')}")
    table.add_row(f"contact force error RMS / max ({comp['mode']}, guided)",
                  f"{_fmt(comp['force_error_rms_N'])} / {_fmt(comp['force_error_max_N'], 'N')}")
    table.add_row("contact torque error RMS / max",
                  f"{_fmt(comp['torque_error_rms_Nm'], fmt='{:.4f}')} / "
                  f"{_fmt(comp['torque_error_max_Nm'], 'N m', '{:.4f}')}")
    offline = comp["offline"]
    table.add_row("offline force RMS " + "/".join(m for m in OFFLINE_MODES if offline.get(m)),
                  " / ".join(_fmt(offline[m]["force_error_rms_N"], fmt="{:.2f}") for m in OFFLINE_MODES
                             if offline.get(m)) + " N")
    table.add_row("static / full force error", _fmt(comp["full_vs_static_ratio"], "x", "{:.1f}"))
    table.add_row("hands-off drift", _fmt(teach.get("hold_drift_mm"), "mm"))
    if rep is None:
        table.add_row("replay", "no replay yet")
    else:
        table.add_row(f"replay ({rep['timing']}) / taught duration",
                      f"{_fmt(rep['duration_s'], fmt='{:.2f}')} / {_fmt(rep['taught_duration_s'], 's', '{:.2f}')}")
        table.add_row("peak joint velocity / acceleration of limit",
                      f"{_fmt(rep['max_velocity_ratio'], fmt='{:.0%}')} / "
                      f"{_fmt(rep['max_acceleration_ratio'], fmt='{:.0%}')}")
    table.add_row("teach real-time factor", _fmt(perf["teach_realtime_factor"], "x", "{:.1f}"))
    table.add_row("control tick median / p99",
                  f"{_fmt(perf['tick_median_us'], fmt='{:.0f}')} / {_fmt(perf['tick_p99_us'], 'us', '{:.0f}')}")
    console.print(table)
    for note in report.get("notes", []):
        console.print(f"[yellow]note:[/yellow] {note}")


def run_report_cli(directory: Path, check: bool = False, program: Path | None = None, console=None) -> int:
    """`wtp report`: write, print; with `check`, compare with the program's [expect] (or PROGRAM's). Exit code."""
    from rich.console import Console

    from wtp.teach.scenario import load_scenario

    console = console or Console()
    directory = Path(directory)
    report = write_report(directory)
    print_summary(report, console)
    console.print(f"wrote {directory / 'report.json'}, {directory / 'report.html'} and "
                  f"{len(report['plots'])} plots in {directory / 'plots'}", highlight=False)
    if not check:
        return 0
    source = program or report.get("program")
    if not source:
        raise WtpError(f"{directory / 'program.json'} names no teach program: give --program PATH for --check")
    scenario = load_scenario(source)
    if not scenario.expect:
        console.print(f"check: {scenario.source} has no [expect] thresholds; nothing to check")
        return 0
    failures = check_report(report, scenario.expect)
    if failures:
        console.print(f"[red]check: {len(failures)} of {len(scenario.expect)} thresholds of {scenario.source} "
                      f"fall short[/red]")
        for line in failures:
            console.print(f"  {line}", markup=False, highlight=False)
        return 1
    console.print(f"[green]check: all {len(scenario.expect)} thresholds of {scenario.source} hold[/green]")
    return 0
