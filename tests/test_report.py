"""wtp report: the figures of a taught and replayed folder, its plots and page, --check against [expect]."""

import base64
import io
import json
import math
import re
import shutil
from urllib.parse import unquote

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.errors import WtpError
from wtp.recording.reader import read_recording
from wtp.replay.session import run_replay
from wtp.report.build import build_report
from wtp.report.checks import PLOT_NAMES, check_report, lookup
from wtp.teach.scenario import load_scenario
from wtp.teach.session import TeachSession

runner = CliRunner()

# A short session: a move, a marked hold, back, hands off for 1 s (4.2 s simulated with the settling).
FIXTURE = """format = 1
name = "report_fixture"
description = "A short move, a marked hold, back, and a hands-off rest"
tool = "hollow_cylinder"
seed = 3

[[steps]]
action = "move"
offset_m = [0.0, -0.08, -0.05]
duration_s = 1.2

[[steps]]
action = "hold"
duration_s = 0.5

[[steps]]
action = "mark"
label = "pick"

[[steps]]
action = "move"
offset_m = [0.0, 0.08, 0.05]
duration_s = 1.2

[[steps]]
action = "release"
duration_s = 1.0
{expect}"""

REQUIRED = [
    "tracking.position_rms_mm", "tracking.position_max_mm", "tracking.orientation_rms_deg",
    "tracking.orientation_max_deg", "tracking.keyframe_error_max_mm", "compensation.force_error_rms_N",
    "compensation.torque_error_rms_Nm", "compensation.force_error_max_N", "compensation.torque_error_max_Nm",
    "teach.duration_s", "teach.keyframes", "teach.hold_drift_mm", "replay.duration_s", "replay.max_velocity_ratio",
    "replay.max_acceleration_ratio", "performance.teach_realtime_factor", "performance.tick_median_us",
    "performance.tick_p99_us", "compensation.full_vs_static_ratio", "compensation.windows.full_vs_static_worst_window",
]
STRINGS = {"tracking.alignment": ("time", "path"), "compensation.mode": ("none", "tare", "static", "full"),
           "compensation.motion": ("command", "kalman", "reference"),
           "compensation.offline_motion": ("command", "kalman", "reference"),
           "replay.timing": ("toppra", "ruckig", "recorded")}


def _program(folder, expect: str = ""):
    path = folder / "report_fixture.toml"
    path.write_text(FIXTURE.format(expect=expect))
    return path


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """The fixture program taught, replayed (toppra) and reported once, through the CLI: (folder, report, output)."""
    root = tmp_path_factory.mktemp("report")
    program = _program(root)
    folder = root / "run"
    TeachSession(load_scenario(program)).run(folder)
    run_replay(folder)
    result = runner.invoke(app, ["report", str(folder)])
    assert result.exit_code == 0, result.output
    return folder, json.loads((folder / "report.json").read_text()), result.output


def _copy(folder, target, replay: bool = True):
    target.mkdir()
    names = ["program.json", "teach.json", "teach.mcap"] + (["replay.mcap", "trajectory.json"] if replay else [])
    for name in names:
        shutil.copy2(folder / name, target / name)
    return target


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _strict(text: str):
    def refuse(constant):
        raise ValueError(f"non-finite number {constant} in report.json")
    return json.loads(text, parse_constant=refuse)


def test_report_has_every_figure_finite(reported):
    """Every contract key is there and finite (hold drift too: the program has a hands-off second); no NaN."""
    folder, report, output = reported
    _strict((folder / "report.json").read_text())
    for key in REQUIRED:
        assert _finite(lookup(report, key)), (key, lookup(report, key))
    for key, allowed in STRINGS.items():
        assert lookup(report, key) in allowed, key
    assert report["tracking"]["alignment"] == "path" and report["replay"]["timing"] == "toppra"
    teach_json = json.loads((folder / "teach.json").read_text())
    for key, value in teach_json.items():  # every teach.json figure resolves under teach.*
        assert lookup(report, f"teach.{key}") == value
    for mode in ("none", "tare", "static", "full"):
        for key in ("force_error_rms_N", "force_error_max_N", "torque_error_rms_Nm", "torque_error_max_Nm"):
            assert _finite(report["compensation"]["offline"][mode][key]), (mode, key)
    assert report["teach"]["keyframes"] == len(json.loads((folder / "program.json").read_text())["poses"])
    # the figures are what they claim: small tracking errors, a compensated contact error well below none's
    assert report["tracking"]["keyframe_error_max_mm"] < 0.5 and report["tracking"]["position_max_mm"] < 5.0
    offline = report["compensation"]["offline"]
    assert offline["full"]["force_error_rms_N"] < 1.0 < 5.0 < offline["none"]["force_error_rms_N"]
    assert "no replay yet" not in output and "TCP position error" in output


