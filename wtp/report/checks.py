"""What report.json's figures mean and how `[expect]` thresholds are checked against them.

`DEFINITIONS` says how each figure is measured (report.html shows it); `lookup` reads a
dotted key, `check_report` lists the thresholds a report falls short of.
"""

from __future__ import annotations

import difflib
from typing import Any

from wtp.errors import ConfigError, WtpError
from wtp.names import COMPENSATION_MODES

REPORT_FORMAT = "wtp.report"
REPORT_VERSION = 1
GUIDED_FORCE_N = 0.5
"""A sample is "guided" when the operator's true force exceeds this [N] (and the controller runs)."""
OFFLINE_MODES = COMPENSATION_MODES
"""The modes the report re-runs offline on the recorded motion: every compensation mode."""
PLOT_NAMES = ("tracking_position", "tracking_keyframes", "compensation_wrenches", "compensation_modes",
              "compensation_errors", "compensation_vibration", "replay_timing")
"""Every plot `wtp report` may write as DIR/plots/NAME.png (the tracking and replay ones need a replay)."""

TRACKING_KEYS = ("alignment", "samples", "position_rms_mm", "position_max_mm", "position_axis_rms_mm",
                 "position_axis_max_mm", "orientation_rms_deg", "orientation_max_deg", "keyframe_error_max_mm",
                 "keyframe_error_rms_mm", "via_error_max_mm", "keyframes")
REPLAY_KEYS = ("timing", "speed", "duration_s", "taught_duration_s", "duration_ratio", "soft_start_s",
               "max_velocity_ratio", "max_acceleration_ratio", "joints", "measured_max_velocity_ratio",
               "jerk_limited", "time_optimal_duration_s", "duration_vs_time_optimal", "max_jerk_ratio",
               "path_deviation_max_mm", "path_deviation_joint_max_rad", "joint_limit_distance_min_deg",
               "workspace_margin_min_mm", "peak_tcp_speed_m_s", "peak_tcp_acceleration_m_s2",
               "tcp_speed_teach_cap_ratio")
NULL_SECTIONS = {"tracking": TRACKING_KEYS, "replay": REPLAY_KEYS}
"""Sections that are null before a replay, with the keys they hold once there is one."""

_ERRORS = ("force_error_rms_N", "force_error_max_N", "torque_error_rms_Nm", "torque_error_max_Nm")
NUMERIC_KEYS = frozenset((
    *(f"tracking.{k}" for k in TRACKING_KEYS if k not in ("alignment", "position_axis_rms_mm",
                                                           "position_axis_max_mm", "keyframes")),
    *(f"compensation.{k}" for k in ("guided_samples", "guided_fraction", "guided_force_threshold_N", "active_from_s",
                                    *_ERRORS, *(f"thresholded.{e}" for e in _ERRORS), "hands_off.samples",
                                    *(f"hands_off.{e}" for e in _ERRORS), "hands_off.thresholded_force_error_rms_N",
                                    "hands_off.thresholded_torque_error_rms_Nm", "offline_none_omitted",
                                    "offline_reproduces_recorded_max", "full_vs_static_ratio")),
    *(f"compensation.offline.{mode}.{k}" for mode in OFFLINE_MODES
      for k in ("samples", *_ERRORS, *(f"hands_off.{e}" for e in _ERRORS))),
    *(f"teach.{k}" for k in ("duration_s", "marks", "force_error_rms_N", "torque_error_rms_Nm", "hold_drift_mm",
                             "release_stop_mm", "peak_tcp_speed_m_s", "peak_tcp_acceleration_m_s2", "min_singular_value",
                             "max_joint_speed_ratio", "joint_limit_distance_min_deg", "limit_events",
                             "joint_margin_stops", "speed_cap_events", "fault_events", "tare_events", "ended_by_fault",
                             "motion_after_fault_mm", "realtime_factor", "tick_median_us", "tick_p99_us", "compile_s",
                             "poses", "keyframes", "stops", "vias", "program_duration_s", "limit_bites",
                             "workspace_margin_min_mm")),
    *(f"replay.{k}" for k in REPLAY_KEYS if k not in ("timing", "joints", "jerk_limited")),
    *(f"performance.{k}" for k in ("teach_realtime_factor", "tick_median_us", "tick_p99_us", "report_s")),
    *(f"compensation.{k}" for k in ("threshold_swallowed_force_rms_N", "threshold_swallowed_fraction",
                                    "vibration_guided_um", "vibration_hands_off_um", "windows.window_s",
                                    "windows.windows", "windows.full_vs_static_worst_window",
                                    "windows.windows_full_worse_than_static")),
    *(f"teach.{k}" for k in ("vibration_guided_um", "vibration_hands_off_um", "stability.damping_ratio",
                             "stability.frequency_hz", "stability.inertia_margin", "stability.spectral_radius")),
    *(f"teach.{k}.{stat}" for k in ("threshold_force_N", "threshold_torque_Nm") for stat in ("median", "max")),
    *(f"{section}{k}" for section in ("script.", "teach.script.")
      for k in ("missed", "moves", "orientation_error_max_deg", "position_error_max_mm", "tolerance_deg",
                "tolerance_mm")),
))
"""Every number of report.json that an `[expect]` threshold may name (tests keep it equal to a real report's)."""
TEXT_KEYS = frozenset((
    "run_id", "directory", "program", "program_name",
    "tracking.alignment", "tracking.position_axis_rms_mm", "tracking.position_axis_max_mm",
    *(f"compensation.{k}" for k in ("mode", "motion", "offline_motion", "frame", "force_error_axis_rms_N",
                                    "torque_error_axis_rms_Nm", "tare_times_s")),
    *(f"compensation.offline.{mode}.{k}" for mode in OFFLINE_MODES
      for k in ("force_error_axis_rms_N", "torque_error_axis_rms_Nm")),
    *(f"teach.{k}" for k in ("run_id", "ended_by", "compensation", "motion", "stability.verdict", "program",
                             "program_name", "tool")),
    "replay.timing", "replay.jerk_limited",
))
"""The other figures of report.json a study may collect: strings, flags and lists of numbers (per axis)."""
FIGURE_KEYS = NUMERIC_KEYS | TEXT_KEYS
"""Every figure of report.json a study's `figures` may name (tests keep it equal to a real report's)."""
MIN_SAMPLES = 50
"""A figure measured over fewer samples than this (0.1 s at 500 Hz) cannot pass a check: it proves nothing."""

