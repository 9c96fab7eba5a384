"""The controller alone, driven by synthetic measurements (no physics): rest, push, fault, re-tare, events.

The synthetic plant tracks perfectly (the measured joints are the last command's q_ref) and its
sensor reads the believed tool's static load at the measured pose (eq. 9: -V(0, 0, 0, g_S) phi),
plus an offset, the operator's push moved to the sensor origin, and optional drift and noise.
Tools, offsets and start poses are drawn from fixed seeds. The synthetic tool has no inertia
(its reading is the static load alone), so the tests that move the arm compensate in mode
`static`: full compensation would add an inertial wrench that this sensor does not see.
"""

import math

import numpy as np
import pinocchio as pin
import pytest
import tomli_w

from wtp.cell.plant import Measurement
from wtp.control.compensation import inertial_vector, regressor
from wtp.control.controller import TARE_WINDOW_S, Command, Controller, ControllerParams, Event
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool, with_mass_scaled

DT = 0.002
SETTLE_S = 0.3
GRAVITY_W = np.array([0.0, 0.0, -9.81])


class SyntheticPlant:
    """Perfect tracking, a sensor that reads the tool's static load at the measured pose (sensor axes)."""

    def __init__(self, tool, q0, offset, rng=None, noise_std=0.0):
        self.kinematics = Kinematics(tool)
        self.phi = inertial_vector(tool)
        self.offset = np.asarray(offset, dtype=float)
        self.rng, self.noise_std = rng, noise_std
        self.push_W = np.zeros(3)      # the operator's force at the TCP, world axes [N]
        self.drift = np.zeros(6)
        self.nan = False
        self.sample_age_s = 0.0
        self.measurement = Measurement(q=np.array(q0, dtype=float), wrench=np.zeros(6))
        self.t = 0.0

    def read(self) -> Measurement:
        m = self.measurement
        R, p_sensor = self.kinematics.frame_pose(m.q, "ft_sensor")
        p_tcp = self.kinematics.pose("tcp")[1]
        g_S = R.T @ GRAVITY_W
        load = -(regressor(np.zeros(3), np.zeros(3), np.zeros(3), g_S) @ self.phi)
        # the push at the TCP, moved to the sensor origin: its moment (p_tcp - p_sensor) x f
        push_S = np.concatenate([R.T @ self.push_W, R.T @ np.cross(p_tcp - p_sensor, self.push_W)])
        m.wrench[:] = load + push_S + self.offset + self.drift
        if self.noise_std:
            m.wrench += self.noise_std * self.rng.standard_normal(6)
        if self.nan:
            m.wrench[:] = np.nan
        m.time_s = self.t
        m.wrench_time_s = self.t - self.sample_age_s
        return m

    def write(self, command: Command) -> None:
        self.measurement.q[:] = command.q

    def advance(self) -> None:
        self.t = round(self.t + DT, 9)

    def tcp(self) -> np.ndarray:
        return self.kinematics.frame_pose(self.measurement.q, "tcp")[1]

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.kinematics.frame_pose(self.measurement.q, "tcp")


def pose_change(a, b) -> tuple[float, float]:
    """How far [m] and how much [rad] the TCP moved from pose a to pose b."""
    (Ra, pa), (Rb, pb) = a, b
    turn = math.acos(min(1.0, max(-1.0, (np.trace(Ra.T @ Rb) - 1.0) / 2.0)))
    return float(np.linalg.norm(pb - pa)), turn


def random_setup(seed: int, compensation: str = "static", motion: str = "kalman", adaptive_threshold: bool = True):
    """A tool (shipped, mass scaled 0.5..2.5, up to ~7 kg), a start pose near home and a sensor offset."""
    rng = np.random.default_rng(seed)
    tool = load_tool(("hollow_cylinder", "gripper")[seed % 2])
    tool = with_mass_scaled(tool, float(rng.uniform(0.5, 2.5)))
    kinematics = Kinematics(tool)
    q0 = kinematics.home + rng.uniform(-0.25, 0.25, 7)
    offset = np.concatenate([rng.uniform(-5, 5, 3), rng.uniform(-0.2, 0.2, 3)])
    params = ControllerParams(dt_s=DT, compensation=compensation, motion=motion, settle_s=SETTLE_S,
                              adaptive_threshold=adaptive_threshold)
    return Controller(tool, params, q0), SyntheticPlant(tool, q0, offset, rng), rng


def run(controller, plant, seconds: float, events: list | None = None) -> Command:
    command = None
    for _ in range(int(round(seconds / DT))):
        command = controller.step(plant.read())
        if events is not None:
            events.extend(command.events)
        plant.write(command)
        plant.advance()
    return command


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("compensation, motion", [("full", "kalman"), ("static", "kalman"), ("full", "reference"),
                                                  ("tare", "kalman")])
