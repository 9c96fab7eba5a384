"""Time-parameterisation of a taught program: significant joint poses -> a trajectory sampled every dt.

Input: the significant poses of a program, joint positions `Q` (K, 7) [rad] with a kind per pose,
"stop" (the arm is at rest there) or "via" (passed through). The first and the last pose are
always treated as stops, whatever their kind: a program starts and ends at rest. Poses are
numbered from 0, as the rows of `Q`, in every message.

This module is the one door to the timing methods; each lives in its own module:

- `wtp.replay.trajectory`: the result (`JointTrajectory`, sampled on a uniform grid, `dt` = 2 ms
  by default), the speed override (`scale_limits`), `check_limits`, `TorqueModel`.
- `wtp.replay.path`: `joint_path`, the C2 spline through the poses that the keyframes were
  checked against.
- `wtp.replay.toppra_timing`: `time_toppra`, time-optimal along that path (TOPP-RA) under joint
  velocity and acceleration limits (optionally torques), re-timed until the SAMPLED trajectory
  holds them. Passes through every pose exactly, stops at the stops.
- `wtp.replay.ruckig_timing`: `time_ruckig`, jerk-limited moves (Ruckig, community edition,
  offline), and `soft_start`, the reduced-speed move to the first pose before a replay.
- `wtp.replay.recorded_timing`: `time_recorded`, the taught timing (`rests_from_extraction`: how long
  it rests at each stop).
"""

from __future__ import annotations

from wtp.replay.path import JointPath, PathSegment, joint_path
from wtp.replay.recorded_timing import rests_from_extraction, time_recorded
from wtp.replay.ruckig_timing import soft_start, time_ruckig
from wtp.replay.toppra_timing import GRID_STEP_RAD, RETIME_ITERATIONS, RETIME_TARGET, time_toppra
from wtp.replay.trajectory import (
    CHECK_TOLERANCE,
    DT_S,
    KINDS,
    METHODS,
    JointTrajectory,
    TorqueModel,
    check_limits,
    scale_limits,
)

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
    "rests_from_extraction",
    "scale_limits",
    "soft_start",
    "time_recorded",
    "time_ruckig",
    "time_toppra",
]
