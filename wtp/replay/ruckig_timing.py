"""Ruckig: jerk-limited replay along the taught path (community edition, offline `calculate` only).

`time_ruckig` passes every significant pose, at rest at the stops and at speed through the vias,
under the joint velocity, acceleration and jerk limits, and stays close to the path the keyframes
were checked against (`wtp.replay.path`). Ruckig's community edition has no offline intermediate
waypoints (that API calls a cloud service), so it is used the way an interpolator would be, one
state-to-state move at a time:

1. A time-optimal REFERENCE along the path: TOPP-RA with the jerk bound
   (`toppra_segments(..., jerk_limited=True)`), planned under `REFERENCE_MARGIN` of the limits so
   that its states are strictly inside what Ruckig accepts. It gives every pose a state on the
   path: the position, the velocity along the path's tangent and the acceleration.
2. Ruckig moves from each pose's reference state to the next one's (zero velocity and
   acceleration at the stops), synchronised, lasting as long as the reference between the two
   (Ruckig's `minimum_duration`; it is feasible, so Ruckig needs no longer). Moves between vias
   are not rounded to whole samples: a move between two moving states cannot be stretched by a
   fraction of a sample without a detour (Ruckig's `Discrete` durations made detours of tenths of
   a rad), so the vias are passed between samples; the move into a stop is, so every stop lands
   on a sample. The concatenated moves are then sampled every dt.
3. Each move is checked against the reference between its two poses (the reference at the same
   fraction of the move's time, an upper bound of the distance to the path): joint deviation
   <= `JOINT_TOLERANCE_RAD` and, given `tcp`, TCP deviation <= `TCP_TOLERANCE_M`. A move that
   strays is split at the reference's middle time into two moves through that intermediate
   reference state, until it holds or the moves are `MIN_MOVE_S` short. The largest deviations
   left are in `limits["path_deviation"]`.

Why not Ruckig tracking the reference online (as MoveIt smooths a time-parameterised path): it
lags the reference and cuts its corners by however much the reference is infeasible, with no
bound on the deviation and no exact passage of the poses; with a jerk-feasible reference it
would track it closely anyway, so the offline moves give the same motion with checked bounds.
A reference of TOPP-RA without the jerk bound is no good either: its accelerations jump at the
switching points, and Ruckig, forced through those states, makes detours of tenths of a rad.

Every move's samples hold the limits by construction (Ruckig's profiles: velocity, acceleration
and jerk bounded, the jerk piecewise constant, so the sampled finite differences too); moves
join with continuous position, velocity and acceleration.

`soft_start` is a reduced-speed rest-to-rest move from wherever the arm is to the first pose,
run before a replay instead of jumping there as fast as possible.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.path import joint_path
from wtp.replay.time_law import TimedSegment
from wtp.replay.toppra_timing import pose_times, toppra_segments
from wtp.replay.trajectory import (
    DT_S,
    DUPLICATE_TOLERANCE_RAD,
    NDOF,
    JointTrajectory,
    assemble,
    check_dt,
    check_duration,
    check_joint_vector,
    check_limits_object,
    check_speed,
    duration_lower_bound,
    scale_limits,
)

_NDOF = NDOF
REFERENCE_MARGIN = 0.99
"""The reference is planned under this fraction of the velocity, acceleration and jerk limits."""
JOINT_TOLERANCE_RAD = 1e-3
"""Largest joint deviation [rad] of a Ruckig move from the reference before it is split."""
TCP_TOLERANCE_M = 0.3e-3
"""Largest TCP deviation [m] of a Ruckig move from the reference before it is split (with `tcp`)."""
MIN_MOVE_S = 0.016
"""Moves are not split below this duration of the reference [s]."""
FIRST_MOVE_S = 0.04
"""Moves are first cut to at most this duration of the reference [s], then split where they stray
(0.04 s: about the length of the moves that hold the tolerances on the bench's program, so few
are planned twice; at 0.06 s a third were split, and planning took 20 % longer)."""
TCP_CHECK_EVERY = 12
"""The TCP deviation is computed on every this many samples of a move (and its last)."""


def _limits_dict(scaled: JointLimits) -> dict:
    return {"velocity": list(map(float, scaled.velocity)), "acceleration": list(map(float, scaled.acceleration)),
            "jerk": list(map(float, scaled.jerk))}


class _Mover:
    """Ruckig state-to-state moves under fixed limits."""

    def __init__(self, scaled: JointLimits, dt: float):
        from ruckig import Ruckig

        self.dt = dt
        self.otg = Ruckig(_NDOF, dt)
        self.limits = [np.asarray(getattr(scaled, n), float) for n in ("velocity", "acceleration", "jerk")]

    def move(self, start: Sequence[np.ndarray], target: Sequence[np.ndarray], what: str, *,
             minimum_duration: float | None = None, discrete: bool = False):
        """Ruckig's trajectory (`_Sampled`) from state `start` to state `target` (each (q, qd, qdd)),
        lasting at least `minimum_duration` [s], or a whole number of dt if `discrete`."""
        from ruckig import DurationDiscretization, InputParameter, Result, RuckigError, Trajectory

        inp = InputParameter(_NDOF)
        inp.current_position, inp.current_velocity, inp.current_acceleration = (list(map(float, x)) for x in start)
        inp.target_position, inp.target_velocity, inp.target_acceleration = (list(map(float, x)) for x in target)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = (x.tolist() for x in self.limits)
        if discrete:
            inp.duration_discretization = DurationDiscretization.Discrete
        if minimum_duration is not None:
            inp.minimum_duration = float(minimum_duration)
        trajectory = Trajectory(_NDOF)
        try:
            result = self.otg.calculate(inp, trajectory)
        except RuckigError as e:
            raise WtpError(f"Ruckig {what}: {str(e).strip()}") from e
        if result not in (Result.Working, Result.Finished):
            raise WtpError(f"Ruckig {what}: no trajectory ({result})")
        return _Sampled(trajectory)

    def inside(self, state: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The state with its velocity and acceleration clipped to 99.9 % of the limits (a reference
        evaluated between its samples may touch them)."""
        q, qd, qdd = state
        v, a, _ = self.limits
        return q, np.clip(qd, -0.999 * v, 0.999 * v), np.clip(qdd, -0.999 * a, 0.999 * a)


