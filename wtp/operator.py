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
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from wtp.errors import ConfigError

if TYPE_CHECKING:
    from wtp.scenario import Scenario, Step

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
        scenario: the program.
        tcp_to_grasp_T: the grasp point in the TCP frame [m] (from the tool file).
        start_time_s: when the script starts (after the settling time).
    """

    end_reason = "script"  # how a session ends when this operator says it is done

    def __init__(self, scenario: Scenario, tcp_to_grasp_T: np.ndarray, start_time_s: float):
        self.hand = scenario.hand
        self.steps = scenario.steps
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

    def _begin(self, step: Step) -> None:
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

    def _target(self, t: float, step: Step) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """TCP target pose and velocity (world) at t."""
        if step.action != "move":
            return self.to_R, self.to_p, np.zeros(3), np.zeros(3)
        s = (t - self.step_start_s) / step.duration_s
        shape, rate = minimum_jerk(s)
        rate /= step.duration_s
        p = self.from_p + shape * (self.to_p - self.from_p)
        v = rate * (self.to_p - self.from_p)
        R = pin.exp3(shape * self._rotation) @ self.from_R
        return R, p, v, rate * self._rotation

    def _spring(self, t, step, R_tcp, p_grasp, v_grasp, omega) -> None:
        h = self.hand
        R_target, p_target, v_target, w_target = self._target(t, step)
        grasp_target = p_target + R_target @ self.grasp_T
        force = h.stiffness_N_m * (grasp_target - p_grasp) + h.damping_N_s_m * (v_target - v_grasp)
        torque = h.stiffness_Nm_rad * pin.log3(R_target @ R_tcp.T) + h.damping_Nm_s_rad * (w_target - omega)
        self._force[:] = _saturate(force, h.force_max_N)
        self._torque[:] = _saturate(torque, h.torque_max_Nm)


def _saturate(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = math.sqrt(vector[0] ** 2 + vector[1] ** 2 + vector[2] ** 2)
    return vector if norm <= limit else vector * (limit / norm)
