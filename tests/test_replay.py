"""wtp replay: the taught program re-timed and replayed; its limits, its path, its bad inputs."""

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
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
    """pick_and_place taught once: the folder and the taught TCP path (every tick)."""
    out = tmp_path_factory.mktemp("pick_and_place")
    session = TeachSession(load_scenario("pick_and_place"))
    logs = {}
    summary = session._summary

    def keep(log, *args):
        logs["log"] = log
        return summary(log, *args)

    session._summary = keep
    session.run(out)
    log = logs["log"]
    return out, log.view("tcp_position").copy(), log.view("tcp_quaternion_xyzw").copy()


@pytest.mark.parametrize("timing", ["toppra", "ruckig", "recorded"])
def test_planned_trajectory_holds_the_limits_and_passes_the_poses(taught, timing):
    """Every 2 ms sample within 100.5 % of the joint limits; every (kept) pose passed within 1e-6 rad, at rest at stops."""
    folder, _, _ = taught
    program = load_program(folder / "program.json")
    kinematics = Kinematics(None)
    trajectory = plan(program, kinematics, timing, speed=1.0)
    assert check_limits(trajectory, kinematics.limits) == []
    for k, pose in enumerate(program.poses):
        index = trajectory.pose_indices[k]
        if index < 0:
            assert timing == "ruckig" and pose.kind == "via"
            continue
        np.testing.assert_allclose(trajectory.q[index], pose.q, atol=1e-6)
        if pose.kind == "stop":
            np.testing.assert_allclose(trajectory.qd[index], 0.0, atol=1e-9)


def test_pick_and_place_replay_reproduces_the_taught_path(taught):
    """toppra replay: stops reached within 0.5 mm; distance to the taught TCP path RMS <= 2 mm, max <= 5 mm."""
    folder, taught_position, taught_quaternion = taught
    result = run_replay(folder, timing="toppra", record=False)
    program = load_program(folder / "program.json")
    moving = result.time_s >= result.program_start_s
    distance, _ = path_errors(result.tcp_position[moving], result.tcp_quaternion_xyzw[moving],
                              taught_position, taught_quaternion)
    positions = np.array([pose.tcp_position_m for pose in program.poses])
    reach = keyframe_reach_m(result.time_s, result.tcp_position, result.pose_times_s, positions)
    stops = [k for k, pose in enumerate(program.poses) if pose.kind == "stop"]
    rms, worst = 1e3 * np.sqrt(np.mean(distance**2)), 1e3 * distance.max()
    print(f"replay toppra: path deviation RMS {rms:.3f} mm, max {worst:.3f} mm; "
          f"stop reach max {1e3 * np.max(reach[stops]):.3f} mm")
    assert np.max(reach[stops]) <= 0.5e-3
    assert rms <= 2.0 and worst <= 5.0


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
