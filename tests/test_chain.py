"""The compiled chain kinematics (wtp.model.chain) against Pinocchio, its source, over random tools and motions."""

import numpy as np
import pinocchio as pin
import pytest

from randomized import random_tool
from wtp.errors import WtpError
from wtp.model.chain import ChainKinematics
from wtp.model.robot import Kinematics
from wtp.names import FRAME_NAMES

TOLERANCE = 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_frame_motion_and_jacobian_equal_pinocchio(seed):
    """Every named frame of a random tool: rotation, omega, classical acceleration, alpha, gravity in frame
    axes, world-aligned Jacobian and placement, other frames' positions, over 200 random (q, qd, qdd)."""
    rng = np.random.default_rng(seed)
    kinematics = Kinematics(random_tool(rng))
    model = kinematics.model
    data = model.createData()
    chain = ChainKinematics(model)
    gravity = np.array(model.gravity.linear)
    out, J, placement = np.zeros(24), np.zeros((6, 7)), np.zeros(12)
    others = np.stack([chain.frame(name) for name in FRAME_NAMES] + [chain.frame("link3")])
    other_ids = [model.getFrameId(name) for name in FRAME_NAMES] + [model.getFrameId("link3")]
    positions = np.zeros((len(other_ids), 3))
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(-3.0, 3.0, 7)
        qd = rng.uniform(-3.0, 3.0, 7)
        qdd = rng.uniform(-30.0, 30.0, 7)
        pin.forwardKinematics(model, data, q, qd, qdd)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        for name in FRAME_NAMES:
            fid = model.getFrameId(name)
            frame = chain.frame(name)
            chain.frame_motion(q, qd, qdd, frame, gravity, out)
            R = data.oMf[fid].rotation
            velocity = pin.getFrameVelocity(model, data, fid, pin.LOCAL)
            acceleration = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL)
            expected = np.concatenate([R.ravel(), velocity.angular, acceleration.linear, acceleration.angular,
                                       R.T @ gravity, data.oMf[fid].translation])
            worst = max(worst, float(np.max(np.abs(out - expected) / np.maximum(1.0, np.abs(expected)))))
            chain.frame_jacobian(q, frame, J, placement, others, positions)
            expected_J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            worst = max(worst, float(np.max(np.abs(J - expected_J))),
                        float(np.max(np.abs(placement - np.concatenate([R.ravel(), data.oMf[fid].translation])))),
                        float(np.max(np.abs(positions - np.stack([data.oMf[i].translation for i in other_ids])))))
    assert worst < TOLERANCE
    assert np.any(out != 0.0) and np.any(J != 0.0)  # the comparison saw real figures


def test_refuses_what_it_cannot_evaluate():
    """A frame the model does not have, one fixed to the world, and a joint that is not revolute: one error each."""
    model = Kinematics(None).model
    chain = ChainKinematics(model)
    with pytest.raises(WtpError, match="no frame 'nowhere'"):
        chain.frame("nowhere")
    with pytest.raises(WtpError, match="fixed to the world"):
        chain.frame("universe")
    prismatic = pin.Model()
    prismatic.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    with pytest.raises(WtpError, match="not a revolute joint"):
        ChainKinematics(prismatic)


@pytest.mark.parametrize("seed", range(2))
def test_estimator_compiled_equals_its_pinocchio_path(seed):
    """KalmanMotionEstimator with the kernels and with Pinocchio + numpy (the report's offline pass): the same
    sensor-frame motion and joint estimates over random encoder readings, to round-off (bit for bit here)."""
    from wtp.control.estimation import KalmanMotionEstimator

    rng = np.random.default_rng(10 + seed)
    kinematics = Kinematics(random_tool(rng))
    fast, slow = (KalmanMotionEstimator(kinematics, 0.002, compiled=c) for c in (True, False))
    q = kinematics.home.copy()
    worst = 0.0
    for _ in range(300):
        q += rng.normal(scale=2e-3, size=7)
        fast.update(q)
        slow.update(q)
        for name in ("a_S", "alpha_S", "omega_S", "g_S", "R_world_sensor", "p_world_sensor", "q", "qd", "qdd"):
            a, b = getattr(fast, name), getattr(slow, name)
            worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))))
    assert worst < TOLERANCE
    assert np.any(fast.a_S != 0.0)
