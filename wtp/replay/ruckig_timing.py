"""Ruckig: jerk-limited time-optimal moves (community edition, offline `calculate`).

`time_ruckig` moves between consecutive STOP poses; vias are skipped (their `pose_times_s` are
NaN): the community edition's intermediate waypoints need Ruckig's cloud service. `soft_start`
is a reduced-speed move from wherever the arm is to the first pose, run before a replay instead
of jumping there as fast as possible. Each move lasts a multiple of dt
(`DurationDiscretization.Discrete`), so its end lands on a sample.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from wtp.errors import WtpError
from wtp.model.robot import JointLimits
from wtp.replay.trajectory import (
    DT_S,
    DUPLICATE_TOLERANCE_RAD,
    NDOF,
    JointTrajectory,
    assemble,
    check_dt,
    check_joint_vector,
    check_limits_object,
    check_poses,
    check_speed,
    scale_limits,
)

_NDOF = NDOF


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
    limits = check_limits_object(limits)
    speed = check_speed(speed)
    check_dt(dt)
    Q, kinds = check_poses(Q, kinds, limits)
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
    return assemble("ruckig", dt, Q[0], pieces, pose_times, used)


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
    used, scaled = _ruckig_used(limits, speed_fraction)
    pieces = []
    if np.linalg.norm(q_first - q_now) > DUPLICATE_TOLERANCE_RAD:
        pieces.append(_ruckig_move(q_now, q_first,
                                   *(np.asarray(getattr(scaled, n), float) for n in ("velocity", "acceleration", "jerk")),
                                   dt, "soft start to the first pose"))
    duration = (len(pieces[0][0]) - 1) * dt if pieces else 0.0
    return assemble("soft_start", dt, q_first, pieces, np.array([duration]), used)
