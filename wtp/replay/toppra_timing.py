"""TOPP-RA: the time-optimal trajectory along the path under joint velocity, acceleration (torque) limits.

Re-timing. TOPP-RA enforces its constraints only at grid points. Here the grid is uniform
between consecutive poses, `GRID_STEP_RAD` apart and at least `MIN_GRID_INTERVALS` intervals per
pair of poses (closely spaced poses bend the path sharply: with 4 intervals a dense-via program
overshot by 19 %); the acceleration and torque constraints use toppra's `Interpolation`
discretisation (the constraint of a grid interval holds at both of its ends; `Collocation`
overshot by up to 3x next to stops); the time law between grid points is toppra's constant path
acceleration (`ParametrizeConstAccel`), evaluated vectorised. The trajectory sampled at `dt`
(warp included) is then measured, and a stop-to-stop segment whose samples exceed a limit by more
than `RETIME_TARGET` (0.1 %) is solved again with that limit scaled down by the measured
overshoot, at most `RETIME_ITERATIONS` times; the best round is kept if it is within
`CHECK_TOLERANCE` (100.5 %), else a WtpError. What was used is in `limits["retime"]`. Measured on
programs around `home`: overshoot before re-timing <= 0.05 % typically, up to ~4 % for dense vias
a few tens of ms apart (there the sample alignment adds most); durations within 0.3 % of
toppra's own at four times the grid density (up to ~2.5 % for dense-via programs, mostly the <=
one `dt` per pose of the alignment).

Grid alignment. TOPP-RA's time law is warped by a monotone C1 map t -> tau, per segment, that
delays each via to the next sample (at most one `dt` per pose; never faster than the optimum).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.path import JointPath, PathSegment, joint_path
from wtp.replay.trajectory import (
    CHECK_TOLERANCE,
    DT_S,
    NDOF,
    JointTrajectory,
    TorqueModel,
    assemble,
    check_dt,
    check_limits_object,
    check_speed,
    limit_ratios,
    scale_limits,
)

_NDOF = NDOF
GRID_STEP_RAD = 0.01
"""Default TOPP-RA grid spacing along the path [rad of joint-space chord length]."""
MIN_GRID_INTERVALS = 16
"""TOPP-RA grid intervals between two consecutive poses, at least (module docstring)."""
RETIME_TARGET = 1.001
"""A TOPP-RA segment is re-timed while a sampled |value| / limit exceeds this."""
RETIME_ITERATIONS = 6
"""Re-timing rounds per segment at most (each a full TOPP-RA solve of the segment); then the best
round is kept if its samples are within `CHECK_TOLERANCE`, else a WtpError."""


# --- TOPP-RA ---------------------------------------------------------------------------------


def _segment_grid(seg: PathSegment, step: float) -> tuple[np.ndarray, np.ndarray]:
    """TOPP-RA grid of a segment, uniform between consecutive poses; (grid, grid index of each knot)."""
    parts, knot_index = [], [0]
    for a, b in zip(seg.s_knots[:-1], seg.s_knots[1:]):
        n = max(MIN_GRID_INTERVALS, int(math.ceil((b - a) / step)))
        parts.append(np.linspace(a, b, n + 1)[:-1])
        knot_index.append(knot_index[-1] + n)
    parts.append(seg.s_knots[-1:])
    return np.concatenate(parts), np.array(knot_index)


def _toppra_constraints(vlim: np.ndarray, alim: np.ndarray, torque: TorqueModel | None,
                        tlim: np.ndarray | None) -> list:
    """toppra's joint velocity, acceleration (and torque) constraints; they hold no path, so one
    list serves every segment."""
    import toppra.constraint as tcon  # toppra imports matplotlib.pyplot: keep it out of `import wtp`

    interp = tcon.DiscretizationType.Interpolation
    constraints = [tcon.JointVelocityConstraint(np.column_stack([-vlim, vlim])),
                   tcon.JointAccelerationConstraint(np.column_stack([-alim, alim]), discretization_scheme=interp)]
    if torque is not None:
        constraints.append(tcon.JointTorqueConstraint(torque.inverse_dynamics, np.column_stack([-tlim, tlim]),
                                                      np.zeros(_NDOF), discretization_scheme=interp))
    return constraints


def _toppra_solve(seg: PathSegment, grid: np.ndarray, constraints: list, torque: bool) -> np.ndarray:
    """Path velocities sd at the grid points, at rest at both ends."""
    import toppra.algorithm as talgo

    algorithm = talgo.TOPPRA(constraints, seg, gridpoints=grid, solver_wrapper="seidel")
    algorithm.compute_parameterization(0.0, 0.0)
    data = algorithm.problem_data
    if data.return_code != talgo.ParameterizationReturnCode.Ok or data.sd_vec is None:
        hint = " (is a pose's gravity torque above its limit?)" if torque else ""
        raise WtpError(f"TOPP-RA found no feasible timing between pose {seg.first} and pose {seg.last}: "
                       f"{data.return_code}{hint}")
    sd = np.maximum(np.asarray(data.sd_vec, dtype=float), 0.0)
    sd[0] = sd[-1] = 0.0
    if np.any(sd[:-1] + sd[1:] <= 0.0):
        raise WtpError(f"TOPP-RA stalled between pose {seg.first} and pose {seg.last} (zero path velocity)")
    return sd


def _grid_aligned_warp(tau_knots: np.ndarray, dt: float) -> tuple[np.ndarray, Any]:
    """(t_knots, warp): sample-aligned knot times, each the first sample at or after its knot
    delayed as much as the previous one, and a monotone C1 map t -> tau through the knots whose
    slope never exceeds 1 at the ends and at interior knots (the trajectory never runs faster)."""
    t_knots = np.zeros_like(tau_knots)
    n_prev, delay = 0, 0.0
    for k in range(1, len(tau_knots)):
        n = max(n_prev + 1, int(math.ceil((tau_knots[k] + delay) / dt - 1e-9)))
        t_knots[k] = n * dt
        delay, n_prev = t_knots[k] - tau_knots[k], n
    secants = np.diff(tau_knots) / np.diff(t_knots)
    slopes = np.empty_like(tau_knots)
    slopes[0], slopes[-1] = secants[0], secants[-1]
    h = np.diff(t_knots)
    w1, w2 = 2 * h[1:] + h[:-1], h[1:] + 2 * h[:-1]  # Fritsch-Butland weighted harmonic mean (PCHIP)
    slopes[1:-1] = (w1 + w2) / (w1 / secants[:-1] + w2 / secants[1:])
    return t_knots, CubicHermiteSpline(t_knots, tau_knots, slopes)


def _sample_toppra(seg: PathSegment, grid: np.ndarray, sd: np.ndarray, knot_grid_index: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) every dt along the segment, and the knots' times (multiples of dt)."""
    ds = np.diff(grid)
    tau_grid = np.concatenate([[0.0], np.cumsum(2.0 * ds / (sd[:-1] + sd[1:]))])
    u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)  # constant path acceleration per grid interval
    t_knots, warp = _grid_aligned_warp(tau_grid[knot_grid_index], dt)
    t = np.arange(int(round(t_knots[-1] / dt)) + 1) * dt
    tau = np.clip(warp(t), 0.0, tau_grid[-1])
    rate, rate_d = warp(t, 1), warp(t, 2)
    i = np.clip(np.searchsorted(tau_grid, tau, side="right") - 1, 0, len(u) - 1)
    h = tau - tau_grid[i]
    v = np.maximum(sd[i] + u[i] * h, 0.0)
    s = np.clip(grid[i] + sd[i] * h + 0.5 * u[i] * h * h, grid[i], grid[i + 1])
    p1, p2 = seg(s, 1), seg(s, 2)
    sd_t = v * rate  # ds/dt
    sdd_t = u[i] * rate ** 2 + v * rate_d  # d2s/dt2
    q = seg(s)
    qd = p1 * sd_t[:, None]
    qdd = p2 * (sd_t ** 2)[:, None] + p1 * sdd_t[:, None]
    qd[0] = qd[-1] = 0.0
    return q, qd, qdd, t_knots



