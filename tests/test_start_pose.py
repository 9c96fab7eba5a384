"""Where a session starts, and that the replay starts there too: a tool whose TCP reaches outside the workspace
box at the home keyframe (a long torch or spindle) was refused ("the TCP starts ... outside the workspace box"),
and a replay always started at home, whatever start_q the teach had: with such a tool, 17 mm below the floor."""

import json
import math
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.control.safety import SafetyParams
from wtp.model.robot import Kinematics
from wtp.model.tool import tool_from_dict
from wtp.recording.reader import read_recording
from wtp.teach.start_pose import START_INSIDE_BOX_M, start_pose

from randomized import random_tool_toml

runner = CliRunner()


def _long_tool_toml(rng, reach_m: float, tilted: bool = True) -> str:
    """A random tool (0.2-7 kg) whose TCP is `reach_m` along the sensor axis (its mount turned at random, or not)."""
    text = random_tool_toml(rng, "long")
    lines = text.splitlines()
    at = lines.index("[tcp]")
    lines[at + 1] = f"position_m = [{rng.uniform(-0.03, 0.03):.4f}, {rng.uniform(-0.03, 0.03):.4f}, {reach_m:.4f}]"
    if not tilted:
        lines[lines.index("[mount]") + 2] = "rpy_deg = [0.0, 0.0, 0.0]"
    return "\n".join(lines) + "\n"


def test_a_start_outside_the_box_moves_inside_with_the_same_orientation():
    """Over random tools with TCPs of 0.38-0.6 m (outside the floor wall at home): the chosen start has the TCP
    inside the box by START_INSIDE_BOX_M where the home TCP was outside it (the other axes unchanged), the home
    orientation, and every joint inside its limits less the margin. Tools that fit keep the home keyframe."""
    rng = np.random.default_rng(11)
    safety = SafetyParams()
    low, high = np.asarray(safety.workspace_min_m), np.asarray(safety.workspace_max_m)
    moved = 0
    for case in range(16):
        reach = rng.uniform(0.38, 0.6) if case % 4 else rng.uniform(0.05, 0.2)
        tool = tool_from_dict(tomllib.loads(_long_tool_toml(rng, reach)), f"case {case}")
        kinematics = Kinematics(tool)
        R_home, p_home = kinematics.frame_pose(kinematics.home, "tcp")
        q, note = start_pose(None, safety, kinematics)
        if np.all(p_home >= low) and np.all(p_home <= high):
            assert note is None and np.array_equal(q, kinematics.home), case
            continue
        assert note is not None and "teach.start_q = [" in note, case
        moved += 1
        R, p = kinematics.frame_pose(q, "tcp")
        expected = np.clip(p_home, low + START_INSIDE_BOX_M, high - START_INSIDE_BOX_M)
        np.testing.assert_allclose(p, expected, atol=1e-8, err_msg=f"case {case}")
        assert np.linalg.norm(R - R_home) < 1e-7, case  # the home orientation (~1e-7 rad)
        margin = math.radians(safety.joint_margin_deg)
        assert np.all(q >= kinematics.limits.position_lower + margin), case
        assert np.all(q <= kinematics.limits.position_upper - margin), case
        given, none = start_pose(q + 0.01, safety, kinematics)  # the program's own start_q is taken as it is
        assert none is None and np.array_equal(given, q + 0.01)
    assert moved >= 6  # the others fit at home: a random mount tilts the TCP


def _program(tmp_path, tool_text: str, extra: str = "") -> str:
    (tmp_path / "long.toml").write_text(tool_text)
    program = tmp_path / "p.toml"
    program.write_text(f'format = 1\nname = "long"\ntool = "long.toml"\nseed = 3\n{extra}\n'
                       '[[steps]]\naction = "move"\noffset_m = [0.03, 0.0, 0.02]\nduration_s = 0.6\n'
                       '[[steps]]\naction = "release"\nduration_s = 0.3\n')
    return str(program)


