"""trajectory.json as the report and the exports read it: its keys, shapes and numbers checked before use.

`wtp replay` writes it (wtp.replay.session); a file edited or damaged since is refused in one line that
names the file and the key, as every other input is, and says to replay again.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wtp.config import is_number, numeric_tree
from wtp.errors import ConfigError, WtpError
from wtp.files import read_input_text
from wtp.model.robot import JointLimits, compile_cell
from wtp.names import JOINT_NAMES
from wtp.replay.trajectory import CHECK_TOLERANCE, POSITION_TOLERANCE_RAD

__all__ = ["MAX_DT_S", "TrajectoryFile", "arm_limits", "read_trajectory_file"]

MAX_DT_S = 1.0
"""The longest sample interval a trajectory.json may give (the replay writes ms)."""


@dataclass(frozen=True)
class TrajectoryFile:
    """A checked trajectory.json.

    Attributes:
        data: the whole file as read (its other keys: limits, soft_start, ids).
        method: the replay's timing ("toppra", "ruckig", "recorded").
        dt_s: sample period [s]; sample i is at i * dt_s from the program's start.
        q, qd, qdd: (N, 7) joint positions [rad], velocities [rad/s], accelerations [rad/s^2], finite, q and qd
            within the arm's limits.
        pose_times_s: (K,) when the trajectory passes each significant pose [s] (NaN: not known).
        speed: the fraction of the limits the replay used.
    """

    data: dict
    method: str
    dt_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    pose_times_s: np.ndarray
    speed: float


def arm_limits() -> JointLimits:
    """The arm's joint limits from the MJCF model (they do not depend on the tool)."""
    return JointLimits.from_model(compile_cell(None))


def read_trajectory_file(path: Path, n_poses: int, min_samples: int = 1) -> TrajectoryFile:
    """DIR/trajectory.json checked against the `n_poses` poses of DIR/program.json; a WtpError names the file and
    the key and says to replay again. `min_samples`: what the reader needs (a program of one stop is one
    sample: a report's; an export needs two)."""
    path = Path(path)
    try:
        data = json.loads(read_input_text(path))  # bounded as every input (a real one of 2 h is ~13 MB)
    except ConfigError as error:
        raise WtpError(str(error)) from None  # missing, no file, too long, not UTF-8: said as for any input
    except json.JSONDecodeError as error:
        raise WtpError(f"{path}: not readable JSON: {error}") from None
    return _checked(data, path, n_poses, min_samples)


def _checked(data: object, where: Path, n_poses: int, min_samples: int) -> TrajectoryFile:
    again = f"run `wtp replay {where.parent}` again"
    if not isinstance(data, dict):
        raise WtpError(f"{where}: expected a JSON object")
    try:
        samples = data["samples"]
        names = data["joint_names"]
        method, dt = data["method"], data["dt_s"]
        pose_times = data["pose_times_s"]
        q, qd, qdd = samples["q"], samples["qd"], samples["qdd"]
    except (KeyError, TypeError) as error:
        raise WtpError(f"{where}: missing key {error}; {again}") from None
    if names != list(JOINT_NAMES):
        raise WtpError(f"{where}: joint_names: expected {list(JOINT_NAMES)}")
    if not isinstance(method, str):
        raise WtpError(f"{where}: method: expected a string, got {method!r:.40}")
    if not (is_number(dt) and math.isfinite(dt) and 0 < dt <= MAX_DT_S):
        raise WtpError(f"{where}: dt_s: expected a number of seconds in (0, {MAX_DT_S:g}], got {dt!r}")
    q = _array(q, (None, 7), where, "samples.q")
    if len(q) < min_samples:
        raise WtpError(f"{where}: samples.q: a trajectory needs at least {min_samples} samples here, got {len(q)}")
    qd = _array(qd, q.shape, where, "samples.qd")
    qdd = _array(qdd, q.shape, where, "samples.qdd")
    limits = arm_limits()
    _check_within(q, limits.position_lower - POSITION_TOLERANCE_RAD, limits.position_upper + POSITION_TOLERANCE_RAD,
                  where, "samples.q", "rad")  # what a real cell is sent: refused, not clipped
    _check_within(qd, -limits.velocity * CHECK_TOLERANCE, limits.velocity * CHECK_TOLERANCE, where, "samples.qd",
                  "rad/s")
    if not isinstance(pose_times, list) or len(pose_times) != n_poses:
        raise WtpError(f"{where}: pose_times_s: expected one time per pose of program.json ({n_poses}); {again}")
    if not all(t is None or (is_number(t) and math.isfinite(t)) for t in pose_times):
        raise WtpError(f"{where}: pose_times_s: expected numbers or null")
    _check_figures_in(data, where, len(q))
    speed = data.get("speed", 1.0)
    return TrajectoryFile(data=data, method=method, dt_s=float(dt), q=q, qd=qd, qdd=qdd,
                          pose_times_s=np.array([math.nan if t is None else float(t) for t in pose_times]),
                          speed=float(speed) if is_number(speed) else 1.0)


