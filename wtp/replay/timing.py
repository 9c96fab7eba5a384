"""Time-parameterisation of a taught program: significant joint poses -> a trajectory sampled every dt.

Input: the significant poses of a program, joint positions `Q` (K, 7) [rad] with a kind per pose,
"stop" (the arm is at rest there) or "via" (passed through). The first and the last pose are
always treated as stops, whatever their kind: a program starts and ends at rest. Poses are
numbered from 0, as the rows of `Q`, in every message.

Methods (each returns a `JointTrajectory` sampled on a uniform grid, `dt` = 2 ms by default):

- `time_toppra`: time-optimal along `joint_path` (TOPP-RA) under joint velocity and acceleration
  limits (optionally joint torques, `TorqueModel`), re-timed until the SAMPLED trajectory holds
  them (see below). Passes through every pose exactly, stops at the stops.
- `time_ruckig`: jerk-limited, time-optimal point-to-point moves (Ruckig, community edition,
  offline `calculate`) between consecutive STOP poses. Vias are skipped (their `pose_times_s` are
  NaN): the community edition's intermediate waypoints need Ruckig's cloud service.
- `time_recorded`: the taught timing. A C2 spline in time through the poses at their taught times
  (zero velocity at stops); it reproduces the teaching's pace, not its every wiggle.
- `soft_start`: a reduced-speed Ruckig move from wherever the arm is to the first pose, to run
  before a replay instead of jumping there as fast as possible.

The path (`joint_path`). Per stop-to-stop segment, `scipy.interpolate.CubicSpline(s, Q_segment,
bc_type="not-a-knot")` with s the cumulative joint-space chord length (Euclidean norm of the pose
differences [rad]). That is C2 inside each segment, passes through every pose exactly, is a
straight line for a segment of two stops and a parabola for stop-via-stop, and it is the
REFERENCE CURVE against which `wtp.teach.keyframes` checks its path tolerance, so the replay keeps that
promise. The path need not be smooth across a stop: the time law comes to rest there (path
velocity zero at both ends of every segment), so the joint trajectory is continuous in
velocity everywhere and in acceleration everywhere except at stops (and at TOPP-RA's switching
points, as any time-optimal profile).

Speed override. `speed` in (0, 1] (and `speed_fraction` of `soft_start`) scales the velocity
limits by speed, the accelerations by speed^2 and the jerks by speed^3 (`scale_limits`): without
torque limits this is exactly the speed-1 trajectory slowed down by 1/speed, as a controller's
override. Torque limits are not scaled.

Sampling and grid alignment. Every pose lands exactly on a sample: `pose_times_s` are multiples
of `dt`, and `q[pose_indices[k]]` is pose k (to ~1e-12 rad). Ruckig moves are given durations that
are multiples of `dt` (`DurationDiscretization.Discrete`); TOPP-RA's time law is warped by a
monotone C1 map t -> tau, per segment, that delays each via to the next sample (at most one `dt`
per pose; never faster than the optimum). Taught times are rounded to the nearest sample.

Re-timing (`time_toppra`). TOPP-RA enforces its constraints only at grid points. Here the
grid is uniform between consecutive poses, `GRID_STEP_RAD` apart and at least
`MIN_GRID_INTERVALS` intervals per pair of poses (closely spaced poses bend the path sharply:
with 4 intervals a dense-via program overshot by 19 %); the acceleration and torque constraints
use toppra's `Interpolation` discretisation (the constraint of a grid interval holds at both of
its ends; `Collocation` overshot by up to 3x next to stops); the time law between grid points is
toppra's constant path acceleration (`ParametrizeConstAccel`), evaluated vectorised. The
trajectory sampled at `dt` (warp included) is then measured, and a stop-to-stop segment whose
samples exceed a limit by more than `RETIME_TARGET` (0.1 %) is solved again with that limit
scaled down by the measured overshoot, at most `RETIME_ITERATIONS` times; the best round is kept
if it is within `CHECK_TOLERANCE` (100.5 %), else a WtpError. What was used is in
`limits["retime"]`. Measured on programs around `home`: overshoot before re-timing <= 0.05 %
typically, up to ~4 % for dense vias a few tens of ms apart (there the sample alignment adds
most); durations within 0.3 % of toppra's own at four times the grid density (up to ~2.5 % for
dense-via programs, mostly the <= one `dt` per pose of the alignment).

A single pose (or poses that all coincide) gives a hold: a one-sample trajectory of duration 0.
Consecutive poses closer than `DUPLICATE_TOLERANCE_RAD` are one pose of the path (a stop if
either is) and share a pose time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from wtp.config import frozen_array
from wtp.errors import WtpError
from wtp.model.robot import JOINT_NAMES, JointLimits

__all__ = [
    "CHECK_TOLERANCE",
    "DT_S",
    "GRID_STEP_RAD",
    "KINDS",
    "METHODS",
    "RETIME_ITERATIONS",
    "RETIME_TARGET",
    "JointPath",
    "JointTrajectory",
    "PathSegment",
    "TorqueModel",
    "check_limits",
    "joint_path",
    "scale_limits",
    "soft_start",
    "time_recorded",
    "time_ruckig",
    "time_toppra",
]

DT_S = 0.002
"""Default sample period [s] (the 500 Hz control rate)."""
KINDS = ("stop", "via")
METHODS = ("toppra", "ruckig", "recorded", "soft_start")
GRID_STEP_RAD = 0.01
"""Default TOPP-RA grid spacing along the path [rad of joint-space chord length]."""
MIN_GRID_INTERVALS = 16
"""TOPP-RA grid intervals between two consecutive poses, at least (module docstring)."""
RETIME_TARGET = 1.001
"""A TOPP-RA segment is re-timed while a sampled |value| / limit exceeds this."""
RETIME_ITERATIONS = 6
"""Re-timing rounds per segment at most (each a full TOPP-RA solve of the segment); then the best
round is kept if its samples are within `CHECK_TOLERANCE`, else a WtpError."""
CHECK_TOLERANCE = 1.005
"""Default tolerance of `check_limits`: samples may reach 100.5 % of a limit."""
DUPLICATE_TOLERANCE_RAD = 1e-9
"""Consecutive poses closer than this (Euclidean, [rad]) are one pose of the path."""
POSITION_TOLERANCE_RAD = 1e-9
"""Position limits are checked strictly, up to this round-off [rad]."""
_NDOF = len(JOINT_NAMES)


# --- the result ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A time-parameterised joint trajectory, sampled on a uniform grid.

    Sample i is at time i * dt; the first sample is at 0 and the last at `duration_s`.

    Attributes:
        method: "toppra" | "ruckig" | "recorded" | "soft_start".
        dt: sample period [s].
        q: (N, 7) joint positions [rad].
        qd: (N, 7) joint velocities [rad/s].
        qdd: (N, 7) joint accelerations [rad/s^2] (at a stop: the departing value).
        pose_times_s: (K,) when the trajectory passes each significant pose [s], multiples of
            dt; NaN for a pose it does not pass (a via skipped by Ruckig).
        limits: the limits used, JSON-able: "speed" (the override), "velocity" [rad/s],
            "acceleration" [rad/s^2], where used "jerk" [rad/s^3] and "torque" [N m] (per joint,
            the override applied), and method-specific entries ("retime" for toppra, "time_scale"
            for recorded).
    """

    method: str
    dt: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    pose_times_s: np.ndarray
    limits: dict

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise WtpError(f"trajectory method must be one of {', '.join(METHODS)}, got {self.method!r}")
        _check_dt(self.dt)
        object.__setattr__(self, "dt", float(self.dt))
        for name in ("q", "qd", "qdd"):
            value = frozen_array(getattr(self, name))
            if value.ndim != 2 or value.shape[1] != _NDOF or value.shape[0] < 1:
                raise WtpError(f"trajectory {name} must have shape (N >= 1, {_NDOF}), got {value.shape}")
            object.__setattr__(self, name, value)
        if not self.q.shape == self.qd.shape == self.qdd.shape:
            raise WtpError(f"trajectory q, qd, qdd shapes differ: {self.q.shape}, {self.qd.shape}, {self.qdd.shape}")
        object.__setattr__(self, "pose_times_s", frozen_array(np.atleast_1d(self.pose_times_s)))

    @property
    def n_samples(self) -> int:
        return self.q.shape[0]

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return (self.n_samples - 1) * self.dt

    @property
    def times_s(self) -> np.ndarray:
        """(N,) sample times [s]."""
        return np.arange(self.n_samples) * self.dt

    @property
    def pose_indices(self) -> np.ndarray:
        """(K,) sample index of each significant pose, -1 for a pose the trajectory skips."""
        t = self.pose_times_s
        return np.where(np.isfinite(t), np.rint(np.nan_to_num(t) / self.dt), -1).astype(int)

    def to_dict(self) -> dict:
        """A JSON-able summary, the content of DIR/trajectory.json.

        Keys: "method"; "dt_s" and "duration_s" [s]; "n_samples"; "joint_names";
        "limits" (as the attribute); "pose_times_s" (list, null for a skipped pose);
        "samples": {"q" [rad], "qd" [rad/s], "qdd" [rad/s^2]}, each a list of N lists of 7
        floats, sample i at time i * dt_s. `from_dict` reads it back.
        """
        return {
            "method": self.method,
            "dt_s": self.dt,
            "duration_s": self.duration_s,
            "n_samples": self.n_samples,
            "joint_names": list(JOINT_NAMES),
            "limits": _jsonable(self.limits),
            "pose_times_s": [float(t) if np.isfinite(t) else None for t in self.pose_times_s],
            "samples": {"q": self.q.tolist(), "qd": self.qd.tolist(), "qdd": self.qdd.tolist()},
        }

    @classmethod
    def from_dict(cls, data: dict) -> JointTrajectory:
        """The trajectory that `to_dict` wrote."""
        try:
            samples = data["samples"]
            return cls(method=data["method"], dt=data["dt_s"], q=samples["q"], qd=samples["qd"],
                       qdd=samples["qdd"],
                       pose_times_s=[np.nan if t is None else t for t in data["pose_times_s"]],
                       limits=dict(data["limits"]))
        except (KeyError, TypeError, ValueError) as e:
            raise WtpError(f"not a trajectory dict: {e!r}") from e


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


