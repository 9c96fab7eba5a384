"""The joint-space path through the significant poses that TOPP-RA times and the keyframes promise.

Per stop-to-stop segment, `scipy.interpolate.CubicSpline(s, Q_segment, bc_type="not-a-knot")`
with s the cumulative joint-space chord length (Euclidean norm of the pose differences [rad]).
That is C2 inside each segment, passes through every pose exactly, is a straight line for a
segment of two stops and a parabola for stop-via-stop, and it is the REFERENCE CURVE against
which `wtp.teach.keyframes` checks its path tolerance, so the replay keeps that promise. The path
need not be smooth across a stop: the time law comes to rest there (path velocity zero at both
ends of every segment), so the joint trajectory is continuous in velocity everywhere and in
acceleration everywhere except at stops (and at TOPP-RA's switching points, as any time-optimal
profile).

A single pose (or poses that all coincide) gives no segment (a hold). Consecutive poses closer
than `DUPLICATE_TOLERANCE_RAD` are one pose of the path (a stop if either is) and share a pose
time.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from wtp.config import frozen_array
from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.names import JOINT_NAMES
from wtp.replay.trajectory import DUPLICATE_TOLERANCE_RAD, NDOF, POSITION_TOLERANCE_RAD, check_poses

_NDOF = NDOF


# --- the path --------------------------------------------------------------------------------


class PathSegment:
    """The path between two consecutive stops, in the form toppra expects of a geometric path.

    Attributes:
        first, last: indices of its end poses in the program (both stops).
        knots: (M,) program indices of the poses it passes, in order (merged duplicates once).
        s_knots: (M,) path parameter at those poses [rad].
        spline: `CubicSpline(s_knots, Q[knots], bc_type="not-a-knot")`.
        dof: 7. path_interval: [s_knots[0], s_knots[-1]].
    """

    dof = _NDOF

    def __init__(self, knots: Sequence[int], s_knots: np.ndarray, poses: np.ndarray):
        self.knots = tuple(int(k) for k in knots)
        self.first, self.last = self.knots[0], self.knots[-1]
        self.s_knots = frozen_array(s_knots)
        self.spline = CubicSpline(self.s_knots, poses, axis=0, bc_type="not-a-knot")
        self._derivatives = (self.spline, self.spline.derivative(1), self.spline.derivative(2))
        self.path_interval = np.array([self.s_knots[0], self.s_knots[-1]])

    @property
    def length(self) -> float:
        return float(self.s_knots[-1] - self.s_knots[0])

    def __call__(self, s: Any, order: int = 0) -> np.ndarray:
        """q(s), q'(s) or q''(s) at path parameter(s) s [rad]."""
        return self._derivatives[order](s)

    def eval(self, s: Any) -> np.ndarray:
        return self(s, 0)

    def evald(self, s: Any) -> np.ndarray:
        return self(s, 1)

    def evaldd(self, s: Any) -> np.ndarray:
        return self(s, 2)


class JointPath:
    """C2 joint-space path through the significant poses (module docstring: the path).

    Attributes:
        poses: (K, 7) [rad]. kinds: (K,) as used (the first and last pose are stops).
        s_poses: (K,) path parameter of each pose: cumulative joint-space chord length [rad].
        length: s_poses[-1] [rad].
        segments: the stop-to-stop `PathSegment`s, in order (none if all poses coincide).
    """

    dof = _NDOF

    def __init__(self, poses: np.ndarray, kinds: tuple[str, ...]):
        self.poses = frozen_array(poses)
        steps = np.linalg.norm(np.diff(self.poses, axis=0), axis=1)
        distinct = steps > DUPLICATE_TOLERANCE_RAD
        # Runs of coincident consecutive poses are one pose of the path, a stop if any of them is.
        starts = [0] + [k + 1 for k in np.flatnonzero(distinct)]
        runs = list(zip(starts, starts[1:] + [len(kinds)]))
        kinds = list(kinds)
        for a, b in runs:
            if "stop" in kinds[a:b]:
                kinds[a:b] = ["stop"] * (b - a)
        self.kinds = tuple(kinds)
        self.s_poses = frozen_array(np.concatenate([[0.0], np.cumsum(np.where(distinct, steps, 0.0))]))
        self.length = float(self.s_poses[-1])
        segments, current = [], [0]
        for a, _ in runs[1:]:
            current.append(a)
            if self.kinds[a] == "stop":
                segments.append(PathSegment(current, self.s_poses[current], self.poses[current]))
                current = [a]
        self.segments = tuple(segments)
        self.path_interval = np.array([0.0, self.length])

    def __call__(self, s: Any, order: int = 0) -> np.ndarray:
        """q(s), q'(s) or q''(s) [rad, per rad of s] at path parameter(s) s in [0, length]."""
        s = np.asarray(s, dtype=float)
        if not self.segments:
            out = np.broadcast_to(self.poses[0] if order == 0 else np.zeros(_NDOF), s.shape + (_NDOF,))
            return out.copy()
        ends = np.array([seg.path_interval[1] for seg in self.segments])
        which = np.clip(np.searchsorted(ends, s, side="left"), 0, len(self.segments) - 1)
        out = np.empty(s.shape + (_NDOF,))
        for i, seg in enumerate(self.segments):
            mask = which == i
            if np.any(mask):
                out[mask] = seg(s[mask], order)
        return out

    def check_position_limits(self, limits: JointLimits, samples_per_interval: int = 64) -> None:
        """WtpError if the spline leaves a joint's range between two poses (it can overshoot)."""
        for seg in self.segments:
            for a, b in zip(seg.knots[:-1], seg.knots[1:]):
                s = np.linspace(self.s_poses[a], self.s_poses[b], samples_per_interval + 1)[1:-1]
                q = seg(s)
                for j, name in enumerate(JOINT_NAMES):
                    lo, hi = limits.position_lower[j], limits.position_upper[j]
                    worst = q[np.argmax(np.abs(q[:, j] - 0.5 * (lo + hi))), j]
                    if not lo - POSITION_TOLERANCE_RAD <= worst <= hi + POSITION_TOLERANCE_RAD:
                        raise WtpError(
                            f"the path between pose {a} and pose {b} leaves {name}'s limits "
                            f"[{lo:.2f}, {hi:.2f}] (reaches {worst:.3f} rad: the spline overshoots "
                            f"there; add a pose in between or make one of them a stop)")


def joint_path(Q: Any, kinds: Sequence[str], limits: JointLimits | None = None) -> JointPath:
    """The C2 joint-space path through every pose (module docstring: the path).

    Args:
        Q: (K, 7) significant poses [rad].
        kinds: (K,) "stop" or "via" per pose; the first and last are stops whatever they say.
        limits: if given, every pose and the path between them must be inside the position
            limits (else a WtpError naming the pose or the pair of poses).
    """
    Q, kinds = check_poses(Q, kinds, limits)
    path = JointPath(Q, kinds)
    if limits is not None:
        path.check_position_limits(limits)
    return path
