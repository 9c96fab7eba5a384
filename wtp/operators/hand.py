"""The operator's hand on the tool: its parameters, what it does each tick, and its spring-damper kernel.

The hand is a spring-damper between where the person wants the tool and where it is, acting at
the tool's `grasp` point, with a saturating force (a person pulls with 5-40 N) and torque:
F = sat(K (x_target - x_grasp) + D (v_target - v_grasp)), likewise for orientation (rotation
vector of R_target R^T). Targets are TCP poses in world; a move follows a minimum-jerk profile
from the previous target (wtp.operators.scripted). The hand feels the real tool (the simulator's
truth), as a person does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from wtp.config import param_number
from wtp.jit import exp3, kernel, log3, matmul, matvec

__all__ = ["HandCommand", "HandParams", "WallClockPacer", "minimum_jerk", "spring_wrench"]


HAND_MAX = {"stiffness_N_m": 2e4, "damping_N_s_m": 2e3, "force_max_N": 200.0, "stiffness_Nm_rad": 500.0,
            "damping_Nm_s_rad": 50.0, "torque_max_Nm": 50.0}
"""What a person's arm can be at most (well above a braced arm's ~5 kN/m, 200 N, 30 N m): beyond, a typo."""


@dataclass(frozen=True)
class HandParams:
    """The hand: translational and rotational spring [N/m, N m/rad], damper [N s/m, N m s/rad], saturation."""

    stiffness_N_m: float = 400.0
    damping_N_s_m: float = 20.0
    force_max_N: float = 40.0
    stiffness_Nm_rad: float = 10.0
    damping_Nm_s_rad: float = 0.2
    torque_max_Nm: float = 6.0  # a wrist gives several N m

    def __post_init__(self):
        for name, value in list(self.__dict__.items()):
            object.__setattr__(self, name, param_number("hand", name, value, 0.0, HAND_MAX[name],
                                                        low_open=name == "force_max_N"))


@dataclass
class HandCommand:
    """What the hand does this tick: wrench at the grasp (world axes) and the script's events."""

    force_W: np.ndarray
    torque_W: np.ndarray
    hands_on: bool
    mark: str | None = None  # a label ("" for an unlabelled mark) when the operator marks this tick
    tare: bool = False       # the operator asks for a re-tare now
    taring: bool = False     # a re-tare is under way: the controller holds the arm still
    done: bool = False


class WallClockPacer:
    """Keeps an interactive session at wall-clock pace: `wait_until(t)` sleeps while simulation is ahead."""

    def __init__(self):
        self._wall_start: float | None = None

    def wait_until(self, t: float) -> None:
        """Sleep until wall time catches up with simulation time t [s] (the first call sets the origin)."""
        if self._wall_start is None:
            self._wall_start = time.perf_counter() - t
        ahead = t - (time.perf_counter() - self._wall_start)
        if ahead > 0:
            time.sleep(ahead)


def minimum_jerk(s: float) -> tuple[float, float]:
    """Position and velocity shape of a minimum-jerk move at s in [0, 1]: (10s^3 - 15s^4 + 6s^5, its derivative)."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2


@kernel
def spring_wrench(shape, rate, from_p, to_p, from_R, rotation, grasp_T, R_tcp, p_grasp, v_grasp, omega,
                   stiffness, damping, force_max, stiffness_rot, damping_rot, torque_max, force, torque):
    """The module docstring's spring-damper, towards the target (from_p, from_R) moved `shape` of the
    way to to_p and along the rotation vector `rotation` (world), at `rate` of the way per second.
    Returns True when the hand is at its limit (force or torque at 99.9 % of its saturation or more)."""
    turn = np.empty(3)
    for i in range(3):
        turn[i] = shape * rotation[i]
    R_target = matmul(exp3(turn), from_R, np.empty((3, 3)))
    grasp_offset = matvec(R_target, grasp_T, np.empty(3))
    error = log3(matmul(R_target, R_tcp.T, np.empty((3, 3))))
    for i in range(3):
        p_target = from_p[i] + shape * (to_p[i] - from_p[i])
        v_target = rate * (to_p[i] - from_p[i])
        force[i] = stiffness * (p_target + grasp_offset[i] - p_grasp[i]) + damping * (v_target - v_grasp[i])
        torque[i] = stiffness_rot * error[i] + damping_rot * (rate * rotation[i] - omega[i])
    _saturate(force, force_max)
    _saturate(torque, torque_max)
    force_squared = force[0] * force[0] + force[1] * force[1] + force[2] * force[2]
    torque_squared = torque[0] * torque[0] + torque[1] * torque[1] + torque[2] * torque[2]
    return force_squared >= (0.999 * force_max) ** 2 or torque_squared >= (0.999 * torque_max) ** 2


@kernel
def _saturate(vector, limit):
    """Scale the 3-vector down in place to norm `limit` if it is longer."""
    norm = math.sqrt(vector[0] ** 2 + vector[1] ** 2 + vector[2] ** 2)
    if norm > limit:
        for i in range(3):
            vector[i] *= limit / norm
