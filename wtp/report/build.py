"""`wtp report DIR`: every section of report.json assembled, the plots and the page rendered, the files written.

See the package docstring (wtp.report) for what DIR holds and what each section means.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wtp import __version__
from wtp.files import FolderLock, own_sub_folder, write_all_atomic
from wtp.names import JOINT_NAMES
from wtp.report.checks import DEFINITIONS, PLOT_NAMES, REPORT_FORMAT, REPORT_VERSION
from wtp.report.drawing import PlotDrawer, plot_jobs
from wtp.report.figures import clean
from wtp.report.inputs import Inputs, load_inputs
from wtp.teach.program import teach_program_file
from wtp.report.tracking import tracking_section

__all__ = ["Report", "build_report", "performance_section", "replay_section", "teach_section", "write_report"]


@dataclass
class Report:
    """The report.json content and the arrays the plots are drawn from."""

    figures: dict
    series: dict


def replay_section(inputs: Inputs) -> tuple[dict | None, dict]:
    if inputs.trajectory is None:
        return None, {}
    trajectory, program = inputs.trajectory, inputs.program
    samples, limits = trajectory["samples"], trajectory.get("limits", {})
    names = list(trajectory.get("joint_names") or JOINT_NAMES)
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
    jerk_peak, jerk_limit, jerk_ratio = _jerk(trajectory)
    optimal = trajectory.get("time_optimal_duration_s")
    deviation = limits.get("path_deviation") or {}
    # TOPP-RA's samples lie on the reference path by construction, and the recorded timing's since it follows that
    # path (limits "on_path"; a trajectory.json of an earlier wtp's recorded timing, a spline in time, does not)
    on_path = trajectory["method"] == "toppra" or limits.get("on_path") is True
    tcp_deviation = deviation.get("tcp_max_m")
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
        "jerk_limited": "jerk" in limits,
        "time_optimal_duration_s": optimal,
        "duration_vs_time_optimal": duration / optimal if optimal else None,
        "max_jerk_ratio": float(np.nanmax(jerk_ratio)) if np.isfinite(jerk_ratio).any() else None,
        "path_deviation_max_mm": 0.0 if on_path else (1e3 * tcp_deviation if tcp_deviation is not None else None),
        "path_deviation_joint_max_rad": 0.0 if on_path else deviation.get("joint_max_rad"),
    }
    section.update(_replay_margins(inputs))
    section.update(_replay_tcp_speed(inputs))
    for j, joint in enumerate(section["joints"]):
        joint.update(peak_jerk_rad_s3=jerk_peak[j], jerk_limit_rad_s3=jerk_limit[j], jerk_ratio=jerk_ratio[j])
    series = {"names": names, "velocity_ratio": v_ratio, "acceleration_ratio": a_ratio,
              "t": np.arange(qd.shape[0]) * float(trajectory["dt_s"]),
              "qd_ratio": np.abs(qd) / v_limit, "qdd_ratio": np.abs(qdd) / a_limit, "timing": trajectory["method"]}
    return section, series


def _replay_margins(inputs: Inputs) -> dict:
    """The replayed arm's closest approach to a joint's position limit [deg] and to the program's workspace box
    [mm] (negative: outside), from replay.mcap's measured joints and TCP; a note when the replay went where the
    teach's safety did not let the arm go (inside a joint margin, outside the box)."""
    if inputs.replay is None or not inputs.replay.q.size:
        return {"joint_limit_distance_min_deg": None, "workspace_margin_min_mm": None}
    from wtp.replay.trajectory_file import arm_limits

    limits = arm_limits()
    q = inputs.replay.q
    to_limit = np.minimum(q - limits.position_lower, limits.position_upper - q)
    joint = int(np.argmin(np.min(to_limit, axis=0)))
    closest_deg = float(np.degrees(np.min(to_limit)))
    # the program's box and margin; unknown when the program cannot be read (the default box is not the teach's)
    safety = inputs.scenario.safety if inputs.scenario is not None else None
    p = inputs.replay.tcp_position
    if safety is None:
        return {"joint_limit_distance_min_deg": closest_deg, "workspace_margin_min_mm": None}
    margin_mm = 1e3 * float(np.min(safety.box_margin_m(p)))
    # program.json's poses from a wtp that did not hold its path inside the margins and the box (keyframes, step 4)
    unbounded = "bounds" not in inputs.program.extraction
    why = ("the path through poses taught at the {0} swings past it between them: these poses were extracted "
           "without holding the path inside the margins and the box (an earlier wtp); the servo's tracking error adds"
           if unbounded else "the servo's tracking error, or the path between two consecutive taught samples")
    if closest_deg < safety.joint_margin_deg - REPLAY_MARGIN_SLACK_DEG:
        inputs.notes.append(f"the replay came {closest_deg:.2f} deg from {JOINT_NAMES[joint]}'s limit, inside the "
                            f"{safety.joint_margin_deg:g} deg margin the teach held ({why.format('margin')})")
    if margin_mm < -REPLAY_WALL_SLACK_MM:
        inputs.notes.append(f"the replayed TCP went {-margin_mm:.2f} mm outside the program's workspace box "
                            f"({why.format('wall')})")
    return {"joint_limit_distance_min_deg": closest_deg, "workspace_margin_min_mm": margin_mm}