class _Sampled:
    """A Ruckig trajectory evaluated at many times: Ruckig's own `at_time`, one time after another
    (0.6 us a call; reading its per-joint profiles into arrays to evaluate them vectorised cost
    more than it saved, ~25 us a move before the first sample)."""

    def __init__(self, trajectory):
        self.trajectory, self.duration = trajectory, trajectory.duration

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at times [s] (clipped to the trajectory), each (len(times), 7)."""
        at_time, flat = self.trajectory.at_time, itertools.chain.from_iterable
        times = np.clip(np.asarray(times, float), 0.0, self.duration).tolist()
        states = np.fromiter(flat(flat(at_time(t) for t in times)), float, 3 * _NDOF * len(times))
        states = states.reshape(len(times), 3, _NDOF)
        return states[:, 0].copy(), states[:, 1].copy(), states[:, 2].copy()


def _ruckig_move(q0: np.ndarray, q1: np.ndarray, scaled: JointLimits, dt: float, what: str):
    """A jerk-limited time-optimal move from rest at q0 to rest at q1, duration a multiple of dt."""
    rest = np.zeros(_NDOF)
    trajectory = _Mover(scaled, dt).move((q0, rest, rest), (q1, rest, rest), what, discrete=True)
    q, qd, qdd = trajectory.sample(np.arange(max(1, int(round(trajectory.duration / dt))) + 1) * dt)
    q[0], q[-1] = q0, q1  # exact ends (Ruckig's are within ~1e-15)
    qd[0] = qd[-1] = qdd[0] = qdd[-1] = 0.0
    return q, qd, qdd


@dataclass
class _Move:
    """A pending or accepted Ruckig move between reference times ta and tb."""

    ta: float
    tb: float
    start: tuple
    target: tuple
    trajectory: Any = None
    done: bool = False  # checked and accepted


class _SegmentFollower:
    """Ruckig moves through the poses of one stop-to-stop segment, split where they stray (module
    docstring). The moves are planned and checked a round at a time: one vectorised evaluation of
    the reference and of the TCP per round, not per move."""

    def __init__(self, mover: _Mover, reference: TimedSegment, poses: np.ndarray,
                 tcp: Callable[[np.ndarray], np.ndarray] | None):
        self.mover, self.reference, self.tcp = mover, reference, tcp
        self.poses = poses  # (M, 7): the exact poses at the reference's knot times
        self.joint_max, self.tcp_max = 0.0, 0.0
        self.moves: list[_Move] = []
        self.what = f"move between pose {reference.segment.first} and pose {reference.segment.last}"

    def _states(self, times: np.ndarray) -> list[tuple]:
        q, qd, qdd = self.reference.state(np.asarray(times, float))
        return [self.mover.inside((q[i], qd[i], qdd[i])) for i in range(len(times))]

    def run(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """The segment's samples every dt, and each pose's time from the segment's start [s]."""
        times = self.reference.knot_times
        states = self._states(times)
        rest = np.zeros(_NDOF)
        states = [(self.poses[k], rest, rest) if k in (0, len(times) - 1) else (self.poses[k], *states[k][1:])
                  for k in range(len(times))]
        # First cut: moves of at most FIRST_MOVE_S of the reference (most are then accepted at once).
        cuts = [np.linspace(times[k], times[k + 1], max(1, int(math.ceil((times[k + 1] - times[k]) / FIRST_MOVE_S))) + 1)
                for k in range(len(times) - 1)]
        inner = np.concatenate([c[1:-1] for c in cuts])
        inner_states = iter(self._states(inner)) if len(inner) else iter(())
        pending = []
        for k, c in enumerate(cuts):
            chain = [states[k]] + [next(inner_states) for _ in c[1:-1]] + [states[k + 1]]
            pending += [_Move(c[i], c[i + 1], chain[i], chain[i + 1]) for i in range(len(c) - 1)]
        while True:
            for move in pending:
                if move.trajectory is None:
                    try:
                        move.trajectory = self.mover.move(move.start, move.target, self.what,
                                                          minimum_duration=move.tb - move.ta)
                    except WtpError:
                        if move.tb - move.ta < 2 * MIN_MOVE_S:
                            raise
            split = self._check(pending)
            if not split:
                break
            middles = self._states([0.5 * (pending[i].ta + pending[i].tb) for i in sorted(split)])
            middle_of = dict(zip(sorted(split), middles))
            refined = []
            for i, move in enumerate(pending):
                if i in middle_of:
                    tm, middle = 0.5 * (move.ta + move.tb), middle_of[i]
                    refined += [_Move(move.ta, tm, move.start, middle), _Move(tm, move.tb, middle, move.target)]
                else:
                    refined.append(move)
            pending = refined
        self.moves = pending
        # The move into the stop ends the segment on a sample (a move ending at rest can be stretched).
        last, elapsed = self.moves[-1], sum(m.trajectory.duration for m in self.moves[:-1])
        rounded = math.ceil((elapsed + last.trajectory.duration) / self.mover.dt - 1e-9) * self.mover.dt - elapsed
        last.trajectory = self.mover.move(last.start, last.target, self.what, minimum_duration=rounded)
        ends = np.cumsum([m.trajectory.duration for m in self.moves])
        pose_times_s = np.concatenate([[0.0], [ends[i] for i, m in enumerate(self.moves) if m.tb in set(times)]])
        return self._samples(), pose_times_s

    def _check(self, pending: list[_Move]) -> set[int]:
        """Indices of the pending moves to split: those that failed, and those that stray from the
        reference by more than the tolerances and are long enough; the others are accepted (their
        largest deviations kept)."""
        split = {i for i, m in enumerate(pending) if m.trajectory is None}
        todo = [i for i, m in enumerate(pending) if m.trajectory is not None and not m.done]
        if not todo:
            return split
        moves = [pending[i] for i in todo]
        dt = self.mover.dt
        local = [np.linspace(0.0, m.trajectory.duration, max(2, int(math.ceil(m.trajectory.duration / dt)) + 1))
                 for m in moves]
        q_ref = self.reference.state(np.concatenate([m.ta + (m.tb - m.ta) * t / m.trajectory.duration
                                                     for m, t in zip(moves, local)]))[0]
        q = np.concatenate([m.trajectory.sample(t)[0] for m, t in zip(moves, local)])
        bounds = np.cumsum([0] + [len(t) for t in local])
        gap = np.max(np.abs(q - q_ref), axis=1)
        joint = np.maximum.reduceat(gap, bounds[:-1])
        tcp = np.zeros(len(moves))
        if self.tcp is not None:
            rows = np.concatenate([a + np.unique(np.r_[np.arange(0, b - a, TCP_CHECK_EVERY), b - a - 1,
                                                       np.argmax(gap[a:b])]) for a, b in zip(bounds[:-1], bounds[1:])])
            distance = np.linalg.norm(self.tcp(q[rows]) - self.tcp(q_ref[rows]), axis=1)
            np.maximum.at(tcp, np.searchsorted(bounds, rows, side="right") - 1, distance)
        strays = (joint > JOINT_TOLERANCE_RAD) | (tcp > TCP_TOLERANCE_M)
        for k, (i, move) in enumerate(zip(todo, moves)):
            if strays[k] and move.tb - move.ta >= 2 * MIN_MOVE_S:
                split.add(i)
            else:
                move.done = True
                self.joint_max, self.tcp_max = max(self.joint_max, float(joint[k])), max(self.tcp_max, float(tcp[k]))
        return split

    def _samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        starts = np.cumsum([0.0] + [m.trajectory.duration for m in self.moves])
        n = int(round(starts[-1] / self.mover.dt))
        t = np.arange(n + 1) * self.mover.dt
        which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.moves) - 1)
        q, qd, qdd = (np.empty((n + 1, _NDOF)) for _ in range(3))
        for i, move in enumerate(self.moves):
            rows = np.flatnonzero(which == i)
            if len(rows):
                q[rows], qd[rows], qdd[rows] = move.trajectory.sample(t[rows] - starts[i])
        q[0], q[-1] = self.poses[0], self.poses[-1]
        qd[0] = qd[-1] = qdd[0] = qdd[-1] = 0.0
        return q, qd, qdd


