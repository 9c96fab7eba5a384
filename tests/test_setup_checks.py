"""Implausible set-ups are refused at load, through `wtp teach`: one line naming the program, the tool file, the
key and the limit, exit 2; unreachable move targets are warned about before the session, one line each."""

import pytest
from typer.testing import CliRunner

from test_tool import BASE
from wtp.cli.app import app

TOOL = BASE  # a 1 kg probe
PROGRAM = """format = 1
name = "setup"
tool = "probe.toml"
[teach]
settle_s = 0.05
{teach}
{extra}
[[steps]]
action = "hold"
duration_s = 0.02
{steps}
"""

IMPLAUSIBLE_TOOLS = {
    "a 500 kg tool": (("mass_kg = 1.0", "mass_kg = 500.0"), "mass_kg", "rated payload"),
    "a tool of 1e-300 kg": (("mass_kg = 1.0", "mass_kg = 1e-300"), "mass_kg", "must be at least 0.01 kg"),
    "a centre of mass 10 m away": (("com_m = [0.0, 0.0, 0.05]", "com_m = [10.0, 0.0, 0.0]"), "com_m", "at most 0.3 m"),
    "1e12 kg m^2 on a 1 kg tool": (("[[0.002, 0.0, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.001]]",
                                    "[[1e12, 0.0, 0.0], [0.0, 1e12, 0.0], [0.0, 0.0, 1e12]]"),
                                   "inertia.about_com_kgm2", "above mass * (1 m)^2"),
    "a mount 5 m out": (("[mount]\nposition_m = [0.0, 0.0, 0.0]", "[mount]\nposition_m = [5.0, 0.0, 0.0]"),
                        "mount.position_m", "at most 0.3 m"),
}


def teach(tmp_path, tool=TOOL, teach_table="", extra="", steps=""):
    (tmp_path / "probe.toml").write_text(tool)
    program = tmp_path / "setup.toml"
    program.write_text(PROGRAM.format(teach=teach_table, extra=extra, steps=steps))
    return program, CliRunner().invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])


def one_line(result) -> str:
    lines = [line for line in result.stderr.splitlines() if not line.startswith("wtp: compiling")]
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.mark.parametrize("case", sorted(IMPLAUSIBLE_TOOLS))
def test_an_implausible_tool_is_refused_naming_the_program_the_tool_file_the_key_and_the_limit(tmp_path, case):
    """The tool file's fault comes with the program that referenced it, and nothing is written."""
    (old, new), key, limit = IMPLAUSIBLE_TOOLS[case]
    program, result = teach(tmp_path, tool=TOOL.replace(old, new))
    assert result.exit_code == 2
    line = one_line(result)
    assert line.startswith(f"wtp: {program}: tool: {tmp_path / 'probe.toml'}: {key}: ") and limit in line, line
    assert not (tmp_path / "out").exists()


def test_a_true_tool_scaled_beyond_the_payload_is_refused(tmp_path):
    """`[true_tool] mass_scale = 8` on a 1 kg tool: 8 kg, above the rated 7 kg."""
    program, result = teach(tmp_path, extra="[true_tool]\nmass_scale = 8.0")
    assert result.exit_code == 2
    assert one_line(result).startswith(f"wtp: {program}: true_tool.mass_scale: 8 x 1 kg makes a true tool of 8 kg")


def test_a_start_outside_the_joint_limits_less_the_margin_is_refused(tmp_path):
    """joint2 at 118 deg: inside its 120 deg limit but not inside the 5 deg margin."""
    program, result = teach(tmp_path, teach_table="start_q = [0.0, 2.0595, 0.0, 1.0, 0.0, 0.5, 0.0]")
    assert result.exit_code == 2
    line = one_line(result)
    assert line.startswith(f"wtp: {program}: teach.start_q: joint2 = 118.00 deg") and "[-115.0, 115.0] deg" in line


def test_a_start_with_the_tcp_outside_the_workspace_box_is_refused(tmp_path):
    """A box whose x begins at 1.1 m: no pose of the home orientation puts the TCP in it; and a start_q of the
    program's own with the TCP outside the box (the home pose's TCP, z about 0.28 m, above a box that ends at 0.2 m)."""
    program, result = teach(tmp_path, extra="[safety]\nworkspace_min_m = [1.1, -0.8, 0.02]\nworkspace_max_m = [1.3, 0.8, 1.3]")
    assert result.exit_code == 2
    line = one_line(result)
    assert "outside the workspace box" in line and f"{program}: safety: " in line and "set [teach] start_q" in line
    home = "start_q = [0.0, -0.531, 0.0, 1.512, 0.0, -1.099, 0.0]"
    program, result = teach(tmp_path, teach_table=home, extra="[safety]\nworkspace_max_m = [1.0, 0.8, 0.2]")
    assert result.exit_code == 2
    line = one_line(result)
    assert "outside the workspace box" in line and f"{program}: teach.start_q: " in line and "set [teach]" not in line
    assert not (tmp_path / "out").exists()


def test_a_home_pose_outside_the_box_starts_inside_it_and_says_so(tmp_path):
    """The same box that ends at 0.2 m, no start_q: the session starts with the TCP 45 mm under that wall
    (a quarter of the box, which is narrower than 4 x 50 mm)."""
    program, result = teach(tmp_path, extra="[safety]\nworkspace_max_m = [1.0, 0.8, 0.2]")
    assert result.exit_code == 0, result.output
    warning = [line for line in result.stderr.splitlines() if "home keyframe" in line]
    assert len(warning) == 1 and f"{program}: the home keyframe puts the TCP at" in warning[0], result.stderr
    assert ", 0.155] m, the same orientation (teach.start_q = [" in warning[0]  # 0.045 m: a quarter of the 0.18 m box


def test_unreachable_and_walled_off_targets_are_warned_about_before_the_session_one_line_each(tmp_path):
    """A target below the workspace floor and one 3 m away: a warning each, naming the step, before the session,
    which still runs."""
    steps = ('[[steps]]\naction = "move"\nposition_m = [0.5, 0.0, -0.3]\nduration_s = 0.02\n'
             '[[steps]]\naction = "move"\noffset_m = [3.0, 0.0, 0.0]\nduration_s = 0.02\n')
    program, result = teach(tmp_path, steps=steps)
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.stderr.splitlines() if line.startswith("wtp: warning:")]
    assert len(warnings) == 3, result.stderr
    assert f"{program}: steps[1].position_m: the target [0.500, 0.000, -0.300] m is outside the workspace box" in warnings[0]
    assert f"{program}: steps[2].offset_m: the target [3.500, 0.000, -0.300] m is outside the workspace box" in warnings[1]
    assert f"{program}: steps[2].offset_m: the target [3.500, 0.000, -0.300] m is out of reach" in warnings[2]


def test_a_sensor_fault_scheduled_after_the_session_is_warned_about(tmp_path):
    """`[sensor] faults = [{start_s = 1e30, ...}]` was accepted without a word and never fired (probe 7): the program
    meant a fault. One warning naming the fault and the session's end; one inside the session is not warned about."""
    extra = ('[sensor]\nfaults = [{kind = "nan", start_s = 0.06, duration_s = 0.001}, '
             '{kind = "drop", start_s = 1e30, duration_s = 0.01}]\n')
    program, result = teach(tmp_path, extra=extra)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("wtp: warning:")]
    assert warnings == [f"wtp: warning: {program}: sensor.faults[1].start_s: 1e+30 s is after the scripted session's "
                        f"end (0.07 s): the fault never happens"], result.stderr