def test_window_ratios_are_the_per_window_rms_ratios():
    """Synthetic errors with a known ratio per 1 s window (full 0.5x static, then 2x in the third window, one
    window barely guided): the worst ratio, the count above 5 % and the skipped window are exact."""
    from wtp.report.compensation import window_ratios

    rng = np.random.default_rng(7)
    t = np.arange(0, 5.0, 0.002)
    static = rng.normal(size=(t.size, 6))
    scale = np.where((t >= 2.0) & (t < 3.0), 2.0, 0.5)
    full = static * scale[:, None]
    guided = ~((t >= 4.0) & (t < 4.9))  # the fifth window has 0.1 s guided: skipped
    result = window_ratios(t, guided, full, static)
    assert result["windows"] == 4 and result["windows_full_worse_than_static"] == 1
    assert result["full_vs_static_worst_window"] == pytest.approx(2.0, rel=1e-9)
    np.testing.assert_allclose(result["window_full_vs_static"], [0.5, 0.5, 2.0, 0.5], rtol=1e-9)
    assert window_ratios(t, np.zeros(t.size, bool), full, static)["full_vs_static_worst_window"] is None


def test_windows_compare_the_sessions_full_estimate_with_static_offline(reported):
    """compensation.windows: the fixture ran full; its worst window is the recorded (command-motion) estimate's
    error over the offline static one's, recomputed here from the recording and the report's own re-run."""
    folder, report, _ = reported
    windows = report["compensation"]["windows"]
    assert windows["window_s"] == 1.0 and windows["windows"] >= 3
    assert 0.0 < windows["full_vs_static_worst_window"] < 2.0  # a gentle pass: both near the noise floor
    assert 0 <= windows["windows_full_worse_than_static"] <= windows["windows"]


def test_offline_full_is_the_sessions_own_estimate(reported):
    """Re-running the session's motion estimate (the default, command: the servo model on /joint_reference) and the
    compensator on the recording reproduces the recorded contact wrench, to the recorded reference's rounding."""
    folder, report, _ = reported
    comp = report["compensation"]
    assert comp["motion"] == comp["offline_motion"] == "command"
    assert comp["offline_reproduces_recorded_max"] < 1e-3
    assert comp["offline"]["full"]["force_error_rms_N"] == pytest.approx(comp["force_error_rms_N"], rel=1e-4)
    # guided: the operator's true force above 0.5 N, controller on; close to teach.json's hands-on figure
    assert comp["force_error_rms_N"] == pytest.approx(report["teach"]["force_error_rms_N"], rel=0.1)


def test_vibration_is_reported_and_plotted(reported):
    """compensation.vibration_* (TCP motion in 8-40 Hz) are in report.json, close to teach.json's, and plotted."""
    folder, report, _ = reported
    comp, teach = report["compensation"], report["teach"]
    for key in ("vibration_guided_um", "vibration_hands_off_um"):
        assert 0.0 < comp[key] < 100.0
        assert comp[key] == pytest.approx(teach[key], rel=0.35)  # guided by the true force, not the hand's flag
    assert (folder / "plots" / "compensation_vibration.png").is_file()
    assert report["script"]["moves"] >= 1 and report["script"]["missed"] == 0
    # the deadband swallows part of the push, never all of it, and the cylinder's threshold is small
    assert 0.0 < comp["threshold_swallowed_fraction"] < 0.5
    assert 0.0 < comp["threshold_swallowed_force_rms_N"] < 2.0


def test_world_axes_agree_with_the_recorded_tf(reported):
    """The wrenches rotated with the FK sensor pose equal those rotated with /tf's ft_sensor quaternion at its ticks."""
    folder, _, _ = reported
    report = build_report(folder)
    recording = read_recording(folder / "teach.mcap")
    frame = recording.tf_frames.index("ft_sensor")
    ticks = np.searchsorted(recording.time_s, recording.tf_time_s - 1e-9)
    x, y, z, w = recording.tf_poses[:, frame, 3:].T
    R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                  np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                  np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)
    raw = recording.wrenches["raw"][ticks]
    expected = np.concatenate([np.einsum("nij,nj->ni", R, raw[:, :3]), np.einsum("nij,nj->ni", R, raw[:, 3:])], 1)
    np.testing.assert_allclose(report.series["compensation"]["raw"][ticks], expected, atol=1e-6)


