"""wtp replay: the taught program re-timed and replayed; its limits, its path, its bad inputs."""

import json
import shutil

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.recording.reader import read_recording
from wtp.teach.program import load_program
from wtp.replay.session import plan, run_replay
from wtp.model.robot import Kinematics
from wtp.teach.scenario import load_scenario
from wtp.teach.session import TeachSession
from wtp.replay.timing import check_limits
from wtp.report.tracking import keyframe_reach_m, path_errors

runner = CliRunner()


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    """pick_and_place taught once: the folder and the taught TCP path (every tick, as recorded in teach.mcap)."""
    out = tmp_path_factory.mktemp("pick_and_place")
    TeachSession(load_scenario("pick_and_place")).run(out)
    teach = read_recording(out / "teach.mcap")
    return out, teach.tcp_position, teach.tcp_quaternion_xyzw


@pytest.mark.parametrize("timing", ["toppra", "toppra_jerk", "ruckig", "recorded"])
def test_planned_trajectory_holds_the_limits_and_passes_the_poses(taught, timing):
    """Every 2 ms sample within 100.5 % of the joint limits (the jerk too for the jerk-limited
    timings); every stop a sample at rest within 1e-6 rad, every via passed within 1e-5 rad."""
    folder, _, _ = taught
    program = load_program(folder / "program.json")
    kinematics = Kinematics(None)
    trajectory = plan(program, kinematics, timing.removesuffix("_jerk"), speed=1.0, jerk_limited=timing.endswith("_jerk"))
    assert ("jerk" in trajectory.limits) == (timing in ("ruckig", "toppra_jerk"))
    assert check_limits(trajectory, kinematics.limits) == []
    for k, pose in enumerate(program.poses):
        index = trajectory.pose_indices[k]
        if pose.kind == "stop":
            np.testing.assert_allclose(trajectory.q[index], pose.q, atol=1e-6)
            np.testing.assert_allclose(trajectory.qd[index], 0.0, atol=1e-9)
        else:  # a via may be passed between two samples
            curve = CubicHermiteSpline(trajectory.times_s, trajectory.q, trajectory.qd)
            np.testing.assert_allclose(curve(trajectory.pose_times_s[k]), pose.q, atol=1e-5)


def replayed(taught, timing):
    """Replay the taught folder: (result, path deviation RMS [mm], max [mm], largest stop reach [mm])."""
    folder, taught_position, taught_quaternion = taught
    result = run_replay(folder, timing=timing, record=False)
    program = load_program(folder / "program.json")
    moving = result.time_s >= result.program_start_s
    distance, _ = path_errors(result.tcp_position[moving], result.tcp_quaternion_xyzw[moving],
                              taught_position, taught_quaternion)
    positions = np.array([pose.tcp_position_m for pose in program.poses])
    reach = keyframe_reach_m(result.time_s, result.tcp_position, result.pose_times_s, positions)
    stops = [k for k, pose in enumerate(program.poses) if pose.kind == "stop"]
    rms, worst, stop_reach = 1e3 * np.sqrt(np.mean(distance**2)), 1e3 * distance.max(), 1e3 * np.max(reach[stops])
    print(f"replay {timing}: path deviation RMS {rms:.3f} mm, max {worst:.3f} mm; stop reach max {stop_reach:.3f} mm")
    return result, rms, worst, stop_reach


def test_pick_and_place_replay_reproduces_the_taught_path(taught):
    """toppra replay: stops reached within 0.5 mm; distance to the taught TCP path RMS <= 2 mm, max <= 5 mm."""
    _, rms, worst, stop_reach = replayed(taught, "toppra")
    assert stop_reach <= 0.5
    assert rms <= 2.0 and worst <= 5.0


