"""The taught timing: the taught pace along the path every timing shares (zero velocity at stops).

It reproduces the teaching's pace, not its every wiggle: the arm rests at a stop as long as the
hand held it still there, then moves through the vias at their taught times, along the joint-space
path through the poses that the significant poses were checked against (`wtp.replay.path`: within
`path_tolerance_m` of the taught path, inside the teach's margins and box). Only the time law is
the hand's: the path parameter s(t) through (taught time, s) of each pose, never backwards. (A
spline in time through the poses, this module's first form, left the checked path by 15 mm where the
hand arrived briskly at a wall and then slowed along it, and ran 14 mm through the floor: probe 8.)
Taught times are rounded to the nearest sample.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PchipInterpolator

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.path import JointPath
from wtp.replay.trajectory import (
    DT_S,
    DUPLICATE_TOLERANCE_RAD,
    MAX_DURATION_S,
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

MAX_TIME_SCALE = 20.0
"""The taught pace is slowed at most this much to hold the limits (more means poses taught too close in time)."""
MOVE_KEPT_S = 0.05
"""The move next to a rest keeps at least this much of its taught time [s] (or a tenth of it, if shorter)."""


# --- recorded timing -------------------------------------------------------------------------


def time_recorded(times_s: Any, Q: Any, kinds: Sequence[str], limits: JointLimits | None = None,
                  speed: float = 1.0, dt: float = DT_S, *, rests_s: Any = None,
                  max_stretch_rounds: int = 10) -> JointTrajectory:
    """The taught timing: per stop-to-stop segment, the path through its poses (`JointPath`, the
    curve every timing shares) at s(t) = `_time_law` through the poses' (taught time, s), at rest at
    the stops, sampled every dt.

    It reproduces the teaching's pace, not its every wiggle: between significant poses the arm
    follows the path, not the taught samples. Times are made relative to the first pose, divided
    by `speed` (0, 1] and rounded to the nearest sample (at least one sample apart).

    `rests_s` (K, 2): how long the arm stood still at each pose before and after its taught time
    [s] (0 for vias; `rests_from_extraction` reads them from a program). The arm holds the stop for
    those times and the spline runs from the end of one stop's rest to the start of the next's (a
    rest leaves the move next to it MOVE_KEPT_S of its taught time at least). Without them a spline
    from a stop taught in the middle of a long pause to the brisk vias after it swings through poses
    nobody taught (15 degrees on a joint, seen on a 3 s hold before a 2 s turn).

    If `limits` is given, the poses and the sampled trajectory must be inside the position limits
    (else a WtpError), and where the taught pace exceeds the velocity or acceleration limits
    (the spline can be brisker than the hand was), the whole timing is stretched uniformly until
    the samples hold them: the replay is never faster than taught and never over the limits. The
    limits are scaled by `speed` as every method's (`scale_limits`), so a reduced speed is the
    speed-1 trajectory slowed down by 1 / speed (up to the rounding of the pose times).
    `limits["time_scale"]` is that stretch (1.0: none); a stretch beyond MAX_TIME_SCALE (poses taught
    too close in time) and a timing longer than MAX_DURATION_S are refused (WtpError) before any
    sample is made.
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
    rests = _rests_within_gaps(_check_rests(rests_s, kinds) / speed, relative, stops)
    scale = 1.0
    paths: dict[tuple[int, int], JointPath] = {}  # per stop pair: the same at every stretch
    for _ in range(max_stretch_rounds + 1):
        n = np.rint(relative * scale / dt).astype(np.int64)
        for k in range(1, len(n)):
            n[k] = max(n[k], n[k - 1] + 1)
        if n[-1] * dt > MAX_DURATION_S:
            raise WtpError(f"the taught timing would last {n[-1] * dt:.0f} s (at most {MAX_DURATION_S:.0f} s): "
                           f"raise --speed or use --timing toppra")
        pieces = []
        for a, b in zip(stops[:-1], stops[1:]):
            if np.all(np.linalg.norm(Q[a:b + 1] - Q[a], axis=1) <= DUPLICATE_TOLERANCE_RAD):
                pieces.append(_hold(Q[a], n[b] - n[a] + 1))
                continue
            # the motion leaves stop a when its rest ends and reaches stop b when b's rest begins
            leave = min(n[a] + int(np.rint(rests[a, 1] * scale / dt)), n[a + 1] - 1)
            arrive = max(n[b] - int(np.rint(rests[b, 0] * scale / dt)), n[b - 1] + 1, leave + 1)
            knots = np.concatenate([[leave], n[a + 1:b], [arrive]])
            t = np.arange(arrive - leave + 1) * dt
            if (a, b) not in paths:
                paths[(a, b)] = JointPath(Q[a:b + 1], ("stop",) + ("via",) * (b - a - 1) + ("stop",))
            path = paths[(a, b)]
            law = _time_law((knots - leave) * dt, path.s_poses, t)
            s_t = np.clip(law(t), 0.0, path.length)
            s_dot, s_ddot = law(t, 1), law(t, 2)
            q, q1, q2 = path(s_t), path(s_t, 1), path(s_t, 2)
            qd = q1 * s_dot[:, None]
            qdd = q2 * (s_dot ** 2)[:, None] + q1 * s_ddot[:, None]
            q[0], q[-1], qd[0], qd[-1] = Q[a], Q[b], 0.0, 0.0
            if leave > n[a]:
                pieces.append(_hold(Q[a], leave - n[a] + 1))
            pieces.append((q, qd, qdd))
            if n[b] > arrive:
                pieces.append(_hold(Q[b], n[b] - arrive + 1))
        if limits is None or not pieces:
            break
        qd_all = np.concatenate([p[1] for p in pieces])
        qdd_all = np.concatenate([p[2] for p in pieces])
        rv, ra, _ = limit_ratios(qd_all, qdd_all, scaled.velocity, scaled.acceleration, None, None)
        if max(rv, ra) <= 1.0:
            break
        scale *= max(rv, math.sqrt(ra)) * 1.001
        if scale > MAX_TIME_SCALE:
            raise WtpError(f"the taught timing would have to be slowed more than {MAX_TIME_SCALE:g}x to hold the "
                           f"joint limits (poses taught too close in time): use --timing toppra")
    else:
        raise WtpError(f"the taught timing could not be stretched within the limits in {max_stretch_rounds} rounds")
    used: dict = {"speed": speed, "time_scale": scale, "on_path": True}
    if limits is not None:
        used.update(velocity=list(map(float, scaled.velocity)), acceleration=list(map(float, scaled.acceleration)))
    traj = assemble("recorded", dt, Q[0], pieces, n * dt if pieces else np.zeros(len(n)), used)
    if limits is not None:
        for problem in check_limits(traj, limits, tolerance=1.0):
            if "position" in problem:
                raise WtpError(f"the taught timing's spline leaves the joint limits: {problem}")
    return traj