DEFINITIONS = {
    "tracking.alignment": (
        "time: `recorded` timing. The replay's program clock (replay time minus the soft start) is mapped "
        "onto the teach clock piecewise linearly between the significant poses (trajectory.json pose_times_s "
        "-> program.json time_s; at speed 1 without stretch this is t_teach = first pose time + t), and the "
        "replayed TCP at each tick is compared with the taught TCP at the mapped time (wtp.report.tracking."
        "time_errors). path: any other timing. Each replayed tick of the program (soft start and final "
        "settling excluded) is compared with the nearest point of the taught TCP polyline (the taught ticks "
        "from the first to the last significant pose; wtp.report.tracking.distance_to_path); per-axis errors are "
        "replayed minus that nearest point, plotted on the replay clock with that nearest point as the taught "
        "curve."),
    "tracking.position": "Norm of the TCP position error [mm], RMS and max over the compared ticks; "
                         "per-axis: world x, y, z, RMS and max of |error|.",
    "tracking.orientation": "Angle of R_taught^T R_replayed [deg], the taught orientation interpolated (slerp) "
                            "between the two taught ticks around the mapped time (time) or at the nearest point of "
                            "the nearest segment (path); for path, a taught tick at most 0.1 mm farther whose "
                            "orientation is closer counts instead (found as the nearest taught pose with 1 deg "
                            "weighing as 0.1 mm): where the tool turned in place, every tick of the turn is as near "
                            "in position (wtp.report.tracking.ORIENTATION_BAND_M).",
    "tracking.keyframe_error": (
        "For each significant pose, the closest the replayed TCP came to the taught TCP position within "
        "0.1 s of the trajectory's passage (wtp.report.tracking.keyframe_reach_m) [mm]. keyframe_error_max_mm and "
        "_rms_mm: over the stop poses, where the replay halts (the pick and place poses); via_error_max_mm: "
        "over the via poses, which are passed at speed (servo lag)."),
    "compensation.guided": (
        f"The samples while the operator acts on a running controller: from the initial tare (the controller "
        f"starts on that tick; without a tare: the first significant pose) until the first sensor fault, where "
        f"the operator's true force |f| exceeds {GUIDED_FORCE_N} N and every compared wrench is finite. "
        f"teach.json's force_error_rms_N uses the session's own hands-on flag, which the recording does not "
        f"hold: the two agree closely but not exactly."),
    "compensation.error": (
        "Estimated contact wrench before the eq. 12 deadband (/wrench/contact_unthresholded, as teach.json) "
        "minus the operator's true wrench (/wrench/operator_truth), both at the ft_sensor origin. Force: norm "
        "[N]; torque: norm [N m]; RMS and max over the guided samples. Norms do not depend on the axes; the "
        "per-axis figures are in world axes. `thresholded` is the same for /wrench/contact, after the deadband "
        "(what the admittance was given)."),
    "compensation.world_axes": (
        "Wrenches are rotated into world axes with the ft_sensor orientation recomputed at every tick by "
        "forward kinematics (wtp.model.robot.Kinematics of the tool file) at the recorded joint positions "
        "(/joint_states position), the kinematics that wrote /tf, so no interpolation of the 50 Hz /tf is "
        "needed. Torques stay about the sensor origin."),
    "compensation.offline": (
        "The same recorded motion, every mode: the session's motion estimate re-run from the first tick "
        "(compensation.offline_motion; wtp.control.offline.session_motion), then Compensator (the tool file's phi and "
        "delta-phi, the program's f_min) on /wrench/raw. Tare (tare, static, full): at the tick of the teach's "
        "initial tare event, on the mean raw reading and the mean estimated gravity of the 0.2 s before it "
        "(as the session does), again at every later tare event (mean of the 0.2 s up to it). Without a tare "
        "event, at the first significant pose. none: the sensor zeroed before the tool was mounted, i.e. raw "
        "minus the sensor's offset at t = 0 as the program's [sensor] model gives it (what the session's mode "
        "none subtracts; the recording itself cannot know it); null if the program file cannot be read. "
        "Errors as compensation.error, on the same guided samples; `hands_off` on the compensation.hands_off "
        "samples. Open loop: every mode sees the motion the session's own mode produced, so these are the "
        "errors it would have fed the admittance tick by tick, not the motion it would have caused; the "
        "paper's Fig. 3 (the tool sagging, the operator fighting an oscillating arm) is a closed-loop effect: "
        "teach with --compensation none to record it."),
    "compensation.hands_off": (
        "The same errors over the other samples of the running controller (operator's true force <= "
        f"{GUIDED_FORCE_N} N: hands off or barely touching), where any estimate is a phantom push that moves the "
        "arm; thresholded_*: after the deadband, what the admittance was given."),
    "compensation.offline_reproduces_recorded_max": (
        "Largest difference [N, N m] between the offline estimate of the session's own mode and the recorded "
        "/wrench/contact_unthresholded, over the ticks where the session's compensator ran (controller active, "
        "before a fault, the recorded estimate changed since the previous tick: it is not updated while the arm "
        "holds for a re-tare). Small when the offline re-run used the session's motion source "
        "(compensation.offline_motion equal to compensation.motion): the offline figures are then those of the "
        "session's own code, off only by the recording's 9-decimal rounding of its inputs: about 1e-9 with the "
        "Kalman motion; with `reference` the rounding of /joint_reference (up to 5e-10 rad, rad/s) differenced "
        "over a tick, about 1e-6; with `command` that rounding times the servo model's omega_n^2 (1.4e5 /s^2) in "
        "the acceleration, up to about 1e-3 N (6e-5 N on pick_and_place). Of the order of the estimators' "
        "difference (~1 N) when it fell back to the Kalman estimate."),
    "compensation.offline_motion": (
        "The sensor-frame motion estimate the offline re-run used: the session's (compensation.motion) when "
        "teach.mcap has /joint_reference (the reference sent each tick; `command` with the servo model its "
        "metadata names, servo_natural_hz and servo_damping_ratio, else robots/lwr4plus/servo.toml); `kalman` "
        "(KalmanMotionEstimator on the recorded joint positions) for the Kalman motion, and for recordings "
        "without that channel (made before it was recorded), whatever the session's motion was."),
    "compensation.full_vs_static_ratio": "Offline static force error RMS / offline full force error RMS.",
    "compensation.windows": (
        "Full against static compensation over time: consecutive windows of window_s (1 s) from the first guided "
        "sample, each over its guided samples (windows less than a quarter guided skipped); per window the force "
        "error RMS of full (the session's recorded estimate when it ran full, with its own motion estimate; "
        "else the offline re-run) over that of static (offline, on the same recorded motion). "
        "full_vs_static_worst_window: the largest ratio; windows_full_worse_than_static: windows above 1.05."),
    "compensation.threshold_swallowed": (
        "The adaptive threshold's price (eq. 11-12), over the guided samples: threshold_swallowed_force_rms_N, RMS "
        "of |f_c before the deadband - f_c after it| [N]; threshold_swallowed_fraction, the sum of that over the "
        "sum of |f_c before the deadband|: the share of the operator's push the admittance never saw."),
    "compensation.vibration": (
        "TCP vibration [um]: RMS of the norm of the measured TCP position (/tcp, from the encoders) band-passed "
        "to 8-40 Hz (4th-order Butterworth forwards and backwards, zero phase: scipy.signal.sosfiltfilt, over the "
        "running controller's samples, wtp.teach.vibration), over the guided samples (vibration_guided_um) and "
        "the hands-off ones where the arm rests (vibration_hands_off_um: from 0.3 s after the hands let go or the "
        "TCP last travelled more than 0.5 mm in 0.25 s, to 0.3 s before the hands take it again; the zero-phase "
        "band-pass's response to the arm's stop at a release and to the guided motion reaches that far, and "
        "is no vibration). The band holds the admittance loop's ringing and none of a "
        "hand's guiding motion; the encoders' quantisation leaves a floor of about 0.1-1 um."),
    "teach.hold_drift": (
        "Over the program's hands-off (`release`) steps of 1 s or more, the largest of each: release_stop_mm, how "
        "far [mm] the TCP went from where the hands let go until it rested (its speed under 2 mm/s over 20 ms, "
        "looked for from 0.1 to 0.6 s after the release: let go while moving, the arm stops at its joints' "
        "acceleration limits); hold_drift_mm, the largest distance [mm] from where it rested to the step's end "
        "(an arm not at rest 0.6 s after the release is drifting: measured from 0.1 s after the release)."),
    "teach.threshold": (
        "The adaptive threshold's dead band (eq. 11: |V dphi| + F_min, sensor axes) the session applied, over the "
        "ticks the controller ran: threshold_force_N, the median and the max of its largest force component [N] (a "
        "push along that sensor axis below it moved nothing); threshold_torque_Nm likewise [N m]. A tool file "
        "without [uncertainty] gets 5 % of the mass: about 4.2 N on a 7 kg tool; `wtp calibrate` writes bounds "
        "that let 1-2 N through."),
    "replay.ratios": (
        "Peak |qd| and |qdd| of the planned program trajectory (trajectory.json samples, soft start "
        "excluded) per joint, divided by the limit it was planned with (trajectory.json limits: the robot's "
        "limit times the --speed override). max_*: over the joints. measured_max_velocity_ratio: the "
        "simulator's joint velocities during the whole replay (/joint_states of replay.mcap) over the same "
        "limits."),
    "replay.duration": "duration_s: the program trajectory [s] (without soft start and settling); taught_duration_s: "
                       "first to last significant pose on the teach clock [s].",
    "replay.jerk": (
        "Peak |jerk| of the planned program trajectory per joint, by finite differences of the 2 ms samples of "
        "qdd (trajectory.json), divided by the robot's jerk limit times speed^3 (trajectory.json "
        "jerk_limits_rad_s3); max_jerk_ratio: over the joints. Reported for every timing: toppra without "
        "--jerk-limited and recorded do not bound it (their acceleration may jump between two samples). "
        "jerk_limited: the timing held the jerk limits (ruckig, toppra --jerk-limited)."),
    "replay.time_optimal": (
        "time_optimal_duration_s: TOPP-RA's time-optimal duration on the same path (the spline through the "
        "poses) under the same joint velocity and acceleration limits and speed, no jerk or torque bound "
        "[s]; duration_vs_time_optimal: duration_s / that, what the chosen timing costs in time."),
    "replay.margins": (
        "joint_limit_distance_min_deg: the replayed arm's closest approach to a joint's position limit [deg] "
        "(replay.mcap /joint_states, measured); workspace_margin_min_mm: the replayed TCP's closest approach to "
        "the program's workspace box [mm] (/tcp; negative: outside; null when the program cannot be read). The teach holds its [safety] joint margin "
        "and the box on the arm it moves; the replay follows a path through the taught poses, which may swing a "
        "little past poses taught at a margin or a wall between them, and the servo's tracking error adds: a note "
        "says so."),
    "replay.tcp_speed": (
        "peak_tcp_speed_m_s, peak_tcp_acceleration_m_s2: the replayed TCP's (replay.mcap /tcp, measured), smoothed "
        "over 20 ms as the teach's; tcp_speed_teach_cap_ratio: that speed over the program's [safety] "
        "tcp_speed_max_m_s (null when the program cannot be read). The cap holds while teaching by hand; a replay "
        "is bound by the joint limits times --speed, not by it (as a robot program in automatic mode): above 1 "
        "the replay moves the TCP faster than the teach let the hand, which a first run on a real cell at reduced "
        "speed (T1, 250 mm/s) would not."),
    "replay.path_deviation": (
        "How far the planned trajectory strays from the path the keyframes were checked against (the spline "
        "through the poses): toppra 0 (its samples lie on it); ruckig the largest TCP [mm] and joint [rad] "
        "deviation of its moves from TOPP-RA's jerk-limited reference at the same fraction of each move "
        "(trajectory.json limits.path_deviation; an upper bound of the distance to the path); recorded null "
        "(its spline in time is another curve through the poses). The tracking section measures the "
        "replayed motion itself against the taught path, whatever the timing."),
    "performance": "From teach.json: simulated / wall-clock time of the session, and the control tick's "
                   "computation time (median, 99th percentile) [us].",
}