def _replay_tcp_speed(inputs: Inputs) -> dict:
    """The replayed TCP's peak speed [m/s] and acceleration [m/s^2] (replay.mcap /tcp, smoothed as the teach's), and
    the speed over the program's teach cap (null when the program cannot be read)."""
    from wtp.teach.vibration import peak_tcp_motion

    speed = acceleration = None
    if inputs.replay is not None and inputs.replay.tcp_position.size:
        speed, acceleration = peak_tcp_motion(inputs.replay.time_s, inputs.replay.tcp_position)
    cap = inputs.scenario.safety.tcp_speed_max_m_s if inputs.scenario is not None else None
    return {"peak_tcp_speed_m_s": speed, "peak_tcp_acceleration_m_s2": acceleration,
            "tcp_speed_teach_cap_ratio": speed / cap if speed is not None and cap else None}


REPLAY_MARGIN_SLACK_DEG = 0.01
"""How far inside the teach's joint margin [deg] a replay may come without a note (the encoders' resolution)."""
REPLAY_WALL_SLACK_MM = 0.01
"""How far outside the workspace box [mm] a replayed TCP may go without a note."""
TEACH_WALL_SLACK_MM = 0.05
"""How far outside the workspace box [mm] the taught TCP may go without a note: what the deflection correction
holds a hand that keeps pushing into a wall to (wtp.control.ik)."""