def test_plots_are_nonempty_pngs(reported):
    folder, report, _ = reported
    assert sorted(report["plots"]) == sorted(f"plots/{name}.png" for name in PLOT_NAMES)
    for name in PLOT_NAMES:
        data = (folder / "plots" / f"{name}.png").read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000, name
    assert not list(folder.rglob("*.part"))


def _same_pixels(a_png: bytes, b_png: bytes) -> bool:
    from PIL import Image

    a, b = (Image.open(io.BytesIO(data)).convert("RGB") for data in (a_png, b_png))
    return a.size == b.size and a.tobytes() == b.tobytes()


def test_plots_drawn_in_two_processes_are_the_ones_drawn_in_one(reported):
    """render_plots with a helper process: the same plots, same order, same pixels; and when the helper dies
    before drawing anything, every plot is drawn here instead."""
    import os
    import signal

    from wtp.report.drawing import PlotDrawer, plot_jobs, render_plots

    folder, _, _ = reported
    built = build_report(folder)
    serial = render_plots(built.figures, built.series, parallel=False)
    parallel = render_plots(built.figures, built.series, parallel=True)
    assert list(parallel) == list(serial) and len(serial) == len(PLOT_NAMES)
    for name, png in serial.items():
        assert _same_pixels(png, parallel[name]), name
    drawer = PlotDrawer(parallel=True)
    assert drawer._process is not None  # this machine can fork a helper (else the test shows nothing)
    os.kill(drawer._process.pid, signal.SIGKILL)
    for name, key in plot_jobs(built.figures, built.series):
        drawer.draw(name, built.figures, built.series[key])
    orphaned = drawer.results()
    assert sorted(orphaned) == sorted(serial) and all(_same_pixels(serial[n], orphaned[n]) for n in serial)


def test_plots_of_a_helper_killed_while_drawing_are_drawn_by_the_others(reported):
    """Every helper says ready with its pid; one of the helpers forked by the first is killed after the plots were
    handed out: what it held is drawn by another (or here), the same pixels, and no helper outlives results()."""
    import os
    import signal

    from wtp.report.drawing import HELPERS, PlotDrawer, plot_jobs, render_plots

    folder, _, _ = reported
    built = build_report(folder)
    serial = render_plots(built.figures, built.series, parallel=False)
    drawer = PlotDrawer(parallel=True)
    while any(helper.pid is None for helper in drawer._helpers):
        drawer._receive(block=True)
    pids = [helper.pid for helper in drawer._helpers]
    assert len(set(pids)) == HELPERS >= 2 and os.getpid() not in pids
    for name, key in plot_jobs(built.figures, built.series):
        drawer.draw(name, built.figures, built.series[key])
    victim = drawer._helpers[-1]
    assert victim.holding  # it was given plots to draw
    os.kill(victim.pid, signal.SIGKILL)
    drawn = drawer.results()
    assert list(drawn) == list(serial) and all(_same_pixels(serial[n], drawn[n]) for n in serial)
    for pid in pids:  # the first helper was joined; it waited for the others
        assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"