def test_ruckig_and_jerk_limited_toppra_follow_the_taught_path_at_little_cost(taught):
    """The issue's acceptance on pick_and_place: ruckig's replay strays <= 1 mm RMS and <= 3 mm
    from the taught TCP path, reaches the stops within 0.5 mm, lasts <= 1.25x toppra; toppra
    --jerk-limited lasts <= 1.15x toppra (both hold the jerk limits: the test above)."""
    program = load_program(taught[0] / "program.json")
    kinematics = Kinematics(None)
    optimal = plan(program, kinematics, "toppra", 1.0).duration_s
    jerk_limited = plan(program, kinematics, "toppra", 1.0, jerk_limited=True).duration_s
    result, rms, worst, stop_reach = replayed(taught, "ruckig")
    print(f"ruckig {result.duration_s:.3f} s = {result.duration_s / optimal:.3f}x toppra's {optimal:.3f} s; "
          f"toppra --jerk-limited {jerk_limited:.3f} s = {jerk_limited / optimal:.3f}x")
    assert stop_reach <= 0.5
    assert rms <= 1.0 and worst <= 3.0
    assert result.duration_s <= 1.25 * optimal
    assert jerk_limited <= 1.15 * optimal


LIGHT_BOX = """format = 1
name = "light_box"
mass_kg = 0.205987
com_m = [-0.0369849, -0.0361523, 0.0380655]
[geometry]
shape = "box"
size_m = [0.166548, 0.21416, 0.0576083]
[mount]
position_m = [0, 0, 0.0168143]
rpy_deg = [-13.545, 19.4992, 8.50501]
[tcp]
position_m = [-0.0285291, -0.0459494, 0.172887]
[grasp]
position_m = [-0.0175311, 0.046528, 0.121345]
"""

HOLD_THEN_TURN = """format = 1
name = "hold_then_turn"
tool = "{tool}"
seed = 682

[teach]
compensation = "static"

[[steps]]
action = "hold"
duration_s = 3.16

[[steps]]
action = "move"
turn_deg = [-49.5, -55.7, 34.5]
duration_s = 1.93
"""


def test_recorded_replay_rests_through_a_long_hold_then_follows_a_brisk_turn(tmp_path):
    """A hand that holds a light tool still 3.2 s, then turns it briskly (a random set-up of the probes):
    the recorded timing rests where the hand rested and follows the taught TCP path within 1 mm (it
    strayed 14 mm when one spline spanned the hold and the turn), and reaches the stops within 0.5 mm."""
    tool = tmp_path / "light_box.toml"
    tool.write_text(LIGHT_BOX)
    source = tmp_path / "hold_then_turn.toml"
    source.write_text(HOLD_THEN_TURN.format(tool=tool))
    out = tmp_path / "run"
    TeachSession(load_scenario(str(source))).run(out)
    teach = read_recording(out / "teach.mcap")
    _, rms, worst, stop_reach = replayed((out, teach.tcp_position, teach.tcp_quaternion_xyzw), "recorded")
    assert stop_reach <= 0.5
    assert rms <= 0.5 and worst <= 1.0


