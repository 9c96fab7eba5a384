"""The hand-guiding controller: one control tick is one `Controller.step(measurement) -> command`.

The rule is kept apart from the I/O (in the spirit of ros2_controllers' AdmittanceRule): the
controller reads a `wtp.cell.plant.Measurement` (time, measured joints, F/T sample and its
status) and returns a `Command` (q_ref, qd_ref for the end of the next tick, and the tick's
events as data); whoever calls it (wtp.teach.session with the simulated cell, or a real arm's
driver loop) writes the reference to the plant and keeps the events.

One step, in the order of the data flow:
  motion estimate of the sensor frame (Kalman on the measured joints, or the reference,
  wtp.control.estimation) -> sensor checks (NaN, stale, saturated: a latched fault, stop and
  hold; wtp.control.safety) -> compensation F_c (eq. 10) and threshold (eq. 11-12,
  wtp.control.compensation) -> admittance (eq. 2) at the TCP (wtp.control.admittance) -> safety
  caps -> kinematic inversion under the joint limits, then the workspace box and the TCP caps on
  the motion the joints will make (wtp.control.ik).

Tare: for `settle_s` after the start the arm holds, hands off, and at the first step after it
the sensor is tared with the tool on (eq. 8-10) on the mean of the readings of the last
TARE_WINDOW_S (mode `none` needs no tare: its bias is the reading without the tool). A re-tare
(`request_retare`, e.g. after thermal drift) uses the last TARE_WINDOW_S of readings too, and
only if the arm rested then; while `request_hold(True)` is on, the arm holds (the operator's
hands are off for the re-tare).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from wtp.cell.plant import Measurement
from wtp.cell.sensor import EncoderParams
from wtp.control.admittance import Admittance, AdmittanceParams
from wtp.control.compensation import (CompensationMode, Compensator, CompensatorParams, inertial_vector,
                                      parameter_uncertainty)
from wtp.control.estimation import CommandedMotionEstimator, KalmanMotionEstimator, ReferenceMotion
from wtp.control.servo_model import ServoModel, load_servo_model
from wtp.control.stability import loop_margin
from wtp.control.ik import (OVERPOWERED_OVERSPEED, OVERPOWERED_PAST_MARGIN, OVERPOWERED_PAST_WALL_M,
                            OVERPOWERED_SPEED_RATIO, DifferentialIK, IKParams)
from wtp.control.safety import SafetyMonitor, SafetyParams
from wtp.errors import ConfigError
from wtp.model.robot import Kinematics
from wtp.model.tool import Tool
from wtp.names import JOINT_NAMES, MOTION_SOURCES

__all__ = ["REST_SPEED_M_S", "TARE_WINDOW_S", "Command", "Controller", "ControllerParams",
           "Event"]

TARE_WINDOW_S = 0.2
"""A tare averages the readings of this long [s] (before the end of the settling time, or before a re-tare)."""

REST_SPEED_M_S = 0.002
"""A re-tare needs the TCP's reference speed below this [m/s] over the whole tare window."""


class Event(NamedTuple):
    """Something that happened in a step: kind "tare" | "info" | "limit" | "fault", a code, a one-line message.

    Codes: wrench, speed, workspace, joints (limits); nan, stale, saturated (faults); None otherwise.
    A limit is one episode (wtp.control.safety): reported when it has ended, at its start, with
    data {start_s, duration_s, bites, ticks, peak}.
    """

    time_s: float
    kind: str
    code: str | None
    message: str
    data: dict | None = None