# --- input checks ----------------------------------------------------------------------------


def _check_dt(dt: float) -> None:
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise WtpError(f"dt must be a positive number of seconds, got {dt!r}")


def _check_speed(speed: float, name: str = "speed") -> float:
    if not (isinstance(speed, (int, float, np.floating)) and 0.0 < speed <= 1.0):
        raise WtpError(f"{name} must be in (0, 1] (a fraction of the limits), got {speed!r}")
    return float(speed)


def _check_joint_vector(q: Any, what: str, limits: JointLimits | None) -> np.ndarray:
    """(7,) finite joint positions inside the position limits, or a WtpError naming `what`."""
    try:
        q = np.array(q, dtype=float)
    except (TypeError, ValueError) as e:
        raise WtpError(f"{what}: not a vector of {_NDOF} joint positions [rad] ({e})") from e
    if q.shape != (_NDOF,):
        raise WtpError(f"{what}: expected {_NDOF} joint positions [rad], got shape {q.shape}")
    _check_row(q, what, limits)
    return q


def _check_row(q: np.ndarray, what: str, limits: JointLimits | None) -> None:
    for j, name in enumerate(JOINT_NAMES):
        if not math.isfinite(q[j]):
            raise WtpError(f"{what}: {name} is not finite ({q[j]})")
        if limits is not None and not (limits.position_lower[j] - POSITION_TOLERANCE_RAD <= q[j]
                                       <= limits.position_upper[j] + POSITION_TOLERANCE_RAD):
            raise WtpError(f"{what}: {name} = {q[j]:.2f} rad is outside its limits "
                           f"[{limits.position_lower[j]:.2f}, {limits.position_upper[j]:.2f}]")


