"""Motion estimation of the sensor frame (wtp.control.estimation): the Kalman filter's properties, both sources against the truth."""

import tracemalloc

import numpy as np
import pytest
from scipy.linalg import expm

from wtp.bench.__main__ import estimation
from wtp.cell.motions import JointSinusoids, record_motion, rms_norm
from wtp.control.estimation import (
    DEFAULT_ORDER,
    DEFAULT_PROCESS_PSD,
    EstimationError,
    KalmanMotionEstimator,
    MotionSource,
    ReferenceMotion,
    encoder_measurement_variance,
    steady_state_filter,
)
from wtp.model.robot import Kinematics
from wtp.cell.sensor import EncoderParams
from wtp.cell.sim import Cell, SimParams

DT = 0.002
RESOLUTION = EncoderParams().resolution_rad


@pytest.fixture(scope="module")
def kinematics(cylinder):
    return Kinematics(cylinder)


def quantised(q, resolution=RESOLUTION):
    return np.round(q / resolution) * resolution


def discretised_model(order, dt, psd):
    """F and Q of a chain of `order` integrators driven by white noise of PSD psd, by Van Loan's matrix exponential."""
    A = np.diag(np.ones(order - 1), 1)
    G = np.zeros((order, 1))
    G[-1, 0] = 1.0
    M = np.block([[-A, psd * G @ G.T], [np.zeros((order, order)), A.T]]) * dt
    E = expm(M)
    F = E[order:, order:].T
    return F, F @ E[:order, order:]


@pytest.mark.parametrize("order", [3, 4])
def test_gain_is_the_limit_of_the_time_varying_filter(order):
    """The steady-state gain is the limit of the time-varying Kalman filter on the same model (built independently)."""
    psd, variance = (30.0 if order == 3 else 5e4), 1e-12 / 12
    transition, gain, posterior = steady_state_filter(DT, psd, variance, order)
    F, Q = discretised_model(order, DT, psd)
    P = np.eye(order)
    for _ in range(5000):
        P = F @ P @ F.T + Q
        K = P[:, 0] / (P[0, 0] + variance)
        P = P - np.outer(K, P[0])
    np.testing.assert_allclose(gain, K, rtol=1e-6)
    np.testing.assert_allclose(posterior, P, rtol=1e-5, atol=1e-30)
    np.testing.assert_allclose(transition[:, :order], (np.eye(order) - np.outer(K, np.eye(order)[0])) @ F, rtol=1e-6,
                               atol=1e-12)
    # With a fixed lag the newest block is still the filter: same gain.
    _, delayed_gain, _ = steady_state_filter(DT, psd, variance, order, delay_ticks=3)
    np.testing.assert_allclose(delayed_gain[:order], gain, rtol=1e-6)


def test_default_filter_estimates_acceleration_without_lag(kinematics):
    """The default (white-snap) filter's acceleration estimate has < 0.05 ms lag and < 0.5 % gain error at 1 Hz; the white-jerk one lags ~2 ms."""
    default = KalmanMotionEstimator(kinematics, DT)
    assert (default.order, default.process_psd) == (DEFAULT_ORDER, DEFAULT_PROCESS_PSD)
    response = default.acceleration_response(1.0)
    assert abs(abs(response) - 1.0) < 5e-3
    assert abs(np.angle(response) / (2 * np.pi)) < 0.05e-3
    white_jerk = KalmanMotionEstimator(kinematics, DT, order=3, process_psd=30.0)
    lag = -np.angle(white_jerk.acceleration_response(1.0)) / (2 * np.pi)
    assert 1.5e-3 < lag < 3e-3
    delayed = KalmanMotionEstimator(kinematics, DT, delay_ticks=2)
    lag = -np.angle(delayed.acceleration_response(1.0)) / (2 * np.pi)
    assert delayed.delay_s == pytest.approx(0.004) and lag == pytest.approx(0.004, abs=5e-5)