@dataclass(frozen=True, eq=False)
class ControllerParams:
    """What the controller is set up with (a teach program's `[teach]`, `[admittance]`, `[safety]` tables).

    Attributes:
        dt_s: the control period [s].
        compensation: none | tare | static | full (wtp.control.compensation.CompensationMode).
        motion: the compensation's motion source: "command" (the references sent, through the identified
            servo model, plus a Kalman estimate of the rest), "kalman" (measured joints only) or
            "reference" (x = x_ref).
        f_min: (6,) threshold floor F_min of eq. (11) [N, N m].
        adaptive_threshold: |V dphi| + F_min (eq. 11) with the tool file's uncertainty; False: F_min only.
        settle_s: hands-off rest before the initial tare [s].
        admittance: Lambda_d, D_d.
        safety: caps, workspace, sensor staleness, joint margins.
        encoder: the encoders' model (the Kalman filter's measurement variance).
        servo: the joint servo's identified model (default: robots/lwr4plus/servo.toml), for motion "command".
        sensor_bias: (6,) mode none: the sensor's reading without the tool, zeroed before it was mounted [N, N m].
    """

    dt_s: float
    compensation: CompensationMode | str = CompensationMode.FULL
    motion: str = "command"
    f_min: np.ndarray = field(default_factory=lambda: np.array([0.75] * 3 + [0.015] * 3))
    adaptive_threshold: bool = True
    settle_s: float = 0.3
    admittance: AdmittanceParams = field(default_factory=AdmittanceParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    sensor_bias: np.ndarray = field(default_factory=lambda: np.zeros(6))
    servo: ServoModel | None = None

    def __post_init__(self):
        if not (isinstance(self.dt_s, (int, float)) and math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ConfigError("controller", "dt_s", f"must be a positive number of seconds, got {self.dt_s!r}")
        try:
            object.__setattr__(self, "compensation", CompensationMode(self.compensation))
        except ValueError:
            raise ConfigError("teach", "compensation", f"{self.compensation!r} is not one of "
                              f"{', '.join(m.value for m in CompensationMode)}") from None
        if self.motion not in MOTION_SOURCES:
            raise ConfigError("teach", "motion", f"{self.motion!r} is not one of {', '.join(MOTION_SOURCES)}")
        if not (isinstance(self.settle_s, (int, float)) and self.settle_s > 0):
            raise ConfigError("teach", "settle_s", f"must be a positive number (the tare needs a rest), "
                              f"got {self.settle_s!r}")


class Command:
    """A step's result; the same object (and buffers) every step, valid until the next.

    Attributes:
        q: (7,) joint position reference for the end of the next tick [rad].
        qd: (7,) joint velocity reference [rad/s].
        events: the step's events (`Event`), in order; emptied at the next step.
        controlling: the admittance is in charge (settled, and no fault).
        brake: a fault is latched (a sensor's, or the arm overpowered): the plant stops and holds the arm
            where it is (`Plant.brake`), the reference holds too.
        F_c: (6,) contact wrench estimate, thresholded (eq. 12) [N, N m], sensor axes.
        F_c_unthresholded: (6,) the same before the threshold.
        F_nc: (6,) the model's non-contact load of the tool on the sensor.
        qd_estimate: (7,) the Kalman filter's joint velocity estimate [rad/s] (zeros with the reference source).
        min_singular_value: the smallest singular value of the TCP Jacobian at q_ref [-].
    """

    __slots__ = ("q", "qd", "events", "controlling", "brake", "F_c", "F_c_unthresholded", "F_nc", "qd_estimate",
                 "min_singular_value")

    def __init__(self, q, qd, F_c, F_c_unthresholded, F_nc, qd_estimate):
        self.q, self.qd = q, qd
        self.events: list[Event] = []
        self.controlling = False
        self.brake = False
        self.F_c, self.F_c_unthresholded, self.F_nc = F_c, F_c_unthresholded, F_nc
        self.qd_estimate = qd_estimate
        self.min_singular_value = 1.0


class ContactEstimator:
    """The operator's wrench from each reading, with the tares: the compensation stage of a tick.

    Holds the sensor `Compensator` (eq. 10-12) and the readings its tares average: those of the
    last TARE_WINDOW_S of the settling time (the initial tare, at the first tick after `settle_s`,
    before that tick's update) and the last TARE_WINDOW_S up to the latest tick (a re-tare).
    The controller runs it every step; the report re-runs it offline on a recording, one per
    compensation mode, with the re-tares where the session made them.

    Args:
        compensator: the mode's compensator (mode none needs no tare).
        dt: the tick period [s]. settle_s: the settling time [s] before the initial tare.
    """

    def __init__(self, compensator: Compensator, dt: float, settle_s: float):
        self.compensator = compensator
        self.settle_s = settle_s
        window = int(round(TARE_WINDOW_S / dt))
        # the settling time's readings for the initial tare, in order (a few rows to spare for rounding)
        self._settle_readings, self._settle_gravity = np.zeros((window + 4, 6)), np.zeros((window + 4, 3))
        # the last TARE_WINDOW_S of readings and gravity (ring buffers)
        self._recent_readings, self._recent_gravity = np.zeros((window, 6)), np.zeros((window, 3))
        self._motion, self._update = None, None  # the compensator's update bound to a motion source's buffers
        self.reset()

    def reset(self) -> None:
        """Before the settling time, untared (but mode none)."""
        self._settle_count = 0
        self._recent_index = 0
        self._recent_count = 0
        self.tared = self.compensator.mode is CompensationMode.NONE
        self.tare_refused = False  # the initial tare's window held a sample that was not finite
        self.settling = True

    def step(self, t: float, reading: np.ndarray, motion, update: bool = True) -> Event | None:
        """One tick at time t [s]: keep the reading, tare at the settling time's end, update the compensator.

        `motion`: the sensor frame's motion (a `wtp.control.estimation.MotionSource`: a_S, alpha_S,
        omega_S, g_S). With `update` False (the arm holds) the compensator keeps its last estimate.
        Returns the initial tare's event at the tick it happens.
        """
        event = None
        self.settling = t < self.settle_s
        if self.settling:
            if t >= self.settle_s - TARE_WINDOW_S:
                self._keep_for_initial_tare(reading, motion.g_S)
        else:
            if not self.tared and not self.tare_refused:
                n = self._settle_count
                if np.all(np.isfinite(self._settle_readings[:n])):
                    event = self._tare(self._settle_readings[:n], self._settle_gravity[:n], t,
                                       "initial tare, tool on, at rest")
                    self.tared = True
                else:  # a sensor fault in the window (latched: the arm holds and the session ends)
                    event = Event(t, "info", None, f"initial tare not done: a sensor sample of the last "
                                                   f"{TARE_WINDOW_S} s of the settling time was not finite")
                    self.tare_refused = True
            if update and self.tared:
                if motion is not self._motion:
                    self.bind(motion)
                self._update(reading)
        self._remember(reading, motion.g_S)
        return event

    def bind(self, motion) -> None:
        """The compensator's update bound to this motion source's buffers (`step` does it when the source
        changes); binding loads its kernel, which a loop does before its first tick."""
        self._motion = motion
        self._update = self.compensator.bound_update(motion.a_S, motion.alpha_S, motion.omega_S, motion.g_S)

    def retare(self, t: float) -> Event | None:
        """Re-tare on the mean of the last TARE_WINDOW_S of readings (the caller decides that the arm rested).

        Returns the tare's event, or an `info` event when a sample of the window was not finite
        (nothing is changed then), or None in mode none.
        """
        if self.compensator.mode is CompensationMode.NONE:
            return None
        n = self._recent_count
        readings, gravity = self._recent_readings[:n], self._recent_gravity[:n]
        if not np.all(np.isfinite(readings)):
            return Event(t, "info", None, f"re-tare refused: a sensor sample of the last {TARE_WINDOW_S} s "
                                          f"was not finite")
        return self._tare(readings, gravity, t, "re-tare at rest (drift)")

    def _tare(self, readings: np.ndarray, gravity: np.ndarray, t: float, why: str) -> Event | None:
        """Zero the compensator on the mean reading and gravity; the tare's event (None in mode none)."""
        if self.compensator.mode is CompensationMode.NONE:
            return None
        self.compensator.zero(np.mean(readings, axis=0), np.mean(gravity, axis=0))
        return Event(t, "tare", None, why)

    def _keep_for_initial_tare(self, reading: np.ndarray, g_S: np.ndarray) -> None:
        i = self._settle_count
        if i == self._settle_readings.shape[0]:  # more ticks than the window holds (a rounding of the clock)
            self._settle_readings[:-1] = self._settle_readings[1:]
            self._settle_gravity[:-1] = self._settle_gravity[1:]
            i -= 1
        self._settle_readings[i] = reading
        self._settle_gravity[i] = g_S
        self._settle_count = i + 1

    def _remember(self, reading: np.ndarray, g_S: np.ndarray) -> None:
        i = self._recent_index
        self._recent_readings[i] = reading
        self._recent_gravity[i] = g_S
        self._recent_index = (i + 1) % self._recent_readings.shape[0]
        self._recent_count = min(self._recent_count + 1, self._recent_readings.shape[0])


class Controller:
    """Admittance hand-guiding with tool compensation and safety limits, one `step` per control tick.

    Args:
        tool: the tool the controller believes in (the tool file; the mounted one may differ).
        params: settings.
        start_q: (7,) where the arm rests at the start [rad] (default: the robot's home).
    """

    def __init__(self, tool: Tool, params: ControllerParams, start_q: np.ndarray | None = None):
        self.tool = tool
        self.params = params
        self.mode = CompensationMode(params.compensation)
        self.motion = params.motion
        self.dt = params.dt_s
        self.settle_s = params.settle_s
        self.kinematics = Kinematics(tool)  # at the reference joints (x = x_ref)
        self.estimator = KalmanMotionEstimator(Kinematics(tool), self.dt, params.encoder)
        self.reference = ReferenceMotion(self.kinematics)
        servo = params.servo or load_servo_model()
        self.commanded = (CommandedMotionEstimator(Kinematics(tool), self.dt, servo, params.encoder)
                          if self.motion == "command" else None)
        self.stability = loop_margin(tool, params.admittance, self.motion, self.mode.value, self.dt, servo,
                                     params.encoder)
        delta_phi = parameter_uncertainty(tool) if params.adaptive_threshold else np.zeros(10)
        self.compensator = Compensator(CompensatorParams(
            mode=self.mode, phi=inertial_vector(tool), delta_phi=delta_phi, f_min=params.f_min,
            sensor_bias=params.sensor_bias if self.mode is CompensationMode.NONE else np.zeros(6)))
        self.admittance = Admittance(params.admittance, self.dt)
        safety = params.safety
        self.ik = DifferentialIK(self.kinematics, IKParams(
            joint_margin_rad=math.radians(safety.joint_margin_deg), tcp_speed_max_m_s=safety.tcp_speed_max_m_s,
            tcp_angular_speed_max_rad_s=safety.tcp_angular_speed_max_rad_s, workspace_min_m=safety.workspace_min_m,
            workspace_max_m=safety.workspace_max_m), self.dt, also_frames=("ft_sensor",), servo=servo.discrete(self.dt))
        self.safety = SafetyMonitor(safety, self.dt)
        self.command = Command(self.ik.q, self.ik.qd, self.compensator.F_c, self.compensator.F_c_unthresholded,
                               self.compensator.F_nc, self.estimator.qd)
        self.contact = ContactEstimator(self.compensator, self.dt, self.settle_s)
        self.motion_source = {"kalman": self.estimator, "command": self.commanded}.get(self.motion, self.reference)
        self.contact.bind(self.motion_source)
        self._hold_twist = np.zeros(6)
        ik, compensator = self.ik, self.compensator
        # the admittance and the caps on the same buffers every tick: bound (checked) once
        self._admittance_update = self.admittance.bound_update(
            compensator.F_c, self.motion_source.R_world_sensor, ik.frame_positions[0], ik.p_tcp,
            compensator.F_c_unthresholded, compensator.F_th)
        self._limit_twist = self.safety.bound_limit_twist(self.admittance.twist, compensator.F_c, ik.p_tcp)
        self._commanded_update = None if self.commanded is None else self.commanded.bound_update(ik.q, ik.qd)
        if self.motion in ("kalman", "command"):  # the estimator's kernel, loaded before the first tick
            self.estimator.prepare(joints_only=self.motion == "command")
        self._qd_ref_previous = np.zeros(7)
        self._qdd_ref = np.zeros(7)
        # the TCP reference speed over the last TARE_WINDOW_S (a ring buffer): a re-tare needs a rest
        self._recent_speed = np.full(int(round(TARE_WINDOW_S / self.dt)), np.inf)
        self.reset(self.kinematics.home if start_q is None else start_q)

    def reset(self, q: np.ndarray) -> None:
        """At rest at q [rad], before the settling time: untared (but mode none), no fault, no events."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ConfigError("controller", "start_q", f"must be 7 finite joint positions [rad], got {q.tolist()}")
        self.estimator.reset(q)
        self.reference.reset(q)
        if self.commanded is not None:
            self.commanded.reset(q)
        self.ik.reset(q)
        self.admittance.reset()
        self._qd_ref_previous.fill(0.0)
        self._qdd_ref.fill(0.0)
        self.contact.reset()
        self._recent_speed.fill(np.inf)
        self._recent_index = 0
        self._hold_requested = False
        self._time_s = -math.inf
        self.fault_time_s: float | None = None
        self.command.events.clear()
        self.command.controlling = False
        self.command.brake = False

    @property
    def fault(self) -> str | None:
        """The latched sensor fault's reason (the arm holds), or None."""
        return self.safety.fault

    def step(self, measurement: Measurement) -> Command:
        """One control tick: the reference for the end of the next tick, and the tick's events."""
        command, safety, contact = self.command, self.safety, self.contact
        events = command.events
        events.clear()
        t = measurement.time_s
        self._time_s = t
        reading = measurement.wrench
        source = self._estimate_motion(measurement.q)
        sensor_ok = safety.check_sensor(t, reading, measurement.wrench_time_s, measurement.saturated)
        if not sensor_ok and self.fault_time_s is None:
            self.fault_time_s = t
        hold = not sensor_ok or self._hold_requested  # a sensor fault, or a re-tare under way
        tare = contact.step(t, reading, source, update=not hold)
        if tare is not None:
            events.append(tare)
        twist = self._hold_twist if contact.settling else self._control(hold)
        ik = self.ik
        ik.step(twist, measurement.q)  # the margins hold on the measured joints too (the arm's deflection)
        if ik.overpowered >= 0 and self.fault_time_s is None:
            safety.report_overpowered(t, self._overpowered_where(ik.overpowered, measurement.q))
            self.fault_time_s = t
        self.admittance.accept(ik.achieved_twist)
        if ik.joints_at_margin:
            safety.report_joint_margin(ik.at_margin, JOINT_NAMES)
        safety.report_wall(ik.at_wall, ik.p_tcp)
        i = self._recent_index  # the TCP reference speed of the last TARE_WINDOW_S (a ring buffer), for a re-tare
        self._recent_speed[i] = ik.tcp_speed
        self._recent_index = (i + 1) % self._recent_speed.shape[0]
        for kind, code, message, data in safety.take_events(t):
            events.append(Event(data["start_s"] if data else t, kind, code, message, data))
        command.controlling = not contact.settling and self.fault_time_s is None
        command.brake = self.fault_time_s is not None
        command.min_singular_value = ik.min_singular_value
        return command

    def _overpowered_where(self, code: int, q_measured: np.ndarray) -> str:
        """Words for `DifferentialIK.overpowered`'s code: which check tripped, where, by how much."""
        ik = self.ik
        if 7 <= code <= 9:
            return (f"the TCP is more than {1e3 * OVERPOWERED_PAST_WALL_M:g} mm past a {'xyz'[code - 7]} wall of the "
                    f"workspace box (a push beyond what the servo holds)")
        joint = code % 10
        limits = self.kinematics.limits
        to_limit = min(limits.position_upper[joint] - q_measured[joint], q_measured[joint] - limits.position_lower[joint])
        if code >= OVERPOWERED_OVERSPEED:
            return (f"{JOINT_NAMES[joint]} moves faster than {OVERPOWERED_SPEED_RATIO:g}x its speed limit (the servo "
                    f"does not hold the arm: a push, or the tool's own load uncompensated)")
        if code >= OVERPOWERED_PAST_MARGIN:
            return (f"{JOINT_NAMES[joint]} is {math.degrees(to_limit):.1f} deg from its limit, half its "
                    f"{self.safety.params.joint_margin_deg:g} deg margin past the margin line (a push beyond what its "
                    f"servo holds)")
        return (f"{JOINT_NAMES[joint]} is bent {math.degrees(abs(ik.deflection[joint])):.1f} deg from its servo's "
                f"response (a push beyond what its servo holds)")

    def finish(self, t: float) -> tuple[Event, ...]:
        """At the session's end (time t [s]): the limit episodes still open, as events."""
        return tuple(Event(data["start_s"] if data else t, kind, code, message, data)
                     for kind, code, message, data in self.safety.take_events(t, final=True))

    def request_hold(self, hold: bool) -> None:
        """From the next step on, hold the arm still (True, e.g. while the operator's hands are off for a re-tare)."""
        self._hold_requested = bool(hold)

    def request_retare(self) -> tuple[Event, ...]:
        """Re-tare now on the mean of the last TARE_WINDOW_S (up to the last step), if the arm rested then.

        Returns the event that says what was done (a tare, or why it was refused); nothing while
        the arm is still settling before its initial tare.
        """
        if self.contact.settling:
            return ()
        t = self._time_s
        fastest = float(self._recent_speed.max())
        if fastest > REST_SPEED_M_S:
            return (Event(t, "info", None, f"re-tare refused: the arm was moving ({fastest:.3f} m/s) in the "
                                          f"last {TARE_WINDOW_S} s"),)
        event = self.contact.retare(t)
        return () if event is None else (event,)

    def _estimate_motion(self, q_measured: np.ndarray):
        if self.motion == "kalman":
            self.estimator.update(q_measured)
            return self.estimator
        if self.motion == "command":  # the reference sent last step is the one for this reading's instant
            self.estimator.update_joints(q_measured)  # only its qd is used: the command's qd_estimate (recorded)
            self._commanded_update(q_measured)  # bound to the inversion's q_ref, qd_ref
            return self.commanded
        # the reference commanded for this instant (the last step's): x = x_ref
        np.subtract(self.ik.qd, self._qd_ref_previous, out=self._qdd_ref)
        self._qdd_ref /= self.dt
        self._qd_ref_previous[:] = self.ik.qd
        self.reference.update(self.ik.q, self.ik.qd, self._qdd_ref)
        return self.reference

    def _control(self, hold: bool) -> np.ndarray:
        """Admittance -> safety caps on the compensator's F_c: the TCP twist for the inversion."""
        if hold:
            self.admittance.reset()
            return self.admittance.twist
        self.ik.jacobian()  # the TCP's and the sensor's positions at q_ref (the inversion reuses the Jacobian)
        # the admittance low-passes the force before the deadband: it takes the unthresholded estimate too
        # (bound in __init__: F_c, R_world_sensor, the sensor's and the TCP's positions, F_c unthresholded, F_th)
        twist = self._admittance_update()
        self._limit_twist()  # on the twist, F_c and the TCP's position
        return twist
