"""The servo model (wtp.control.servo_model), its identification, and the command-based motion estimate.

Oracle: the simulator's true joint accelerations (MjData.qacc) and sensor-frame motion (Truth).
"""

import math

import numpy as np
import pytest

from wtp.calibration.servo import identify_cell_servo, servo_excitation
from wtp.cell.motions import JointSinusoids, record_motion
from wtp.cell.sim import Cell, SimParams
from wtp.control.estimation import CommandedMotionEstimator, KalmanMotionEstimator
from wtp.control.servo_model import ServoModel, load_servo_model, simulate_servo
from wtp.errors import ConfigError
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool


def test_discretisation_is_exact_for_the_hermite_reference():
    """One tick of Phi, Gamma equals a fine integration of q'' = w^2 (u - q) - 2 z w q' under the cubic Hermite u."""
    model, dt = ServoModel(42.0, 0.8), 0.002
    Phi, Gamma = model.discrete(dt)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, knots = rng.normal(size=2), rng.normal(size=4)
        q0, v0, q1, v1 = knots
        q, qd, n = x[0], x[1], 20000
        h = dt / n
        for i in range(n):  # midpoint (RK2) integration
            def f(s, q, qd):
                u = ((2 * s**3 - 3 * s**2 + 1) * q0 + dt * (s**3 - 2 * s**2 + s) * v0 + (3 * s**2 - 2 * s**3) * q1
                     + dt * (s**3 - s**2) * v1)
                return qd, model.omega**2 * (u - q) - 2 * model.damping_ratio * model.omega * qd
            dq, dqd = f(i / n, q, qd)
            dq2, dqd2 = f((i + 0.5) / n, q + 0.5 * h * dq, qd + 0.5 * h * dqd)
            q, qd = q + h * dq2, qd + h * dqd2
        np.testing.assert_allclose(Phi @ x + Gamma @ knots, [q, qd], rtol=1e-6, atol=1e-8)


def test_identification_from_data_matches_the_shipped_model():
    """Identified again on another tool and seed, the servo model agrees with robots/lwr4plus/servo.toml
    within 1 %; the fit's position residual is near the encoders' resolution."""
    shipped = load_servo_model()
    cell = Cell(load_tool("hollow_cylinder"), SimParams(seed=21))
    model, residual = identify_cell_servo(cell, cell.home, duration_s=1.5, seed=4)
    assert model.natural_hz == pytest.approx(shipped.natural_hz, rel=0.01)
    assert model.damping_ratio == pytest.approx(shipped.damping_ratio, rel=0.01)
    assert residual < 3e-6


def test_model_acceleration_matches_the_true_joint_accelerations():
    """Driven by a multisine reference (0.7-31 Hz, another seed than the identification's), the shipped
    model's joint accelerations match the simulator's within 0.5 % RMS, where the servo's nominal
    design (continuous 50 Hz, critically damped: what one would read off the simulator) is off by > 3 %."""
    cell = Cell(load_tool("zoo/hand_tool_2k35"), SimParams(seed=2))
    dt = cell.params.control_dt
    q_ref, qd_ref = servo_excitation(cell.home, dt, duration_s=1.2, seed=9)
    n = q_ref.shape[0]
    qacc = np.zeros((n, 7))
    cell.reset(cell.home)
    for k in range(1, n):
        cell.set_reference(q_ref[k], qd_ref[k])
        cell.step()
        qacc[k] = cell.data.qacc[:7]
    size = np.sqrt(np.mean(qacc ** 2))
    errors = {}
    for name, model in (("identified", load_servo_model()), ("nominal", ServoModel(50.0, 1.0))):
        _, _, qdd = simulate_servo(model, dt, q_ref, qd_ref)
        errors[name] = np.sqrt(np.mean((qdd - qacc)[1:] ** 2)) / size
    print(errors)
    assert errors["identified"] < 0.005 and errors["nominal"] > 0.03


def test_commanded_estimate_beats_the_kalman_filter_against_the_truth():
    """Along brisk sinusoids with the default encoders, the command-based estimate of the sensor frame's
    linear and angular acceleration is at least 2x closer to the truth than the Kalman filter's (what is
    left is mostly the encoders' quantisation through the residual filter)."""
    tool = load_tool("zoo/hand_tool_2k35")
    cell = Cell(tool, SimParams(seed=5))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits), duration_s=1.2)
    kin = Kinematics(tool)
    kalman = KalmanMotionEstimator(kin, run.dt)
    commanded = CommandedMotionEstimator(kin, run.dt, load_servo_model())
    kalman.reset(run.q_measured[0])
    commanded.reset(run.q_measured[0])
    err = {"kalman": [], "command": []}
    for k in range(run.q_ref.shape[0]):
        kalman.update(run.q_measured[k])
        commanded.update(run.q_measured[k], run.q_ref[k], run.qd_ref[k])
        for name, est in (("kalman", kalman), ("command", commanded)):
            err[name].append(np.concatenate([est.a_S - run.a_S[k], est.alpha_S - run.alpha_S[k]]))
    rms = {k: np.sqrt(np.mean(np.square(v)[run.rest_ticks + 50:], axis=0)) for k, v in err.items()}
    print({k: np.round(v, 4) for k, v in rms.items()})
    assert np.linalg.norm(rms["command"][:3]) < 0.5 * np.linalg.norm(rms["kalman"][:3])
    assert np.linalg.norm(rms["command"][3:]) < 0.5 * np.linalg.norm(rms["kalman"][3:])


def test_commanded_estimator_response_is_flat_where_the_kalman_filter_overshoots():
    """The joint acceleration estimate's gain to a reference sinusoid through the model is 1 (within 0.5 %,
    phase within 1 deg) from 1 to 30 Hz; the Kalman filter's is > 1.2 at 20 Hz."""
    kin = Kinematics(load_tool("gripper"))
    model, dt = load_servo_model(), 0.002
    estimator = CommandedMotionEstimator(kin, dt, model)
    for f in (1.0, 5.0, 12.0, 20.0, 30.0):
        w, n = 2 * math.pi * f, 3000
        t = np.arange(n) * dt
        q_ref = kin.home + 1e-3 * np.sin(w * t)[:, None] * np.ones(7)
        qd_ref = 1e-3 * w * np.cos(w * t)[:, None] * np.ones(7)
        q_true, _, qdd_true = simulate_servo(model, dt, q_ref, qd_ref)
        estimator.reset(kin.home)
        qdd = np.zeros(n)
        for k in range(n):
            estimator.update(q_true[k], q_ref[k], qd_ref[k])
            qdd[k] = estimator.qdd[0]
        b = np.exp(-1j * w * t[1000:])
        gain = (qdd[1000:] * b).sum() / (qdd_true[1000:, 0] * b).sum()
        assert abs(abs(gain) - 1) < 0.005 and abs(np.angle(gain, deg=True)) < 1.0, (f, gain)
    assert abs(KalmanMotionEstimator(kin, dt).acceleration_response(20.0)) > 1.2


def test_bad_servo_model_file_names_the_key(tmp_path):
    """A servo file with a bad value is one ConfigError naming the file and the key."""
    path = tmp_path / "servo.toml"
    path.write_text("natural_hz = -3.0\ndamping_ratio = 1.0\n")
    with pytest.raises(ConfigError, match="natural_hz"):
        load_servo_model(path)
    path.write_text("natural_hz = 60.0\n")
    with pytest.raises(ConfigError, match="damping_ratio"):
        load_servo_model(path)