_MISSING = object()


_NO_DEFAULT = object()


def lookup(report: dict, key: str, default: Any = _NO_DEFAULT) -> Any:
    """The value of a dotted key ("tracking.position_rms_mm"); for a key the report does not have, `default`
    if given, else a KeyError.

    A key inside a section that is null before a replay (tracking, replay) is known and gives None.
    """
    parts = key.split(".")
    value: Any = report
    for i, part in enumerate(parts):
        if value is None and i == 1 and parts[0] in NULL_SECTIONS and part in NULL_SECTIONS[parts[0]]:
            return None
        if not isinstance(value, dict) or part not in value:
            if default is not _NO_DEFAULT:
                return default
            raise KeyError(key)
        value = value[part]
    return value


def _timing_note(report: dict, key: str) -> str:
    """For a figure of the replay: which timing it was replayed with (a bound may hold for one and not another)."""
    replay = report.get("replay")
    if key.split(".")[0] in NULL_SECTIONS and isinstance(replay, dict) and replay.get("timing"):
        limited = " --jerk-limited" if replay["timing"] == "toppra" and replay.get("jerk_limited") else ""
        return f" (replayed with {replay['timing']}{limited} timing)"
    return ""


def check_expect_keys(expect: dict, source: str) -> None:
    """A ConfigError for an `[expect]` key that names no number of the report (checked when the program loads)."""
    for key in expect:
        check_figure_name(key, NUMERIC_KEYS, "NUMERIC_KEYS", source, f"expect.{key}")


