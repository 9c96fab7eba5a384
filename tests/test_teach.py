"""Teach sessions against the simulator's truth: drift, push response, contact-wrench error, outputs."""

import json
import math

import numpy as np
import pytest

from wtp.teach.program import load_program
from wtp.teach.scenario import load_scenario, scenario_from_dict
from wtp.recording.reader import read_recording
from wtp.teach.session import TeachSession

PUSH_PROGRAM = {
    "format": 1, "name": "push_x", "tool": "hollow_cylinder", "seed": 3,
    "safety": {"tcp_speed_max_m_s": 0.5},
    "steps": [{"action": "push", "force_N": [10.0, 0.0, 0.0], "at": "tcp", "duration_s": 1.0}],
}


def program(data: dict, tmp_path):
    return scenario_from_dict(data, tmp_path / f"{data['name']}.toml")


@pytest.fixture(scope="module")
def hold_still_runs():
    scenario = load_scenario("hold_still")
    return {mode: TeachSession(scenario, compensation=mode).run() for mode in ("full", "static", "tare", "none")}


def test_hold_still_full_compensation_drifts_less_than_a_millimetre(hold_still_runs):
    """Hands off for 5 s with full compensation, default noise and drift: the TCP moves at most 1 mm."""
    drifts = {mode: run.summary["hold_drift_mm"] for mode, run in hold_still_runs.items()}
    print("hold_still drift [mm] by mode:", {k: round(v, 3) for k, v in drifts.items()})
    assert drifts["full"] <= 1.0


def test_hold_still_without_compensation_the_tool_falls(hold_still_runs):
    """With the sensor zeroed before the tool was mounted (`none`), the tool's weight drives the arm > 50 mm."""
    assert hold_still_runs["none"].summary["hold_drift_mm"] > 50.0


@pytest.mark.parametrize("tool", ["zoo/touch_probe", "zoo/heavy_gripper"])
def test_a_release_at_speed_is_a_stop_then_the_drift_is_measured_at_rest(tool, tmp_path):
    """Let go at the speed cap, the arm stops at its joints' acceleration limits (release_stop_mm: mm, the true
    TCP's path agrees) and then rests: hold_drift_mm, from where it came to rest, stays under 0.1 mm."""
    session = TeachSession(program({
        "format": 1, "name": "release_at_speed", "tool": tool, "seed": 3,
        "steps": [{"action": "move", "offset_m": [0.15, 0.15, 0.1], "duration_s": 0.4},
                  {"action": "release", "duration_s": 1.5}]}, tmp_path))
    summary = session.run().summary
    t, p_true = session.log.view("time_s"), session.log.view("tcp_true")
    released = session.settle_s + 0.4
    travelled = 1e3 * np.linalg.norm(p_true[t >= released] - p_true[np.searchsorted(t, released)], axis=1)
    assert summary["peak_tcp_speed_m_s"] > 0.2
    assert 5.0 < summary["release_stop_mm"] <= travelled.max() + 0.05
    assert summary["hold_drift_mm"] <= 0.1
    assert travelled.max() - travelled[t[t >= released] <= released + 0.6].max() <= 0.1  # at rest after the stop


def test_steady_push_moves_the_tcp_at_force_over_damping(tmp_path):
    """A steady 10 N push along +x of the world moves the TCP along +x at (10 N - threshold) / 60 N s/m within 5 %."""
    session = TeachSession(program(PUSH_PROGRAM, tmp_path))
    session.run(tmp_path / "out")
    teach = read_recording(tmp_path / "out" / "teach.mcap")  # every tick's TCP, to 0.5 nm
    t, p = teach.time_s, teach.tcp_position
    window = (t > session.settle_s + 0.5) & (t < session.settle_s + 0.95)
    velocity = np.polyfit(t[window], p[window], 1)[0]
    # the sensor's x axis is the world's -x at home: the threshold of that component applies
    threshold = session.compensator.F_th[0]
    expected = (10.0 - threshold) / 60.0
    print(f"push: v = {velocity.round(5)} m/s, expected {expected:.5f} (threshold {threshold:.3f} N)")
    assert velocity[0] == pytest.approx(expected, rel=0.05)
    assert np.all(np.abs(velocity[1:]) < 0.05 * expected)


