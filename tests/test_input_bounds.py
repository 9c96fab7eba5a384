"""Bounds a careless or hostile user could get past: refused in one line naming the file (or the
option) and the key, exit 2, before anything runs.

- `wtp calibrate --true-mass-scale S` that puts the true tool above the arm's payload simulated the
  whole excitation and only refused when writing.
- a program's `[safety]` speed caps and workspace box beyond anything a hand-guided LWR does
  (`tcp_speed_max_m_s = 100` was accepted: no cap at all).
- a 5000-character mark label became a 5000-character KRL comment and plot label.
"""

import glob
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from test_hostile_input import _one_line_refusal
from wtp.cli.app import app
from wtp.control.safety import SafetyParams  # TEMP
from wtp.errors import ConfigError
from wtp.model.tool import RATED_PAYLOAD_KG, load_tool
MAX_LABEL_CHARS = 60; TCP_SPEED_CAP_MAX_M_S = 2.0; TCP_ANGULAR_SPEED_CAP_MAX_RAD_S = 6.283; WORKSPACE_EXTENT_MAX_M = 2.5
from wtp.paths import PROGRAMS_DIR
from wtp.teach.program import load_program
from wtp.teach.scenario import load_scenario

runner = CliRunner()
PROGRAM = ('format = 1\nname = "probe"\ntool = "hollow_cylinder"\n{extra}\n'
           '[[steps]]\naction = "mark"\nlabel = "{label}"\n[[steps]]\naction = "release"\nduration_s = 0.3\n')


# --- calibrate: the true tool within the payload, before any simulation ----------------------


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tool=st.sampled_from(["hollow_cylinder", "gripper", "zoo/heavy_gripper", "zoo/touch_probe"]),
       over=st.floats(1.0001, 50.0))
def test_calibrate_refuses_a_true_tool_above_the_payload_before_simulating(tmp_path_factory, monkeypatch, tool, over):
    """Any scale that puts the simulated tool above 7 kg: exit 2, one line naming --true-mass-scale and
    the mass it would have, no simulation started, nothing written."""
    import wtp.cell.sim as sim

    def no_cell(*args, **kwargs):
        raise AssertionError("simulated a tool the arm cannot carry")

    monkeypatch.setattr(sim, "Cell", no_cell)
    mass = load_tool(tool).mass_kg
    scale = over * RATED_PAYLOAD_KG / mass
    out = tmp_path_factory.mktemp("cal") / "id.toml"
    line = _one_line_refusal(runner.invoke(app, ["calibrate", tool, "--out", str(out), "--true-mass-scale",
                                                 repr(scale)]), "--true-mass-scale", "rated payload")
    assert f"{mass * scale:.4g} kg" in line
    assert not out.exists()


def test_calibrate_refuses_a_true_tool_below_what_the_sensor_resolves(tmp_path):
    line = _one_line_refusal(runner.invoke(app, ["calibrate", "gripper", "--out", str(tmp_path / "x.toml"),
                                                 "--true-mass-scale", "1e-6"]), "--true-mass-scale", "kg")
    assert "below" in line


# --- safety caps a hand-guided arm should never need -----------------------------------------


def _teach_refusal(tmp_path, extra, *words, label="m"):
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(extra=extra, label=label))
    out = tmp_path / "out"
    line = _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", str(out)]), str(program), *words)
    assert not out.exists()
    return line


@settings(max_examples=8, deadline=None)
@given(key=st.sampled_from(["tcp_speed_max_m_s", "tcp_angular_speed_max_rad_s"]), factor=st.floats(1.001, 1e6))
def test_a_speed_cap_above_what_the_arm_should_do_is_refused(tmp_path_factory, key, factor):
    """Caps above 2 m/s (ISO 13855's hand speed) or a turn a second are no caps: refused naming the
    file and `safety.KEY`."""
    high = TCP_SPEED_CAP_MAX_M_S if key == "tcp_speed_max_m_s" else TCP_ANGULAR_SPEED_CAP_MAX_RAD_S
    _teach_refusal(tmp_path_factory.mktemp("cap"), f"[safety]\n{key} = {high * factor!r}", f"safety.{key}", "above")


@pytest.mark.parametrize("value", ["0.0", "-0.25", "nan"])
def test_a_speed_cap_of_zero_or_less_stays_refused(tmp_path, value):
    _teach_refusal(tmp_path, f"[safety]\ntcp_speed_max_m_s = {value}", "safety.tcp_speed_max_m_s")


@pytest.mark.parametrize("key, value, axis", [("workspace_max_m", "[1e6, 0.8, 1.3]", "x"),
                                              ("workspace_min_m", "[-0.3, -0.8, -3.0]", "z")])