def check_figure_name(figure: str, known: frozenset[str], listed: str, source: str, where: str) -> None:
    """A ConfigError(source, where) for a figure not in `known` (wtp.report.checks.`listed`), with the nearest."""
    if figure not in known:
        close = difflib.get_close_matches(figure, sorted(known), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(source, where, f"not a figure of the report; {hint}(the figures are "
                                         f"wtp.report.checks.{listed})")


def _samples_behind(report: dict, key: str) -> tuple[str, Any] | None:
    """The sample count a figure was measured over: the nearest `samples` beside it or above it (compensation's
    own figures: guided_samples), or None for a figure that is not a statistic over samples."""
    parts = key.split(".")
    for depth in range(len(parts) - 1, 0, -1):
        for name in ("samples", "guided_samples"):
            candidate = ".".join((*parts[:depth], name))
            if candidate != key and candidate in NUMERIC_KEYS:
                try:
                    return candidate, lookup(report, candidate)
                except KeyError:
                    return None
    return None


def check_report(report: dict, expect: dict) -> list[str]:
    """One line per [expect] threshold that the report falls short of ("key = value, bound"); [] when all hold.

    A threshold naming a key the report does not have, or one whose value is not a number, is a WtpError.
    A null value (e.g. tracking before a replay) falls short, and so does a figure measured over
    fewer than MIN_SAMPLES samples.
    """
    failures = []
    for key, bound in expect.items():
        try:
            value = lookup(report, key)
        except KeyError:
            raise WtpError(f"[expect] names {key!r}, which the report does not have") from None
        if value is not None and (isinstance(value, (dict, list, str)) or isinstance(value, bool)):
            raise WtpError(f"[expect] {key!r}: the report's value is not a number ({value!r})")
        samples = _samples_behind(report, key)
        if samples is not None and samples[1] is not None and samples[1] < MIN_SAMPLES:
            failures.append(f"{key}: measured over {samples[0]} = {samples[1]}, too few to check "
                            f"(at least {MIN_SAMPLES})")
            continue
        for side in ("max", "min"):
            if side not in bound:
                continue
            limit = float(bound[side])
            if value is None:
                section = key.split(".")[0]
                why = " (no replay yet)" if section in NULL_SECTIONS and report.get(section) is None else ""
                failures.append(f"{key} = null{why}, {side} {limit:g}")
            elif (side == "max" and not value <= limit) or (side == "min" and not value >= limit):
                failures.append(f"{key} = {value:.6g}, {side} {limit:g}{_timing_note(report, key)}")
    return failures
