"""The result of every timing method, a joint trajectory sampled every dt, and its checks.

A `JointTrajectory` is sampled on a uniform grid (`DT_S` = 2 ms by default). Every stop lands
exactly on a sample (its `pose_times_s` is a multiple of `dt` and `q[pose_indices[k]]` is pose k
to ~1e-12 rad), and so does every pose of `recorded`; `toppra` and `ruckig` pass their vias
between samples, at their exact `pose_times_s` (`pose_indices` is then the nearest sample, within
half a sample's motion of the pose; the samples' cubic Hermite curve passes the pose there). Poses are numbered from 0, as the rows of the program's
`Q`, in every message.

Speed override. `speed` in (0, 1] scales the velocity limits by speed, the accelerations by
speed^2 and the jerks by speed^3 (`scale_limits`): without torque limits a time-optimal
trajectory is then exactly the speed-1 one slowed down by 1/speed, as a controller's override.
Torque limits are not scaled.

Also here: the input checks every method shares (each bad input is a WtpError naming what is
wrong), `TorqueModel` (RNEA torques for TOPP-RA's torque constraint and the checks),
`check_limits` (what a sampled trajectory violates) and `assemble` (segments -> trajectory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin

from wtp.config import as_given, frozen_array
from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.names import JOINT_NAMES, POSE_KINDS, TRAJECTORY_METHODS

DT_S = 0.002
"""Default sample period [s] (the 500 Hz control rate)."""
KINDS = POSE_KINDS
METHODS = TRAJECTORY_METHODS
CHECK_TOLERANCE = 1.005
"""Default tolerance of `check_limits`: samples may reach 100.5 % of a limit."""
DUPLICATE_TOLERANCE_RAD = 1e-9
"""Consecutive poses closer than this (Euclidean, [rad]) are one pose of the path."""
POSITION_TOLERANCE_RAD = 1e-9
"""Position limits are checked strictly, up to this round-off [rad]."""
NDOF = len(JOINT_NAMES)
_NDOF = NDOF
MAX_DURATION_S = 7200.0
"""The longest trajectory of any timing [s] (two hours of samples, 3.6 million: a one-hour teach at
half speed). Checked before the samples are made (`check_duration`): a long program at `--speed
0.01` would otherwise sample tens of millions of points and exhaust memory."""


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
        pose_times_s: (K,) when the trajectory passes each significant pose [s] (multiples of
            dt but for toppra's vias, module docstring); NaN for a pose it does not pass.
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
        check_dt(self.dt)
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


def check_dt(dt: float) -> None:
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise WtpError(f"dt must be a positive number of seconds, got {dt!r}")


def check_speed(speed: float, name: str = "speed") -> float:
    if not (isinstance(speed, (int, float, np.floating)) and 0.0 < speed <= 1.0):
        raise WtpError(f"{name} must be in (0, 1] (a fraction of the limits), got {speed!r}")
    return float(speed)


def check_duration(duration_s: float, method: str, speed: float | None, *, at_least: bool = False) -> None:
    """A WtpError unless `duration_s` [s] (the timing's duration, or with `at_least` a lower bound
    of it) is within MAX_DURATION_S; the message says what to change (`speed`: the override, None
    if not known here)."""
    if duration_s <= MAX_DURATION_S:
        return
    if speed is None:
        advice = "raise --speed, or replay a shorter program"
    elif speed < 1.0:
        advice = f"raise --speed (now {as_given(speed)})"
    else:
        advice = "split the program: it is too long to replay even at full speed"
    value = f"{duration_s:.0f}" if duration_s < 1e12 else f"{duration_s:.3g}"
    raise WtpError(f"the {method} timing would last {'at least ' if at_least else ''}{value} s, over the "
                   f"{MAX_DURATION_S:.0f} s a replay may last: {advice}")


def duration_lower_bound(Q: np.ndarray, kinds: Any, scaled: JointLimits) -> float:
    """A lower bound [s] of any timing through the poses `Q` (K, 7) at rest at their stops under the
    (already scaled) velocity and acceleration limits: per stop-to-stop segment, the slowest joint's
    rest-to-rest time over the distance it must at least travel (the sum of its moves between the
    poses). Costs O(K): it is checked before any timing is solved or sampled."""
    Q = np.asarray(Q, float)
    if len(Q) < 2:
        return 0.0
    v, a = np.asarray(scaled.velocity, float), np.asarray(scaled.acceleration, float)
    stops = [0] + [k for k in range(1, len(Q) - 1) if kinds[k] == "stop"] + [len(Q) - 1]
    total = 0.0
    for i, j in zip(stops[:-1], stops[1:]):
        travel = np.sum(np.abs(np.diff(Q[i:j + 1], axis=0)), axis=0)
        bang = 2.0 * np.sqrt(travel / a)  # never reaching the velocity limit
        cruise = travel / v + v / a
        total += float(np.max(np.where(travel >= v * v / a, cruise, bang)))
    return total


def check_joint_vector(q: Any, what: str, limits: JointLimits | None) -> np.ndarray:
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
            lower, upper = limits.position_lower[j], limits.position_upper[j]
            past = q[j] - upper if q[j] > upper else lower - q[j]
            value = f"{q[j]:.6f}" if abs(q[j]) < 1e6 else f"{q[j]:.3g}"  # 1e308 is not 309 digits
            raise WtpError(f"{what}: {name} = {value} rad is outside its limits [{lower:.6f}, {upper:.6f}] "
                           f"({past:.3g} rad past)")


def check_taught_poses(poses: Any, limits: JointLimits, source: Any) -> None:
    """A WtpError naming `source` (program.json) and the pose unless every pose's q is inside the limits."""
    for i, pose in enumerate(poses):
        check_joint_vector(pose.q, f"{source}: poses[{i}].q", limits)


