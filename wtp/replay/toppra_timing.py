"""TOPP-RA: the time-optimal trajectory along the path under joint velocity, acceleration (torque) limits.

Re-timing. TOPP-RA enforces its constraints only at grid points. Here the grid is uniform
between consecutive poses, `GRID_STEP_RAD` apart and at least `MIN_GRID_INTERVALS` intervals per
pair of poses (closely spaced poses bend the path sharply: with 4 intervals a dense-via program
overshot by 19 %); the acceleration and torque constraints use toppra's `Interpolation`
discretisation (the constraint of a grid interval holds at both of its ends; `Collocation`
overshot by up to 3x next to stops); the time law between grid points is toppra's constant path
acceleration (`wtp.replay.time_law.ConstantAccelerationLaw`). The trajectory sampled at `dt` is
then measured, and a stop-to-stop segment whose samples exceed a limit by more than
`RETIME_TARGET` (0.1 %) is solved again with that limit scaled down by the measured overshoot, at
most `RETIME_ITERATIONS` times; the best round is kept if it is within `CHECK_TOLERANCE`
(100.5 %), else a WtpError. What was used is in `limits["retime"]`. Measured on the ten shipped
programs with vias (taught by `wtp batch`): overshoot before re-timing <= 0.8 % (acceleration
factors 0.992-1.0, at most one round); durations within 2 % of toppra's own at four times the
grid density (a test).

Grid alignment. Each stop-to-stop segment is stretched uniformly so that it lasts a whole
number of samples (`TimedSegment`: at most one dt slower per segment, velocities scaled by the
stretch, accelerations by its square): every stop lands on a sample, the vias are passed between
samples at their exact `pose_times_s`. (Until this was changed, a per-pose warp delayed every
via to the next sample; with vias ~20 ms apart, as taught programs have, its curvature added up
to 40 % of the acceleration limit, which the re-timing paid for with acceleration factors of
0.55-0.77 and durations up to 23 % longer, pick_and_place 2.45 s instead of 2.00 s: the "0.05 %
typical overshoot" stated then held only for vias far apart.)

Jerk bound (`jerk_limited`), per segment, every candidate checked on the 2 ms samples
(velocity, acceleration, and jerk by finite differences):

1. TOPP-RA's time law box-filtered (`BoxFilteredLaw`, the window from the largest acceleration
   swing over the jerk limit, ~22 ms with the LWR's limits), still exactly on the path. Kept if
   it holds every limit: segments between poses far apart, where only the switching makes jerk.
2. Else a jerk-bounded profile by linear programming on TOPP-RA's grid
   (`wtp.replay.jerk_profile`: sd^2 at the grid points under the acceleration limits and a
   linearised, never optimistic jerk bound, below TOPP-RA's profile), played on a fine time law
   (`_fine_law`), box-filtered over `PROFILE_FILTER_S`, and tightened locally (the LP's bounds
   around a sample that exceeds a limit, by the overshoot) for at most `PROFILE_ROUNDS` solves.
   Why: at the corners among closely taught vias the filter of 1. averages the path speed across
   the valley that the acceleration limit dictates and overshoots there; capping the speed around
   each overshoot (3.) until the samples held cost up to 1.31x the unbounded duration on the
   shipped zoo programs, 1.17x on deburring_pass, where the LP's profile costs 1.01-1.08x.
3. Where the LP finds nothing, and with torque limits (which it does not hold), the earlier
   re-timing: where a sample exceeds the velocity, acceleration or jerk limit, the path speed is
   capped around it (a toppra constraint sd <= cap, by the overshoot's inverse, square root or
   cube root), or the window of 1. widened where the switching makes the jerk; a feasible
   round's caps are then raised by the slack its samples leave (`RELAX_ROUNDS`).

Measured on the 40 shipped programs with vias (programs/ and programs/zoo/, taught by `wtp
teach`): 1.01-1.14x the unbounded duration (before the LP: 1.05-1.31x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.ndimage import minimum_filter1d

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.jerk_profile import JerkProfile
from wtp.replay.path import JointPath, PathSegment, joint_path
from wtp.replay.reachability import passes, stage_data
from wtp.replay.time_law import BoxFilteredLaw, ConstantAccelerationLaw, TimedSegment
from wtp.replay.trajectory import (
    CHECK_TOLERANCE,
    DT_S,
    NDOF,
    JointTrajectory,
    TorqueModel,
    assemble,
    check_dt,
    check_duration,
    check_limits_object,
    check_speed,
    duration_lower_bound,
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
JERK_RETIME_ITERATIONS = 16
RELAX_ROUNDS = 2
PROFILE_ROUNDS = 12
PROFILE_TIGHTEN = 0.995
"""A bound of the LP is scaled by this over the overshoot of the sample that exceeds it."""
PROFILE_SETTLE_ROUNDS = 4
"""From this round on, the LP rounds stop at a round within `CHECK_TOLERANCE` (the first ones
aim at `RETIME_TARGET`)."""
PROFILE_FILTER_S = 0.004
"""Box filter window of the LP profile's time law [s] (widened where the ramps at the stops need it)."""
FINE_STEPS_PER_SAMPLE = 0.25
"""The LP profile's time law takes steps of at most this many samples (`_fine_law`)."""
RELINEARISE = 1.1
"""The jerk LP is solved again linearised at this much (in sd^2) above its first solution."""
"""LP solves per segment at most for the jerk-bounded profile (`wtp.replay.jerk_profile`)."""
"""Times the jerk-limited re-timing raises its speed caps by the slack a feasible round leaves."""
"""The same with the jerk bound (a round that only widens the jerk filter solves nothing again)."""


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
    """Path velocities sd at the grid points, at rest at both ends (TOPP-RA's passes, compiled:
    `wtp.replay.reachability`, on toppra's constraint data)."""
    a, b, c, low, high = stage_data(constraints, seg, grid)
    status, xs, _ = passes(a, b, c, low, high, np.diff(grid), 0.0)
    if status != 1 or not np.all(np.isfinite(xs)):
        hint = " (is a pose's gravity torque above its limit?)" if torque else ""
        reason = "the path is not controllable" if status == 0 else "its forward pass failed (numerical error)"
        raise WtpError(f"TOPP-RA found no feasible timing between pose {seg.first} and pose {seg.last}: "
                       f"{reason}{hint}")
    sd = np.sqrt(np.maximum(xs, 0.0))
    sd[0] = sd[-1] = 0.0
    if np.any(sd[:-1] + sd[1:] <= 0.0):
        raise WtpError(f"TOPP-RA stalled between pose {seg.first} and pose {seg.last} (zero path velocity)")
    return sd


