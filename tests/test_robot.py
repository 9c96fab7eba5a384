"""The robot model: MJCF kinematics and limits, and Pinocchio built from it agreeing with MuJoCo."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from wtp.model.robot import Kinematics, compile_cell
from wtp.names import FRAME_NAMES, JOINT_NAMES

DATASHEET_POSITION_DEG = [170, 120, 170, 120, 170, 120, 170]
DATASHEET_VELOCITY_DEG_S = [110, 110, 128, 128, 204, 184, 184]
DATASHEET_TORQUE_NM = [176, 176, 100, 100, 100, 38, 38]


def test_flange_height_at_zero():
    """At q = 0 the arm points straight up and the flange is 1.1785 m above the mounting face."""
    model = compile_cell(None)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    flange = data.site("flange")
    np.testing.assert_allclose(flange.xpos, [0, 0, 1.1785], atol=1e-3)
    np.testing.assert_allclose(flange.xmat.reshape(3, 3), np.eye(3), atol=1e-12)


def test_joint_names_and_datasheet_limits():
    """joint1..joint7 exist with the data sheet's position, velocity and torque limits."""
    kin = Kinematics(None)
    assert tuple(kin.mj_model.joint(i).name for i in range(7)) == JOINT_NAMES
    np.testing.assert_allclose(np.degrees(kin.limits.position_upper), DATASHEET_POSITION_DEG, atol=1e-4)
    np.testing.assert_allclose(np.degrees(kin.limits.position_lower), -np.array(DATASHEET_POSITION_DEG), atol=1e-4)
    np.testing.assert_allclose(np.degrees(kin.limits.velocity), DATASHEET_VELOCITY_DEG_S, atol=1e-4)
    np.testing.assert_allclose(kin.limits.torque, DATASHEET_TORQUE_NM)
    assert np.all(kin.limits.acceleration > 0) and np.all(kin.limits.jerk > 0)


def test_home_is_in_front_wrist_down_and_not_singular():
    """`home` puts the tool in front of the robot (+x), the flange z axis pointing down, away from singularities."""
    kin = Kinematics(None)
    R, p = kin.frame_pose(kin.home, "flange")
    assert p[0] > 0.4 and abs(p[1]) < 1e-6 and 0.2 < p[2] < 0.6
    assert R[:, 2] @ np.array([0, 0, -1]) > 0.999
    singular_values = np.linalg.svd(kin.jacobian(kin.home, "tcp"), compute_uv=False)
    assert singular_values[-1] > 0.05


def test_mujoco_and_pinocchio_agree(any_tool):
    """At 100 random configurations MuJoCo and Pinocchio agree on every frame (1e-9) and on gravity torques (1e-6 N m)."""
    kin = Kinematics(any_tool)
    model = kin.mj_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(kin.limits.position_lower, kin.limits.position_upper)
        data.qpos[:] = q
        data.qvel[:] = 0
        mujoco.mj_forward(model, data)
        kin.update(q)
        for frame in FRAME_NAMES:
            R, p = kin.pose(frame)
            site = data.site(frame)
            assert np.linalg.norm(p - site.xpos) < 1e-9, frame
            assert np.linalg.norm(pin.log3(R.T @ site.xmat.reshape(3, 3))) < 1e-9, frame
        np.testing.assert_allclose(kin.gravity_torques(q), data.qfrc_bias, atol=1e-6)


def test_pinocchio_jacobian_matches_finite_differences(gripper):
    """The TCP's world-aligned Jacobian equals central finite differences of forward kinematics."""
    kin = Kinematics(gripper)
    q = kin.home + 0.1
    J = kin.jacobian(q, "tcp")
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        Rp, pp = kin.frame_pose(q + dq, "tcp")
        Rm, pm = kin.frame_pose(q - dq, "tcp")
        np.testing.assert_allclose((pp - pm) / (2 * eps), J[:3, i], atol=1e-6)
        np.testing.assert_allclose(pin.log3(Rp @ Rm.T) / (2 * eps), J[3:, i], atol=1e-6)


def test_tool_mass_and_inertia_exactly_as_the_file_says(gripper):
    """The compiled tool body carries the file's mass, centre of mass and inertia (in sensor axes)."""
    model = compile_cell(gripper)
    body = model.body("tool")
    assert body.mass[0] == pytest.approx(gripper.mass_kg, abs=1e-12)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, body.iquat)
    R = R.reshape(3, 3)
    np.testing.assert_allclose(body.ipos, gripper.com_sensor_m, atol=1e-12)
    np.testing.assert_allclose(R @ np.diag(body.inertia) @ R.T, gripper.inertia_com_sensor_kgm2, atol=1e-12)
