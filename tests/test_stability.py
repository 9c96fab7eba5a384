"""The loop-margin prediction (wtp.control.stability): its inertia model, its figures over the zoo, the
session's record of it.

Not proven here: agreement with simulated sessions. Short sessions of configurations the linear model
calls unstable (Kalman or reference estimate, tools heavier than the admittance mass) do not diverge in
the simulated cell: the inversion's joint-acceleration limit bounds the growth (a ringing of some um).
"""

import numpy as np
import pytest

from wtp.control.admittance import AdmittanceParams
from wtp.control.servo_model import load_servo_model
from wtp.control.stability import loop_margin, tool_inertia_at_tcp
from wtp.model.tool import load_tool, with_mass_scaled
from wtp.paths import TOOLS_DIR
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession


def test_tool_inertia_at_the_tcp_is_the_spatial_inertia():
    """M [a; alpha] is the tool's inertial force and moment about the TCP (checked against a direct sum)."""
    tool = load_tool("zoo/hand_tool_2k35")
    M = tool_inertia_at_tcp(tool)
    rng = np.random.default_rng(0)
    a, alpha = rng.normal(size=3), rng.normal(size=3)
    c = tool.com_sensor_m - tool.tcp_sensor_position_m
    a_com = a + np.cross(alpha, c)
    force = tool.mass_kg * a_com
    moment = np.cross(c, force) + tool.inertia_com_sensor_kgm2 @ alpha
    np.testing.assert_allclose(M @ np.r_[a, alpha], np.r_[force, moment], rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)


ZOO = ["zoo/" + p.stem for p in sorted((TOOLS_DIR / "zoo").glob("*.toml"))]


@pytest.mark.parametrize("name", ZOO + ["hollow_cylinder", "gripper"])
def test_command_estimate_leaves_a_margin_for_every_zoo_tool(name):
    """Paper defaults, full compensation: with the command-based estimate (servo model 1 % off) every tool's
    loop keeps a margin of 2x its inertia or more, and is never worse than with the Kalman estimate."""
    tool, servo = load_tool(name), load_servo_model()
    command = loop_margin(tool, AdmittanceParams(), "command", "full", 0.002, servo)
    kalman = loop_margin(tool, AdmittanceParams(), "kalman", "full", 0.002, servo)
    assert command.verdict == "stable" and command.inertia_margin >= 2.0
    assert command.inertia_margin >= kalman.inertia_margin


def test_margin_scales_with_the_tool_and_names_the_fix():
    """The issue's 2.35 kg tool with the Kalman estimate is predicted unstable (the order-4 filter's
    overshoot); the margin of a tool twice as heavy is half as large; the advice names the command estimate."""
    tool, servo = load_tool("zoo/hand_tool_2k35"), load_servo_model()
    kalman = loop_margin(tool, AdmittanceParams(), "kalman", "full", 0.002, servo)
    assert kalman.verdict == "unstable" and kalman.inertia_margin < 1.0
    heavy = with_mass_scaled(tool, 2.0)
    assert loop_margin(heavy, AdmittanceParams(), "kalman", "full", 0.002, servo).inertia_margin == pytest.approx(
        kalman.inertia_margin / 2.0, rel=0.03)
    advice = kalman.advice(tool.name, "kalman")
    assert "hand_tool_2k35" in advice and "unstable" in advice and 'motion = "command"' in advice
    assert "\n" not in advice
    assert loop_margin(tool, AdmittanceParams(), "kalman", "static", 0.002, servo) is None


def test_session_records_the_margin(tmp_path):
    """A teach session computes the margin at set-up and teach.json carries it."""
    program = {"format": 1, "name": "margin", "tool": "zoo/hand_tool_2k35", "seed": 3,
               "teach": {"motion": "kalman", "settle_s": 0.1},
               "steps": [{"action": "release", "duration_s": 0.1}]}
    session = TeachSession(scenario_from_dict(program, tmp_path / "margin.toml"))
    assert session.stability.verdict == "unstable"
    result = session.run(tmp_path / "out")
    import json
    stability = json.loads((tmp_path / "out" / "teach.json").read_text())["stability"]
    assert stability["verdict"] == "unstable" and stability["inertia_margin"] == pytest.approx(
        session.stability.inertia_margin)
    assert result.summary["stability"] == stability
