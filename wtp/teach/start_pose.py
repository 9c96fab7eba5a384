"""Where a teach session starts: the program's `[teach] start_q`, else the robot's home keyframe, else (a tool
whose TCP reaches outside the workspace box at home: a long torch, a spindle) the nearest pose of the home
orientation with the TCP inside the box.

A real arm starts wherever the operator left it; the simulated one starts at rest here, and the replay starts
where the teach did (program.json `settings.start_q`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wtp.control.safety import SafetyParams
    from wtp.model.robot import Kinematics

START_INSIDE_BOX_M = 0.05
"""A start that wtp chooses has its TCP this far inside the box's walls [m] (less in a box narrower than 4x it)."""

_IK_ITERATIONS = 100
_IK_TOLERANCE = 1e-9  # [m] and [rad], the norm of the pose error

__all__ = ["START_INSIDE_BOX_M", "pose_ik", "start_pose"]


def start_pose(start_q: np.ndarray | None, safety: SafetyParams, kinematics: Kinematics) -> tuple[np.ndarray, str | None]:
    """The session's start joints [rad] and, when wtp chose them instead of the home keyframe, a line saying so
    (for the operator). `start_q`: the program's own (taken as it is: the set-up check judges it)."""
    if start_q is not None:
        return np.asarray(start_q, dtype=float), None
    home = kinematics.home
    rotation, p_home = kinematics.frame_pose(home, "tcp")
    low, high = np.asarray(safety.workspace_min_m), np.asarray(safety.workspace_max_m)
    if safety.box_margin_m(p_home) >= 0:
        return home, None
    inset = np.minimum(START_INSIDE_BOX_M, (high - low) / 4)
    target = np.clip(p_home, low + inset, high - inset)
    q = pose_ik(kinematics, home, rotation, target)
    lower, upper = safety.joint_bounds(kinematics.limits.position_lower, kinematics.limits.position_upper)
    if q is None or np.any(q < lower) or np.any(q > upper):
        return home, None  # no such pose: the set-up check refuses the home keyframe, naming start_q
    values = ", ".join(f"{round(v, 4) + 0.0:.4f}" for v in q)  # + 0.0: no "-0.0000"
    return q, (f"the home keyframe puts the TCP at {_metres(p_home)} m, outside the workspace box: the session "
               f"starts with the TCP at {_metres(target)} m, the same orientation (teach.start_q = [{values}]); set "
               f"[teach] start_q to start elsewhere")


def pose_ik(kinematics: Kinematics, q0: np.ndarray, rotation: np.ndarray, target: np.ndarray) -> np.ndarray | None:
    """Joints near q0 [rad] that put the TCP at `target` [m] with `rotation`, by damped Gauss-Newton; None when
    it does not converge (out of reach in that orientation)."""
    import pinocchio as pin

    q = np.array(q0, dtype=float)
    for _ in range(_IK_ITERATIONS):
        R, p = kinematics.frame_pose(q, "tcp")
        error = np.concatenate([target - p, pin.log3(rotation @ R.T)])  # world-aligned, as the Jacobian
        if np.linalg.norm(error) < _IK_TOLERANCE:
            return q
        J = kinematics.jacobian(q, "tcp")
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), error)
    return None


def _metres(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in p) + "]"