def _jerk_ratio(qdd: np.ndarray, jlim: np.ndarray, dt: float) -> float:
    """Largest |finite-difference jerk of the samples| / limit."""
    return float(np.max(np.abs(np.diff(qdd, axis=0)) / (dt * jlim))) if len(qdd) > 1 else 0.0


def _initial_width(qdd: np.ndarray, jlim: np.ndarray, dt: float) -> float:
    """The shortest box window [s] over which the unfiltered acceleration swings by at most
    jerk limit * window on every joint: the filtered jerk is about that swing / window."""
    m_max = max(1, len(qdd) - 1)
    for m in range(1, m_max + 1):
        swing = np.max(np.abs(qdd[m:] - qdd[:-m]), axis=0)
        if np.all(swing <= 0.98 * jlim * m * dt):
            return m * dt
    return m_max * dt


@dataclass
class _Round:
    worst: float
    timed: TimedSegment
    samples: tuple
    factors: tuple
    rounds: int


def _time_segment(seg: PathSegment, grid_step_rad: float, dt: float, vlim: np.ndarray, alim: np.ndarray,
                  jlim: np.ndarray | None, torque: TorqueModel | None, tlim: np.ndarray | None,
                  nominal: list) -> _Round:
    """One stop-to-stop segment timed and re-timed until its samples hold the limits (module docstring)."""
    grid, knot_grid_index = _segment_grid(seg, grid_step_rad)
    if jlim is not None:
        return _time_segment_jerk_bounded(seg, grid, knot_grid_index, dt, vlim, alim, jlim, torque, tlim, nominal)
    fv = fa = ft = 1.0
    best: _Round | None = None
    for rounds in range(RETIME_ITERATIONS + 1):
        constraints = nominal if rounds == 0 else _toppra_constraints(
            vlim * fv, alim * fa, torque, None if tlim is None else tlim * ft)
        law = ConstantAccelerationLaw(grid, _toppra_solve(seg, grid, constraints, torque is not None))
        timed = TimedSegment(seg, law, knot_grid_index, dt)
        sampled = timed.samples()
        torques = torque.torques(*sampled) if torque is not None else None
        rv, ra, rt = limit_ratios(sampled[1], sampled[2], vlim, alim, torques, tlim)
        worst = max(rv, ra, rt)
        if best is None or worst < best.worst:
            best = _Round(worst, timed, sampled, (fv, fa, ft, None), rounds)
        if worst <= RETIME_TARGET:
            break
        # Scale each limit that the samples exceed down by its overshoot (a hair more).
        fv *= 0.9995 / rv if rv > RETIME_TARGET else 1.0
        fa *= 0.9995 / ra if ra > RETIME_TARGET else 1.0
        ft *= 0.9995 / rt if rt > RETIME_TARGET else 1.0
    return _converged(best, seg, RETIME_ITERATIONS)


