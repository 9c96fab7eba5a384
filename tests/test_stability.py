"""The loop-margin prediction (wtp.control.stability): its inertia model, its figures over the zoo, the
session's record of it, and its agreement with simulated sessions.

The agreement is one-sided, and the test says so: a loop predicted stable must not ring in the simulated
cell (random tools, admittances, input filters, motion estimates; a kick, then hands off, with the sensor's
noise and the deadband off, so that only the loop's own dynamics remain). The converse does not hold:
set-ups the linear model calls unstable (Kalman estimate, tools heavier than the admittance mass, spectral
radius up to ~5) decay after the same kick in the simulator (1.7-2.8 um 1 s later against 1.0-1.6 um for
predicted-stable ones, 10 random set-ups measured): the prediction is conservative there, so a warning at
set-up may be a false alarm, never a missed instability among the set-ups sampled here.
"""

import numpy as np
import pytest

from randomized import random_tool_toml
from wtp.control.admittance import PAPER_DAMPING, PAPER_MASS, AdmittanceParams
from wtp.control.servo_model import load_servo_model
from wtp.control.stability import loop_margin, tool_inertia_at_tcp
from wtp.model.tool import load_tool, with_mass_scaled
from wtp.paths import TOOLS_DIR
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession
from wtp.teach.vibration import band_motion_m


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
    loop keeps a margin of 2x its inertia or more, is never worse than with the Kalman estimate, and a 3 Hz
    input filter on the forces leaves it at least as large as without the filter."""
    tool, servo = load_tool(name), load_servo_model()
    command = loop_margin(tool, AdmittanceParams(), "command", "full", 0.002, servo)
    kalman = loop_margin(tool, AdmittanceParams(), "kalman", "full", 0.002, servo)
    filtered = loop_margin(tool, AdmittanceParams(input_filter_hz=[3.0] * 3 + [0.0] * 3), "command", "full", 0.002,
                           servo)
    assert command.verdict == "stable" and command.inertia_margin >= 2.0
    assert command.inertia_margin >= kalman.inertia_margin
    assert filtered.inertia_margin >= 0.99 * command.inertia_margin


def test_the_input_filter_is_a_stage_of_the_loop_model():
    """With the tool's inertia out of the loop (M = 0) nothing feeds back: the transition's poles are those of
    its stages, among them the input low-pass's, exp(p dt) with p = w (-z +- j sqrt(1 - z^2)) per filtered
    axis (here 3 Hz on the three forces)."""
    from wtp.control.stability import _transition_parts

    servo = load_servo_model()
    filtered = AdmittanceParams(input_filter_hz=[3.0] * 3 + [0.0] * 3)
    A0, _ = _transition_parts(np.zeros((6, 6)), filtered, "command", 0.002, servo, servo, None)
    poles = np.linalg.eigvals(A0)
    w, z = 2 * np.pi * 3.0, np.sqrt(0.5)
    expected = np.exp(0.002 * w * (-z + 1j * np.sqrt(1 - z * z)))
    assert np.sum(np.abs(poles - expected) < 1e-6) == 3 and np.sum(np.abs(poles - expected.conjugate()) < 1e-6) == 3


def test_margin_scales_with_the_tool_and_names_the_fix():
    """The issue's 2.35 kg tool with the Kalman estimate and no input filter is predicted unstable (the order-4
    filter's overshoot); the margin of a tool twice as heavy is half as large; the advice names the command
    estimate. A 3 Hz input filter takes gain out of the band where the estimate overshoots: the margin rises
    above 1."""
    tool, servo = load_tool("zoo/hand_tool_2k35"), load_servo_model()
    unfiltered = AdmittanceParams(input_filter_hz=np.zeros(6))
    kalman = loop_margin(tool, unfiltered, "kalman", "full", 0.002, servo)
    assert kalman.verdict == "unstable" and kalman.inertia_margin < 1.0
    heavy = with_mass_scaled(tool, 2.0)
    assert loop_margin(heavy, unfiltered, "kalman", "full", 0.002, servo).inertia_margin == pytest.approx(
        kalman.inertia_margin / 2.0, rel=0.03)
    filtered = AdmittanceParams(input_filter_hz=[3.0] * 3 + [0.0] * 3)
    assert loop_margin(tool, filtered, "kalman", "full", 0.002, servo).inertia_margin > 1.5
    advice = kalman.advice(tool.name, "kalman")
    assert "hand_tool_2k35" in advice and "unstable" in advice and 'motion = "command"' in advice
    assert "\n" not in advice
    assert loop_margin(tool, AdmittanceParams(), "kalman", "static", 0.002, servo) is None


def test_session_records_the_margin(tmp_path):
    """A teach session computes the margin at set-up and teach.json carries it."""
    program = {"format": 1, "name": "margin", "tool": "zoo/hand_tool_2k35", "seed": 3,
               "teach": {"motion": "kalman", "settle_s": 0.1}, "admittance": {"input_filter_hz": [0.0] * 6},
               "steps": [{"action": "release", "duration_s": 0.1}]}
    session = TeachSession(scenario_from_dict(program, tmp_path / "margin.toml"))
    assert session.stability.verdict == "unstable"
    result = session.run(tmp_path / "out")
    import json
    stability = json.loads((tmp_path / "out" / "teach.json").read_text())["stability"]
    assert stability["verdict"] == "unstable" and stability["inertia_margin"] == pytest.approx(
        session.stability.inertia_margin)
    assert result.summary["stability"] == stability


def _kick_then_hands_off(tmp_path, rng, index):
    """A random tool, admittance (mass 0.5-4x the paper's), input filter (none or 2-6 Hz) and motion estimate;
    the prediction, and the simulated TCP motion above 5 Hz [um RMS] in the 0.3 s after a 3 N kick and in
    the last 0.3 s of 1 s hands off (no sensor noise, no deadband)."""
    path = tmp_path / f"tool{index}.toml"
    path.write_text(random_tool_toml(rng, f"random{index}"))
    motion = str(rng.choice(["command", "kalman"]))
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(4.0))))
    cutoff = float(rng.choice([0.0, rng.uniform(2.0, 6.0)]))
    admittance = {"mass": [m * scale for m in PAPER_MASS], "damping": list(PAPER_DAMPING),
                  "input_filter_hz": [cutoff] * 3 + [0.0] * 3}
    program = {"format": 1, "name": "kick", "tool": str(path), "seed": 5 + index,
               "teach": {"motion": motion, "settle_s": 0.3, "f_min": [0.0] * 6, "adaptive_threshold": False},
               "admittance": admittance, "sensor": {"noise_std": [0.0] * 6},
               "steps": [{"action": "push", "force_N": [0.0, 0.0, 3.0], "duration_s": 0.1},
                         {"action": "release", "duration_s": 1.0}]}
    session = TeachSession(scenario_from_dict(program, tmp_path / "kick.toml"))
    session.run()
    log = session.log
    t, running, hands = log.view("time_s"), log.view("controlling"), log.view("hands_on")
    band = band_motion_m(t[running], log.view("tcp_true")[running], (5.0, 240.0))
    t, off = t[running], ~hands[running]
    released = t[off][0]
    amplitude = 1e6 * np.linalg.norm(band, axis=1)
    early = amplitude[off & (t < released + 0.3)]
    late = amplitude[off & (t > t[-1] - 0.3)]
    return session.stability, float(np.sqrt(np.mean(early ** 2))), float(np.sqrt(np.mean(late ** 2)))


@pytest.mark.parametrize("seed", [11, 12])
def test_a_loop_predicted_stable_does_not_ring_in_the_simulator(tmp_path, seed):
    """Random set-ups (seeded): every one predicted stable settles after a kick (the motion above 5 Hz in the
    last 0.3 s of 1 s hands off under 3 um and under a fifth of the kick's); the margin is recorded for each.
    Predicted-unstable ones are run too and must at least stay bounded (no divergence: under 50 um)."""
    rng = np.random.default_rng(seed)
    stable = 0
    for index in range(3):
        prediction, early, late = _kick_then_hands_off(tmp_path, rng, index)
        print(f"seed {seed}.{index}: {prediction.verdict} (margin {prediction.inertia_margin:.2f}, radius "
              f"{prediction.spectral_radius:.3f}); kick {early:.1f} um, 1 s later {late:.2f} um")
        assert late < 50.0
        if prediction.verdict == "stable":
            stable += 1
            assert late < 3.0 and late < 0.2 * early, (prediction, early, late)
    assert stable >= 1  # the sample holds at least one predicted-stable set-up to check