def test_a_workspace_wall_beyond_any_reach_is_refused(tmp_path, key, value, axis):
    line = _teach_refusal(tmp_path, f"[safety]\n{key} = {value}", f"safety.{key}", f"{WORKSPACE_EXTENT_MAX_M:g} m")
    assert f"{axis} = " in line


def test_every_shipped_program_is_within_the_bounds():
    """None of the shipped programs is refused by the new bounds (their caps: 0.25 m/s, 1.2 m/s brisk)."""
    files = [f for f in glob.glob(str(PROGRAMS_DIR / "**" / "*.toml"), recursive=True) if "/studies/" not in f]
    assert len(files) >= 40
    for f in files:
        scenario = load_scenario(f)
        assert scenario.safety.tcp_speed_max_m_s <= TCP_SPEED_CAP_MAX_M_S
        assert all(len(s.label or "") <= MAX_LABEL_CHARS for s in scenario.steps)


def test_the_bounds_hold_on_the_params_themselves():
    """Whoever builds SafetyParams (a study's axis, a test) meets the same bounds."""
    with pytest.raises(ConfigError, match="tcp_speed_max_m_s"):
        SafetyParams(tcp_speed_max_m_s=100.0)
    with pytest.raises(ConfigError, match="tcp_angular_speed_max_rad_s"):
        SafetyParams(tcp_angular_speed_max_rad_s=100.0)
    SafetyParams(tcp_speed_max_m_s=TCP_SPEED_CAP_MAX_M_S, tcp_angular_speed_max_rad_s=2 * math.pi)


# --- label lengths ---------------------------------------------------------------------------


@settings(max_examples=6, deadline=None)
@given(n=st.integers(MAX_LABEL_CHARS + 1, 5000), char=st.sampled_from(["a", "ü", "字", "[", " "]))
def test_a_label_too_long_is_refused_naming_the_step(tmp_path_factory, n, char):
    label = ("x" + char * n)[:n]
    line = _teach_refusal(tmp_path_factory.mktemp("label"), "", "steps[0].label", f"at most {MAX_LABEL_CHARS}",
                          label=label)
    assert len(line) < 400


def test_a_label_at_the_bound_is_kept(tmp_path):
    scenario_file = tmp_path / "p.toml"
    scenario_file.write_text(PROGRAM.format(extra="", label="é" * MAX_LABEL_CHARS))
    assert load_scenario(scenario_file).steps[0].label == "é" * MAX_LABEL_CHARS


def test_a_program_json_with_a_long_label_is_still_read(tmp_path):
    """program.json is a format earlier sessions wrote when a program's labels had no bound: a longer
    label is read as it was written (the KRL export cuts its comment at MAX_LABEL_CHARS)."""
    import numpy as np

    from test_export import _random_program
    from wtp.teach.program import write_program

    path = tmp_path / "program.json"
    write_program(path, _random_program(np.random.default_rng(0), 4))
    data = json.loads(path.read_text())
    for pose in data["poses"]:
        pose["label"] = None
    data["poses"][1]["label"] = "b" * 5000
    path.write_text(json.dumps(data))
    assert load_program(path).poses[1].label == "b" * 5000


@pytest.mark.parametrize("name, problem", [("t" * (MAX_LABEL_CHARS + 1), f"at most {MAX_LABEL_CHARS}"),
                                           ("two\\nlines", r"control character U\+000A")])
def test_a_tool_name_too_long_or_of_two_lines_is_refused(tmp_path, name, problem):
    """A tool's name is shown in one-line warnings and summaries: one line, MAX_LABEL_CHARS at most."""
    text = open(load_tool("gripper").source).read()
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join(f'name = "{name}"' if line.startswith("name") else line for line in text.splitlines()))
    with pytest.raises(ConfigError, match=problem) as e:
        load_tool(bad)
    assert e.value.key == "name" and str(bad) in str(e.value)


# --- a refused number is shown as it was given -----------------------------------------------


@given(value=st.floats(allow_nan=False))
def test_a_number_in_a_message_reads_back_as_the_one_given(value):
    """%g rounded to 6 digits: `--speed 1.0000001` was refused with "got 1"."""
    from wtp.config import as_given

    assert float(as_given(value)) == value and float(as_given(np.float64(value))) == value


@pytest.mark.parametrize("speed", ["1.0000001", "0.0099999999", "1.0000000000000002"])
def test_an_out_of_range_speed_is_refused_as_given(tmp_path, speed):
    from test_hostile_input import _replayed

    _replayed(tmp_path / "run")
    _one_line_refusal(runner.invoke(app, ["replay", str(tmp_path / "run"), "--speed", speed]), "--speed",
                      f"got {speed}")


def test_a_mass_just_above_the_payload_is_refused_as_given(tmp_path):
    from test_hostile_input import _tool_with

    with pytest.raises(ConfigError, match=r"mass_kg: 7\.0000001 kg is above"):
        load_tool(str(_tool_with(tmp_path, "mass_kg", "7.0000001")))