@pytest.mark.parametrize("encoder", [EncoderParams(), EncoderParams.ideal()], ids=["1e-6 rad", "ideal"])
def test_constant_joint_velocity_gives_zero_joint_acceleration(encoder, kinematics):
    """At constant joint velocities, after 0.2 s qd is the velocity and qdd ~ 0; a_S is then the centripetal acceleration of that motion."""
    estimator = KalmanMotionEstimator(kinematics, DT, encoder)
    reference = ReferenceMotion(kinematics)
    velocity = np.array([0.5123, -0.3311, 0.4217, 0.2459, -0.6173, 0.5531, 1.0307])
    q0 = kinematics.home
    estimator.reset(q0)
    qdd, qd_error, a_error = [], [], []
    for k in range(1, 400):
        q = q0 + velocity * k * DT
        estimator.update(quantised(q, encoder.resolution_rad) if encoder.resolution_rad else q)
        if k * DT > 0.2:
            reference.update(q, velocity, np.zeros(7))
            qdd.append(estimator.qdd.copy())
            qd_error.append(estimator.qd - velocity)
            a_error.append(estimator.a_S - reference.a_S)
    assert np.linalg.norm(reference.a_S) > 0.2  # the centripetal part is not trivially zero
    # Quantisation noise alone: qdd ~0.04 rad/s^2 RMS per joint for 1e-6 rad steps (wtp/control/estimation.md).
    tolerance = 1e-6 if encoder.resolution_rad == 0 else 0.06
    assert np.sqrt(np.mean(np.square(qdd))) < tolerance
    assert np.abs(qd_error).max() < (1e-9 if encoder.resolution_rad == 0 else 5e-4)
    assert rms_norm(np.array(a_error)) < (1e-6 if encoder.resolution_rad == 0 else 0.06)


def test_stationary_arm_gives_no_motion_and_gravity_in_sensor_axes(cylinder, kinematics):
    """An arm at rest (quantised encoders): a, alpha, omega are 0 and g_S = R^T g, as the simulator's truth says."""
    cell = Cell(cylinder, SimParams(seed=1))
    q = np.clip(cell.home + np.array([0.4, 0.3, -0.6, 0.2, 0.9, -0.5, 1.1]), cell.limits.position_lower,
                cell.limits.position_upper)
    cell.reset(q)
    estimator = KalmanMotionEstimator(kinematics, DT)
    estimator.reset(cell.q_measured)
    for _ in range(100):
        cell.set_reference(q)
        cell.step()
        estimator.update(cell.q_measured)
    for buffer in (estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.qd, estimator.qdd):
        np.testing.assert_allclose(buffer, 0.0, atol=1e-6)
    np.testing.assert_allclose(estimator.g_S, cell.truth.g_S, atol=1e-5)
    R, _ = kinematics.frame_pose(estimator.q, "ft_sensor")
    np.testing.assert_allclose(estimator.g_S, R.T @ [0.0, 0.0, -9.81], atol=1e-12)
    np.testing.assert_allclose(estimator.R_world_sensor, R, atol=1e-12)


def _errors_against_truth(source, run, update):
    """RMS errors of a source's a, alpha, omega, g against a recording's truth, updating it per tick with update(k)."""
    errors = {key: np.zeros((len(run.q_ref), 3)) for key in ("a", "alpha", "omega", "g")}
    for k in range(len(run.q_ref)):
        update(k)
        errors["a"][k] = source.a_S - run.a_S[k]
        errors["alpha"][k] = source.alpha_S - run.alpha_S[k]
        errors["omega"][k] = source.omega_S - run.omega_S[k]
        errors["g"][k] = source.g_S - run.g_S[k]
    return {key: rms_norm(value) for key, value in errors.items()}