def test_at_rest_the_reference_does_not_move(seed, compensation, motion):
    """Hands off, the tool's static load plus an offset: the TCP reference stays put (1 um, 1e-5 rad).

    (The elbow may turn: the inversion pulls the joints towards home in the null space.)"""
    controller, plant, _ = random_setup(seed, compensation, motion)
    start = plant.tcp_pose()
    events = []
    command = run(controller, plant, SETTLE_S + 0.5, events)
    moved, turned = pose_change(start, plant.tcp_pose())
    print(f"seed {seed} {compensation}/{motion}: {moved:.2e} m, {turned:.2e} rad")
    assert moved < 1e-6 and turned < 1e-5
    assert np.max(np.abs(command.F_c)) == 0.0  # inside the threshold
    assert [e.kind for e in events] == ["tare"]
    assert command.controlling


@pytest.mark.parametrize("seed", range(4))
def test_a_push_along_world_x_moves_the_tcp_along_x(seed):
    """10 N along +x of the world at the TCP: the TCP reference moves along +x, at (F - F_min) / D to F / D.

    (The threshold is F_min alone here: the adaptive one would bend the direction by design.)"""
    controller, plant, _ = random_setup(seed, adaptive_threshold=False)
    run(controller, plant, SETTLE_S + 0.1)
    start = plant.tcp()
    plant.push_W[:] = (10.0, 0.0, 0.0)
    run(controller, plant, 0.2)
    middle = plant.tcp()
    run(controller, plant, 0.2)
    moved = plant.tcp() - start
    direction = moved / np.linalg.norm(moved)
    speed = np.linalg.norm(plant.tcp() - middle) / 0.2  # at steady state
    damping = controller.params.admittance.damping[0]
    print(f"seed {seed}: moved {1e3 * moved.round(5)} mm, speed {speed:.4f} m/s")
    assert direction[0] > 0.995
    # the threshold (eq. 11-12) takes at most |F_min| off the push; steady state
    assert 0.95 * (10.0 - np.linalg.norm(controller.params.f_min[:3])) / damping < speed <= 10.0 / damping


@pytest.mark.parametrize("seed", range(3))
def test_a_nan_sample_is_a_fault_event_and_the_arm_holds(seed):
    """While pushed, one NaN sample: a `fault` event with code nan, the arm stops within 0.1 s and stays."""
    controller, plant, _ = random_setup(seed)
    run(controller, plant, SETTLE_S + 0.1)
    plant.push_W[:] = (0.0, 15.0, 0.0)
    run(controller, plant, 0.3)
    plant.nan = True
    t_fault = plant.t
    command = controller.step(plant.read())
    faults = [e for e in command.events if e.kind == "fault"]
    assert len(faults) == 1 and faults[0].code == "nan" and faults[0].time_s == t_fault
    assert not command.controlling and controller.fault is not None and controller.fault_time_s == t_fault
    plant.write(command)
    plant.advance()
    plant.nan = False  # the samples come back, the push goes on: the fault stays latched
    run(controller, plant, 0.1)
    held = plant.tcp_pose()
    events = []
    command = run(controller, plant, 0.5, events)
    moved, turned = pose_change(held, plant.tcp_pose())
    print(f"seed {seed}: after the fault {moved:.2e} m, {turned:.2e} rad")
    assert moved < 1e-6 and turned < 1e-5
    assert not command.controlling and not any(e.kind == "fault" for e in events)


def test_a_stale_sample_is_a_fault_event():
    """No new sample for longer than sensor_stale_s: a `fault` event with code stale."""
    controller, plant, _ = random_setup(0)
    run(controller, plant, SETTLE_S + 0.05)
    plant.sample_age_s = 2 * controller.params.safety.sensor_stale_s
    command = controller.step(plant.read())
    assert [(e.kind, e.code) for e in command.events] == [("fault", "stale")]


@pytest.mark.parametrize("seed", range(3))
def test_retare_refused_while_moving_accepted_at_rest(seed):
    """A re-tare request while the arm moves is refused (info event); after a rest of TARE_WINDOW_S it is accepted
    and removes a drift that appeared since the first tare."""
    controller, plant, _ = random_setup(seed)
    run(controller, plant, SETTLE_S + 0.1)
    plant.push_W[:] = (8.0, -4.0, 0.0)
    run(controller, plant, 0.2)
    refused = controller.request_retare()
    assert len(refused) == 1 and refused[0].kind == "info" and "refused" in refused[0].message
    # hands off, the drift rises; the arm comes to rest, then holds for the re-tare
    plant.push_W[:] = 0.0
    plant.drift[:] = (0.4, -0.3, 0.2, 0.004, 0.003, -0.002)  # within the threshold: the arm stays at rest
    run(controller, plant, 0.3)
    assert controller.command.F_c_unthresholded[:3] @ controller.command.F_c_unthresholded[:3] > 0.1
    controller.request_hold(True)
    run(controller, plant, TARE_WINDOW_S + 0.02)
    accepted = controller.request_retare()
    assert [e.kind for e in accepted] == ["tare"] and accepted[0].time_s == pytest.approx(plant.t - DT)
    controller.request_hold(False)
    command = run(controller, plant, 0.1)
    assert np.max(np.abs(command.F_c_unthresholded)) < 1e-6  # the drift is tared away