def _check_poses(Q: Any, kinds: Any, limits: JointLimits | None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Validated poses (K, 7) and kinds (first and last forced to "stop")."""
    try:
        Q = np.array(Q, dtype=float)
    except (TypeError, ValueError) as e:
        raise WtpError(f"poses must be an array of shape (K, {_NDOF}) [rad]: {e}") from e
    if Q.ndim != 2 or Q.shape[1] != _NDOF:
        raise WtpError(f"poses must be an array of shape (K, {_NDOF}) [rad], got shape {Q.shape}")
    if Q.shape[0] < 1:
        raise WtpError("a program needs at least 1 pose, got 0")
    for k in range(Q.shape[0]):
        _check_row(Q[k], f"pose {k}", limits)
    if isinstance(kinds, str):
        raise WtpError(f"kinds must be a sequence of {' / '.join(KINDS)}, one per pose, got the string {kinds!r}")
    kinds = list(kinds)
    if len(kinds) != Q.shape[0]:
        raise WtpError(f"kinds must have one entry per pose ({Q.shape[0]}), got {len(kinds)}")
    for k, kind in enumerate(kinds):
        if kind not in KINDS:
            raise WtpError(f"pose {k}: kind {kind!r} is not one of {', '.join(map(repr, KINDS))}")
    kinds[0] = kinds[-1] = "stop"
    return Q, tuple(str(k) for k in kinds)


def _check_limits_object(limits: Any) -> JointLimits:
    if not isinstance(limits, JointLimits):
        raise WtpError(f"limits must be a wtp.model.robot.JointLimits, got {type(limits).__name__}")
    for name in ("velocity", "acceleration", "jerk"):
        value = np.asarray(getattr(limits, name), dtype=float)
        if value.shape != (_NDOF,) or not np.all(np.isfinite(value)) or np.any(value <= 0):
            raise WtpError(f"limits.{name} must be {_NDOF} positive finite numbers, got {value}")
    return limits


def scale_limits(limits: JointLimits, speed: float) -> JointLimits:
    """The limits under a speed override: velocity * speed, acceleration * speed^2, jerk * speed^3
    (positions and torques unchanged), so that, without torque limits, a time-optimal trajectory
    is the speed-1 one slowed down by 1/speed."""
    speed = _check_speed(speed)
    return replace(limits, velocity=frozen_array(limits.velocity * speed),
                   acceleration=frozen_array(limits.acceleration * speed ** 2),
                   jerk=frozen_array(limits.jerk * speed ** 3))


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
    Q, kinds = _check_poses(Q, kinds, limits)
    path = JointPath(Q, kinds)
    if limits is not None:
        path.check_position_limits(limits)
    return path


# --- torque ----------------------------------------------------------------------------------


class TorqueModel:
    """Joint torques of the arm with its sensor and tool: Pinocchio's RNEA on a Kinematics' model.

    Args:
        kinematics: a `wtp.model.robot.Kinematics` (its model holds the sensor and the tool).
        torque_limits: (7,) |tau| limits [N m]; default the kinematics' limits.torque.
    """

    def __init__(self, kinematics: Any, torque_limits: Any = None):
        self.model = kinematics.model
        self.data = self.model.createData()
        limits = kinematics.limits.torque if torque_limits is None else torque_limits
        self.torque_limits = frozen_array(limits)
        if self.torque_limits.shape != (_NDOF,) or not np.all(self.torque_limits > 0):
            raise WtpError(f"torque limits must be {_NDOF} positive numbers [N m], got {self.torque_limits}")

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """tau (7,) [N m] for q [rad], qd [rad/s], qdd [rad/s^2], gravity included."""
        return pin.rnea(self.model, self.data, np.asarray(q, dtype=float), np.asarray(qd, dtype=float),
                        np.asarray(qdd, dtype=float)).copy()

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """(N, 7) torques [N m] along sampled states (N, 7)."""
        model, data, rnea = self.model, self.data, pin.rnea
        return np.array([rnea(model, data, a, b, c) for a, b, c in zip(q, qd, qdd)]).reshape(-1, _NDOF)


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


def _ratios(qd: np.ndarray, qdd: np.ndarray, vlim: np.ndarray, alim: np.ndarray,
            torques: np.ndarray | None, tlim: np.ndarray | None) -> tuple[float, float, float]:
    rv = float(np.max(np.abs(qd) / vlim))
    ra = float(np.max(np.abs(qdd) / alim))
    rt = float(np.max(np.abs(torques) / tlim)) if torques is not None else 0.0
    return rv, ra, rt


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
    limits = _check_limits_object(limits)
    speed = _check_speed(speed)
    _check_dt(dt)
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
            rv, ra, rt = _ratios(sampled[1], sampled[2], vlim, alim, torques, tlim)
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
    return _assemble("toppra", dt, path.poses[0], pieces, _pose_times(path, knot_times), used)


def _pose_times(path: JointPath, knot_times: dict[int, float]) -> np.ndarray:
    """Times of every pose: a duplicate shares the time of the first pose of its run."""
    times = np.zeros(len(path.kinds))
    last = 0.0
    for k in range(len(path.kinds)):
        if k in knot_times:
            last = knot_times[k]
        times[k] = last
    return times


def _assemble(method: str, dt: float, q_start: np.ndarray, pieces: list, pose_times: np.ndarray,
              used: dict) -> JointTrajectory:
    """Concatenates segment samples (each starts where the previous ended; that sample is kept once,
    with the departing segment's values)."""
    if not pieces:
        hold = np.asarray(q_start, dtype=float)[None, :]
        return JointTrajectory(method, dt, hold, np.zeros_like(hold), np.zeros_like(hold),
                               np.where(np.isnan(pose_times), np.nan, 0.0), used)
    q = [p[0][:-1] for p in pieces] + [pieces[-1][0][-1:]]
    qd = [p[1][:-1] for p in pieces] + [pieces[-1][1][-1:]]
    qdd = [p[2][:-1] for p in pieces] + [pieces[-1][2][-1:]]
    # Round the pose times to the samples they were built on (they are multiples of dt).
    pose_times = np.where(np.isnan(pose_times), np.nan, np.rint(np.nan_to_num(pose_times) / dt) * dt)
    return JointTrajectory(method, dt, np.concatenate(q), np.concatenate(qd), np.concatenate(qdd), pose_times, used)


# --- Ruckig ----------------------------------------------------------------------------------


def _ruckig_move(q0: np.ndarray, q1: np.ndarray, vlim: np.ndarray, alim: np.ndarray, jlim: np.ndarray,
                 dt: float, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A jerk-limited time-optimal move from rest at q0 to rest at q1, duration a multiple of dt."""
    from ruckig import DurationDiscretization, InputParameter, Result, Ruckig, RuckigError, Trajectory

    inp = InputParameter(_NDOF)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.current_velocity = inp.current_acceleration = [0.0] * _NDOF
    inp.target_velocity = inp.target_acceleration = [0.0] * _NDOF
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = vlim.tolist(), alim.tolist(), jlim.tolist()
    inp.duration_discretization = DurationDiscretization.Discrete
    trajectory = Trajectory(_NDOF)
    try:
        result = Ruckig(_NDOF, dt).calculate(inp, trajectory)
    except RuckigError as e:
        raise WtpError(f"Ruckig {what}: {str(e).strip()}") from e
    if result not in (Result.Working, Result.Finished):
        raise WtpError(f"Ruckig {what}: no trajectory ({result})")
    n = int(round(trajectory.duration / dt))
    states = [trajectory.at_time(i * dt) for i in range(n + 1)]
    q = np.array([s[0] for s in states])
    qd = np.array([s[1] for s in states])
    qdd = np.array([s[2] for s in states])
    q[0], q[-1] = q0, q1  # exact ends (Ruckig's end is within ~1e-15)
    qd[0] = qd[-1] = qdd[0] = qdd[-1] = 0.0
    return q, qd, qdd


def _ruckig_used(limits: JointLimits, speed: float) -> tuple[dict, JointLimits]:
    scaled = scale_limits(limits, speed)
    return ({"speed": speed, "velocity": list(map(float, scaled.velocity)),
             "acceleration": list(map(float, scaled.acceleration)), "jerk": list(map(float, scaled.jerk))}, scaled)


def time_ruckig(Q: Any, kinds: Sequence[str], limits: JointLimits, speed: float = 1.0,
                dt: float = DT_S) -> JointTrajectory:
    """Jerk-limited time-optimal point-to-point moves (Ruckig) between consecutive stop poses.

    Vias are skipped: the arm moves on Ruckig's time-optimal (not straight) joint-space curve
    from stop to stop and rests at each; a via's `pose_times_s` is NaN. (Ruckig's intermediate
    waypoints are not in the community edition offline.) Velocity, acceleration and jerk limits
    are scaled by `speed` as in `scale_limits`. Each move lasts a multiple of dt.
    """
    limits = _check_limits_object(limits)
    speed = _check_speed(speed)
    _check_dt(dt)
    Q, kinds = _check_poses(Q, kinds, limits)
    used, scaled = _ruckig_used(limits, speed)
    vlim, alim, jlim = (np.asarray(getattr(scaled, n), float) for n in ("velocity", "acceleration", "jerk"))
    stops = [k for k, kind in enumerate(kinds) if kind == "stop"]
    pose_times = np.full(len(kinds), np.nan)
    pose_times[0] = 0.0
    pieces, t0 = [], 0.0
    for a, b in zip(stops[:-1], stops[1:]):
        if np.linalg.norm(Q[b] - Q[a]) > DUPLICATE_TOLERANCE_RAD:
            piece = _ruckig_move(Q[a], Q[b], vlim, alim, jlim, dt, f"move from pose {a} to pose {b}")
            pieces.append(piece)
            t0 += (len(piece[0]) - 1) * dt
        pose_times[b] = t0
    return _assemble("ruckig", dt, Q[0], pieces, pose_times, used)


def soft_start(q_now: Any, q_first: Any, limits: JointLimits, speed_fraction: float = 0.25,
               dt: float = DT_S) -> JointTrajectory:
    """A reduced-speed Ruckig move from the arm's current position to the program's first pose.

    Velocity, acceleration and jerk limits are scaled by `speed_fraction` (0, 1] as in
    `scale_limits` (0.25: a quarter of the velocity, 1/16 of the acceleration). The move ends at
    rest at q_first; `pose_times_s` is (1,), its arrival. Method "soft_start". Both positions must
    be inside the position limits.
    """
    limits = _check_limits_object(limits)
    speed_fraction = _check_speed(speed_fraction, "speed_fraction")
    _check_dt(dt)
    q_now = _check_joint_vector(q_now, "current position", limits)
    q_first = _check_joint_vector(q_first, "first pose", limits)
    used, scaled = _ruckig_used(limits, speed_fraction)
    pieces = []
    if np.linalg.norm(q_first - q_now) > DUPLICATE_TOLERANCE_RAD:
        pieces.append(_ruckig_move(q_now, q_first,
                                   *(np.asarray(getattr(scaled, n), float) for n in ("velocity", "acceleration", "jerk")),
                                   dt, "soft start to the first pose"))
    duration = (len(pieces[0][0]) - 1) * dt if pieces else 0.0
    return _assemble("soft_start", dt, q_first, pieces, np.array([duration]), used)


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
    the samples hold them: the replay is never faster than taught and never over the limits.
    `limits["time_scale"]` is that stretch (1.0: none).
    """
    speed = _check_speed(speed)
    _check_dt(dt)
    if limits is not None:
        limits = _check_limits_object(limits)
    Q, kinds = _check_poses(Q, kinds, limits)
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
        rv, ra, _ = _ratios(qd_all, qdd_all, limits.velocity, limits.acceleration, None, None)
        if max(rv, ra) <= 1.0:
            break
        scale *= max(rv, math.sqrt(ra)) * 1.001
    else:
        raise WtpError(f"the taught timing could not be stretched within the limits in {max_stretch_rounds} rounds")
    used: dict = {"speed": speed, "time_scale": scale}
    if limits is not None:
        used.update(velocity=list(map(float, limits.velocity)), acceleration=list(map(float, limits.acceleration)))
    traj = _assemble("recorded", dt, Q[0], pieces, n * dt if pieces else np.zeros(len(n)), used)
    if limits is not None:
        for problem in check_limits(traj, limits, tolerance=1.0):
            if "position" in problem:
                raise WtpError(f"the taught timing's spline leaves the joint limits: {problem}")
    return traj


# --- checks ----------------------------------------------------------------------------------


def check_limits(traj: JointTrajectory, limits: JointLimits, tolerance: float = CHECK_TOLERANCE, *,
                 torque: TorqueModel | None = None) -> list[str]:
    """Human-readable limit violations of the sampled trajectory; empty when it holds them.

    Checks, per joint, against `limits` exactly as given (pass `scale_limits(limits, speed)` for a
    reduced-speed trajectory): |qd| and |qdd| <= tolerance * limit; the jerk, by finite
    difference of qdd, if the trajectory was timed under a jerk limit ("jerk" in traj.limits:
    Ruckig); positions inside [lower, upper] strictly (round-off 1e-9 rad); and, with `torque`,
    |RNEA torque| <= tolerance * torque.torque_limits. One message per joint and quantity, at
    its worst sample.
    """
    problems: list[str] = []
    t = traj.times_s

    def over(values: np.ndarray, limit: np.ndarray, quantity: str, unit: str, times: np.ndarray) -> None:
        ratio = np.abs(values) / np.asarray(limit, float)
        for j, name in enumerate(JOINT_NAMES):
            i = int(np.argmax(ratio[:, j]))
            if ratio[i, j] > tolerance:
                problems.append(f"{name}: {quantity} {values[i, j]:.3f} {unit} at t = {times[i]:.3f} s is "
                                f"{ratio[i, j]:.1%} of its limit {limit[j]:.3f} {unit} (allowed {tolerance:.1%})")

    over(traj.qd, limits.velocity, "velocity", "rad/s", t)
    over(traj.qdd, limits.acceleration, "acceleration", "rad/s^2", t)
    if "jerk" in traj.limits and traj.n_samples > 1:
        over(np.diff(traj.qdd, axis=0) / traj.dt, limits.jerk, "jerk", "rad/s^3", t[:-1] + 0.5 * traj.dt)
    for j, name in enumerate(JOINT_NAMES):
        lo, hi = limits.position_lower[j], limits.position_upper[j]
        low, high = int(np.argmin(traj.q[:, j])), int(np.argmax(traj.q[:, j]))
        for i in (low, high):
            if not lo - POSITION_TOLERANCE_RAD <= traj.q[i, j] <= hi + POSITION_TOLERANCE_RAD:
                problems.append(f"{name}: position {traj.q[i, j]:.4f} rad at t = {t[i]:.3f} s is outside "
                                f"its limits [{lo:.4f}, {hi:.4f}]")
    if torque is not None:
        over(torque.torques(traj.q, traj.qd, traj.qdd), torque.torque_limits, "torque", "N m", t)
    return problems