def _jerk(trajectory: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint: peak |jerk| of the planned samples (finite differences of qdd) [rad/s^3], the jerk
    limit (the robot's times speed^3; NaN for a trajectory.json that predates it) and their ratio."""
    qdd, dt = trajectory["samples"]["qdd"], float(trajectory["dt_s"])
    limit = np.array(trajectory.get("jerk_limits_rad_s3") or trajectory.get("limits", {}).get("jerk") or [np.nan] * 7,
                     dtype=float)
    peak = np.max(np.abs(np.diff(qdd, axis=0)), axis=0) / dt if qdd.shape[0] > 1 else np.zeros(7)
    return peak, limit, peak / limit


def teach_section(inputs: Inputs) -> dict:
    summary = dict(inputs.teach_summary)
    program = inputs.program
    kinds = [p.kind for p in program.poses]
    section = dict(summary)
    section.setdefault("duration_s", inputs.teach.duration_s)
    section["hold_drift_mm"] = summary.get("hold_drift_mm")
    section["release_stop_mm"] = summary.get("release_stop_mm")
    section.update(keyframes=len(program.poses), stops=kinds.count("stop"), vias=kinds.count("via"),
                   program_duration_s=float(program.poses[-1].time_s - program.poses[0].time_s),
                   program=teach_program_file(program), program_name=program.settings.get("program_name"),
                   tool=program.tool.get("name"))
    margin_mm = summary.get("workspace_margin_min_mm")
    if isinstance(margin_mm, (int, float)) and margin_mm < -TEACH_WALL_SLACK_MM:
        inputs.notes.append(f"the taught TCP went {-margin_mm:.2f} mm outside the program's workspace box (the arm "
                            f"yielding to a push, or its servo's overshoot; teach.workspace_margin_min_mm)")
    return section


def performance_section(inputs: Inputs) -> dict:
    s = inputs.teach_summary
    return {"teach_realtime_factor": s.get("realtime_factor"), "tick_median_us": s.get("tick_median_us"),
            "tick_p99_us": s.get("tick_p99_us")}


def build_report(directory: Path, drawer=None) -> Report:
    """Every figure and the plots' arrays, from the folder (nothing is written).

    `drawer` (a wtp.report.drawing.PlotDrawer): gets the tracking and replay plots as soon as their
    sections exist, before the (slower) compensation section is computed."""
    start = time.perf_counter()
    inputs = load_inputs(Path(directory))
    tracking, tracking_series = tracking_section(inputs)
    replay, replay_series = replay_section(inputs)
    if drawer is not None:
        early = {"tracking": tracking, "replay": replay}
        for name, key in plot_jobs(early, {"tracking": tracking_series, "replay": replay_series}):
            drawer.draw(name, early, {"tracking": tracking_series, "replay": replay_series}[key])
    # imported only now, after the early plots were handed over: the control modules, Pinocchio, MuJoCo
    from wtp.report.compensation import compensation_section

    compensation, compensation_series = compensation_section(inputs)
    teach = teach_section(inputs)  # before the notes are taken: it adds one
    figures = {
        "format": REPORT_FORMAT,
        "version": REPORT_VERSION,
        "wtp_version": __version__,
        "run_id": inputs.run_id,
        "directory": str(inputs.directory),
        "program": teach_program_file(inputs.program),
        "program_name": inputs.program.settings.get("program_name"),
        "notes": list(inputs.notes),
        "tracking": tracking,
        "compensation": compensation,
        "teach": teach,
        "script": inputs.teach_summary.get("script"),
        "replay": replay,
        "performance": performance_section(inputs),
        "plots": [],
        "definitions": DEFINITIONS,
    }
    figures["performance"]["report_s"] = time.perf_counter() - start
    series = {"compensation": compensation_series, "tracking": tracking_series, "replay": replay_series,
              "expect": inputs.scenario.expect if inputs.scenario is not None else None}
    return Report(figures=figures, series=series)


def write_report(directory: Path, video=None, drawer: PlotDrawer | None = None) -> dict:
    """Builds the report, renders the plots and the page, writes them (report.json last); returns its content.

    `video` (a wtp.report.video.VideoSettings): also the replay's animation, embedded in the page and written as
    plots/replay.gif; report.json's `video` says whether it was rendered and, if not, why (the rest is the same).
    `drawer` (default: one that draws here): who draws the plots; `wtp report` gives a `PlotDrawer(parallel=True)`
    made at its start, whose helper processes draw them while this one computes (a batch or sweep worker does
    not: its pool is parallel already). The files are the same. It is closed here.
    """
    directory = Path(directory)
    drawer = drawer or PlotDrawer()
    try:
        if not directory.is_dir():
            return build_report(directory)  # says what is missing
        with FolderLock(directory, "report"):
            return _write_report(directory, video, drawer)
    finally:
        drawer.close()


def _write_report(directory: Path, video, drawer: PlotDrawer) -> dict:
    from wtp.report.html import render_html
    from wtp.report.video import GIF_NAME, render_video

    start = time.perf_counter()
    report = build_report(directory, drawer)
    jobs = plot_jobs(report.figures, report.series)
    for name, key in jobs:
        drawer.draw(name, report.figures, report.series[key])
    drawn = drawer.results()  # the helpers, if any, are stopped before anything is written
    plots = {name: drawn[name] for name, _ in jobs}  # the page's order
    report.figures["plots"] = [f"plots/{name}.png" for name in plots]
    report.figures["performance"]["report_s"] = time.perf_counter() - start
    gif = None
    if video is not None:
        gif, note = render_video(directory, video)
        report.figures["video"] = {"rendered": gif is not None, "file": f"plots/{GIF_NAME}" if gif else None,
                                   "frames": video.frames, "width": video.width, "height": video.height,
                                   "fps": video.fps, "note": note or None}
    figures = clean(report.figures)
    html = render_html(figures, plots, report.series.get("expect"), gif)
    # fails here, before anything is written, if a non-finite number slipped through
    text = json.dumps(figures, indent=2, allow_nan=False) + "\n"
    plot_dir = own_sub_folder(directory / "plots", "the plots folder")
    files = [(plot_dir / f"{name}.png", png) for name, png in plots.items()]
    files += [(plot_dir / GIF_NAME, gif)] if gif is not None else []
    files += [(directory / "report.html", html.encode()),
              (directory / "report.json", text.encode())]
    write_all_atomic(files)  # all or nothing: a full disk leaves the earlier report whole, not half replaced
    for name in PLOT_NAMES:  # a plot of an earlier report that this one has not drawn (e.g. no replay now)
        if name not in plots:
            (plot_dir / f"{name}.png").unlink(missing_ok=True)
    if gif is None:  # an animation of an earlier run is not left beside this report
        (plot_dir / GIF_NAME).unlink(missing_ok=True)
    return figures