def time_ruckig(Q: Any, kinds: Sequence[str], limits: JointLimits, speed: float = 1.0, dt: float = DT_S, *,
                tcp: Callable[[np.ndarray], np.ndarray] | None = None) -> JointTrajectory:
    """Jerk-limited trajectory through every pose along the taught path (module docstring).

    Args:
        Q: (K, 7) significant poses [rad]; kinds: (K,) "stop" / "via".
        limits: the joint limits; velocity, acceleration and jerk, scaled by `speed` as in
            `scale_limits`; positions bound the poses and the path.
        speed: override in (0, 1]. dt: sample period [s].
        tcp: (N, 7) joints [rad] -> (N, 3) TCP positions [m]; with it the moves are also held
            within `TCP_TOLERANCE_M` of the reference.

    Returns:
        The trajectory, method "ruckig". Every stop lands on a sample. `limits` holds the limits
        used, "reference" (the reference's margin and its re-timing), and "path_deviation":
        the largest joint [rad] and TCP [m] deviation of a move from the reference (null TCP
        without `tcp`), the tolerances and the number of moves.
    """
    limits = check_limits_object(limits)
    speed = check_speed(speed)
    check_dt(dt)
    path = joint_path(Q, kinds, limits)
    scaled = scale_limits(limits, speed)
    m = REFERENCE_MARGIN
    reference_limits = replace(scaled, velocity=scaled.velocity * m, acceleration=scaled.acceleration * m,
                               jerk=scaled.jerk * m)
    check_duration(duration_lower_bound(path.poses, path.kinds, scaled), "ruckig", speed, at_least=True)
    rounds, reference_used = toppra_segments(path, reference_limits, dt, jerk_limited=True, method="ruckig",
                                             speed=speed)
    mover = _Mover(scaled, dt)
    pieces, knot_times, t0 = [], {}, 0.0
    joint_max, tcp_max, moves = 0.0, 0.0, 0
    for r in rounds:
        seg = r.timed.segment
        follower = _SegmentFollower(mover, r.timed, path.poses[list(seg.knots)], tcp)
        samples, seg_times = follower.run()
        pieces.append(samples)
        for knot, tk in zip(seg.knots, seg_times):
            knot_times[knot] = t0 + tk
        t0 += seg_times[-1]
        joint_max, tcp_max, moves = max(joint_max, follower.joint_max), max(tcp_max, follower.tcp_max), moves + len(follower.moves)
    used = {"speed": speed, **_limits_dict(scaled),
            "reference": {"margin": m, "duration_s": float(sum(r.timed.duration for r in rounds)),
                          "retime": reference_used["retime"]},
            "path_deviation": {"joint_max_rad": joint_max, "tcp_max_m": tcp_max if tcp is not None else None,
                               "joint_tolerance_rad": JOINT_TOLERANCE_RAD,
                               "tcp_tolerance_m": TCP_TOLERANCE_M if tcp is not None else None, "moves": moves}}
    return assemble("ruckig", dt, path.poses[0], pieces, pose_times(path, knot_times), used)


