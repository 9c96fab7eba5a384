"""The adaptive threshold's dead band is said: a set-up warning when it swallows an easy push at the start pose,
and teach.json's `threshold_force_N` / `threshold_torque_Nm` (what the session applied).

Probe 9: a 7 kg tool without `[uncertainty]` (the default 5 % mass bound) has a dead band of about 4.2 N on the
axis gravity loads (0.05 x 7 kg x 9.81 + 0.75 N); 2 N and 3 N pushes moved the TCP 0.0 mm and nothing said so.
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.teach.threshold import EASY_PUSH_N, dead_band_warning, start_threshold

runner = CliRunner()
HEAVY = (Path(__file__).parents[1] / "tools" / "zoo" / "heavy_gripper.toml").read_text()
HEAVY_WITHOUT_BOUNDS = HEAVY[:HEAVY.index("[uncertainty]")]
# the bounds `wtp calibrate` wrote for probe 9's 7 kg tool (rt00c)
CALIBRATED_BOUNDS = """[uncertainty]
mass_kg = 0.00128
com_m = [1.7e-05, 1.2e-05, 5.0e-06]
inertia_kgm2 = [8.6e-05, 5.6e-05, 5.6e-05, 8.8e-05, 5.5e-05, 9.1e-05]
"""
PROGRAM = """format = 1
name = "dead_band"
tool = "{tool}"
[teach]
settle_s = 0.3
[[steps]]
action = "hold"
duration_s = 0.2
"""


def teach(tmp_path: Path, tool_text: str):
    (tmp_path / "tool.toml").write_text(tool_text)
    program = tmp_path / "dead_band.toml"
    program.write_text(PROGRAM.format(tool="tool.toml"))
    out = tmp_path / "out"
    result = runner.invoke(app, ["teach", str(program), "--out", str(out)])
    assert result.exit_code == 0, (result.stdout, result.stderr)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("wtp: warning:")]
    return warnings, json.loads((out / "teach.json").read_text())


def test_a_heavy_tool_without_uncertainty_warns_of_its_dead_band_and_teach_json_gives_it(tmp_path):
    """The 7 kg gripper without [uncertainty]: one warning naming the tool file, the threshold (about 4.2 N: 5 % of
    7 kg times gravity on that axis + 0.75 N) and `wtp calibrate`; teach.json's threshold_force_N is the same figure
    (the arm rests at its start pose), above the easy push."""
    warnings, summary = teach(tmp_path, HEAVY_WITHOUT_BOUNDS)
    tool_file = str((tmp_path / "tool.toml").resolve())
    dead_band = [line for line in warnings if "adaptive threshold" in line]
    assert len(dead_band) == 1, warnings
    line = dead_band[0]
    assert f"wtp: warning: {tool_file}: uncertainty:" in line and "wtp calibrate" in line
    assert "without [uncertainty]" in line
    tool = load_tool(str(tmp_path / "tool.toml"))
    kinematics = Kinematics(tool)
    R = kinematics.frame_pose(kinematics.home, "ft_sensor")[0]
    expected = 0.05 * 7.0 * np.abs(R.T @ [0.0, 0.0, -9.81]).max() + 0.75  # force rows of V at rest: dm g_S
    stated = float(re.search(r"start pose is ([0-9.]+) N", line).group(1))
    assert stated == pytest.approx(expected, abs=0.05) and stated > 3.5
    figure = summary["threshold_force_N"]
    assert figure["median"] == pytest.approx(expected, abs=0.05)  # at rest, as at the start pose
    assert expected - 0.05 <= figure["median"] <= figure["max"] < expected + 0.2
    torque = summary["threshold_torque_Nm"]
    assert 0.015 < torque["median"] <= torque["max"]


@pytest.mark.parametrize("tool_text", [HEAVY_WITHOUT_BOUNDS + CALIBRATED_BOUNDS,
                                       (Path(__file__).parents[1] / "tools" / "hollow_cylinder.toml").read_text()],
                         ids=["heavy, calibrated bounds", "light, its own bounds"])
def test_a_calibrated_or_light_tool_gets_no_dead_band_warning(tmp_path, tool_text):
    """The same 7 kg tool with the bounds calibrate writes, and the 1 kg hollow cylinder: no warning; the figure
    stays near F_min."""
    warnings, summary = teach(tmp_path, tool_text)
    assert not [line for line in warnings if "adaptive threshold" in line], warnings
    assert summary["threshold_force_N"]["max"] < EASY_PUSH_N


def test_no_warning_where_the_threshold_is_the_programs_own_floor_or_off():
    """A floor F_min above the easy push is the program's choice, and modes tare/none use F_min alone."""
    tool = load_tool("zoo/heavy_gripper")
    kinematics = Kinematics(tool)
    q = kinematics.home
    f_min = np.array([0.75] * 3 + [0.015] * 3)
    assert dead_band_warning(tool, kinematics, q, "full", True, f_min) is not None  # its CAD bounds: 2.8 N
    assert dead_band_warning(tool, kinematics, q, "full", True, np.array([3.0] * 3 + [0.06] * 3)) is None
    assert dead_band_warning(tool, kinematics, q, "tare", True, f_min) is None
    assert dead_band_warning(tool, kinematics, q, "full", False, f_min) is None
    np.testing.assert_array_equal(start_threshold(tool, kinematics, q, "none", True, f_min), f_min)


def test_a_teach_json_whose_threshold_figure_is_no_object_is_one_line(tmp_path):
    """The report reads teach.json's threshold_force_N as {median, max}: a number there is a WtpError naming the
    file and the key, not an AttributeError."""
    from wtp.errors import WtpError
    from wtp.report.inputs import check_teach_summary

    path = tmp_path / "teach.json"
    with pytest.raises(WtpError, match=r"teach\.json: threshold_force_N: expected an object or null"):
        check_teach_summary({"threshold_force_N": 4.2}, path)
    with pytest.raises(WtpError, match=r"threshold_torque_Nm\.max: expected a number or null"):
        check_teach_summary({"threshold_torque_Nm": {"median": 0.1, "max": "high"}}, path)
    check_teach_summary({"threshold_force_N": {"median": 4.2, "max": 5.0}, "threshold_torque_Nm": None}, path)
