"""The scripted operator: a person's hand playing a teach program's `[[steps]]` against the simulated tool."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from wtp.jit import prepare
from wtp.operators.hand import HandCommand, HandParams, minimum_jerk, spring_wrench

__all__ = ["ScriptedOperator", "TAKES_TIME"]

TAKES_TIME = ("move", "hold", "release", "push", "tare")
"""Step actions that last their duration_s (the others are instants)."""

_NO_ROTATION = np.zeros(3)
_NO_ROTATION.setflags(write=False)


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
        self.move_ends: list[dict] = []  # per finished move: its target, where the TCP was, the hand's saturation
        self._saturated_ticks = 0
        self._move_ticks = 0
        self._holding_target = False  # the last move's target is still held (hold steps after it)
        self._busy_until_s = -np.inf  # before this time [s] no step begins or ends

    def prepare(self, R_tcp: np.ndarray, p_tcp: np.ndarray, p_grasp: np.ndarray, v_grasp: np.ndarray,
                omega: np.ndarray) -> None:
        """Load the hand's kernel for the buffers `update` will be given, for a move and a hold (wtp.jit.prepare)."""
        h = self.hand
        for rotation in (self._rotation, _NO_ROTATION):
            prepare(spring_wrench, 0.0, 0.0, p_tcp.copy(), p_tcp.copy(), R_tcp.copy(), rotation, self.grasp_T, R_tcp,
                    p_grasp, v_grasp, omega, h.stiffness_N_m, h.damping_N_s_m, h.force_max_N, h.stiffness_Nm_rad,
                    h.damping_Nm_s_rad, h.torque_max_Nm, self._force, self._torque)

    def update(self, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray, p_grasp: np.ndarray,
               v_grasp: np.ndarray, omega: np.ndarray) -> HandCommand:
        """The hand's wrench at time t [s], given the tool's true TCP pose and grasp-point motion (world)."""
        if self.to_p is None:
            self.from_p = self.to_p = p_tcp.copy()
            self.from_R = self.to_R = R_tcp.copy()
        tare = self._advance(t, R_tcp, p_tcp) if t >= self._busy_until_s else False
        mark = self._pending_marks.pop(0) if self._pending_marks else None
        step = self.steps[self.index] if 0 <= self.index < len(self.steps) else None
        action = step.action if step else "release"
        if action in ("move", "hold"):  # the spring sets the whole wrench
            self._spring(t, step, R_tcp, p_grasp, v_grasp, omega)
            return HandCommand(self._force, self._torque, hands_on=True, mark=mark, tare=tare)
        self._force.fill(0.0)
        self._torque.fill(0.0)
        if self.index >= len(self.steps):
            return HandCommand(self._force, self._torque, hands_on=False, mark=mark, done=True)
        if action == "push":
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
        tare = self._next_steps(t, R_tcp, p_tcp)
        # until when nothing is due: `update` skips this call before then
        if self.index < 0:
            self._busy_until_s = self.start_time_s
        elif self.index < len(self.steps) and self.steps[self.index].action in TAKES_TIME:
            self._busy_until_s = self.step_start_s + self.steps[self.index].duration_s - 1e-9
        else:
            self._busy_until_s = -np.inf
        return tare

    def _next_steps(self, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray) -> bool:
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
                if step.action == "move":
                    self._end_move(self.index, t, R_tcp, p_tcp)
                elif step.action == "hold" and self.move_ends and self._holding_target:
                    self._reached(t, R_tcp, p_tcp)
                    self.move_ends[-1]["hand_saturated_fraction"] = self._saturated_ticks / max(self._move_ticks, 1)
                if step.action in TAKES_TIME and step.action not in ("move", "hold"):
                    self._holding_target = False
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
        self._saturated_ticks = self._move_ticks = 0
        if step.position_m is not None:
            self.to_p = np.array(step.position_m, dtype=float)
        elif step.offset_m is not None:
            self.to_p = self.from_p + step.offset_m
        if step.rpy_deg is not None:
            self.to_R = pin.rpy.rpyToMatrix(*np.radians(step.rpy_deg))
        elif step.turn_deg is not None:
            self.to_R = pin.exp3(np.radians(step.turn_deg)) @ self.from_R
        self._rotation = pin.log3(self.to_R @ self.from_R.T)  # the move's rotation vector (world)

    def _end_move(self, index: int, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray) -> None:
        """Keep how far the TCP ended from the move's target, and how often the hand was at its limit."""
        self._holding_target = True
        self.move_ends.append({"step": index, "start_s": self.step_start_s,
                               "hand_saturated_fraction": self._saturated_ticks / max(self._move_ticks, 1)})
        self._reached(t, R_tcp, p_tcp)

    def _reached(self, t: float, R_tcp: np.ndarray, p_tcp: np.ndarray) -> None:
        """Where the last move ended: at the move's end, or at the end of the holds right after it (the
        hand stays on its target until the next move or a release)."""
        self.move_ends[-1].update({
            "end_s": t, "position_error_mm": 1e3 * float(np.linalg.norm(p_tcp - self.to_p)),
            "orientation_error_deg": float(np.degrees(np.linalg.norm(pin.log3(self.to_R @ R_tcp.T))))})

    def _spring(self, t, step, R_tcp, p_grasp, v_grasp, omega) -> None:
        """The hand's wrench towards the target of this instant: on the minimum-jerk move, or at the held pose."""
        h = self.hand
        if step.action == "move":
            shape, rate = minimum_jerk((t - self.step_start_s) / step.duration_s)
            rate /= step.duration_s
            from_p, from_R, rotation = self.from_p, self.from_R, self._rotation
        else:  # hold: exactly at the last target
            shape, rate, from_p, from_R, rotation = 0.0, 0.0, self.to_p, self.to_R, _NO_ROTATION
        at_limit = spring_wrench(shape, rate, from_p, self.to_p, from_R, rotation, self.grasp_T, R_tcp, p_grasp,
                                 v_grasp, omega, h.stiffness_N_m, h.damping_N_s_m, h.force_max_N, h.stiffness_Nm_rad,
                                 h.damping_Nm_s_rad, h.torque_max_Nm, self._force, self._torque)
        if step.action == "move" or self._holding_target:
            self._move_ticks += 1
            self._saturated_ticks += at_limit
