"""The controller's compiled stages one by one: admittance, safety caps, kinematic inversion, their helpers."""

import math

import numpy as np
import pinocchio as pin
import pytest

from wtp.admittance import Admittance, AdmittanceParams
from wtp.ik import DifferentialIK, IKParams
from wtp.jit import gram, matmul, matvec, quaternion_xyzw, rmatvec, smallest_eigenvalue
from wtp.operator import _exp3, _log3
from wtp.robot import Kinematics
from wtp.safety import SafetyMonitor, SafetyParams
from wtp.sensor import NormalStream

DT = 0.002


@pytest.fixture(scope="module")
def kinematics(cylinder):
    return Kinematics(cylinder)


def random_rotation(rng, angle):
    axis = rng.normal(size=3)
    return pin.exp3(axis / np.linalg.norm(axis) * angle)


# --- admittance ------------------------------------------------------------------------


def test_admittance_is_the_exact_mass_damper_response_to_a_held_wrench():
    """Constant 10 N along x and 0.1 N m about z at the TCP: v(t) = F/D (1 - exp(-t D / Lambda)) to 1e-12."""
    params = AdmittanceParams()
    admittance = Admittance(params, DT)
    wrench = np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    for k in range(1, 201):
        twist = admittance.update(wrench, np.eye(3), np.zeros(3), np.zeros(3))
        t = k * DT
        expected = wrench / params.damping * (1.0 - np.exp(-t * params.damping / params.mass))
        np.testing.assert_allclose(twist, expected, rtol=0, atol=1e-12)


def test_admittance_moves_the_sensor_wrench_to_the_tcp_in_world_axes(rng):
    """The wrench at the TCP is R f and R tau + (p_S - p_tcp) x R f."""
    admittance = Admittance(AdmittanceParams(), DT)
    for _ in range(50):
        R = random_rotation(rng, rng.uniform(0, np.pi))
        F_S, p_S, p_tcp = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
        admittance.reset()
        admittance.update(F_S, R, p_S, p_tcp)
        f = R @ F_S[:3]
        np.testing.assert_allclose(admittance.wrench_tcp_W, np.concatenate([f, R @ F_S[3:] + np.cross(p_S - p_tcp, f)]),
                                   atol=1e-12)


# --- safety caps -----------------------------------------------------------------------


def test_an_excessive_contact_wrench_holds_the_arm_and_is_reported_once():
    safety = SafetyMonitor(SafetyParams(contact_force_max_N=80.0), DT)
    for _ in range(3):
        twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        safety.limit_twist(twist, np.array([90.0, 0, 0, 0, 0, 0]), np.array([0.5, 0.0, 0.5]))
        assert not twist.any()
    events = safety.take_events()
    assert [code for _, code, _ in events] == ["wrench"] and "90.0 N" in events[0][2]


def test_speed_caps_keep_the_direction():
    safety = SafetyMonitor(SafetyParams(tcp_speed_max_m_s=0.25, tcp_angular_speed_max_rad_s=1.5), DT)
    twist = np.array([0.3, 0.4, 0.0, 0.0, 2.0, 2.0])
    safety.limit_twist(twist, np.zeros(6), np.array([0.5, 0.0, 0.5]))
    np.testing.assert_allclose(twist[:3], np.array([0.6, 0.8, 0.0]) * 0.25, atol=1e-15)
    np.testing.assert_allclose(twist[3:], np.array([0.0, 1.0, 1.0]) / math.sqrt(2) * 1.5, atol=1e-15)
    assert [code for _, code, _ in safety.take_events()] == ["speed"]


def test_the_workspace_wall_stops_outward_motion_only():
    params = SafetyParams()
    safety = SafetyMonitor(params, DT)
    at_wall = np.array([0.5, 0.0, params.workspace_min_m[2] + 1e-5])
    outward = np.array([0.1, 0.0, -0.1, 0.0, 0.0, 0.0])
    safety.limit_twist(outward, np.zeros(6), at_wall)
    np.testing.assert_array_equal(outward, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert [code for _, code, _ in safety.take_events()] == ["workspace"]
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


def test_random_twists_never_break_a_joint_limit(kinematics):
    """2000 ticks of random, often excessive twists: speed, acceleration and position margins all hold."""
    params = IKParams(tcp_speed_max_m_s=0.25, tcp_angular_speed_max_rad_s=1.5)
    ik = DifferentialIK(kinematics, params, DT)
    rng = np.random.default_rng(3)
    previous = ik.qd.copy()
    for k in range(2000):
        twist = rng.normal(scale=[0.5, 0.5, 0.5, 2.0, 2.0, 2.0]) if k % 200 < 150 else np.zeros(6)
        qd = ik.step(twist)
        assert np.all(np.abs(qd) <= ik.speed_max * (1 + 1e-12))
        assert np.all(np.abs(qd - previous) <= ik.velocity_step_max * (1 + 1e-9))
        assert np.all(ik.q >= ik.lower) and np.all(ik.q <= ik.upper)
        assert np.linalg.norm(ik.achieved_twist[:3]) <= 0.25 + 1e-12
        assert np.linalg.norm(ik.achieved_twist[3:]) <= 1.5 + 1e-12
        previous = qd.copy()


def test_a_joint_driven_into_its_margin_stops_there_and_the_others_stay_free(kinematics):
    """Joint 2 pushed towards its upper margin: it brakes to a stop at the margin, the rest still moves."""
    ik = DifferentialIK(kinematics, IKParams(), DT)
    q = kinematics.home.copy()
    q[1] = ik.upper[1] - 0.05
    ik.reset(q)
    J = kinematics.jacobian(q, "tcp")
    twist = J @ np.eye(7)[1] * 0.5  # the TCP motion of joint 2 alone, at 0.5 rad/s
    flagged = False
    for _ in range(500):
        kinematics.update(ik.q)
        ik.step(twist)
        flagged |= bool(ik.at_margin[1])
        assert ik.q[1] <= ik.upper[1]
    assert flagged
    assert ik.upper[1] - ik.q[1] < 1e-3 and abs(ik.qd[1]) < 1e-3


def test_near_a_singularity_the_inversion_stays_bounded(kinematics):
    """Elbow stretched (joint 4 at 0): damping keeps every joint within its speed limit."""
    ik = DifferentialIK(kinematics, IKParams(), DT)
    q = kinematics.home.copy()
    q[3] = 1e-4
    ik.reset(q)
    for _ in range(100):
        qd = ik.step(np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]))
        assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= ik.speed_max * (1 + 1e-12))
    assert ik.min_singular_value < IKParams().singular_threshold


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


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.3, 2.0, math.pi - 1e-3, math.pi - 1e-6])
def test_rotations_agree_with_pinocchio(rng, angle):
    for _ in range(100):
        R = random_rotation(rng, angle)
        w = pin.log3(R)
        np.testing.assert_allclose(_exp3(w), pin.exp3(w), atol=1e-14)
        np.testing.assert_allclose(_log3(R), w, atol=1e-7 if angle > 3 else 1e-12)
        np.testing.assert_allclose(quaternion_xyzw(R, np.empty(4)), pin.Quaternion(R).coeffs(), atol=1e-15)


def test_block_drawn_normals_are_the_generators_own_sequence():
    one_by_one, blocks = np.random.default_rng(5), NormalStream(np.random.default_rng(5), 6, block=100)
    for _ in range(250):
        np.testing.assert_array_equal(blocks.draw(), one_by_one.standard_normal(6))