def _sampled_ratios(sampled: tuple, vlim: np.ndarray, alim: np.ndarray, jlim: np.ndarray, dt: float):
    """Per-sample |value| / limit, the largest over the joints: velocity, acceleration (N + 1,), jerk (N,)."""
    jerk = np.abs(np.diff(sampled[2], axis=0)) / (dt * jlim)
    return (np.max(np.abs(sampled[1]) / vlim, axis=1), np.max(np.abs(sampled[2]) / alim, axis=1),
            np.max(jerk, axis=1) if len(jerk) else np.zeros(0))


def _time_segment_jerk_bounded(seg: PathSegment, grid: np.ndarray, knot_grid_index: np.ndarray, dt: float,
                               vlim: np.ndarray, alim: np.ndarray, jlim: np.ndarray, torque: TorqueModel | None,
                               tlim: np.ndarray | None, nominal: list) -> _Round:
    """The jerk-limited timing of a segment (module docstring): TOPP-RA box-filtered if that holds
    every limit already; else the jerk-bounded LP profile (`wtp.replay.jerk_profile`), box-filtered
    over a short window and tightened around the samples that exceed a limit; the speed-capping
    re-timing where the LP finds nothing (and with torque limits, which the LP does not hold)."""
    if torque is not None:
        return _time_segment_jerk_limited(seg, grid, knot_grid_index, dt, vlim, alim, jlim, torque, tlim)
    sd = _toppra_solve(seg, grid, nominal, False)
    law = ConstantAccelerationLaw(grid, sd)
    width = _initial_width(TimedSegment(seg, law, knot_grid_index, dt).samples()[2], jlim, dt)
    timed = TimedSegment(seg, BoxFilteredLaw(law, width), knot_grid_index, dt)
    sampled = timed.samples()
    worst = max(float(np.max(r, initial=0.0)) for r in _sampled_ratios(sampled, vlim, alim, jlim, dt))
    if worst <= RETIME_TARGET:
        return _Round(worst, timed, sampled, (1.0, 1.0, 1.0, width), 0)
    found = _jerk_profile_rounds(seg, grid, knot_grid_index, dt, vlim, alim, jlim, sd ** 2)
    if found is not None:
        return found
    return _time_segment_jerk_limited(seg, grid, knot_grid_index, dt, vlim, alim, jlim, torque, tlim)


