"""Compiled forward kinematics of the arm's chain of revolute joints, read from the Pinocchio model.

Pinocchio stays the model's one source (wtp.model.robot builds it from the MJCF); this module reads
its joint placements, joint axes, parents and frame placements once, and evaluates the few things
the control tick needs in numba kernels, with no per-call Python overhead of the bindings:

- `ChainKinematics.frame_motion(q, qd, qdd, frame, gravity, out)`: a frame's placement, and its
  angular velocity, classical linear acceleration and angular acceleration in the frame's own
  axes (what `pin.forwardKinematics(q, v, a)` then `getFrameVelocity` / `getFrameClassicalAcceleration`
  in LOCAL give);
- `ChainKinematics.frame_jacobian(q, frame, J, placement, ...)`: a frame's placement and its 6 x nq Jacobian
  [linear; angular] in world-aligned axes at the frame's origin (`getFrameJacobian` in
  LOCAL_WORLD_ALIGNED), and the positions of other frames at the same q.

The recursion is Pinocchio's (Featherstone's, motions in each joint's own frame): for joint i
with parent p, liMi = placement_i * Rot(axis_i, q_i), v_i = liMi^-1 v_p + S_i qd_i,
a_i = liMi^-1 a_p + S_i qdd_i + v_i x (S_i qd_i), S_i = [0; axis_i]. Equal to Pinocchio to
round-off (tests/test_chain.py). Units: [rad], [rad/s], [rad/s^2], [m], [m/s], [m/s^2].
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from wtp.errors import WtpError
from wtp.jit import kernel

__all__ = ["ChainKinematics"]


class ChainKinematics:
    """The joint and frame placements of a Pinocchio model of revolute joints, packed for the kernels below.

    Args:
        model: a Pinocchio model whose joints are all 1-dof revolute (any axis), nq = nv = joints,
            each joint's parent before it.

    Layouts (float64, so that a kernel call passes few arrays): `joints` (nq, 16) rows
    [parent (-1: the base), placement rotation (9, row-major), placement position (3), axis (3)];
    a frame (13,) [parent joint, rotation (9), position (3)] in its joint's frame (`frame(name)`).
    """

    def __init__(self, model: pin.Model):
        n = model.njoints - 1
        if not (model.nq == model.nv == n):
            raise WtpError(f"ChainKinematics: needs one coordinate per joint, got nq {model.nq}, nv {model.nv}, "
                           f"{n} joints")
        self.nq = n
        self.joints = np.zeros((n, 16))
        for i in range(1, model.njoints):
            axis = _revolute_axis(model.joints[i].extract())
            if axis is None or model.joints[i].idx_q != i - 1 or model.parents[i] >= i:
                raise WtpError(f"ChainKinematics: joint {model.names[i]!r} ({model.joints[i].shortname()}) is not a "
                               f"revolute joint in tree order")
            placement = model.jointPlacements[i]
            self.joints[i - 1] = [model.parents[i] - 1, *np.ravel(placement.rotation), *placement.translation, *axis]
        self.joints.setflags(write=False)
        self._model = model
        self._frame_ids = {frame.name: index for index, frame in enumerate(model.frames)}
        # per joint, at the last evaluation: world rotation (9), position (3), velocity and acceleration
        # [linear; angular] in its own axes (6 + 6), the rotation from its parent (9)
        self.work = np.zeros((n, 33))

    def frame(self, name: str) -> np.ndarray:
        """A frame of the model as (13,) [parent joint, rotation (9), position (3)] (the kernels' layout)."""
        if name not in self._frame_ids:
            raise WtpError(f"ChainKinematics: no frame {name!r} in the model")
        frame = self._model.frames[self._frame_ids[name]]
        parent = int(frame.parentJoint) - 1
        if parent < 0:
            raise WtpError(f"ChainKinematics: frame {name!r} is fixed to the world")
        packed = np.array([parent, *np.ravel(frame.placement.rotation), *frame.placement.translation], dtype=float)
        packed.setflags(write=False)
        return packed

    def frame_motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, frame: np.ndarray, gravity: np.ndarray,
                     out: np.ndarray) -> None:
        """A frame's motion at (q, qd, qdd) [rad, rad/s, rad/s^2] ((nq,) float64 arrays) into out (24,):

        [R_world_frame (9, row-major), omega [rad/s], classical linear acceleration [m/s^2], alpha [rad/s^2],
        gravity [m/s^2], all four in the frame's axes, p_world_frame [m]]. `frame`: `self.frame(name)`;
        gravity (3,) in world.
        """
        frame_motion(self.joints, self.work, frame, gravity, q, qd, qdd, out)

    def frame_jacobian(self, q: np.ndarray, frame: np.ndarray, J: np.ndarray, placement: np.ndarray,
                       others: np.ndarray, other_positions: np.ndarray) -> None:
        """At q [rad]: the frame's Jacobian J (6, nq) [linear; angular] (world axes, at its origin) and placement.

        placement (12,): [R_world_frame (9, row-major), p_world_frame (3) [m]]. `others`: (k, 13) more
        frames (`frame(name)` rows), whose world positions (k, 3) [m] go to `other_positions`.
        """
        frame_jacobian(self.joints, self.work, q, frame, J, placement, others, other_positions)


