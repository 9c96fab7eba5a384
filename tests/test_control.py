"""The controller's compiled stages one by one: admittance, safety caps, kinematic inversion, their helpers."""

import math

import numpy as np
import pinocchio as pin
import pytest

from wtp.control.admittance import Admittance, AdmittanceParams
from wtp.control.ik import DifferentialIK, IKParams
from wtp.jit import gram, matmul, matvec, quaternion_xyzw, rmatvec, smallest_eigenvalue
from wtp.jit import exp3, log3
from wtp.model.robot import Kinematics
from wtp.control.safety import SafetyMonitor, SafetyParams
from wtp.cell.sensor import NormalStream

DT = 0.002


@pytest.fixture(scope="module")
def kinematics(cylinder):
    return Kinematics(cylinder)


def random_rotation(rng, angle):
    axis = rng.normal(size=3)
    return pin.exp3(axis / np.linalg.norm(axis) * angle)


# --- admittance ------------------------------------------------------------------------


def test_admittance_is_the_exact_mass_damper_response_to_a_held_wrench():
    """Without the input filter, constant 10 N along x and 0.1 N m about z at the TCP:
    v(t) = F/D (1 - exp(-t D / Lambda)) to 1e-12."""
    params = AdmittanceParams(input_filter_hz=np.zeros(6))
    admittance = Admittance(params, DT)
    wrench = np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    for k in range(1, 201):
        twist = admittance.update(wrench, np.eye(3), np.zeros(3), np.zeros(3))
        t = k * DT
        expected = wrench / params.damping * (1.0 - np.exp(-t * params.damping / params.mass))
        np.testing.assert_allclose(twist, expected, rtol=0, atol=1e-12)


def test_admittance_moves_the_sensor_wrench_to_the_tcp_in_world_axes(rng):
    """The wrench at the TCP is R f and R tau + (p_S - p_tcp) x R f (no input filter)."""
    admittance = Admittance(AdmittanceParams(input_filter_hz=np.zeros(6)), DT)
    for _ in range(50):
        R = random_rotation(rng, rng.uniform(0, np.pi))
        F_S, p_S, p_tcp = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
        admittance.reset()
        admittance.update(F_S, R, p_S, p_tcp)
        f = R @ F_S[:3]
        np.testing.assert_allclose(admittance.wrench_tcp_W, np.concatenate([f, R @ F_S[3:] + np.cross(p_S - p_tcp, f)]),
                                   atol=1e-12)