@pytest.mark.parametrize("timing", ["ruckig", "recorded"])
def test_torque_limits_with_a_timing_that_cannot_hold_them_is_refused(taught, tmp_path, timing):
    """--torque-limits with ruckig or recorded: one line, exit 2, nothing replayed (it was silently ignored)."""
    folder = tmp_path / "run"
    shutil.copytree(taught[0], folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    result = runner.invoke(app, ["replay", str(folder), "--timing", timing, "--torque-limits"])
    assert result.exit_code == 2, result.output
    assert "--torque-limits" in result.output and len(result.output.strip().splitlines()) == 1
    after = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert {k: v for k, v in after.items() if k != ".wtp.lock"} == {k: v for k, v in before.items() if k != ".wtp.lock"}


def test_replay_writes_the_trajectory_file(taught, tmp_path):
    """trajectory.json says the timing method, the duration, the limits used, and holds the samples."""
    folder = tmp_path / "copy"
    shutil.copytree(taught[0], folder)
    result = runner.invoke(app, ["replay", str(folder), "--timing", "ruckig", "--speed", "0.5"])
    assert result.exit_code == 0, result.output
    trajectory = json.loads((folder / "trajectory.json").read_text())
    assert trajectory["method"] == "ruckig"
    assert trajectory["duration_s"] > 0 and trajectory["speed"] == 0.5
    assert len(trajectory["samples"]["q"]) == trajectory["n_samples"]
    assert "velocity" in json.dumps(trajectory["limits"])
    assert trajectory["limits"]["path_deviation"]["tcp_max_m"] <= 0.3e-3
    assert trajectory["time_optimal_duration_s"] < trajectory["duration_s"]
    np.testing.assert_allclose(trajectory["jerk_limits_rad_s3"], 0.125 * Kinematics(None).limits.jerk)
    result = runner.invoke(app, ["replay", str(folder), "--jerk-limited"])
    assert result.exit_code == 0, result.output
    assert "toppra --jerk-limited timing" in result.output
    trajectory = json.loads((folder / "trajectory.json").read_text())
    assert trajectory["method"] == "toppra" and trajectory["limits"]["jerk_limited"] is True
    np.testing.assert_allclose(trajectory["limits"]["jerk"], Kinematics(None).limits.jerk)


def _break(folder, edit):
    data = json.loads((folder / "program.json").read_text())
    edit(data)
    (folder / "program.json").write_text(json.dumps(data))


@pytest.mark.parametrize("case, edit, message", [
    ("outside_limits", lambda d: d["poses"][1]["q"].__setitem__(3, 2.5), "joint4"),
    ("empty", lambda d: d.__setitem__("poses", []), "poses"),
])
def test_bad_programs_are_refused_without_output(taught, tmp_path, case, edit, message):
    """A pose outside the joint limits or an empty program: a clear error, exit code 2, no output written."""
    folder = tmp_path / case
    folder.mkdir()
    shutil.copy(taught[0] / "program.json", folder)
    _break(folder, edit)
    result = runner.invoke(app, ["replay", str(folder)])
    assert result.exit_code == 2
    assert message in result.output
    assert not (folder / "replay.mcap").exists() and not (folder / "trajectory.json").exists()
    assert not list(folder.glob("*.part"))


def test_corrupt_program_is_refused(tmp_path):
    """A program.json that is not JSON: the error names the file, exit code 2."""
    (tmp_path / "program.json").write_text("{ not json")
    result = runner.invoke(app, ["replay", str(tmp_path)])
    assert result.exit_code == 2
    assert "program.json" in result.output
    assert not (tmp_path / "replay.mcap").exists()


def test_replay_and_report_use_the_tool_as_taught_when_its_file_changes_or_goes(tmp_path):
    """The tool file edited after the teach (3 kg, TCP 0.30 m: `wtp calibrate --force` over it, say): replay and
    report took the new one without a word, and the report showed ~150 mm of tracking error that was not there.
    program.json keeps the file's text: both use it, and both say the file changed (or is gone, or a pipe)."""
    import json
    import os

    from typer.testing import CliRunner

    from wtp.cli.app import app
    from wtp.paths import TOOLS_DIR

    runner = CliRunner()
    tool = tmp_path / "mytool.toml"
    tool.write_text((TOOLS_DIR / "gripper.toml").read_text())
    program = tmp_path / "p.toml"
    program.write_text(f'format = 1\nname = "changed"\ntool = "{tool}"\n[[steps]]\naction = "move"\n'
                       'offset_m = [0.05, 0.0, 0.0]\nduration_s = 0.6\n')
    out = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(program), "--out", str(out)]).exit_code == 0
    assert json.loads((out / "program.json").read_text())["tool"]["toml"] == tool.read_text()
    taught = runner.invoke(app, ["replay", str(out)])
    assert taught.exit_code == 0 and "note:" not in taught.output
    error_as_taught = json.loads((_report(runner, app, out)).read_text())["tracking"]["position_max_mm"]
    tool.write_text(tool.read_text().replace("mass_kg = 2.0", "mass_kg = 3.0")
                    .replace("position_m = [0.0, 0.0, 0.15]", "position_m = [0.0, 0.0, 0.30]"))
    for now, said in (("changed", "has changed since the teach"), ("gone", "cannot be read (no such file)"),
                      ("a pipe", "cannot be read (is a device, pipe or socket")):  # a pipe: read, it blocked for ever
        if now == "gone":
            tool.unlink()
        if now == "a pipe":
            os.mkfifo(tool)
        replayed = runner.invoke(app, ["replay", str(out)])
        assert replayed.exit_code == 0, replayed.output
        assert said in " ".join(replayed.output.split()), replayed.output
        report = json.loads(_report(runner, app, out).read_text())
        assert any(said in note for note in report["notes"]), report["notes"]
        assert report["tracking"]["position_max_mm"] < max(2 * error_as_taught, 2.0)