def _revolute_axis(joint) -> np.ndarray | None:
    """The unit axis of a Pinocchio revolute joint model in its own frame, or None if it is not one."""
    if isinstance(joint, pin.JointModelRevoluteUnaligned):
        return np.array(joint.axis, dtype=float)
    for name, axis in (("RX", (1.0, 0.0, 0.0)), ("RY", (0.0, 1.0, 0.0)), ("RZ", (0.0, 0.0, 1.0))):
        if isinstance(joint, getattr(pin, f"JointModel{name}")):
            return np.array(axis)
    return None


@kernel
def joint_placements(joints, work, q, last):
    """work[i, :12] = the world rotation and position of joints 0..last at q, work[i, 24:33] their rotation from the parent."""
    for i in range(last + 1):
        row, w = joints[i], work[i]
        # the rotation from the parent: placement @ Rot(axis, q_i) (Rodrigues: c I + s [axis]x + (1 - c) axis axis^T)
        c, s = math.cos(q[i]), math.sin(q[i])
        x, y, z = row[13], row[14], row[15]
        t = 1.0 - c
        r00, r01, r02 = c + t * x * x, t * x * y - s * z, t * x * z + s * y
        r10, r11, r12 = t * x * y + s * z, c + t * y * y, t * y * z - s * x
        r20, r21, r22 = t * x * z - s * y, t * y * z + s * x, c + t * z * z
        for r in range(3):
            a0, a1, a2 = row[1 + 3 * r], row[2 + 3 * r], row[3 + 3 * r]
            w[24 + 3 * r] = a0 * r00 + a1 * r10 + a2 * r20
            w[25 + 3 * r] = a0 * r01 + a1 * r11 + a2 * r21
            w[26 + 3 * r] = a0 * r02 + a1 * r12 + a2 * r22
        p = int(row[0])
        if p < 0:
            for k in range(9):
                w[k] = w[24 + k]
            for k in range(3):
                w[9 + k] = row[10 + k]
        else:
            parent = work[p]
            for r in range(3):
                w[9 + r] = parent[9 + r] + _rotate(parent, row[10], row[11], row[12], r)
                for col in range(3):
                    w[3 * r + col] = (parent[3 * r] * w[24 + col] + parent[3 * r + 1] * w[27 + col]
                                      + parent[3 * r + 2] * w[30 + col])


@kernel
def _motion_inverse(R, p, m, out):
    """out[:6] = (R, p)^-1 . m for a motion m = [v; w] (R (9,) row-major): w' = R^T w, v' = R^T (v - p x w)."""
    vx = m[0] - (p[1] * m[5] - p[2] * m[4])
    vy = m[1] - (p[2] * m[3] - p[0] * m[5])
    vz = m[2] - (p[0] * m[4] - p[1] * m[3])
    wx, wy, wz = m[3], m[4], m[5]
    for c in range(3):
        out[c] = R[c] * vx + R[3 + c] * vy + R[6 + c] * vz
        out[3 + c] = R[c] * wx + R[3 + c] * wy + R[6 + c] * wz