def _jerk_profile_rounds(seg: PathSegment, grid: np.ndarray, knot_grid_index: np.ndarray, dt: float,
                         vlim: np.ndarray, alim: np.ndarray, jlim: np.ndarray, x_topp: np.ndarray) -> _Round | None:
    """The LP profile, played on a fine time law (`_fine_law`) box-filtered over `PROFILE_FILTER_S`,
    checked on the samples and tightened around each sample that exceeds a limit (or the window
    widened where the ramps at the stops make the jerk), at most `PROFILE_ROUNDS` solves. The first
    round holding every limit to `RETIME_TARGET` is kept, else the best within `CHECK_TOLERANCE`;
    None if there is none (or the LP fails)."""
    profile = JerkProfile(seg, grid, x_topp, alim, jlim)
    width, best = PROFILE_FILTER_S, None
    step = float(np.max(np.diff(grid)))
    for rounds in range(1, PROFILE_ROUNDS + 1):
        x = profile.solve()
        if x is not None and rounds == 1:
            # Linearised at TOPP-RA's speeds the jerk rows are tight where the profile is much slower
            # (the corners): once more near the profile found.
            profile.reference(RELINEARISE * x)
            x = profile.solve()
        if x is None or np.any(x[1:-1] <= 0.0):
            break
        law = _fine_law(grid, x, dt)
        if not math.isfinite(law.duration):
            break
        timed = TimedSegment(seg, BoxFilteredLaw(law, width), knot_grid_index, dt)
        sampled = timed.samples()
        ratios = _sampled_ratios(sampled, vlim, alim, jlim, dt)
        worst = max(float(np.max(r, initial=0.0)) for r in ratios)
        if best is None or worst < best.worst:
            best = _Round(worst, timed, sampled, (1.0, 1.0, 1.0, width), rounds)
        if worst <= RETIME_TARGET or (rounds >= PROFILE_SETTLE_ROUNDS and best.worst <= CHECK_TOLERANCE):
            return best
        t = np.arange(timed.n_samples + 1) * dt
        s, sd_t, _ = timed.law.state(timed.rate * t)
        sd_t = timed.rate * sd_t
        widen = 1.0
        for quantity, ratio in zip(("velocity", "acceleration", "jerk"), ratios):
            for i in np.flatnonzero(ratio > RETIME_TARGET):
                if quantity == "jerk" and min(t[i], timed.duration - t[i]) <= 1.5 * width:
                    widen = max(widen, ratio[i])
                else:
                    profile.tighten(s[i], max(2.0 * step, sd_t[i] * width), PROFILE_TIGHTEN / ratio[i], quantity)
        width *= 1.0005 * widen if widen > 1.0 else 1.0
    return best if best is not None and best.worst <= CHECK_TOLERANCE else None


def _fine_law(grid: np.ndarray, x: np.ndarray, dt: float) -> ConstantAccelerationLaw:
    """The profile x = sd^2 at the grid points as a time law whose path acceleration changes in
    steps much shorter than a sample: each grid interval is split into pieces lasting at most
    `FINE_STEPS_PER_SAMPLE` dt, x
    interpolated by a cubic spline through the grid points (C2: the path acceleration x' / 2
    changes smoothly; PCHIP's zero slopes at the extrema of x kinked it). (A constant path acceleration
    per interval would step the joint acceleration at every grid point, by up to the jerk limit
    times the interval's duration: 30 ms at the corners' low speeds; and where a sample spans
    two grid points it sees two steps.)"""
    from scipy.interpolate import CubicSpline

    sd = np.sqrt(np.maximum(x, 0.0))
    durations = 2.0 * np.diff(grid) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    parts = np.clip(np.ceil(durations / (FINE_STEPS_PER_SAMPLE * dt)), 1, 64).astype(int)
    if np.all(parts == 1):
        return ConstantAccelerationLaw(grid, sd)
    fine = np.concatenate([np.linspace(a, b, m + 1)[:-1] for a, b, m in zip(grid[:-1], grid[1:], parts)] + [grid[-1:]])
    interval = np.clip(np.searchsorted(grid, fine, side="right") - 1, 0, len(grid) - 2)
    # Between its two grid values on every interval (no overshoot, no stall at zero speed); linear
    # (constant path acceleration from and to rest) on the first and the last.
    lo, hi = np.minimum(x[:-1], x[1:])[interval], np.maximum(x[:-1], x[1:])[interval]
    x_fine = np.clip(CubicSpline(grid, x)(fine), lo, hi)
    ends = (interval == 0) | (interval == len(grid) - 2)
    x_fine[ends] = np.interp(fine[ends], grid, x)
    return ConstantAccelerationLaw(fine, np.sqrt(x_fine))


