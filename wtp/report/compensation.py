"""The report's compensation section (paper Figs. 3-5): the estimated contact wrench against the truth,
and the offline re-run of every compensation mode on the same recorded motion.

The offline recomputation re-runs the controller's own stages on the recording: the session's motion
estimate (wtp.control.offline.session_motion: the command-based estimate on the recorded joints and
/joint_reference, the reference itself, or the Kalman estimate on the joints; Kalman also when the
recording has no /joint_reference), and the controller's compensation stage with its tares
(wtp.control.controller.ContactEstimator) per mode on the recorded raw wrench, re-taring where the
session did (`offline_compensation`).
"""

from __future__ import annotations

import math

import numpy as np

from wtp.control.compensation import CompensationMode
from wtp.errors import WtpError
from wtp.report.checks import GUIDED_FORCE_N, OFFLINE_MODES
from wtp.report.figures import largest, rms
from wtp.report.inputs import Inputs, event_times

__all__ = ["WINDOW_S", "compensation_section", "error_figures", "offline_compensation", "to_world", "window_ratios"]

WINDOW_S = 1.0
"""Width [s] of the windows in which full compensation is compared with static (compensation.windows)."""
WINDOW_TOLERANCE = 1.05
"""A window counts as full worse than static when its force error RMS exceeds static's by more than this factor."""