def _check_figures_in(data: dict, where: Path, n_samples: int) -> None:
    """The fields the report takes its replay figures from (speed, durations [s], the limits used) have the types
    and ranges a replay writes; an optional one may be missing, a nullable one null."""
    def check(ok: bool, key: str, expected: str, value: object) -> None:
        if not ok:
            raise WtpError(f"{where}: {key}: expected {expected}, got {value!r:.40}")

    def seconds(value: object, key: str, nullable: bool = False) -> None:
        check((nullable and value is None) or (is_number(value) and 0 <= value < math.inf), key,
              "a number of seconds, at least 0" + (", or null" if nullable else ""), value)

    def per_joint(value: object, key: str) -> None:
        ok = value is None or (isinstance(value, list) and len(value) == 7
                               and all(is_number(v) and 0 < v < math.inf for v in value))
        check(ok, key, "7 positive numbers (one per joint) or null", value)

    def table(value: object, key: str) -> dict:
        check(isinstance(value, dict), key, "an object", value)
        return value

    seconds(data.get("duration_s", 0.0), "duration_s")  # the report's also need to be there
    seconds(table(data.get("soft_start", {}), "soft_start").get("duration_s", 0.0), "soft_start.duration_s")
    speed = data.get("speed", 1.0)
    check(is_number(speed) and 0 < speed <= 1, "speed", "a fraction of the limits in (0, 1]", speed)
    count = data.get("n_samples", n_samples)
    check(type(count) is int and count == n_samples, "n_samples", f"the number of samples ({n_samples})", count)
    seconds(data.get("time_optimal_duration_s"), "time_optimal_duration_s", nullable=True)
    per_joint(data.get("jerk_limits_rad_s3"), "jerk_limits_rad_s3")
    limits = table(data.get("limits", {}), "limits")
    for key in ("velocity", "acceleration", "jerk"):
        per_joint(limits.get(key), f"limits.{key}")
    if limits.get("path_deviation") is not None:
        deviation = table(limits["path_deviation"], "limits.path_deviation")
        for key in ("tcp_max_m", "joint_max_rad"):
            value = deviation.get(key)
            check(value is None or (is_number(value) and 0 <= value < math.inf), f"limits.path_deviation.{key}",
                  "a distance, at least 0, or null", value)


def _array(value: object, shape: tuple, where: Path, key: str) -> np.ndarray:
    array = None
    if numeric_tree(value):
        try:
            array = np.array(value, dtype=float)
        except ValueError:  # ragged
            array = None
    if array is None:
        raise WtpError(f"{where}: {key}: expected an array of numbers") from None
    if array.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, array.shape)):
        raise WtpError(f"{where}: {key}: expected shape {tuple('N' if n is None else n for n in shape)}, "
                       f"got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise WtpError(f"{where}: {key}: non-finite number")
    return array


def _check_within(values: np.ndarray, low: np.ndarray, high: np.ndarray, where: Path, key: str, unit: str) -> None:
    outside = np.argwhere((values < low) | (values > high))
    if len(outside):
        i, j = outside[0]
        raise WtpError(f"{where}: {key}: sample {i}: {JOINT_NAMES[j]} = {values[i, j]:.4g} {unit} is outside its "
                       f"limits [{low[j]:.4g}, {high[j]:.4g}] {unit}")