def _time_law(t_knots: np.ndarray, s_knots: np.ndarray, t: np.ndarray):
    """s(t) [rad of path] through (t_k, s_k), at rest at both ends, never backwards: the clamped cubic spline (C2)
    where it increases on the samples `t`, else the monotone piecewise-cubic Hermite curve (Fritsch-Carlson, as
    scipy's PchipInterpolator, C1) with zero slope at the ends. The spline overshoots where the pace changes
    sharply (a hand that arrives briskly, then crawls along a wall) and poses that coincide hold s still."""
    spline = CubicSpline(t_knots, s_knots, bc_type="clamped")
    if np.all(spline(t, 1) >= -1e-12) and np.all(np.diff(s_knots) > 0):
        return spline
    slopes = PchipInterpolator(t_knots, s_knots)(t_knots, 1)
    slopes[0] = slopes[-1] = 0.0
    return CubicHermiteSpline(t_knots, s_knots, slopes)


def rests_from_extraction(extraction: dict, n_poses: int) -> np.ndarray:
    """(K, 2) rests [s] before and after each pose's taught time, from a program's `extraction`
    ("stops": pose, sources, still_s): a pause's stop is taught at its middle, the start's and the
    end's at its one end. Zeros where the extraction says nothing (an older or hand-written program)."""
    rests = np.zeros((n_poses, 2))
    for stop in extraction.get("stops", []) if isinstance(extraction, dict) else []:
        try:
            k, still, sources = int(stop["pose"]), float(stop.get("still_s", 0.0)), stop.get("sources", [])
        except (KeyError, TypeError, ValueError):
            continue
        if not (0 <= k < n_poses and math.isfinite(still) and still > 0 and isinstance(sources, list)):
            continue
        if "start" in sources:
            rests[k, 1] = still
        elif "end" in sources:
            rests[k, 0] = still
        else:
            rests[k] = 0.5 * still
    return rests


def _check_rests(rests_s: Any, kinds: Sequence[str]) -> np.ndarray:
    """The (K, 2) rests as floats, zero at vias; a WtpError naming what is wrong otherwise."""
    if rests_s is None:
        return np.zeros((len(kinds), 2))
    try:
        rests = np.array(rests_s, dtype=float)
    except (TypeError, ValueError) as e:
        raise WtpError(f"rests_s must be ({len(kinds)}, 2) times [s]: {e}") from e
    if rests.shape != (len(kinds), 2):
        raise WtpError(f"rests_s must have shape ({len(kinds)}, 2), got {rests.shape}")
    if not np.all(np.isfinite(rests)) or np.any(rests < 0):
        raise WtpError("rests_s must be finite and >= 0")
    rests[[k for k, kind in enumerate(kinds) if kind != "stop"]] = 0.0
    return rests


def _rests_within_gaps(rests: np.ndarray, relative: np.ndarray, stops: list[int]) -> np.ndarray:
    """The rests cut so that each move next to one keeps min(MOVE_KEPT_S, a tenth) of its taught time
    (both rests of a move between two stops together): a rest longer than its gap, from an edited
    program, would leave a move of one sample that no stretch slows down."""
    rests = rests.copy()

    def room(gap: float) -> float:
        return gap - min(MOVE_KEPT_S, 0.1 * gap)

    for a, b in zip(stops[:-1], stops[1:]):
        rests[a, 1] = min(rests[a, 1], room(relative[a + 1] - relative[a]))
        rests[b, 0] = min(rests[b, 0], room(relative[b] - relative[b - 1]))
        both = rests[a, 1] + rests[b, 0]
        if b == a + 1 and both > room(relative[b] - relative[a]):
            rests[[a, b], [1, 0]] *= room(relative[b] - relative[a]) / both
    return rests


def _hold(q: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    hold = np.broadcast_to(q, (samples, _NDOF)).copy()
    return hold, np.zeros_like(hold), np.zeros_like(hold)