def test_kalman_estimate_against_the_truth_on_a_brisk_motion(cylinder, kinematics):
    """On 1 s of brisk sinusoids (to 19 m/s^2, 25 rad/s^2), from 1e-6 rad encoders: RMS a < 0.1 m/s^2, alpha < 0.25 rad/s^2.

    Measured: a 0.06 m/s^2, alpha 0.12 rad/s^2 (encoder quantisation dominates: with ideal
    encoders a ~0.01). omega: the simulator moves positions with each 1 ms step's end velocity,
    half a step ahead of the velocity it reports: ~physics_dt / 2 * alpha = 0.01 rad/s.
    The commanded reference is printed for comparison: it is only as good as the servo's tracking.
    """
    cell = Cell(cylinder, SimParams(seed=3))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits), duration_s=1.0)
    kalman = KalmanMotionEstimator(kinematics, DT, cell.params.encoder)
    kalman.reset(run.q_measured[0])
    rms = _errors_against_truth(kalman, run, lambda k: kalman.update(run.q_measured[k]))
    reference = ReferenceMotion(kinematics)
    rms_reference = _errors_against_truth(
        reference, run, lambda k: reference.update(run.q_ref[k], run.qd_ref[k], run.qdd_ref[k]))
    for name, r in (("kalman", rms), ("commanded reference", rms_reference)):
        print(f"\n{name}: RMS error a {r['a']:.4f} m/s^2, alpha {r['alpha']:.4f} rad/s^2, "
              f"omega {r['omega']:.4f} rad/s, g {r['g']:.2e} m/s^2")
    assert rms["a"] < 0.1 and rms["alpha"] < 0.25 and rms["omega"] < 0.015 and rms["g"] < 1e-4


def test_reference_motion_of_the_true_joint_motion_is_the_true_sensor_motion(cylinder, kinematics):
    """ReferenceMotion fed the simulator's own q, qd, qdd gives its sensor-frame a, alpha, omega, g (1e-9): frames and signs."""
    cell = Cell(cylinder, SimParams(seed=5))
    assert cell.model.nv == 7  # qacc is the seven joints'
    motion = JointSinusoids(cell.home, cell.limits)
    reference = ReferenceMotion(kinematics)
    worst = 0.0
    for k in range(400):
        q, qd, _ = motion((k + 1) * DT)
        cell.set_reference(q, qd)
        cell.step()
        t = cell.truth
        reference.update(t.q, t.qd, cell.data.qacc)
        for mine, truth in ((reference.a_S, t.a_S), (reference.alpha_S, t.alpha_S),
                            (reference.omega_S, t.omega_S), (reference.g_S, t.g_S)):
            worst = max(worst, float(np.abs(mine - truth).max()))
    assert np.abs(cell.truth.a_S).max() > 1.0 and np.abs(cell.truth.alpha_S).max() > 1.0
    assert worst < 1e-9


def test_delayed_output_describes_the_instant_delay_ticks_ago(cylinder, kinematics):
    """With delay_ticks = 2 the outputs match the truth of 2 ticks earlier better than the undelayed filter matches the present."""
    cell = Cell(cylinder, SimParams(seed=4))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits), duration_s=1.0)
    delayed = KalmanMotionEstimator(kinematics, DT, delay_ticks=2)
    now = KalmanMotionEstimator(kinematics, DT)
    for estimator in (delayed, now):
        estimator.reset(run.q_measured[0])
    errors_delayed, errors_now = [], []
    for k in range(len(run.q_ref)):
        delayed.update(run.q_measured[k])
        now.update(run.q_measured[k])
        if k >= 2:
            errors_delayed.append(delayed.a_S - run.a_S[k - 2])
            errors_now.append(now.a_S - run.a_S[k])
    assert rms_norm(np.array(errors_delayed)) < 0.8 * rms_norm(np.array(errors_now))