def test_wtp_report_leaves_matplotlib_and_scipy_signal_to_its_helpers(reported, tmp_path):
    """`wtp report` (helpers forked): its own process imports neither matplotlib nor scipy.signal (the slowest
    imports), and the report is the one written without helpers."""
    import subprocess
    import sys

    from wtp.report.build import write_report

    folder, _, _ = reported
    a, b = _copy(folder, tmp_path / "a"), _copy(folder, tmp_path / "b")
    code = ("import sys; from wtp.cli.report import run_report_cli; run_report_cli(sys.argv[1]); "
            "print(sorted(m for m in ('matplotlib', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code, str(a)], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
    helped, serial = json.loads((a / "report.json").read_text()), write_report(b)
    for report in (helped, serial):
        report["performance"].pop("report_s")
        report.pop("directory")
    assert helped == serial and helped["compensation"]["vibration_guided_um"] is not None


def test_loading_a_program_imports_no_kinematics():
    """wtp.teach.scenario (which `wtp report` imports before its early plots) leaves Pinocchio and MuJoCo to the
    compensation section, so that the helpers get the tracking plots while this process imports them."""
    import subprocess
    import sys

    code = ("import sys; from wtp.teach.scenario import load_scenario; load_scenario('pick_and_place'); "
            "print(sorted(m for m in ('pinocchio', 'mujoco', 'wtp.model.robot') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_a_plot_that_fails_in_the_helper_is_drawn_here(reported, monkeypatch):
    """A plot the helper cannot draw (it raises there) is drawn by the parent: the same pixels; a plot that fails
    everywhere raises in the parent, and no helper process is left behind."""
    import multiprocessing
    import os

    from wtp.report import plots
    from wtp.report.drawing import plot_jobs, render_plots

    folder, _, _ = reported
    built = build_report(folder)
    serial = render_plots(built.figures, built.series, parallel=False)
    parent, draw = os.getpid(), plots.RENDERERS["compensation_errors"]

    def only_here(figures, arrays):
        if os.getpid() != parent:
            raise RuntimeError("not in the helper")
        return draw(figures, arrays)

    monkeypatch.setitem(plots.RENDERERS, "compensation_errors", only_here)  # inherited by the forked helper
    drawn = render_plots(built.figures, built.series, parallel=True)
    assert list(drawn) == [name for name, _ in plot_jobs(built.figures, built.series)]
    assert _same_pixels(serial["compensation_errors"], drawn["compensation_errors"])

    def nowhere(figures, arrays):
        raise RuntimeError("a broken plot")

    monkeypatch.setitem(plots.RENDERERS, "compensation_errors", nowhere)
    with pytest.raises(RuntimeError, match="a broken plot"):
        render_plots(built.figures, built.series, parallel=True)
    assert not multiprocessing.active_children()


def test_report_with_the_helper_writes_what_the_serial_one_writes(reported, tmp_path):
    """write_report with a helper process (what `wtp report` does) and without: the same report.json but for
    its own timing, the same plots in the same order, the same pixels."""
    from wtp.report.build import write_report
    from wtp.report.drawing import PlotDrawer

    folder, _, _ = reported
    a, b = _copy(folder, tmp_path / "a"), _copy(folder, tmp_path / "b")
    one, two = write_report(a), write_report(b, drawer=PlotDrawer(parallel=True))
    for report in (one, two):
        report["performance"].pop("report_s")
        report.pop("directory")
    assert one == two
    for name in one["plots"]:
        assert _same_pixels((a / name).read_bytes(), (b / name).read_bytes()), name


def test_html_is_self_contained(reported):
    """No URL of any kind: no http, no //, every src is a data: URI holding the plot PNG byte for byte."""
    folder, _, _ = reported
    page = (folder / "report.html").read_text()
    assert "http" not in page.lower() and "//" not in page and page.count("src=") == len(PLOT_NAMES)
    assert "url(" not in page and "<link" not in page and "<script" not in page and "@import" not in page
    sources = re.findall(r"""src\s*=\s*["']?([^"'\s>]+)""", page, flags=re.IGNORECASE)
    assert len(sources) == len(PLOT_NAMES)
    pngs = {(folder / "plots" / f"{name}.png").read_bytes() for name in PLOT_NAMES}
    for source in sources:
        assert source.startswith("data:image/png;base64,")
        assert base64.b64decode(unquote(source.split(",", 1)[1]), validate=True) in pngs
    assert "Tracking" in page and "Compensation" in page and "Replay timing" in page and "Performance" in page


def test_check_fails_on_a_tight_threshold_and_passes_on_loose_ones(reported, tmp_path):
    """--check: exit 1 naming the key, value and bound that fall short; exit 0 when all hold."""
    folder, report, _ = reported
    rms = report["tracking"]["position_rms_mm"]
    loose = _program(tmp_path, f'\n[expect]\n"tracking.position_rms_mm" = {{ max = {10 * rms + 1} }}\n'
                               f'"compensation.full_vs_static_ratio" = {{ min = 0.1 }}\n'
                               f'"teach.hold_drift_mm" = {{ max = 100.0 }}\n')
    result = runner.invoke(app, ["report", str(folder), "--check", "--program", str(loose)])
    assert result.exit_code == 0, result.output
    assert "all 3 thresholds" in result.output
    # tight, through program.json's settings.program (the default source of the thresholds)
    run = _copy(folder, tmp_path / "tight")
    tight = tmp_path / "tight.toml"
    tight.write_text(FIXTURE.format(expect=f'\n[expect]\n"tracking.position_rms_mm" = {{ max = {rms / 2} }}\n'
                                           f'"teach.keyframes" = {{ min = 1 }}\n'))
    data = json.loads((run / "program.json").read_text())
    data["settings"]["program"] = str(tight)
    (run / "program.json").write_text(json.dumps(data))
    result = runner.invoke(app, ["report", str(run), "--check"])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if "tracking.position_rms_mm" in line]
    assert len(lines) == 1 and f"{rms:.6g}" in lines[0] and f"max {rms / 2:g}" in lines[0]
    assert "teach.keyframes" not in result.output.split("fall short")[-1]
    assert (run / "report.json").is_file()  # written before the check


def test_check_refuses_an_unknown_key(reported, tmp_path):
    folder, _, _ = reported
    program = _program(tmp_path, '\n[expect]\n"tracking.wobble_mm" = { max = 1.0 }\n')
    result = runner.invoke(app, ["report", str(folder), "--check", "--program", str(program)])
    assert result.exit_code == 2, result.output
    assert "tracking.wobble_mm" in result.output


def test_program_without_check_is_refused_before_anything_is_written(reported, tmp_path):
    """--program alone was ignored: the report was written and nothing checked, exit 0 (the user meant a check)."""
    folder = _copy(reported[0], tmp_path / "run")
    program = _program(tmp_path, '\n[expect]\n"tracking.position_rms_mm" = { max = 1e-9 }\n')
    result = runner.invoke(app, ["report", str(folder), "--program", str(program)])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1 and "only with --check" in result.output, result.output
    assert not (folder / "report.json").exists()


def test_the_replay_section_reports_how_close_the_replayed_arm_came_to_the_limits(reported, tmp_path):
    """The teach holds its joint margin and the box on the arm it moves; the replay section said nothing of the
    replayed arm's. Its closest approach is the brute force over replay.mcap; a note when it went inside the
    program's margin or outside its box (here a program whose margin and box the replay cannot keep)."""
    from wtp.control.safety import SafetyParams
    from wtp.replay.trajectory_file import arm_limits

    folder, report, _ = reported
    replay, limits, safety = read_recording(folder / "replay.mcap"), arm_limits(), SafetyParams()
    q, p = replay.q, replay.tcp_position
    expected_deg = np.degrees(np.min(np.minimum(q - limits.position_lower, limits.position_upper - q)))
    expected_mm = 1e3 * np.min(np.minimum(p - safety.workspace_min_m, safety.workspace_max_m - p))
    assert report["replay"]["joint_limit_distance_min_deg"] == pytest.approx(expected_deg, abs=1e-9)
    assert report["replay"]["workspace_margin_min_mm"] == pytest.approx(expected_mm, abs=1e-9)
    assert not any("the replay came" in n or "replayed TCP went" in n for n in report["notes"])
    # a replay 4.9 deg from joint4's limit and 0.5 mm under the floor of a program with a 5 deg margin
    from types import SimpleNamespace

    from wtp.report.build import _replay_margins

    q = np.tile(limits.position_lower + np.radians(30.0), (3, 1))
    q[1, 3] = limits.position_upper[3] - np.radians(4.9)
    tcp = np.tile([0.5, 0.0, 0.4], (3, 1))
    tcp[2, 2] = safety.workspace_min_m[2] - 5e-4
    for extraction, why in (({}, "extracted without holding the path inside the margins and the box"),
                            ({"bounds": {}}, "the servo's tracking error, or the path between two consecutive")):
        inputs = SimpleNamespace(replay=SimpleNamespace(q=q, tcp_position=tcp), scenario=SimpleNamespace(safety=safety),
                                 program=SimpleNamespace(extraction=extraction), notes=[])
        margins = _replay_margins(inputs)
        assert margins == {"joint_limit_distance_min_deg": pytest.approx(4.9),
                           "workspace_margin_min_mm": pytest.approx(-0.5)}
        assert len(inputs.notes) == 2, inputs.notes
        assert inputs.notes[0].startswith("the replay came 4.90 deg from joint4's limit, inside the 5 deg margin")
        assert inputs.notes[1].startswith("the replayed TCP went 0.50 mm outside the program's workspace box")
        assert all(why in note for note in inputs.notes), inputs.notes
    unknown = SimpleNamespace(replay=inputs.replay, scenario=None, notes=[])  # the program cannot be read: its box
    assert _replay_margins(unknown) == {"joint_limit_distance_min_deg": pytest.approx(4.9),
                                        "workspace_margin_min_mm": None} and unknown.notes == []


def test_check_report_api(reported):
    _, report, _ = reported
    assert check_report(report, {"teach.keyframes": {"min": 1}}) == []
    [line] = check_report(report, {"teach.keyframes": {"max": 0}})
    assert line.startswith("teach.keyframes = ") and "max 0" in line
    with pytest.raises(WtpError, match="not a number"):
        check_report(report, {"tracking.alignment": {"max": 1}})
    with pytest.raises(WtpError, match="compensation.nope"):
        check_report(report, {"compensation.nope": {"max": 1}})


def test_recorded_timing_is_time_aligned(reported, tmp_path):
    folder, _, _ = reported
    run = _copy(folder, tmp_path / "recorded", replay=False)
    run_replay(run, timing="recorded")
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 0, result.output
    report = _strict((run / "report.json").read_text())
    assert report["tracking"]["alignment"] == "time" and report["replay"]["timing"] == "recorded"
    for key in REQUIRED:
        assert _finite(lookup(report, key)), key
    # the recorded pace: the replay lasts as long as the teaching did
    assert report["replay"]["duration_ratio"] == pytest.approx(1.0, abs=0.05)
    assert report["tracking"]["position_max_mm"] < 10.0


def test_replay_section_says_what_each_timing_costs(reported, tmp_path):
    """report.json replay: the duration against TOPP-RA's time-optimal on the same path, the peak jerk
    against its limit and the planned path deviation, for toppra and for ruckig; a threshold that
    falls short names the timing."""
    folder, report, _ = reported
    toppra = report["replay"]
    assert toppra["duration_vs_time_optimal"] == pytest.approx(1.0) and toppra["jerk_limited"] is False
    assert toppra["path_deviation_max_mm"] == 0.0 and toppra["max_jerk_ratio"] > 0
    run = _copy(folder, tmp_path / "ruckig", replay=False)
    run_replay(run, timing="ruckig")
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 0, result.output
    ruckig = _strict((run / "report.json").read_text())["replay"]
    assert ruckig["timing"] == "ruckig" and ruckig["jerk_limited"] is True
    assert ruckig["time_optimal_duration_s"] == pytest.approx(toppra["duration_s"])
    assert 1.0 <= ruckig["duration_vs_time_optimal"] <= 1.25
    assert ruckig["max_jerk_ratio"] <= 1.005 < toppra["max_jerk_ratio"]
    assert 0.0 < ruckig["path_deviation_max_mm"] <= 0.3 and 0.0 < ruckig["path_deviation_joint_max_rad"] <= 1e-3
    for joint in ruckig["joints"]:
        assert joint["jerk_ratio"] == pytest.approx(joint["peak_jerk_rad_s3"] / joint["jerk_limit_rad_s3"])
    [line] = check_report(_strict((run / "report.json").read_text()), {"replay.duration_vs_time_optimal": {"max": 1.0}})
    assert "(replayed with ruckig timing)" in line


def test_no_replay_yet(reported, tmp_path):
    """Without replay.mcap: tracking and replay are null, the report says so, exit 0; their plots are not left over."""
    folder, _, _ = reported
    run = _copy(folder, tmp_path / "taught", replay=False)
    (run / "plots").mkdir()
    (run / "plots" / "tracking_position.png").write_bytes(b"stale")
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 0, result.output
    assert "no replay yet" in result.output
    report = _strict((run / "report.json").read_text())
    assert report["tracking"] is None and report["replay"] is None
    assert any("no replay yet" in note for note in report["notes"])
    assert _finite(report["compensation"]["force_error_rms_N"]) and _finite(report["teach"]["duration_s"])
    assert not (run / "plots" / "tracking_position.png").exists()
    assert "No replay yet" in (run / "report.html").read_text()
    # a tracking threshold cannot hold without a replay
    program = _program(tmp_path, '\n[expect]\n"tracking.position_rms_mm" = { max = 2.0 }\n')
    result = runner.invoke(app, ["report", str(run), "--check", "--program", str(program)])
    assert result.exit_code == 1 and "tracking.position_rms_mm = null (no replay yet)" in result.output


@pytest.mark.parametrize("missing", ["teach.mcap", "program.json"])
def test_a_missing_input_is_named(reported, tmp_path, missing):
    folder, _, _ = reported
    run = _copy(folder, tmp_path / "run", replay=False)
    (run / missing).unlink()
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 2
    assert missing in result.output
    assert not (run / "report.json").exists() and not (run / "report.html").exists()


def test_a_replay_of_another_program_is_refused(reported, tmp_path):
    """A trajectory.json that misses program.json's poses (a replay of an earlier teach): exit 2, nothing written."""
    folder, _, _ = reported
    run = _copy(folder, tmp_path / "run")
    data = json.loads((run / "trajectory.json").read_text())
    data["pose_times_s"] = data["pose_times_s"][:-1]
    (run / "trajectory.json").write_text(json.dumps(data))
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 2 and "trajectory.json" in result.output
    assert not (run / "report.json").exists()


def test_path_alignment_of_the_taught_path_itself_is_exact(reported):
    """Points halfway along the taught polyline, with the halfway orientation: zero position and orientation error."""
    from wtp.report.tracking import closest_on_path, slerp

    folder, _, _ = reported
    teach = read_recording(folder / "teach.mcap")
    path, quaternions = teach.tcp_position[150:1500], teach.tcp_quaternion_xyzw[150:1500]
    halfway = 0.5 * (path[:-1] + path[1:])
    turned = slerp(quaternions[:-1], quaternions[1:], np.full(halfway.shape[0], 0.5))
    closest, arc, distance, angle, cumulative = closest_on_path(halfway, path, quaternions, turned)
    assert np.max(distance) < 1e-9 and np.max(np.abs(closest - halfway)) < 1e-9
    # [deg]: at the floor of arccos near 1 (the recorded quaternions are unit to 5e-10); the orientation of the
    # segment's first tick, instead of the interpolated one, would show half the taught rotation of a tick
    tick_rotation = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(quaternions[:-1] * quaternions[1:], 1)), 0, 1)))
    assert np.max(angle) < 5e-4 < 0.1 * np.max(tick_rotation)
    assert np.all((arc >= 0) & (arc <= cumulative[-1] + 1e-12))