def test_a_long_tool_teaches_from_a_start_inside_the_box_and_replays_from_it(tmp_path):
    """teach says where it starts (one warning line), program.json keeps it, the replay starts there (its soft
    start from it) and the TCP stays inside the box all through the teach and the replay, soft start included;
    `recover` keeps the start too. A program.json without settings.start_q (an earlier wtp) replays from home:
    for this tool a soft start through the floor, refused before the arm moves."""
    rng = np.random.default_rng(5)
    program = _program(tmp_path, _long_tool_toml(rng, 0.45, tilted=False))
    out = tmp_path / "run"
    taught = runner.invoke(app, ["teach", program, "--out", str(out)])
    assert taught.exit_code == 0, taught.output
    said = " ".join(taught.output.split())  # rich wraps the warning at the terminal's width
    assert said.count("the home keyframe puts the TCP") == 1 and "teach.start_q = [" in said, taught.output
    start_q = json.loads((out / "program.json").read_text())["settings"]["start_q"]
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    trajectory = json.loads((out / "trajectory.json").read_text())
    assert trajectory["soft_start"]["from_q"] == start_q
    floor = SafetyParams().workspace_min_m[2]
    for name in ("teach.mcap", "replay.mcap"):
        recording = read_recording(out / name)
        assert recording.tcp_position[:, 2].min() > floor - 1e-3, name
        np.testing.assert_allclose(recording.q[0], start_q, atol=1e-3, err_msg=name)
    meta = read_recording(out / "teach.mcap").metadata
    from wtp.cli.recover import _start_q
    assert _start_q(meta) == {"start_q": start_q} and _start_q({}) == {} and _start_q({"start_q": "[1, 2]"}) == {}
    # an earlier program.json: from home, as before, which takes this tool's TCP through the floor: refused
    data = json.loads((out / "program.json").read_text())
    del data["settings"]["start_q"]
    (out / "program.json").write_text(json.dumps(data))
    before = (out / "trajectory.json").read_bytes()
    refused = runner.invoke(app, ["replay", str(out)])
    assert refused.exit_code == 2 and "mm outside the workspace box" in refused.output, refused.output
    assert "at t = 0." in refused.output and (out / "trajectory.json").read_bytes() == before  # the soft start
    home = Kinematics(None).home
    data["settings"]["start_q"] = [0.0, 9.0, 0, 0, 0, 0, 0]  # a hand-edited one outside the limits: one line
    (out / "program.json").write_text(json.dumps(data))
    refused = runner.invoke(app, ["replay", str(out)])
    assert refused.exit_code == 2 and "settings.start_q" in refused.output and "joint2" in refused.output
    # inside the limits but not where the teach started (home, for this tool 0.25 m through the floor: probe 6)
    data["settings"]["start_q"] = home.tolist()
    (out / "program.json").write_text(json.dumps(data))
    refused = runner.invoke(app, ["replay", str(out)])
    assert refused.exit_code == 2 and "deg from the first taught pose" in refused.output, refused.output


def test_a_tool_that_reaches_out_of_the_box_from_every_start_is_refused_with_what_to_do(tmp_path):
    program = _program(tmp_path, _long_tool_toml(np.random.default_rng(1), 0.95, tilted=False))
    result = runner.invoke(app, ["teach", program, "--out", str(tmp_path / "run")])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output
    assert "outside the workspace box" in result.output and "set [teach] start_q" in result.output
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("given", [False, True])
def test_the_program_start_q_is_the_replay_start(tmp_path, given):
    """A start_q that the program gives (a default tool): the replay's soft start is from it, not from home."""
    start = [0.2, -0.4, 0.1, 1.3, 0.0, -1.2, 0.3]
    extra = f"[teach]\nstart_q = {start}\n" if given else ""
    (tmp_path / "p.toml").write_text(f'format = 1\nname = "s"\ntool = "hollow_cylinder"\n{extra}\n'
                                     '[[steps]]\naction = "move"\noffset_m = [0.03, 0.0, 0.0]\nduration_s = 0.5\n')
    out = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(tmp_path / "p.toml"), "--out", str(out)]).exit_code == 0
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    from_q = json.loads((out / "trajectory.json").read_text())["soft_start"]["from_q"]
    np.testing.assert_allclose(from_q, start if given else Kinematics(None).home)