def test_recording_and_session_log_hold_the_same_ticks(tmp_path):
    """Each tick's row of teach.mcap (filled with the log's row by one kernel) holds the log's numbers:
    time, measured joints, the TCP pose at them (also the last /tf frame), and contact error =
    unthresholded contact wrench - true operator wrench; to the recording's 9 decimals."""
    session = TeachSession(program(PUSH_PROGRAM, tmp_path))
    session.run(tmp_path / "out")
    teach, log = read_recording(tmp_path / "out" / "teach.mcap"), session.log
    assert teach.time_s.shape == (log.n,)
    tolerance = dict(rtol=0, atol=6e-10)
    np.testing.assert_allclose(teach.time_s, log.view("time_s"), **tolerance)
    np.testing.assert_allclose(teach.q, log.view("q"), **tolerance)
    np.testing.assert_allclose(teach.tcp_position, log.view("tcp_position"), **tolerance)
    np.testing.assert_allclose(teach.tcp_quaternion_xyzw, log.view("tcp_quaternion_xyzw"), **tolerance)
    error = teach.wrenches["contact_unthresholded"] - teach.wrenches["operator_truth"]
    np.testing.assert_allclose(error, log.view("contact_error"), rtol=0, atol=2e-9)
    assert np.abs(log.view("contact_error")).max() > 0.1  # the push is felt: the comparison is not of zeros
    assert teach.tf_frames[-1] == "tcp"
    at_tf = np.searchsorted(teach.time_s, teach.tf_time_s)
    np.testing.assert_allclose(teach.tf_poses[:, -1, :3], log.view("tcp_position")[at_tf], **tolerance)


@pytest.fixture(scope="module")
def pick_and_place_runs():
    scenario = load_scenario("pick_and_place")
    return {mode: TeachSession(scenario, compensation=mode).run() for mode in ("full", "static", "tare", "none")}


def test_pick_and_place_contact_wrench_error_at_the_noise_floor(pick_and_place_runs):
    """pick_and_place, full + Kalman: the unthresholded contact estimate errs by <= 0.6 N and 0.02 N m RMS while guided."""
    for name, run in pick_and_place_runs.items():
        s = run.summary
        print(f"pick_and_place {name}: {s['force_error_rms_N']:.3f} N, {s['torque_error_rms_Nm']:.4f} N m RMS")
    full = pick_and_place_runs["full"].summary
    assert full["force_error_rms_N"] <= 0.6
    assert full["torque_error_rms_Nm"] <= 0.02
    assert full["ended_by"] == "script"


def test_commanded_acceleration_in_the_loop_hurts_when_the_tool_outweighs_lambda(tmp_path):
    """The `reference` source (commanded motion) is much worse than Kalman when m_tool > Lambda_d, fine when Lambda_d > m_tool.

    Feeding the commanded acceleration back closes a loop of effective mass Lambda_d - m_tool.
    """
    errors = {}
    for mass in (0.3, 3.0):
        for motion in ("kalman", "reference"):
            data = dict(PUSH_PROGRAM, admittance={"mass": [mass] * 3 + [0.005] * 3, "damping": [60.0] * 3 + [0.2] * 3})
            errors[mass, motion] = TeachSession(program(data, tmp_path), motion=motion).run().summary["force_error_rms_N"]
    print("force error RMS [N] by (Lambda_d, motion source):", {k: round(v, 3) for k, v in errors.items()})
    assert errors[0.3, "reference"] > 2.5 * errors[0.3, "kalman"]
    assert errors[3.0, "reference"] < 1.3 * errors[3.0, "kalman"]


def test_teach_writes_a_valid_program_with_the_marked_poses(tmp_path):
    """program.json holds stops for the start, pick, place and end, labelled by the marks, with vias between."""
    result = TeachSession(load_scenario("pick_and_place")).run(tmp_path)
    taught = load_program(tmp_path / "program.json")
    labels = [pose.label for pose in taught.poses if pose.kind == "stop"]
    assert "pick" in labels and "place" in labels
    assert taught.poses[0].kind == "stop" and taught.poses[-1].kind == "stop"
    assert any(pose.kind == "via" for pose in taught.poses)
    assert taught.settings["compensation"] == "full"
    summary = json.loads((tmp_path / "teach.json").read_text())
    assert summary["marks"] == 2 and math.isfinite(summary["realtime_factor"])
    assert result.program_path == tmp_path / "program.json"


@pytest.mark.parametrize("table, message", [
    ({"timing": "fastest"}, "replay.timing"),
    ({"jerk_limited": "yes"}, "replay.jerk_limited"),
    ({"speed": 1.5}, "replay.speed"),
    ({"tempo": 1}, "replay.tempo"),
])
def test_replay_table_of_a_program_is_checked(tmp_path, table, message):
    """[replay] (how `wtp batch` replays a program): a bad entry is a ConfigError naming the file and the key;
    a good one is read, and the shipped deburring_pass replays with ruckig."""
    from wtp.errors import ConfigError

    data = {"format": 1, "name": "x", "tool": "hollow_cylinder", "steps": [{"action": "hold", "duration_s": 0.1}]}
    good = scenario_from_dict({**data, "replay": {"timing": "toppra", "jerk_limited": True, "speed": 0.5}},
                              tmp_path / "x.toml")
    assert (good.replay.timing, good.replay.jerk_limited, good.replay.speed) == ("toppra", True, 0.5)
    assert scenario_from_dict(data, tmp_path / "x.toml").replay.timing == "toppra"
    assert load_scenario("deburring_pass").replay.timing == "ruckig"
    with pytest.raises(ConfigError, match=message) as error:
        scenario_from_dict({**data, "replay": table}, tmp_path / "x.toml")
    assert "x.toml" in str(error.value)