def soft_start(q_now: Any, q_first: Any, limits: JointLimits, speed_fraction: float = 0.25,
               dt: float = DT_S) -> JointTrajectory:
    """A reduced-speed Ruckig move from the arm's current position to the program's first pose.

    Velocity, acceleration and jerk limits are scaled by `speed_fraction` (0, 1] as in
    `scale_limits` (0.25: a quarter of the velocity, 1/16 of the acceleration). The move ends at
    rest at q_first; `pose_times_s` is (1,), its arrival. Method "soft_start". Both positions must
    be inside the position limits.
    """
    limits = check_limits_object(limits)
    speed_fraction = check_speed(speed_fraction, "speed_fraction")
    check_dt(dt)
    q_now = check_joint_vector(q_now, "current position", limits)
    q_first = check_joint_vector(q_first, "first pose", limits)
    scaled = scale_limits(limits, speed_fraction)
    used = {"speed": speed_fraction, **_limits_dict(scaled)}
    pieces = []
    if np.linalg.norm(q_first - q_now) > DUPLICATE_TOLERANCE_RAD:
        pieces.append(_ruckig_move(q_now, q_first, scaled, dt, "soft start to the first pose"))
    duration = (len(pieces[0][0]) - 1) * dt if pieces else 0.0
    return assemble("soft_start", dt, q_first, pieces, np.array([duration]), used)