def test_retare_while_settling_does_nothing():
    """Before the initial tare a re-tare request returns no event and changes nothing."""
    controller, plant, _ = random_setup(1)
    run(controller, plant, SETTLE_S / 2)
    assert controller.request_retare() == ()
    assert not controller.compensator.is_zeroed


def test_events_are_data_of_the_step():
    """The step returns its events as `Event` records stamped with the tick's time; the next step empties them."""
    controller, plant, _ = random_setup(2)
    run(controller, plant, SETTLE_S - DT / 2)  # up to the last tick of the settling time
    measurement = plant.read()
    command = controller.step(measurement)
    assert command.events == [Event(measurement.time_s, "tare", None, "initial tare, tool on, at rest")]
    assert isinstance(command.events[0], tuple) and command.events[0].time_s >= SETTLE_S
    plant.write(command)
    plant.advance()
    assert controller.step(plant.read()).events == []
    assert controller.step(plant.read()) is command  # the same object every step (buffers reused)


def test_a_wrench_above_the_maximum_holds_and_reports_a_limit():
    """A push beyond contact_force_max_N: a `limit` event with code wrench, and the arm does not move."""
    controller, plant, _ = random_setup(3)
    run(controller, plant, SETTLE_S + 0.05)
    start = plant.tcp_pose()
    plant.push_W[:] = (0.0, 0.0, controller.params.safety.contact_force_max_N + 20.0)
    events = []
    run(controller, plant, 0.1, events)
    assert events == []  # a limit is reported once its episode has ended: here, at the session's end
    events += controller.finish(plant.read().time_s)
    assert [(e.kind, e.code) for e in events] == [("limit", "wrench")]
    assert events[0].data["duration_s"] == pytest.approx(0.1, abs=0.005)
    moved, turned = pose_change(start, plant.tcp_pose())
    assert moved < 1e-6 and turned < 1e-5