def time_toppra(Q: Any, kinds: Sequence[str], limits: JointLimits, speed: float = 1.0, dt: float = DT_S,
                torque: TorqueModel | None = None, *, grid_step_rad: float = GRID_STEP_RAD) -> JointTrajectory:
    """Time-optimal trajectory along `joint_path(Q, kinds)` (TOPP-RA), re-timed until its samples
    hold the limits (module docstring).

    Args:
        Q: (K, 7) significant poses [rad]; kinds: (K,) "stop" / "via".
        limits: the joint limits; velocity and acceleration are used, scaled by `speed` as in
            `scale_limits`; positions bound the poses and the path.
        speed: override in (0, 1].
        dt: sample period [s].
        torque: if given, joint torque limits too (TOPP-RA's JointTorqueConstraint on RNEA).
        grid_step_rad: TOPP-RA grid spacing along the path [rad].

    Returns:
        The trajectory, method "toppra"; `limits["retime"]` holds the smallest factors by which
        re-timing scaled the velocity, acceleration and torque limits of a segment (1.0: never)
        and the largest number of re-timing rounds a segment took.
    """
    limits = check_limits_object(limits)
    speed = check_speed(speed)
    check_dt(dt)
    if not (math.isfinite(grid_step_rad) and grid_step_rad > 0):
        raise WtpError(f"grid_step_rad must be positive, got {grid_step_rad!r}")
    path = joint_path(Q, kinds, limits)
    scaled = scale_limits(limits, speed)
    vlim, alim = np.asarray(scaled.velocity, float), np.asarray(scaled.acceleration, float)
    tlim = None if torque is None else np.asarray(torque.torque_limits, float)
    used = {"speed": speed, "velocity": vlim.tolist(), "acceleration": alim.tolist()}
    if tlim is not None:
        used["torque"] = tlim.tolist()
    factor_min = {"velocity": 1.0, "acceleration": 1.0, "torque": 1.0}
    rounds_max = 0
    pieces, knot_times = [], {}
    t0 = 0.0
    nominal = _toppra_constraints(vlim, alim, torque, tlim) if path.segments else []
    for seg in path.segments:
        grid, knot_grid_index = _segment_grid(seg, grid_step_rad)
        fv = fa = ft = 1.0
        best = None
        for rounds in range(RETIME_ITERATIONS + 1):
            constraints = nominal if rounds == 0 else _toppra_constraints(
                vlim * fv, alim * fa, torque, None if tlim is None else tlim * ft)
            sd = _toppra_solve(seg, grid, constraints, torque is not None)
            sampled = _sample_toppra(seg, grid, sd, knot_grid_index, dt)
            torques = torque.torques(*sampled[:3]) if torque is not None else None
            rv, ra, rt = limit_ratios(sampled[1], sampled[2], vlim, alim, torques, tlim)
            if best is None or max(rv, ra, rt) < best[0]:
                best = (max(rv, ra, rt), sampled, (fv, fa, ft), rounds)
            if max(rv, ra, rt) <= RETIME_TARGET:
                break
            # Scale each limit that the samples exceed down by its overshoot (a hair more).
            fv *= 0.9995 / rv if rv > RETIME_TARGET else 1.0
            fa *= 0.9995 / ra if ra > RETIME_TARGET else 1.0
            ft *= 0.9995 / rt if rt > RETIME_TARGET else 1.0
        worst, (q, qd, qdd, t_knots), (fv, fa, ft), rounds = best
        if worst > CHECK_TOLERANCE:
            raise WtpError(f"re-timing between pose {seg.first} and pose {seg.last} did not converge: "
                           f"the samples reach {worst:.2%} of a limit after {RETIME_ITERATIONS} rounds")
        factor_min = {"velocity": min(factor_min["velocity"], fv),
                      "acceleration": min(factor_min["acceleration"], fa), "torque": min(factor_min["torque"], ft)}
        rounds_max = max(rounds_max, rounds)
        pieces.append((q, qd, qdd))
        for knot, tk in zip(seg.knots, t_knots):
            knot_times[knot] = t0 + tk
        t0 += t_knots[-1]
    used["retime"] = {**factor_min, "rounds": rounds_max, "target": RETIME_TARGET, "grid_step_rad": grid_step_rad}
    return assemble("toppra", dt, path.poses[0], pieces, _pose_times(path, knot_times), used)


def _pose_times(path: JointPath, knot_times: dict[int, float]) -> np.ndarray:
    """Times of every pose: a duplicate shares the time of the first pose of its run."""
    times = np.zeros(len(path.kinds))
    last = 0.0
    for k in range(len(path.kinds)):
        if k in knot_times:
            last = knot_times[k]
        times[k] = last
    return times
