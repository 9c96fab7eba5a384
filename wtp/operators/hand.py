"""The operator: a person's hand on the tool, scripted from a teach program.

The hand is a spring-damper between where the person wants the tool and where it is, acting at
the tool's `grasp` point, with a saturating force (a person pulls with 5-40 N) and torque:
F = sat(K (x_target - x_grasp) + D (v_target - v_grasp)), likewise for orientation (rotation
vector of R_target R^T). Targets are TCP poses in world; a move follows a minimum-jerk profile
from the previous target. The hand feels the real tool (the simulator's truth), as a person does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from wtp.errors import ConfigError
from wtp.jit import kernel, matmul, matvec

TAKES_TIME = ("move", "hold", "release", "push", "tare")


@dataclass(frozen=True)
class HandParams:
    """The hand: translational and rotational spring [N/m, N m/rad], damper [N s/m, N m s/rad], saturation."""

    stiffness_N_m: float = 400.0
    damping_N_s_m: float = 20.0
    force_max_N: float = 40.0
    stiffness_Nm_rad: float = 3.0
    damping_Nm_s_rad: float = 0.05
    torque_max_Nm: float = 2.0

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ConfigError("hand", name, f"must be a number >= 0, got {value!r}")
        if not 0 < self.force_max_N <= 200:
            raise ConfigError("hand", "force_max_N", "must be in (0, 200] N")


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


class ScriptedOperator:
    """Plays a program's `[[steps]]` against the simulated tool.

    Args:
        steps: the program's `[[steps]]` (`wtp.teach.scenario.Step`).
        hand: the hand's spring, damper and saturation.
        tcp_to_grasp_T: the grasp point in the TCP frame [m] (from the tool file).
        start_time_s: when the script starts (after the settling time).
    """

    end_reason = "script"  # how a session ends when this operator says it is done

    def __init__(self, steps: Sequence, hand: HandParams, tcp_to_grasp_T: np.ndarray, start_time_s: float):
        self.hand = hand
        self.steps = tuple(steps)
        self.grasp_T = np.asarray(tcp_to_grasp_T, dtype=float)
        self.start_time_s = start_time_s
        self.index = -1
        self.step_start_s = start_time_s
        self.from_p = self.to_p = None
        self.from_R = self.to_R = None
        self._pending_marks: list[str] = []
        self._rotation = np.zeros(3)
        self._force = np.zeros(3)
        self._torque = np.zeros(3)

    def update(self, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray, p_grasp: np.ndarray,
               v_grasp: np.ndarray, omega: np.ndarray) -> HandCommand:
        """The hand's wrench at time t [s], given the tool's true TCP pose and grasp-point motion (world)."""
        if self.to_p is None:
            self.from_p = self.to_p = p_tcp.copy()
            self.from_R = self.to_R = R_tcp.copy()
        tare = self._advance(t, R_tcp, p_tcp)
        mark = self._pending_marks.pop(0) if self._pending_marks else None
        self._force.fill(0.0)
        self._torque.fill(0.0)
        if self.index >= len(self.steps):
            return HandCommand(self._force, self._torque, hands_on=False, mark=mark, done=True)
        step = self.steps[self.index] if self.index >= 0 else None
        action = step.action if step else "release"
        if action in ("move", "hold"):
            self._spring(t, step, R_tcp, p_grasp, v_grasp, omega)
        elif action == "push":
            if step.force_N is not None:
                self._force[:] = step.force_N
            if step.torque_Nm is not None:
                self._torque[:] = step.torque_Nm
            if step.at == "tcp":  # the same push applied at the TCP, expressed at the grasp
                self._torque += np.cross(p_tcp - p_grasp, self._force)
        return HandCommand(self._force, self._torque, hands_on=action in ("move", "hold", "push"),
                           mark=mark, tare=tare, taring=action == "tare")

    def _advance(self, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray) -> bool:
        """Move on to the steps whose time has come; returns True when a tare step has just ended."""
        tare = False
        while True:
            if self.index >= len(self.steps):
                return tare
            if self.index >= 0:
                step = self.steps[self.index]
                if step.action in TAKES_TIME and t < self.step_start_s + step.duration_s - 1e-9:
                    return tare
                if step.action == "tare":
                    tare = True
                self.step_start_s += step.duration_s if step.action in TAKES_TIME else 0.0
            elif t < self.start_time_s:
                return tare
            self.index += 1
            if self.index < len(self.steps):
                self._begin(self.steps[self.index])

    def _begin(self, step) -> None:
        if step.action == "mark":
            self._pending_marks.append(step.label or "")
        if step.action != "move":
            return
        self.from_p, self.from_R = self.to_p, self.to_R
        if step.position_m is not None:
            self.to_p = np.array(step.position_m, dtype=float)
        elif step.offset_m is not None:
            self.to_p = self.from_p + step.offset_m
        if step.rpy_deg is not None:
            self.to_R = pin.rpy.rpyToMatrix(*np.radians(step.rpy_deg))
        self._rotation = pin.log3(self.to_R @ self.from_R.T)  # the move's rotation vector (world)

    def _spring(self, t, step, R_tcp, p_grasp, v_grasp, omega) -> None:
        """The hand's wrench towards the target of this instant: on the minimum-jerk move, or at the held pose."""
        h = self.hand
        if step.action == "move":
            shape, rate = minimum_jerk((t - self.step_start_s) / step.duration_s)
            rate /= step.duration_s
            from_p, from_R, rotation = self.from_p, self.from_R, self._rotation
        else:  # hold: exactly at the last target
            shape, rate, from_p, from_R, rotation = 0.0, 0.0, self.to_p, self.to_R, _NO_ROTATION
        _spring_wrench(shape, rate, from_p, self.to_p, from_R, rotation, self.grasp_T, R_tcp, p_grasp, v_grasp,
                       omega, h.stiffness_N_m, h.damping_N_s_m, h.force_max_N, h.stiffness_Nm_rad,
                       h.damping_Nm_s_rad, h.torque_max_Nm, self._force, self._torque)