def _converged(best: _Round, seg: PathSegment, iterations: int) -> _Round:
    if best.worst > CHECK_TOLERANCE:
        raise WtpError(f"re-timing between pose {seg.first} and pose {seg.last} did not converge: "
                       f"the samples reach {best.worst:.2%} of a limit after {iterations} rounds")
    return best


def _time_segment_jerk_limited(seg: PathSegment, grid: np.ndarray, knot_grid_index: np.ndarray, dt: float,
                               vlim: np.ndarray, alim: np.ndarray, jlim: np.ndarray, torque: TorqueModel | None,
                               tlim: np.ndarray | None) -> _Round:
    """The speed-capping jerk-limited re-timing of a segment (module docstring, 3.): TOPP-RA, box filter, then where a
    sample exceeds a limit the path speed is capped around it (by the overshoot's cube root for
    the jerk, square root for the acceleration), or the filter widened where the jerk comes from
    the time law's switching rather than the path's shape."""
    cap = np.full(len(grid), np.inf)
    ft, width, law = 1.0, None, None
    best: _Round | None = None
    relaxed = 0
    third = seg.spline.derivative(3)
    for rounds in range(JERK_RETIME_ITERATIONS + 1):
        if law is None:
            constraints = _toppra_constraints(vlim, alim, torque, None if tlim is None else tlim * ft)
            if np.any(np.isfinite(cap)):
                constraints.append(_path_speed_cap(cap))
            law = ConstantAccelerationLaw(grid, _toppra_solve(seg, grid, constraints, torque is not None))
            if width is None:
                width = _initial_width(TimedSegment(seg, law, knot_grid_index, dt).samples()[2], jlim, dt)
        timed = TimedSegment(seg, BoxFilteredLaw(law, width), knot_grid_index, dt)
        sampled = timed.samples()
        torques = torque.torques(*sampled) if torque is not None else None
        rv, ra, rt = limit_ratios(sampled[1], sampled[2], vlim, alim, torques, tlim)
        jerk = np.diff(sampled[2], axis=0) / dt
        rj = float(np.max(np.abs(jerk) / jlim)) if len(jerk) else 0.0
        worst = max(rv, ra, rt, rj)
        if worst <= RETIME_TARGET:
            # Feasible: the caps may have overshot (each is set from one round's samples); raise them
            # once by the slack the samples leave, kept if that still holds.
            if best is None or best.worst > RETIME_TARGET or timed.duration < best.timed.duration:
                best = _Round(worst, timed, sampled, (1.0, 1.0, ft, width), rounds)
            if relaxed >= RELAX_ROUNDS or not np.any(np.isfinite(cap)):
                break
            s_t = timed.law.state(timed.rate * np.arange(timed.n_samples + 1) * dt)[0]
            jerk_t = np.abs(np.diff(sampled[2], axis=0)) / jlim
            local = np.minimum.reduce([0.999 / np.maximum(np.max(np.abs(sampled[1]) / vlim, axis=1), 1e-9),
                                       (0.999 / np.maximum(np.max(np.abs(sampled[2]) / alim, axis=1), 1e-9)) ** 0.5,
                                       (0.999 / np.maximum(np.max(np.r_[jerk_t, jerk_t[-1:]], axis=1), 1e-9)) ** (1 / 3)])
            order = np.argsort(s_t)
            slack = np.interp(grid, s_t[order], local[order])
            # The smallest slack within a few grid points (a raised cap also speeds its neighbourhood).
            slack = np.clip(minimum_filter1d(slack, size=2 * max(1, int(round(width / dt))) + 1, mode="nearest"),
                            1.0, 1.2)
            if np.max(slack[np.isfinite(cap)], initial=1.0) < 1.005:
                break
            relaxed += 1
            cap = cap * slack
            law = None
            continue
        if best is None or (best.worst > RETIME_TARGET and worst < best.worst):
            best = _Round(worst, timed, sampled, (1.0, 1.0, ft, width), rounds)
        if best.worst <= RETIME_TARGET and relaxed:
            break  # the relaxed caps fail: keep the feasible round
        t = np.arange(timed.n_samples + 1) * dt
        s, sd, sdd = timed.law.state(timed.rate * t)
        sd, sdd = timed.rate * sd, timed.rate ** 2 * sdd
        caps_before = cap.copy()
        ratio_v = np.max(np.abs(sampled[1]) / vlim, axis=1)
        ratio_a = np.max(np.abs(sampled[2]) / alim, axis=1)
        for ratio, power in ((ratio_v, 1.0), (ratio_a, 0.5)):
            for i in np.flatnonzero(ratio > RETIME_TARGET):
                _lower_cap(cap, grid, s[i], sd[i] * width, sd[i] * (0.999 / ratio[i]) ** power)
        if rj > RETIME_TARGET:
            # Where the path's shape makes much of the jerk (q3 sd^3 + 3 q2 sd sdd, q3 and q2 the
            # path's third and second derivatives; 30 % or more), slow down there; where the time
            # law's switching makes nearly all of it (q1 sddd), widen the filter.
            mid = 0.5 * (s[1:] + s[:-1])
            sd_mid, sdd_mid = 0.5 * (sd[1:] + sd[:-1]), 0.5 * (sdd[1:] + sdd[:-1])
            shape = third(mid) * (sd_mid ** 3)[:, None] + 3 * seg(mid, 2) * (sd_mid * sdd_mid)[:, None]
            ratio_j = np.abs(jerk) / jlim
            widen = 1.0
            for i in np.flatnonzero(np.max(ratio_j, axis=1) > RETIME_TARGET):
                j = int(np.argmax(ratio_j[i]))
                if abs(shape[i, j]) >= 0.3 * abs(jerk[i, j]):
                    _lower_cap(cap, grid, mid[i], sd_mid[i] * width, sd_mid[i] * (0.999 / ratio_j[i, j]) ** (1 / 3))
                else:
                    widen = max(widen, ratio_j[i, j])
            width *= 1.0005 * widen if widen > 1.0 else 1.0
        if rt > RETIME_TARGET:
            ft *= 0.9995 / rt
        if rt > RETIME_TARGET or not np.array_equal(cap, caps_before):
            law = None
    return _converged(best, seg, JERK_RETIME_ITERATIONS)