@kernel
def frame_motion(joints, work, frame, gravity, q, qd, qdd, out):
    """`ChainKinematics.frame_motion`: placements, then velocities and accelerations up to the frame's joint."""
    last = int(frame[0])
    joint_placements(joints, work, q, last)
    for i in range(last + 1):
        row, w = joints[i], work[i]
        p = int(row[0])
        if p < 0:
            for k in range(12, 24):
                w[k] = 0.0
        else:
            _motion_inverse(w[24:33], row[10:13], work[p, 12:18], w[12:18])
            _motion_inverse(w[24:33], row[10:13], work[p, 18:24], w[18:24])
        ax, ay, az = row[13] * qd[i], row[14] * qd[i], row[15] * qd[i]  # S qd
        w[15] += ax
        w[16] += ay
        w[17] += az
        w[21] += row[13] * qdd[i]
        w[22] += row[14] * qdd[i]
        w[23] += row[15] * qdd[i]
        # a_i += v_i x (S qd): [v_lin x w_j; w x w_j], w_j = axis qd
        vx, vy, vz, wx, wy, wz = w[12], w[13], w[14], w[15], w[16], w[17]
        w[18] += vy * az - vz * ay
        w[19] += vz * ax - vx * az
        w[20] += vx * ay - vy * ax
        w[21] += wy * az - wz * ay
        w[22] += wz * ax - wx * az
        w[23] += wx * ay - wy * ax
    w = work[last]
    # the frame's velocity (out[9:12] its angular part, out[12:15] first its linear part) and acceleration
    _motion_inverse(frame[1:10], frame[10:13], w[12:18], out[9:15])
    v0, v1, v2 = out[9], out[10], out[11]
    w0, w1, w2 = out[12], out[13], out[14]
    out[9], out[10], out[11] = w0, w1, w2
    _motion_inverse(frame[1:10], frame[10:13], w[18:24], out[12:18])
    out[12] += w1 * v2 - w2 * v1
    out[13] += w2 * v0 - w0 * v2
    out[14] += w0 * v1 - w1 * v0
    _frame_rotation(w, frame, out)
    for c in range(3):  # gravity in frame axes: R^T g
        out[18 + c] = out[c] * gravity[0] + out[3 + c] * gravity[1] + out[6 + c] * gravity[2]
    _frame_position(w, frame, out, 21)


@kernel
def _frame_rotation(w, frame, out):
    """out[:9] = the joint's world rotation (w[:9]) times the frame's (frame[1:10]), row-major."""
    for r in range(3):
        for c in range(3):
            out[3 * r + c] = w[3 * r] * frame[1 + c] + w[3 * r + 1] * frame[4 + c] + w[3 * r + 2] * frame[7 + c]


@kernel
def _rotate(R, x, y, z, r):
    """Row r of R (9,) row-major times (x, y, z), summed in Eigen's order (the same bits as Pinocchio): rows 0
    and 1 as one SIMD packet, ((a + b) + c), row 2 as a scalar pairwise sum, (a + (b + c))."""
    if r < 2:
        return (R[3 * r] * x + R[3 * r + 1] * y) + R[3 * r + 2] * z
    return R[6] * x + (R[7] * y + R[8] * z)


@kernel
def _frame_position(w, frame, out, at):
    """out[at:at + 3] = the frame's world position from its joint's placement w[:12]."""
    for r in range(3):
        out[at + r] = w[9 + r] + _rotate(w, frame[10], frame[11], frame[12], r)


@kernel
def frame_jacobian(joints, work, q, frame, J, placement, others, other_positions):
    """`ChainKinematics.frame_jacobian`: placements, the frame's Jacobian over its support, other frames' positions."""
    last = int(frame[0])
    deepest = last
    for k in range(others.shape[0]):
        deepest = max(deepest, int(others[k, 0]))
    joint_placements(joints, work, q, deepest)
    _frame_rotation(work[last], frame, placement)
    _frame_position(work[last], frame, placement, 9)
    for j in range(J.shape[1]):
        for r in range(6):
            J[r, j] = 0.0
    j = last
    while j >= 0:  # the frame's support: its joint and that joint's ancestors
        w, row = work[j], joints[j]
        wx = w[0] * row[13] + w[1] * row[14] + w[2] * row[15]
        wy = w[3] * row[13] + w[4] * row[14] + w[5] * row[15]
        wz = w[6] * row[13] + w[7] * row[14] + w[8] * row[15]
        # as Pinocchio does it (to the last bit): the world column p_j x w, then moved to the frame's origin
        px, py, pz = w[9], w[10], w[11]
        fx, fy, fz = placement[9], placement[10], placement[11]
        J[0, j] = (py * wz - pz * wy) - (fy * wz - fz * wy)
        J[1, j] = (pz * wx - px * wz) - (fz * wx - fx * wz)
        J[2, j] = (px * wy - py * wx) - (fx * wy - fy * wx)
        J[3, j], J[4, j], J[5, j] = wx, wy, wz
        j = int(row[0])
    for k in range(others.shape[0]):
        _frame_position(work[int(others[k, 0])], others[k], other_positions[k], 0)