_NO_ROTATION = np.zeros(3)
_NO_ROTATION.setflags(write=False)


@kernel
def _spring_wrench(shape, rate, from_p, to_p, from_R, rotation, grasp_T, R_tcp, p_grasp, v_grasp, omega,
                   stiffness, damping, force_max, stiffness_rot, damping_rot, torque_max, force, torque):
    """The module docstring's spring-damper, towards the target (from_p, from_R) moved `shape` of the
    way to to_p and along the rotation vector `rotation` (world), at `rate` of the way per second."""
    turn = np.empty(3)
    for i in range(3):
        turn[i] = shape * rotation[i]
    R_target = matmul(_exp3(turn), from_R, np.empty((3, 3)))
    grasp_offset = matvec(R_target, grasp_T, np.empty(3))
    error = _log3(matmul(R_target, R_tcp.T, np.empty((3, 3))))
    for i in range(3):
        p_target = from_p[i] + shape * (to_p[i] - from_p[i])
        v_target = rate * (to_p[i] - from_p[i])
        force[i] = stiffness * (p_target + grasp_offset[i] - p_grasp[i]) + damping * (v_target - v_grasp[i])
        torque[i] = stiffness_rot * error[i] + damping_rot * (rate * rotation[i] - omega[i])
    _saturate(force, force_max)
    _saturate(torque, torque_max)


@kernel
def _saturate(vector, limit):
    """Scale the 3-vector down in place to norm `limit` if it is longer."""
    norm = math.sqrt(vector[0] ** 2 + vector[1] ** 2 + vector[2] ** 2)
    if norm > limit:
        for i in range(3):
            vector[i] *= limit / norm


@kernel
def _exp3(w):
    """Rotation matrix of the rotation vector w [rad] (Rodrigues)."""
    theta = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta ** 2
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 2] = -w[2], w[1], -w[0]
    K[1, 0], K[2, 0], K[2, 1] = w[2], -w[1], w[0]
    R = matmul(K, K, np.empty((3, 3)))
    for i in range(3):
        for j in range(3):
            R[i, j] = b * R[i, j] + a * K[i, j] + (1.0 if i == j else 0.0)
    return R


@kernel
def _log3(R):
    """Rotation vector [rad] of the rotation matrix R, angle in [0, pi].

    The angle from atan2(sin, cos), both read off R (accurate at every angle, unlike acos near pi).
    """
    w = np.empty(3)
    w[0], w[1], w[2] = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    sin_theta = 0.5 * math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    cos_theta = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = math.atan2(sin_theta, cos_theta)
    if math.pi - theta > 1e-3:
        scale = 0.5 if theta < 1e-6 else 0.5 * theta / sin_theta
        for i in range(3):
            w[i] *= scale
        return w
    # near pi the skew part vanishes: the axis from the diagonal, its signs from the symmetric part
    k = 0
    for i in range(3):
        if R[i, i] > R[k, k]:
            k = i
    sign = 1.0 if w[k] >= 0.0 else -1.0
    for i in range(3):
        magnitude = theta * math.sqrt(max((R[i, i] - cos_theta) / (1.0 - cos_theta), 0.0))
        w[i] = sign * (magnitude if i == k else math.copysign(magnitude, R[i, k] + R[k, i]))
    return w
