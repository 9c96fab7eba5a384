"""The taught timing: a C2 spline in time through the poses at their taught times (zero velocity at stops).

It reproduces the teaching's pace, not its every wiggle. Taught times are rounded to the nearest
sample.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.trajectory import (
    DT_S,
    DUPLICATE_TOLERANCE_RAD,
    NDOF,
    JointTrajectory,
    assemble,
    check_dt,
    check_limits,
    check_limits_object,
    check_poses,
    check_speed,
    limit_ratios,
    scale_limits,
)

_NDOF = NDOF


# --- recorded timing -------------------------------------------------------------------------


def time_recorded(times_s: Any, Q: Any, kinds: Sequence[str], limits: JointLimits | None = None,
                  speed: float = 1.0, dt: float = DT_S, *, max_stretch_rounds: int = 10) -> JointTrajectory:
    """The taught timing: per stop-to-stop segment, `CubicSpline(t, Q_segment, bc_type="clamped")`
    through the poses at their taught times (zero velocity at the stops), sampled every dt.

    It reproduces the teaching's pace, not its every wiggle: between significant poses the arm
    follows the spline, not the taught samples. Times are made relative to the first pose, divided
    by `speed` (0, 1] and rounded to the nearest sample (at least one sample apart).

    If `limits` is given, the poses and the sampled trajectory must be inside the position limits
    (else a WtpError), and where the taught pace exceeds the velocity or acceleration limits
    (the spline can be brisker than the hand was), the whole timing is stretched uniformly until
    the samples hold them: the replay is never faster than taught and never over the limits. The
    limits are scaled by `speed` as every method's (`scale_limits`), so a reduced speed is the
    speed-1 trajectory slowed down by 1 / speed (up to the rounding of the pose times).
    `limits["time_scale"]` is that stretch (1.0: none).
    """
    speed = check_speed(speed)
    check_dt(dt)
    if limits is not None:
        limits = check_limits_object(limits)
    Q, kinds = check_poses(Q, kinds, limits)
    scaled = scale_limits(limits, speed) if limits is not None else None
    try:
        taught = np.array(times_s, dtype=float)
    except (TypeError, ValueError) as e:
        raise WtpError(f"times_s must be {Q.shape[0]} times [s]: {e}") from e
    if taught.shape != (Q.shape[0],):
        raise WtpError(f"times_s must have one time per pose ({Q.shape[0]}), got shape {taught.shape}")
    for k in range(len(taught)):
        if not math.isfinite(taught[k]):
            raise WtpError(f"pose {k}: taught time is not finite ({taught[k]})")
        if k and not taught[k] > taught[k - 1]:
            raise WtpError(f"times_s must increase strictly: pose {k} at {taught[k]:.3f} s is not after "
                           f"pose {k - 1} at {taught[k - 1]:.3f} s")
    relative = (taught - taught[0]) / speed
    stops = [k for k, kind in enumerate(kinds) if kind == "stop"]
    scale = 1.0
    for _ in range(max_stretch_rounds + 1):
        n = np.rint(relative * scale / dt).astype(np.int64)
        for k in range(1, len(n)):
            n[k] = max(n[k], n[k - 1] + 1)
        pieces = []
        for a, b in zip(stops[:-1], stops[1:]):
            tk = (n[a:b + 1] - n[a]) * dt
            t = np.arange(n[b] - n[a] + 1) * dt
            if np.all(np.linalg.norm(Q[a:b + 1] - Q[a], axis=1) <= DUPLICATE_TOLERANCE_RAD):
                hold = np.broadcast_to(Q[a], (len(t), _NDOF)).copy()
                pieces.append((hold, np.zeros_like(hold), np.zeros_like(hold)))
                continue
            spline = CubicSpline(tk, Q[a:b + 1], axis=0, bc_type="clamped")
            q, qd, qdd = spline(t), spline(t, 1), spline(t, 2)
            q[0], q[-1], qd[0], qd[-1] = Q[a], Q[b], 0.0, 0.0
            pieces.append((q, qd, qdd))
        if limits is None or not pieces:
            break
        qd_all = np.concatenate([p[1] for p in pieces])
        qdd_all = np.concatenate([p[2] for p in pieces])
        rv, ra, _ = limit_ratios(qd_all, qdd_all, scaled.velocity, scaled.acceleration, None, None)
        if max(rv, ra) <= 1.0:
            break
        scale *= max(rv, math.sqrt(ra)) * 1.001
    else:
        raise WtpError(f"the taught timing could not be stretched within the limits in {max_stretch_rounds} rounds")
    used: dict = {"speed": speed, "time_scale": scale}
    if limits is not None:
        used.update(velocity=list(map(float, scaled.velocity)), acceleration=list(map(float, scaled.acceleration)))
    traj = assemble("recorded", dt, Q[0], pieces, n * dt if pieces else np.zeros(len(n)), used)
    if limits is not None:
        for problem in check_limits(traj, limits, tolerance=1.0):
            if "position" in problem:
                raise WtpError(f"the taught timing's spline leaves the joint limits: {problem}")
    return traj