def test_input_filter_is_the_butterworth_low_pass_before_the_mass_damper(rng):
    """A random wrench sequence, random cutoffs and a random orientation: the twist is scipy's exact ZOH
    discretisation of the 2nd-order Butterworth (world axes, at the sensor origin) followed by the
    mass-damper, to 1e-9; the gain at DC is 1 and a 3 Hz filter attenuates 20 Hz by (3/20)^2."""
    from scipy.signal import cont2discrete, lfilter

    for _ in range(5):
        cutoff = rng.uniform(1.0, 20.0, size=6)
        params = AdmittanceParams(input_filter_hz=cutoff)
        admittance = Admittance(params, DT)
        R = random_rotation(rng, rng.uniform(0, np.pi))
        F_S = rng.normal(size=(400, 6)) * [10, 10, 10, 0.5, 0.5, 0.5]
        twists = np.array([admittance.update(F, R, np.zeros(3), np.zeros(3)).copy() for F in F_S])
        world = np.concatenate([F_S[:, :3] @ R.T, F_S[:, 3:] @ R.T], axis=1)
        decay = np.exp(-DT * params.damping / params.mass)
        for i in range(6):
            w = 2 * np.pi * cutoff[i]
            num, den, _ = cont2discrete(([w * w], [1.0, 2 * np.sqrt(0.5) * w, w * w]), DT, method="zoh")
            num = np.ravel(num)
            assert num[0] == 0.0  # strictly proper: the ZOH sample k+1 depends on inputs up to k
            # the admittance uses the filter's state at the end of the tick (sample k+1) under input k
            y_next = lfilter(num[1:], den, world[:, i])
            expected = lfilter([(1 - decay[i]) / params.damping[i]], [1.0, -decay[i]], y_next)
            np.testing.assert_allclose(twists[:, i], expected, rtol=1e-9, atol=1e-12)
    filtered = Admittance(AdmittanceParams(input_filter_hz=[3.0] * 6), DT)
    for k in range(2000):
        filtered.update(np.ones(6), np.eye(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(filtered.filter_state[:, 0], 1.0, rtol=1e-9)
    filtered.reset()
    t = np.arange(5000) * DT
    out = []
    for tk in t:
        filtered.update(np.full(6, np.sin(2 * np.pi * 20 * tk)), np.eye(3), np.zeros(3), np.zeros(3))
        out.append(filtered.filter_state[0, 0])
    amplitude = np.max(np.abs(out[2500:]))
    assert amplitude == pytest.approx(1 / np.sqrt(1 + (20 / 3) ** 4), rel=0.02)


def test_deadband_acts_on_the_filtered_force_and_a_release_leaves_no_push():
    """Given the unthresholded estimate and the threshold, the admittance's force input is the filtered force
    soft-thresholded in sensor axes: a push held long enough gives (F - F_th) / D; a push that falls inside
    the deadband but not to zero is still filtered (the input decays smoothly); once the thresholded force
    is zero the input is exactly zero at that tick (the filter forgets), and the arm stops within a few
    admittance time constants."""
    from wtp.control.compensation import apply_deadband

    params = AdmittanceParams(input_filter_hz=[3.0] * 3 + [0.0] * 3)
    admittance = Admittance(params, DT)
    R = pin.exp3(np.array([0.3, -0.2, 0.5]))
    push = np.array([5.0, -3.0, 2.0, 0.0, 0.0, 0.0])
    threshold = np.array([1.0, 1.0, 1.0, 0.02, 0.02, 0.02])
    for _ in range(1500):
        twist = admittance.update(apply_deadband(push, threshold), R, np.zeros(3), np.zeros(3), push, threshold)
    expected_S = np.sign(push[:3]) * np.maximum(np.abs(push[:3]) - threshold[:3], 0)
    np.testing.assert_allclose(twist[:3], R @ expected_S / params.damping[:3], rtol=1e-6)
    lower = np.array([3.0, -2.0, 1.5, 0.0, 0.0, 0.0])  # x and y still outside the deadband
    admittance.update(apply_deadband(lower, threshold), R, np.zeros(3), np.zeros(3), lower, threshold)
    assert np.linalg.norm(admittance.wrench_tcp_W[:3]) > np.linalg.norm(R @ expected_S) - 0.1  # filtered: slow
    admittance.update(np.zeros(6), R, np.zeros(3), np.zeros(3), np.full(6, 0.5), threshold)  # inside: forgotten
    assert not admittance.wrench_tcp_W.any() and np.all(np.abs(admittance.filter_state[:3, 0]) < 1e-3)  # restarted
    for k in range(100):
        admittance.update(np.zeros(6), R, np.zeros(3), np.zeros(3), np.zeros(6), threshold)
    assert np.all(np.abs(admittance.twist) < 1e-12)


# --- safety caps -----------------------------------------------------------------------


def test_an_excessive_contact_wrench_holds_the_arm_and_is_reported_once():
    safety = SafetyMonitor(SafetyParams(contact_force_max_N=80.0), DT)
    events = []
    for k in range(3):
        twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        safety.limit_twist(twist, np.array([90.0, 0, 0, 0, 0, 0]), np.array([0.5, 0.0, 0.5]))
        assert not twist.any()
        events += safety.take_events(k * DT)
    events += safety.take_events(3 * DT, final=True)
    assert [code for _, code, _, _ in events] == ["wrench"] and "90.0 N" in events[0][2]
    assert events[0][3]["ticks"] == 3 and events[0][3]["peak"]["force_N"] == 90.0


def test_speed_caps_keep_the_direction():
    safety = SafetyMonitor(SafetyParams(tcp_speed_max_m_s=0.25, tcp_angular_speed_max_rad_s=1.5), DT)
    twist = np.array([0.3, 0.4, 0.0, 0.0, 2.0, 2.0])
    safety.limit_twist(twist, np.zeros(6), np.array([0.5, 0.0, 0.5]))
    np.testing.assert_allclose(twist[:3], np.array([0.6, 0.8, 0.0]) * 0.25, atol=1e-15)
    np.testing.assert_allclose(twist[3:], np.array([0.0, 1.0, 1.0]) / math.sqrt(2) * 1.5, atol=1e-15)
    assert [code for _, code, _, _ in safety.take_events(0.0, final=True)] == ["speed"]


def test_the_workspace_wall_stops_outward_motion_only():
    """The twist is cut at the wall; the event comes with the inversion's report (which may add its own stop)."""
    params = SafetyParams()
    safety = SafetyMonitor(params, DT)
    at_wall = np.array([0.5, 0.0, params.workspace_min_m[2] + 1e-5])
    outward = np.array([0.1, 0.0, -0.1, 0.0, 0.0, 0.0])
    safety.limit_twist(outward, np.zeros(6), at_wall)
    np.testing.assert_array_equal(outward, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert safety.take_events(0.0, final=True) == []
    safety.limit_twist(np.array([0.1, 0.0, -0.1, 0.0, 0.0, 0.0]), np.zeros(6), at_wall)
    safety.report_wall(False, at_wall)
    assert [code for _, code, _, _ in safety.take_events(0.0, final=True)] == ["workspace"]
    inward = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    safety.limit_twist(inward, np.zeros(6), at_wall)
    np.testing.assert_array_equal(inward, [0.0, 0.0, 0.1, 0.0, 0.0, 0.0])


# --- kinematic inversion ---------------------------------------------------------------


def test_inversion_far_from_limits_is_the_least_squares_solution_with_the_posture_pull(kinematics):
    """Away from limits and singularities: qd = J+ v + (I - J+ J) z with z = k (home - q), and J qd = v."""
    ik = DifferentialIK(kinematics, IKParams(), DT)
    q = kinematics.home + np.array([0.1, 0.1, -0.1, 0.1, 0.1, -0.1, 0.1])
    ik.reset(q)
    twist = np.array([0.02, -0.01, 0.015, 0.05, -0.02, 0.03])
    J = kinematics.jacobian(q, "tcp")
    z = IKParams().nullspace_gain * (kinematics.home - q)
    J_pinv = np.linalg.pinv(J)
    expected = J_pinv @ twist + (np.eye(7) - J_pinv @ J) @ z
    ik.qd[:] = expected  # already moving so: the acceleration limit does not bite
    qd = ik.step(twist)
    assert ik.min_singular_value > IKParams().singular_threshold and not ik.at_margin.any()
    np.testing.assert_allclose(qd, expected, atol=1e-9)
    np.testing.assert_allclose(ik.achieved_twist, twist, atol=1e-9)
    np.testing.assert_allclose(ik.q, q + DT * qd, atol=1e-12)


def braking_speeds(ik):
    """Per joint, the fastest speed towards each margin from which it can still stop there (from ik.q)."""
    room_up, room_down = np.maximum(ik.upper - ik.q, 0.0), np.maximum(ik.q - ik.lower, 0.0)
    return (np.minimum(np.sqrt(room_up * 2 * ik.brake), room_up / DT),
            np.minimum(np.sqrt(room_down * 2 * ik.brake), room_down / DT))


def test_random_twists_never_break_a_joint_limit(kinematics):
    """2000 ticks of random, often excessive twists, each held for 0.2 s so that the arm travels into its
    limits: every joint within its speed limit and within its acceleration limit unless a cap brakes it,
    never faster towards a margin than it can brake, never past a margin (before the final clamp)."""
    params = IKParams(tcp_speed_max_m_s=0.25, tcp_angular_speed_max_rad_s=1.5)
    ik = DifferentialIK(kinematics, params, DT)
    rng = np.random.default_rng(3)
    held = braked = 0
    for k in range(2000):
        if k % 100 == 0:
            twist = rng.normal(scale=[0.5, 0.5, 0.5, 2.0, 2.0, 2.0]) if k % 400 < 300 else np.zeros(6)
        q_before, qd_before = ik.q.copy(), ik.qd.copy()
        fastest_up, fastest_down = braking_speeds(ik)
        qd = ik.step(twist)
        assert np.all(np.abs(qd) <= ik.speed_max * (1 + 1e-12))
        within_step = np.abs(qd - qd_before) <= ik.velocity_step_max * (1 + 1e-9)
        assert np.all(within_step | (np.abs(qd) < np.abs(qd_before)))  # faster only when the caps brake
        braked += not within_step.all()
        assert np.all(qd <= fastest_up + 1e-12) and np.all(qd >= -fastest_down - 1e-12)
        unclamped = q_before + 0.5 * DT * (qd_before + qd)
        assert np.all(unclamped >= ik.lower - 1e-12) and np.all(unclamped <= ik.upper + 1e-12)
        assert np.linalg.norm(ik.achieved_twist[:3]) <= 0.25 + 1e-12
        assert np.linalg.norm(ik.achieved_twist[3:]) <= 1.5 + 1e-12
        held += bool(ik.at_margin.any())
    assert held > 50  # the margins were exercised, not just the speed limits
    assert braked < 100  # the acceleration limit held in all but a few capped ticks


def test_a_fast_twist_far_from_the_limits_is_scaled_not_held_at_a_margin(kinematics):
    """At home every joint is far from its limits: a twist too fast for the joints is scaled as a whole, and no
    joint reads as held at its margin (the margin check sees the scaled speeds)."""
    ik = DifferentialIK(kinematics, IKParams(), DT)
    twist = np.array([1.5, -1.0, 1.0, 3.0, 2.0, -3.0])
    ik.qd[:] = np.linalg.pinv(kinematics.jacobian(ik.q, "tcp")) @ twist * 0.05  # moving: the acceleration limit aside
    ik.step(twist)
    assert ik.speed_scale < 0.5
    assert not ik.at_margin.any()


def test_a_joint_driven_into_its_margin_stops_there_and_the_others_stay_free(kinematics):
    """Joint 2 pushed towards its upper margin: it brakes to a stop at the margin, while the other joints keep
    working at the twist."""
    ik = DifferentialIK(kinematics, IKParams(), DT)
    q = kinematics.home.copy()
    q[1] = ik.upper[1] - 0.05
    ik.reset(q)
    J = kinematics.jacobian(q, "tcp")
    twist = J @ np.eye(7)[1] * 0.5  # the TCP motion of joint 2 alone, at 0.5 rad/s
    flagged = False
    for _ in range(500):
        fastest_up, _ = braking_speeds(ik)
        ik.step(twist)
        assert ik.qd[1] <= fastest_up[1] + 1e-12
        flagged |= bool(ik.at_margin[1])
    assert flagged
    assert ik.upper[1] - ik.q[1] < 1e-3 and abs(ik.qd[1]) < 1e-3
    others = np.delete(ik.qd, 1)
    assert np.abs(others).max() > 0.01  # still moving to approach the twist without joint 2
    assert np.linalg.norm(ik.achieved_twist) > 0.01


def test_near_a_singularity_damping_bounds_the_joint_speeds(kinematics):
    """Elbow stretched (joint 4 near 0), a twist along the direction J cannot follow: damped least squares
    keeps |qd| <= |v| / (2 lambda_max) with no speed scaling; undamped it would need far more than the limits."""
    q = kinematics.home.copy()
    q[3] = 1e-4
    U, sigma, _ = np.linalg.svd(kinematics.jacobian(q, "tcp"))
    twist = 0.02 * U[:, -1]
    damped, undamped = (DifferentialIK(kinematics, IKParams(damping_max=d), DT) for d in (0.05, 1e-9))
    for ik in (damped, undamped):
        ik.reset(q)
        ik.step(twist)
    assert sigma[-1] < 1e-3 and damped.min_singular_value < IKParams().singular_threshold
    assert damped.speed_scale == 1.0 and np.linalg.norm(damped.qd) <= 0.02 / (2 * 0.05) + 1e-9
    assert undamped.speed_scale < 0.1  # the contrast: without damping the joints would run away
    for _ in range(100):
        qd = damped.step(twist)
        assert np.all(np.isfinite(qd)) and np.linalg.norm(qd) <= 0.02 / (2 * 0.05) + 1e-9


# --- helpers ---------------------------------------------------------------------------


def test_dense_products_and_the_smallest_eigenvalue(rng):
    for _ in range(200):
        A, B, x, y = rng.normal(size=(6, 7)), rng.normal(size=(7, 3)), rng.normal(size=7), rng.normal(size=6)
        np.testing.assert_allclose(matvec(A, x, np.empty(6)), A @ x, atol=1e-13)
        np.testing.assert_allclose(rmatvec(A, y, np.empty(7)), A.T @ y, atol=1e-13)
        np.testing.assert_allclose(matmul(A, B, np.empty((6, 3))), A @ B, atol=1e-13)
        S = gram(A, np.empty((6, 6)))
        np.testing.assert_allclose(S, A @ A.T, atol=1e-13)
        assert smallest_eigenvalue(S, np.empty((6, 6))) == pytest.approx(np.linalg.eigvalsh(S)[0], abs=1e-12)
    A[:, 6] = A[:, 5]  # rank-deficient rows: an eigenvalue of A A^T near 0
    A[5] = A[4]
    S = gram(A, np.empty((6, 6)))
    assert abs(smallest_eigenvalue(S, np.empty((6, 6)))) < 1e-12


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.3, 2.0, 3.0, math.pi - 1.01e-3, math.pi - 1e-3,
                                   math.pi - 2e-4, math.pi - 1.01e-4, math.pi - 1e-6, math.pi])
def test_rotations_agree_with_pinocchio(rng, angle):
    for _ in range(100):
        R = random_rotation(rng, angle)
        w = pin.log3(R)
        np.testing.assert_allclose(exp3(w), pin.exp3(w), atol=1e-14)
        np.testing.assert_allclose(log3(R), w, atol=1e-10)
        np.testing.assert_allclose(quaternion_xyzw(R, np.empty(4)), pin.Quaternion(R).coeffs(), atol=1e-15)


def test_block_drawn_normals_are_the_generators_own_sequence():
    one_by_one, blocks = np.random.default_rng(5), NormalStream(np.random.default_rng(5), 6, block=100)
    for _ in range(250):
        np.testing.assert_array_equal(blocks.draw(), one_by_one.standard_normal(6))