def to_world(R: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """(N, 6) sensor-axes wrenches into world axes with R (N, 3, 3) world <- sensor."""
    return np.concatenate([np.einsum("nij,nj->ni", R, wrench[:, :3]),
                           np.einsum("nij,nj->ni", R, wrench[:, 3:])], axis=1)


def error_figures(error: np.ndarray, mask: np.ndarray, R: np.ndarray | None = None) -> dict:
    """RMS and max of the force and torque error norms over `mask`; per world axis RMS when R is given."""
    e = error[mask]
    e = e[np.all(np.isfinite(e), axis=1)]
    force, torque = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    figures = {"samples": int(e.shape[0]), "force_error_rms_N": rms(force), "force_error_max_N": largest(force),
               "torque_error_rms_Nm": rms(torque), "torque_error_max_Nm": largest(torque)}
    if R is not None:
        world = to_world(R[mask], error[mask])
        world = world[np.all(np.isfinite(world), axis=1)]
        figures["force_error_axis_rms_N"] = [rms(world[:, i]) for i in range(3)]
        figures["torque_error_axis_rms_Nm"] = [rms(world[:, i]) for i in range(3, 6)]
    return figures


def window_ratios(t: np.ndarray, guided: np.ndarray, full_error: np.ndarray, static_error: np.ndarray,
                  width_s: float = WINDOW_S) -> dict:
    """Force error RMS of full over static compensation [-] in consecutive windows of `width_s` [s] from the
    first guided sample, over each window's guided samples (windows with less than a quarter of their
    width guided are skipped). Returns the worst ratio, the windows, and how many exceed WINDOW_TOLERANCE."""
    keep = guided & np.all(np.isfinite(full_error[:, :3]), axis=1) & np.all(np.isfinite(static_error[:, :3]), axis=1)
    ratios, starts = [], []
    if keep.sum() > 1:
        dt = float(np.median(np.diff(t)))
        t0, end = float(t[keep][0]), float(t[keep][-1])
        for k in range(int(math.ceil((end - t0) / width_s + 1e-9))):
            window = keep & (t >= t0 + k * width_s) & (t < t0 + (k + 1) * width_s)
            if window.sum() * dt < 0.25 * width_s:
                continue
            full = rms(np.linalg.norm(full_error[window, :3], axis=1))
            static = rms(np.linalg.norm(static_error[window, :3], axis=1))
            if static and static > 0:
                ratios.append(full / static)
                starts.append(t0 + k * width_s)
    return {"window_s": width_s, "windows": len(ratios),
            "full_vs_static_worst_window": max(ratios) if ratios else None,
            "windows_full_worse_than_static": sum(r > WINDOW_TOLERANCE for r in ratios),
            "window_start_s": starts, "window_full_vs_static": ratios}


def _recorded_servo(recording):
    """The servo model teach.mcap's metadata names (servo_natural_hz, servo_damping_ratio), or None (then the
    shipped robots/lwr4plus/servo.toml, as the controller loads it) when it names none or an invalid one."""
    from wtp.control.servo_model import ServoModel

    try:
        return ServoModel(float(recording.metadata["servo_natural_hz"]), float(recording.metadata["servo_damping_ratio"]))
    except (KeyError, ValueError, WtpError):
        return None


def _sensor_motion(recording, kinematics, dt: float, encoder, motion: str) -> dict:
    """The sensor motion at every tick as the session's motion source estimated it (`session_motion`: "source"
    says which ran; the servo model the session recorded), and the sensor orientation by FK at the recorded joints."""
    from wtp.control.offline import session_motion

    source, out = session_motion(kinematics, dt, motion, recording.q, recording.q_reference,
                                 recording.qd_reference, encoder, _recorded_servo(recording))
    R = np.zeros((recording.n_ticks, 3, 3))
    for k, q in enumerate(recording.q):
        R[k] = kinematics.frame_pose(q, "ft_sensor")[0]
    out["R"], out["source"] = R, source
    return out


class _RecordedMotion:
    """The sensor frame's motion of one recorded tick, as a `MotionSource` (rows of the recomputed arrays)."""

    __slots__ = ("a_S", "alpha_S", "omega_S", "g_S")


class _TareLog:
    """Stands in for a tared mode's `Compensator` in a `ContactEstimator`: keeps each tare it asks for (the mean
    reading and gravity) and the tick it happened at, computes nothing. The tares of modes tare, static and
    full are the same readings; each mode's compensator is then zeroed on them (`offline_compensation`)."""

    mode = CompensationMode.TARE

    def __init__(self):
        self.tick = 0
        self.tares: list[tuple[int, np.ndarray, np.ndarray]] = []  # (tick, mean reading, mean gravity)

    def zero(self, reading_at_rest: np.ndarray, g_sensor_init: np.ndarray) -> None:
        self.tares.append((self.tick, np.array(reading_at_rest, dtype=float), np.array(g_sensor_init, dtype=float)))

    def update(self, *args) -> None:
        pass


def _settle_s(tare_times: list[float], first_pose_s: float, scenario, dt: float) -> float:
    """When the session's settling time ended: the program's `settle_s` if the first tare agrees with it,
    else just before the first tare (or the first pose, in mode none)."""
    first = tare_times[0] if tare_times else first_pose_s
    if scenario is not None:
        settle = float(scenario.teach.settle_s)
        if not tare_times or settle - 1e-9 <= first < settle + dt + 1e-9:
            return settle
    return first - 1e-6


def offline_compensation(recording, motion: dict, phi: np.ndarray, delta_phi: np.ndarray, f_min: np.ndarray,
                         settle_s: float, retare_times: list[float],
                         modes: dict[str, np.ndarray | None]) -> dict[str, np.ndarray]:
    """mode -> (N, 6) unthresholded contact estimate on the recorded motion (NaN before the first tare).

    The controller's compensation stage (`ContactEstimator`) runs once over the recorded raw wrench and
    the recomputed gravity, for its tares: the initial tare at the end of `settle_s` [s], a re-tare at
    each of `retare_times` [s] (the session's accepted re-tares). Each mode's `Compensator` is then
    zeroed on those tares and evaluated on the ticks between them at once (`unthresholded_many`: the
    same arithmetic as its per-tick `update`, bit for bit). `modes`: mode name -> sensor bias (mode
    none; None for the others).
    """
    from wtp.control.compensation import Compensator, CompensatorParams
    from wtp.control.controller import ContactEstimator

    raw, t = recording.wrenches["raw"], recording.time_s
    n = raw.shape[0]
    a, alpha, omega, g = motion["a"], motion["alpha"], motion["omega"], motion["g"]
    dt = float(np.median(np.diff(t))) if n > 1 else 0.002
    retare_ticks = {min(int(np.searchsorted(t, when - 1e-6)), n - 1) for when in retare_times}
    finite = np.all(np.isfinite(raw), axis=1)
    log = _TareLog()
    contact = ContactEstimator(log, dt, settle_s)
    tick = _RecordedMotion()
    settled = np.zeros(n, dtype=bool)
    for k in range(n):
        log.tick = k
        tick.g_S = g[k]
        contact.step(float(t[k]), raw[k], tick, update=False)
        settled[k] = not contact.settling
        if k in retare_ticks:
            log.tick = k + 1  # a re-tare after tick k's update: it applies from the next tick
            contact.retare(float(t[k]))
    shown = finite & settled
    results = {}
    for name, bias in modes.items():
        compensator = Compensator(CompensatorParams(mode=CompensationMode(name), phi=phi, delta_phi=delta_phi,
                                                    f_min=f_min, sensor_bias=np.zeros(6) if bias is None else bias))
        estimate = np.full((n, 6), np.nan)
        segments = [(0, None, None)] if compensator.mode is CompensationMode.NONE else log.tares
        for i, (start, reading, gravity) in enumerate(segments):
            stop = segments[i + 1][0] if i + 1 < len(segments) else n
            if reading is not None:
                compensator.zero(reading, gravity)
            rows = np.flatnonzero(shown[start:stop]) + start
            if rows.size:
                estimate[rows] = compensator.unthresholded_many(raw[rows], a[rows], alpha[rows], omega[rows], g[rows])
        results[name] = estimate
    return results


def compensation_section(inputs: Inputs) -> tuple[dict, dict]:
    from wtp.teach.vibration import band_motion_m, hands_off_at_rest, vibration_rms_um
    from wtp.control.compensation import inertial_vector, parameter_uncertainty
    from wtp.replay.session import tools_of
    from wtp.model.robot import Kinematics
    from wtp.teach.scenario import TeachSettings
    from wtp.cell.sensor import EncoderParams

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
    motion_source = str(inputs.teach_summary.get("motion") or program.settings.get("motion"))
    motion = _sensor_motion(rec, kinematics, dt, encoder, motion_source)
    R = motion["R"]
    if motion["source"] != motion_source and motion_source in ("command", "reference"):
        why = ("has no /joint_reference (recorded before it was)" if rec.q_reference is None
               else "has a /joint_reference that is not 7 finite joints per tick")
        inputs.notes.append(f"teach.mcap {why}: the offline comparison re-runs the Kalman motion estimate, not the "
                            f"session's ({motion_source})")

    tare_times = event_times(rec, "tare")
    first_pose_s = float(program.poses[0].time_s)
    active_s = tare_times[0] if tare_times else first_pose_s
    faults = event_times(rec, "fault")
    fault_s = faults[0] if faults else math.inf
    truth = rec.wrenches["operator_truth"]
    recorded = rec.wrenches["contact_unthresholded"]
    guided = ((t >= active_s - 1e-6) & (t < fault_s) & (np.linalg.norm(truth[:, :3], axis=1) > GUIDED_FORCE_N)
              & np.all(np.isfinite(truth), axis=1) & np.all(np.isfinite(recorded), axis=1))

    phi = inertial_vector(tool)
    delta_phi = parameter_uncertainty(tool) if teach_settings.adaptive_threshold else np.zeros(10)
    modes: dict[str, np.ndarray | None] = {mode: None for mode in OFFLINE_MODES}
    if scenario is not None:
        modes["none"] = np.asarray(scenario.sensor.offset, dtype=float).copy()  # bias_at(0) of the sensor model
    else:
        del modes["none"]
    settle_s = _settle_s(tare_times, first_pose_s, scenario, dt)
    estimates = offline_compensation(rec, motion, phi, delta_phi, np.asarray(teach_settings.f_min, float), settle_s,
                                     tare_times[1:], modes)

    mode = str(inputs.teach_summary.get("compensation") or program.settings.get("compensation"))
    headline = error_figures(recorded - truth, guided, R)
    resting = ((t >= active_s - 1e-6) & (t < fault_s) & ~guided & np.all(np.isfinite(truth), axis=1)
               & np.all(np.isfinite(recorded), axis=1))
    resting_thresholded = error_figures(rec.wrenches["contact"] - truth, resting)
    hands_off = {"samples": int(resting.sum()),
                 **{k: v for k, v in error_figures(recorded - truth, resting).items() if k != "samples"},
                 "thresholded_force_error_rms_N": resting_thresholded["force_error_rms_N"],
                 "thresholded_torque_error_rms_Nm": resting_thresholded["torque_error_rms_Nm"]}
    thresholded = error_figures(rec.wrenches["contact"] - truth, guided)
    offline = {}
    for name in OFFLINE_MODES:
        if name not in estimates:
            offline[name] = None
            continue
        offline[name] = error_figures(estimates[name] - truth, guided, R)
        off = error_figures(estimates[name] - truth, resting)
        offline[name]["hands_off"] = {k: v for k, v in off.items() if k != "samples"}
    static_rms = (offline["static"] or {}).get("force_error_rms_N")
    full_rms = (offline["full"] or {}).get("force_error_rms_N")
    ratio = static_rms / full_rms if static_rms is not None and full_rms else None
    # full as the session ran it (its recorded estimate) when it ran full, else the offline re-run; static offline
    full_estimate = recorded if mode == "full" else estimates.get("full")
    windows = (window_ratios(t, guided, full_estimate - truth, estimates["static"] - truth)
               if full_estimate is not None and "static" in estimates else None)
    reproduced = None
    if mode in estimates:
        # the ticks where the session's compensator ran: controller active, before a fault, and the recorded
        # estimate changed since the previous tick (while the arm holds for a re-tare it is not updated)
        updated = np.concatenate([[False], np.any(np.diff(recorded, axis=0) != 0.0, axis=1)])
        after = ((t >= active_s - 1e-6) & (t < fault_s) & updated & np.all(np.isfinite(recorded), axis=1)
                 & np.all(np.isfinite(estimates[mode]), axis=1))
        if after.any():
            reproduced = float(np.max(np.abs(estimates[mode][after] - recorded[after])))
    active = (t >= active_s - 1e-6) & (t < fault_s)
    swallowed = np.linalg.norm(recorded[:, :3] - rec.wrenches["contact"][:, :3], axis=1)
    pushed = np.linalg.norm(recorded[:, :3], axis=1)
    band = band_motion_m(t[active], rec.tcp_position[active])
    section = {
        "mode": mode,
        "motion": motion_source,
        "offline_motion": motion["source"],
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
        "windows": None if windows is None else {k: v for k, v in windows.items() if not isinstance(v, list)},
        # the deadband's price (eq. 11-12): how much of the operator's push the admittance never saw
        "threshold_swallowed_force_rms_N": rms(swallowed[guided]) if guided.any() else None,
        "threshold_swallowed_fraction": (float(swallowed[guided].sum() / pushed[guided].sum())
                                         if guided.any() and pushed[guided].sum() > 0 else None),
        "vibration_guided_um": vibration_rms_um(band, guided[active]),
        "vibration_hands_off_um": vibration_rms_um(band, resting[active] & hands_off_at_rest(
            t[active], rec.tcp_position[active], guided[active])),
    }
    series = {
        "t": t, "guided": guided, "resting": resting, "active_from_s": active_s,
        "raw": to_world(R, rec.wrenches["raw"]),
        "noncontact": to_world(R, rec.wrenches["noncontact"]),
        "contact": to_world(R, recorded),
        "truth": to_world(R, truth),
        "offline": {name: to_world(R, est) for name, est in estimates.items()},
        "mode": mode,
        "vibration_t": t[active], "vibration_um": None if band is None else 1e6 * np.linalg.norm(band, axis=1),
        "vibration_guided": guided[active],
    }
    return section, series