def test_reset_restarts_the_filter_exactly(kinematics):
    """After reset(q) the estimator is at rest at q and then reproduces a fresh estimator's outputs bit for bit."""
    motion = JointSinusoids(kinematics.home, kinematics.limits)
    readings = [quantised(motion((k + 1) * DT)[0]) for k in range(300)]
    used = KalmanMotionEstimator(kinematics, DT)
    for q in readings[:200]:
        used.update(q)
    used.reset(readings[0])
    np.testing.assert_array_equal(used.q, readings[0])
    for buffer in (used.qd, used.qdd, used.a_S, used.alpha_S, used.omega_S):
        np.testing.assert_array_equal(buffer, 0.0)
    fresh = KalmanMotionEstimator(kinematics, DT)
    fresh.reset(readings[0])
    for q in readings:
        used.update(q)
        fresh.update(q)
        for name in ("q", "qd", "qdd", "a_S", "alpha_S", "omega_S", "g_S"):
            np.testing.assert_array_equal(getattr(used, name), getattr(fresh, name))


def test_buffers_are_reused_and_updates_do_not_allocate(kinematics):
    """update() refills the same arrays every tick and leaves no memory behind (tracemalloc)."""
    kalman, reference = KalmanMotionEstimator(kinematics, DT), ReferenceMotion(kinematics)
    assert isinstance(kalman, MotionSource) and isinstance(reference, MotionSource)
    motion = JointSinusoids(kinematics.home, kinematics.limits)
    samples = [motion((k + 1) * DT) for k in range(600)]
    names = ("q", "qd", "qdd", "a_S", "alpha_S", "omega_S", "g_S", "R_world_sensor")
    for source in (kalman, reference):
        before = {name: getattr(source, name) for name in names}
        update = (lambda s: kalman.update(s[0])) if source is kalman else (lambda s: reference.update(*s))
        for s in samples[:100]:
            update(s)
        tracemalloc.start()
        snapshot_before = tracemalloc.take_snapshot()
        for s in samples[100:]:
            update(s)
        snapshot_after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        grown = sum(stat.size_diff for stat in snapshot_after.compare_to(snapshot_before, "filename")
                    if "estimation" in str(stat.traceback))
        assert grown < 1024
        for name in names:
            assert getattr(source, name) is before[name]
        assert np.any(source.a_S != 0.0)


def test_bad_settings_are_refused(kinematics):
    """Unknown order, non-positive noise, an odd delay, a wrong shape or frame raise EstimationError."""
    for kwargs in ({"order": 2}, {"process_psd": 0.0}, {"measurement_variance": -1.0}, {"delay_ticks": -1},
                   {"delay_ticks": 1.5}, {"frame": "nowhere"}):
        with pytest.raises(EstimationError):
            KalmanMotionEstimator(kinematics, DT, **kwargs)
    with pytest.raises(EstimationError):
        KalmanMotionEstimator(kinematics, DT).reset(np.zeros(6))
    assert encoder_measurement_variance(EncoderParams(resolution_rad=1e-6, noise_std_rad=2e-6)) == pytest.approx(
        1e-12 / 12 + 4e-12)
    assert encoder_measurement_variance(EncoderParams.ideal()) > 0


def test_default_tuning_is_near_the_best_of_the_sweep():
    """On the sweep against the truth (python -m wtp.bench estimation, reduced), the default filter is within 10 % of the best on each motion.

    Prints the sweep: RMS contact-wrench error of full compensation per filter and motion.
    """
    sweep = ((3, (10.0, 30.0)), (4, (1e4, DEFAULT_PROCESS_PSD, 1e5, 3e5)))
    rows = estimation("gripper", seed=0, sweep=sweep)
    default = next(r for r in rows if r["order"] == DEFAULT_ORDER and r["process_psd"] == DEFAULT_PROCESS_PSD)
    for motion in ("sines 2 rad/s", "sines 0.6 rad/s", "jerk-limited"):
        for axis in (0, 1):
            best = min(r[motion][axis] for r in rows)
            assert default[motion][axis] <= 1.10 * best, (motion, axis, default[motion], best)