def _report(runner, app, out):
    result = runner.invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    return out / "report.json"


def test_the_soft_start_is_not_faster_than_the_replays_speed(taught, tmp_path):
    """The soft start ran at 25 % of the limits at any --speed: at --speed 0.1 faster than the program after it."""
    import shutil

    from wtp.replay.session import SOFT_START_SPEED, soft_start_speed

    assert soft_start_speed(1.0) == soft_start_speed(0.5) == SOFT_START_SPEED and soft_start_speed(0.1) == 0.1
    folder = tmp_path / "run"
    shutil.copytree(taught[0], folder, ignore=shutil.ignore_patterns(".wtp.lock", "replay*", "trajectory.json"))
    assert runner.invoke(app, ["replay", str(folder), "--speed", "0.1"]).exit_code == 0
    assert json.loads((folder / "trajectory.json").read_text())["soft_start"]["speed_fraction"] == 0.1


@pytest.mark.parametrize("what", ["box", "margin"])
def test_a_planned_motion_outside_the_programs_box_or_margin_is_refused_before_the_arm_moves(taught, tmp_path, what):
    """The replay held nothing of the program's [safety] (probe 8: a spline in time ran 14 mm through the floor, an
    earlier wtp's poses swung 0.45 deg into a margin, and only the report said so afterwards). Now the planned motion,
    soft start included, is checked against the teach program's box and joint margin before the arm moves: here the
    program edited since the teach, its box's ceiling 5 mm under the highest taught TCP, or its margin 1 deg wider
    than the taught poses' closest approach: one line, exit 2, nothing written."""
    import tomllib

    import tomli_w

    from wtp.paths import PROGRAMS_DIR

    folder = tmp_path / what
    shutil.copytree(taught[0], folder)
    data = json.loads((folder / "program.json").read_text())
    program = tomllib.loads((PROGRAMS_DIR / "pick_and_place.toml").read_text())
    safety = program.setdefault("safety", {})
    if what == "box":
        top = max(pose["tcp_position_m"][2] for pose in data["poses"])
        safety["workspace_max_m"] = [1.0, 0.8, top - 0.005]
        said = "mm outside the workspace box"
    else:
        limits = Kinematics(None).limits
        q = np.array([pose["q"] for pose in data["poses"]])
        closest = np.degrees(np.min(np.minimum(q - limits.position_lower, limits.position_upper - q)))
        safety["joint_margin_deg"] = float(closest) + 1.0
        said = "deg past the"
    edited = tmp_path / f"{what}.toml"
    edited.write_text(tomli_w.dumps(program))
    data["settings"]["program"] = str(edited)
    (folder / "program.json").write_text(json.dumps(data))
    for name in ("replay.mcap", "trajectory.json"):
        (folder / name).unlink(missing_ok=True)
    result = runner.invoke(app, ["replay", str(folder)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and said in lines[0] and "nothing was moved" in lines[0], result.output
    assert not (folder / "replay.mcap").exists() and not (folder / "trajectory.json").exists()
    assert not list(folder.glob("*.part")) and not list(folder.glob(".*.part"))