def test_a_teach_that_went_outside_the_box_is_a_note(reported, tmp_path):
    """teach.json's workspace_margin_min_mm said the taught TCP went outside the box (probe 8: 2.3 mm through the floor
    at a 0.5 m/s cap), and the only note blamed the replay's path: the report says so of the teach."""
    folder = _copy(reported[0], tmp_path / "run")
    summary = json.loads((folder / "teach.json").read_text())
    assert summary["workspace_margin_min_mm"] > 0
    assert not any("taught TCP went" in note for note in reported[1]["notes"])
    summary["workspace_margin_min_mm"] = -2.273
    (folder / "teach.json").write_text(json.dumps(summary))
    result = runner.invoke(app, ["report", str(folder)])
    assert result.exit_code == 0, result.output
    notes = json.loads((folder / "report.json").read_text())["notes"]
    assert sum("the taught TCP went 2.27 mm outside the program's workspace box" in note for note in notes) == 1, notes


def test_the_replay_section_reports_the_replayed_tcp_speed_against_the_teach_cap(reported):
    """A replay is bound by the joint limits, not by the teach's TCP speed cap, and report.json said nothing of the
    replayed TCP's speed (probe 8: the shipped deburring_pass replays at 1.07 m/s, 4.3x its 0.25 m/s cap). Its peak
    against a brute force over replay.mcap: the largest 20 ms chord's speed (within 3 %), and the ratio to the cap."""
    from wtp.teach.scenario import load_scenario

    folder, report, _ = reported
    replay = read_recording(folder / "replay.mcap")
    t, p = replay.time_s, replay.tcp_position
    chord = np.linalg.norm(p[10:] - p[:-10], axis=1) / (t[10:] - t[:-10])
    section = report["replay"]
    assert section["peak_tcp_speed_m_s"] == pytest.approx(float(chord.max()), rel=0.03)
    assert section["peak_tcp_acceleration_m_s2"] > 0
    cap = load_scenario(report["program"]).safety.tcp_speed_max_m_s
    assert section["tcp_speed_teach_cap_ratio"] == pytest.approx(section["peak_tcp_speed_m_s"] / cap, rel=1e-12)