def test_bad_settings_are_config_errors():
    """An unknown mode or motion source, a non-positive period or settle time: one ConfigError naming the key."""
    from wtp.errors import ConfigError

    for bad in ({"compensation": "magic"}, {"motion": "oracle"}, {"dt_s": 0.0}, {"settle_s": 0.0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            ControllerParams(**{"dt_s": DT, **bad})


RETARE_PROGRAM = {
    "format": 1, "name": "retare_offline", "tool": "hollow_cylinder", "seed": 7,
    "sensor": {"drift_per_s": [0.4, -0.3, 0.5, 0.004, -0.003, 0.002]},
    "steps": [{"action": "push", "force_N": [6.0, 0.0, 0.0], "at": "tcp", "duration_s": 0.4},
              {"action": "release", "duration_s": 0.3},
              {"action": "tare", "duration_s": 0.3},
              {"action": "push", "force_N": [0.0, 5.0, 0.0], "at": "tcp", "duration_s": 0.4}],
}


@pytest.mark.parametrize("mode, motion", [("full", "command"), ("static", "command"), ("full", "kalman")])
def test_the_reports_offline_rerun_reproduces_the_session_through_a_retare(tmp_path, mode, motion):
    """The report re-runs the session's motion estimate and the controller's ContactEstimator on the recording:
    with a re-tare in the session (drift 0.4 N/s), its estimate of the session's mode equals the recorded one
    (kalman: 1e-8, the recording's rounding; command: 1e-3, that rounding of /joint_reference through the servo
    model, tests/test_session_motion.py)."""
    from wtp.report.build import build_report
    from wtp.teach.scenario import scenario_from_dict
    from wtp.teach.session import TeachSession

    program_file = tmp_path / "retare_offline.toml"
    program_file.write_text(tomli_w.dumps(RETARE_PROGRAM))
    scenario = scenario_from_dict(RETARE_PROGRAM, program_file)
    summary = TeachSession(scenario, compensation=mode, motion=motion).run(tmp_path / "out").summary
    assert summary["tare_events"] == 2  # the initial tare and the re-tare
    compensation = build_report(tmp_path / "out").figures["compensation"]
    assert len(compensation["tare_times_s"]) == 2
    assert compensation["offline_motion"] == motion
    assert compensation["offline_reproduces_recorded_max"] < (1e-8 if motion == "kalman" else 1e-3)


def test_the_stages_bound_to_their_buffers_are_their_unbound_calls_bit_for_bit():
    """The admittance, the caps, the compensator and the commanded-motion estimate, bound once to buffers that
    are refilled every tick (as the controller runs them), give the same bits and events as their calls with
    the buffers passed, over random wrenches, poses and references (some above the caps and outside the box)."""
    from wtp.cell.sensor import EncoderParams
    from wtp.control.admittance import Admittance, AdmittanceParams
    from wtp.control.compensation import CompensationMode, Compensator
    from wtp.control.estimation import CommandedMotionEstimator
    from wtp.control.safety import SafetyMonitor, SafetyParams
    from wtp.control.servo_model import load_servo_model

    rng = np.random.default_rng(21)
    tool = load_tool("hollow_cylinder")
    admittances = [Admittance(AdmittanceParams(input_filter_hz=[10.0] * 6), DT) for _ in range(2)]
    safeties = [SafetyMonitor(SafetyParams(tcp_speed_max_m_s=0.2, workspace_min_m=[-0.5, -0.5, 0.1],
                                           workspace_max_m=[0.5, 0.5, 1.0]), DT) for _ in range(2)]
    compensators = [Compensator.for_tool(tool, CompensationMode.FULL, np.array([0.75] * 3 + [0.015] * 3))
                    for _ in range(2)]
    kinematics = Kinematics(tool)
    estimators = [CommandedMotionEstimator(Kinematics(tool), DT, load_servo_model(), EncoderParams())
                  for _ in range(2)]
    for compensator in compensators:
        compensator.zero(np.zeros(6), np.array([0.0, 0.0, -9.81]))
    F_c, F_u, F_th, R, p_sensor, p_tcp = (np.zeros(6), np.zeros(6), np.zeros(6), np.eye(3), np.zeros(3),
                                          np.zeros(3))
    a, alpha, omega, g, q_ref, qd_ref = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(7),
                                         np.zeros(7))
    admittance_tick = admittances[1].bound_update(F_c, R, p_sensor, p_tcp, F_u, F_th)
    caps_tick = safeties[1].bound_limit_twist(admittances[1].twist, F_c, p_tcp)
    compensator_tick = compensators[1].bound_update(a, alpha, omega, g)
    estimator_tick = estimators[1].bound_update(q_ref, qd_ref)
    for k in range(400):
        F_c[:] = rng.normal(scale=[40, 40, 40, 3, 3, 3])
        F_u[:] = F_c + rng.normal(scale=0.5, size=6)
        F_th[:] = np.abs(rng.normal(scale=0.5, size=6))
        R[:] = pin.exp3(rng.normal(size=3))
        p_sensor[:], p_tcp[:] = rng.uniform(-0.7, 0.7, 3), rng.uniform(-0.7, 1.2, 3)
        a[:], alpha[:], omega[:] = rng.normal(scale=5, size=3), rng.normal(scale=20, size=3), rng.normal(size=3)
        g[:] = 9.81 * pin.exp3(rng.normal(size=3)) @ np.array([0.0, 0.0, -1.0])
        q_ref[:] = kinematics.home + rng.uniform(-0.5, 0.5, 7)
        qd_ref[:] = rng.normal(scale=0.5, size=7)
        q_measured, reading = q_ref + rng.normal(scale=1e-3, size=7), rng.normal(scale=[20] * 3 + [1] * 3)
        unbound = admittances[0].update(F_c, R, p_sensor, p_tcp, F_u, F_th)
        safeties[0].limit_twist(unbound, F_c, p_tcp)
        bound = admittance_tick()
        caps_tick()
        np.testing.assert_array_equal(bound, unbound)
        np.testing.assert_array_equal(admittances[1].filter_state, admittances[0].filter_state)
        assert safeties[1].take_events(k * DT) == safeties[0].take_events(k * DT)
        np.testing.assert_array_equal(compensator_tick(reading), compensators[0].update(reading, a, alpha, omega, g))
        for name in ("F_nc", "F_th", "F_c_unthresholded"):
            np.testing.assert_array_equal(getattr(compensators[1], name), getattr(compensators[0], name))
        estimators[0].update(q_measured, q_ref, qd_ref)
        estimator_tick(q_measured)
        for name in ("q", "qd", "qdd", "a_S", "alpha_S", "omega_S", "g_S", "R_world_sensor"):
            np.testing.assert_array_equal(getattr(estimators[1], name), getattr(estimators[0], name))
    assert any(e[0] == "limit" for e in safeties[0].take_events(1.0, final=True))  # the caps did bite
