"""The replay's check of its planned motion against the teach program's [safety], before the arm moves.

The joint margin is checked on every sample (one numpy expression). The workspace box needs the TCP, one
forward kinematics per sample (~10 us: 36 s before a 2 h replay started), so `first_box_overshoot` runs it
only where the box could be left: the TCP moves at most sum_j reach_j |dq_j| between two samples
(`Kinematics.reach_bounds_m`), and the box margin is a distance to walls (it changes no faster than the TCP
moves), so after a sample well inside the box the samples until the joints could have carried the TCP to
the wall (less the slack) need none. The result is the same as the check of every sample's TCP.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from wtp.errors import WtpError
from wtp.model.robot import Kinematics

__all__ = ["PLANNED_MARGIN_SLACK_DEG", "PLANNED_WALL_SLACK_M", "check_planned_motion", "first_box_overshoot",
           "tcp_positions"]

PLANNED_MARGIN_SLACK_DEG = 0.1
"""How far past the teach's joint margin [deg] a planned replay may go: ruckig leaves the path by up to 1e-3 rad."""
PLANNED_WALL_SLACK_M = 5e-4
"""How far outside the workspace box [m] a planned replay's TCP may go: ruckig leaves the path by up to 0.3 mm, and
the taught TCP itself can be 0.05 mm outside (the arm yielding to a push into the wall)."""
_REACH_ROUNDING = 1e-9
"""The reach bounds are tight for some configurations (a joint's reach along a stretched chain): widened by this
fraction, and the skip budget shortened by 1 um plus the cumulative sum's rounding, so that rounding never skips a
sample that the check of every sample would refuse."""


def tcp_positions(kinematics: Kinematics) -> Callable[[np.ndarray], np.ndarray]:
    """(N, 7) joints [rad] -> (N, 3) TCP positions [m] in world, for the tool of `kinematics`."""
    def tcp(q: np.ndarray) -> np.ndarray:
        return np.array([kinematics.frame_pose(row, "tcp")[1] for row in q]).reshape(len(q), 3)
    return tcp


def first_box_overshoot(q: np.ndarray, tcp: Callable[[np.ndarray], np.ndarray],
                        margin: Callable[[np.ndarray], float], reach_m: np.ndarray, slack_m: float) -> int | None:
    """A sample of q (N, 7) [rad] whose TCP (`tcp(q[k])` [m]) is more than `slack_m` outside the box (`margin(p)`,
    the distance inside its walls [m], below -slack_m), or None when no sample's is; `tcp` runs on as few samples as
    prove it.

    `reach_m` (7,) bounds how far the TCP moves per radian of each joint (`Kinematics.reach_bounds_m`): from a
    sample a at margin m_a, sample k's TCP is within c_k - c_a of a's (c: the cumulative sum of reach_m . |dq|),
    and so at least m_a - (c_k - c_a) inside; the samples until that can fall below -slack_m are skipped.
    `margin` must change no faster than the TCP moves (a distance to walls does)."""
    q = np.asarray(q, dtype=float)
    n = len(q)
    if n == 0:
        return None
    steps = np.abs(np.diff(q, axis=0)) @ (np.asarray(reach_m, dtype=float) * (1.0 + _REACH_ROUNDING))
    travel = np.concatenate([[0.0], np.cumsum(steps)])
    rounding = 1e-6 + 4.0 * n * np.finfo(float).eps * travel[-1]  # the cumulative sum's error, worst case
    k = 0
    while k < n:
        inside = float(margin(tcp(q[k])))
        if not inside >= -slack_m:  # NaN too
            return k
        # the next sample that could be more than slack_m outside: the first whose travel from k exceeds the budget
        # (looked for among the next 4096 first: a search of the whole of a long motion costs a cache miss a step)
        budget = travel[k] + inside + slack_m - rounding
        ahead = int(np.searchsorted(travel[k:k + 4096], budget, side="right"))
        k = max(k + 1, k + ahead if ahead < 4096 else int(np.searchsorted(travel, budget, side="right")))
    return None


def check_planned_motion(program, source: Path, kinematics: Kinematics, q_ref: np.ndarray, lower: np.ndarray,
                         upper: np.ndarray, dt: float) -> None:
    """WtpError before the arm moves when the planned motion (soft start and program, q_ref (N, 7) every dt [s])
    takes a joint past the limits less the teach's margin by more than PLANNED_MARGIN_SLACK_DEG, or the TCP out of
    the program's workspace box by more than PLANNED_WALL_SLACK_M: poses of an earlier wtp (whose spline could
    swing past poses taught at a margin or a wall), a program edited since, a soft start whose joint-space move
    swings the TCP out. Unchecked when the teach program cannot be read: its margin and box are unknown."""
    from wtp.teach.program import teach_program_file
    from wtp.teach.scenario import load_scenario

    program_file = teach_program_file(program)
    try:
        safety = load_scenario(program_file).safety if program_file else None
    except WtpError:
        safety = None
    if safety is None:
        return
    low, high = safety.joint_bounds(lower, upper)
    past = np.maximum(low - q_ref, q_ref - high)
    k, j = np.unravel_index(int(np.argmax(past)), past.shape)
    if np.degrees(past[k, j]) > PLANNED_MARGIN_SLACK_DEG:
        raise WtpError(f"{source}: the planned motion takes joint{j + 1} {np.degrees(past[k, j]):.2f} deg past the "
                       f"{safety.joint_margin_deg:g} deg margin of {program_file} at t = {k * dt:.2f} s of the replay "
                       f"(poses of an earlier wtp, or a program edited since the teach): nothing was moved; teach again")
    if first_box_overshoot(q_ref, lambda q: kinematics.frame_position(q, "tcp"), safety.box_margin_m,
                           kinematics.reach_bounds_m("tcp"), PLANNED_WALL_SLACK_M) is None:
        return
    outside = -safety.box_margin_m(tcp_positions(kinematics)(q_ref))  # refused: every sample, to name the worst
    k = int(np.argmax(outside))
    if outside[k] > PLANNED_WALL_SLACK_M:
        raise WtpError(f"{source}: the planned motion takes the TCP {1e3 * outside[k]:.2f} mm outside the workspace "
                       f"box of {program_file} at t = {k * dt:.2f} s of the replay (poses of an earlier wtp, or a "
                       f"program edited since the teach): nothing was moved; teach again")