def _lower_cap(cap: np.ndarray, grid: np.ndarray, s: float, radius: float, value: float) -> None:
    """Caps the path speed at `value` [rad/s] on the grid points within half of `radius` (at least
    2 grid steps) of path parameter `s` [rad]: narrower than the filter's reach, which smears a
    cap, so that a cap too narrow is deepened next round rather than one too wide costing time."""
    step = float(np.max(np.diff(grid))) if len(grid) > 1 else 0.0
    near = np.abs(grid - s) <= max(0.5 * radius, 2.0 * step)
    cap[near] = np.minimum(cap[near], max(value, 1e-3))


def _path_speed_cap(cap: np.ndarray):
    """A toppra constraint sd <= cap at the grid points (sd^2 bounded: toppra's x bound)."""
    from toppra.constraint.linear_constraint import LinearConstraint

    class PathSpeedCap(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = _NDOF

        def compute_constraint_params(self, path, gridpoints):
            bound = np.where(np.isfinite(cap), cap, 1e6) ** 2
            return None, None, None, None, None, None, np.column_stack([np.zeros_like(bound), bound])

    return PathSpeedCap()


def toppra_segments(path: JointPath, scaled: JointLimits, dt: float, torque: TorqueModel | None = None, *,
                    grid_step_rad: float = GRID_STEP_RAD, jerk_limited: bool = False, method: str = "toppra",
                    speed: float = 1.0) -> tuple[list[_Round], dict]:
    """Every stop-to-stop segment of `path` timed by TOPP-RA under the (already scaled) limits, with
    the jerk bound if `jerk_limited`; and the `limits` entry of the trajectory (what was used).
    Refused (WtpError) once the segments would last over MAX_DURATION_S, before more are sampled;
    `method` and `speed` (the override the limits were scaled by) only word that refusal."""
    vlim, alim = np.asarray(scaled.velocity, float), np.asarray(scaled.acceleration, float)
    jlim = np.asarray(scaled.jerk, float) if jerk_limited else None
    tlim = None if torque is None else np.asarray(torque.torque_limits, float)
    used: dict = {"velocity": vlim.tolist(), "acceleration": alim.tolist()}
    if jlim is not None:
        used["jerk"] = jlim.tolist()
    if tlim is not None:
        used["torque"] = tlim.tolist()
    nominal = _toppra_constraints(vlim, alim, torque, tlim) if path.segments else []
    rounds, elapsed = [], 0.0
    for seg in path.segments:
        # A segment's law is refused past MAX_DURATION_S before it is sampled (`TimedSegment`); the
        # segments together too, before the next one is timed.
        rounds.append(_time_segment(seg, grid_step_rad, dt, vlim, alim, jlim, torque, tlim, nominal))
        elapsed += rounds[-1].timed.duration
        check_duration(elapsed, method, speed, at_least=True)
    factors = [r.factors for r in rounds] or [(1.0, 1.0, 1.0, None)]
    used["retime"] = {"velocity": min(f[0] for f in factors), "acceleration": min(f[1] for f in factors),
                      "torque": min(f[2] for f in factors), "rounds": max((r.rounds for r in rounds), default=0),
                      "target": RETIME_TARGET, "grid_step_rad": grid_step_rad}
    if jlim is not None:
        used["retime"]["filter_width_s"] = max((f[3] for f in factors if f[3] is not None), default=0.0)
    return rounds, used


def time_toppra(Q: Any, kinds: Sequence[str], limits: JointLimits, speed: float = 1.0, dt: float = DT_S,
                torque: TorqueModel | None = None, *, grid_step_rad: float = GRID_STEP_RAD,
                jerk_limited: bool = False) -> JointTrajectory:
    """Time-optimal trajectory along `joint_path(Q, kinds)` (TOPP-RA), re-timed until its samples
    hold the limits (module docstring).

    Args:
        Q: (K, 7) significant poses [rad]; kinds: (K,) "stop" / "via".
        limits: the joint limits; velocity and acceleration (and jerk, if `jerk_limited`) are
            used, scaled by `speed` as in `scale_limits`; positions bound the poses and the path.
        speed: override in (0, 1].
        dt: sample period [s].
        torque: if given, joint torque limits too (TOPP-RA's JointTorqueConstraint on RNEA).
        grid_step_rad: TOPP-RA grid spacing along the path [rad].
        jerk_limited: also hold the jerk limits (finite differences of the sampled acceleration):
            the time law is box-filtered (`wtp.replay.time_law.BoxFilteredLaw`), still exactly
            on the path.

    Returns:
        The trajectory, method "toppra"; `limits["retime"]` holds the smallest factors by which
        re-timing scaled the velocity, acceleration and torque limits of a segment (1.0: never),
        the largest number of re-timing rounds a segment took and, jerk-limited, the widest
        filter window [s]; `limits["jerk_limited"]` says which.
    """
    limits = check_limits_object(limits)
    speed = check_speed(speed)
    check_dt(dt)
    if not (math.isfinite(grid_step_rad) and grid_step_rad > 0):
        raise WtpError(f"grid_step_rad must be positive, got {grid_step_rad!r}")
    path = joint_path(Q, kinds, limits)
    scaled = scale_limits(limits, speed)
    check_duration(duration_lower_bound(path.poses, path.kinds, scaled), "toppra", speed, at_least=True)
    rounds, used = toppra_segments(path, scaled, dt, torque, grid_step_rad=grid_step_rad, jerk_limited=jerk_limited,
                                   speed=speed)
    used = {"speed": speed, **used, "jerk_limited": bool(jerk_limited)}
    pieces, knot_times, t0 = [], {}, 0.0
    for r in rounds:
        pieces.append(r.samples)
        for knot, tk in zip(r.timed.segment.knots, r.timed.knot_times):
            knot_times[knot] = t0 + tk
        t0 += r.timed.duration
    return assemble("toppra", dt, path.poses[0], pieces, pose_times(path, knot_times), used)


def pose_times(path: JointPath, knot_times: dict[int, float]) -> np.ndarray:
    """Times of every pose: a duplicate shares the time of the first pose of its run."""
    times = np.zeros(len(path.kinds))
    last = 0.0
    for k in range(len(path.kinds)):
        if k in knot_times:
            last = knot_times[k]
        times[k] = last
    return times