def check_poses(Q: Any, kinds: Any, limits: JointLimits | None) -> tuple[np.ndarray, tuple[str, ...]]:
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


def check_limits_object(limits: Any) -> JointLimits:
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
    speed = check_speed(speed)
    return replace(limits, velocity=frozen_array(limits.velocity * speed),
                   acceleration=frozen_array(limits.acceleration * speed ** 2),
                   jerk=frozen_array(limits.jerk * speed ** 3))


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


def limit_ratios(qd: np.ndarray, qdd: np.ndarray, vlim: np.ndarray, alim: np.ndarray,
            torques: np.ndarray | None, tlim: np.ndarray | None) -> tuple[float, float, float]:
    rv = float(np.max(np.abs(qd) / vlim))
    ra = float(np.max(np.abs(qdd) / alim))
    rt = float(np.max(np.abs(torques) / tlim)) if torques is not None else 0.0
    return rv, ra, rt


def assemble(method: str, dt: float, q_start: np.ndarray, pieces: list, pose_times: np.ndarray,
              used: dict) -> JointTrajectory:
    """Concatenates segment samples (each starts where the previous ended; that sample is kept once,
    with the departing segment's values)."""
    if not pieces:
        hold = np.asarray(q_start, dtype=float)[None, :]
        return JointTrajectory(method, dt, hold, np.zeros_like(hold), np.zeros_like(hold),
                               np.where(np.isnan(pose_times), np.nan, 0.0), used)
    check_duration(sum(len(p[0]) - 1 for p in pieces) * dt, method, float(used.get("speed", 1.0)))
    q = [p[0][:-1] for p in pieces] + [pieces[-1][0][-1:]]
    qd = [p[1][:-1] for p in pieces] + [pieces[-1][1][-1:]]
    qdd = [p[2][:-1] for p in pieces] + [pieces[-1][2][-1:]]
    # Times built on samples become exact multiples of dt (vias passed between samples keep theirs).
    n = np.rint(np.nan_to_num(pose_times) / dt)
    pose_times = np.where(np.abs(np.nan_to_num(pose_times) / dt - n) < 1e-6, n * dt, pose_times)
    return JointTrajectory(method, dt, np.concatenate(q), np.concatenate(qd), np.concatenate(qdd), pose_times, used)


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
