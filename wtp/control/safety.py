"""What a real cell demands while hand-guiding: speed caps, a workspace box, a maximum contact
wrench, and a latched stop-and-hold on a sensor fault (NaN, stale or saturated sample) or when the arm
is overpowered (its measured motion shows a push its servo cannot hold: wtp.control.ik).

The caps are checked at the TCP (the control point; ISO 10218-1's reduced speed is 250 mm/s
there). They shape the admittance's twist here, and hold on the motion the joints actually make
in the kinematic inversion, after every other limit (`wtp.control.ik`, step 5), which also
enforces the joint-limit margins and joint speed limits.
A limit that bites, lets go and bites again within `EPISODE_GAP_S` is one episode (a speed cap
flickers for as long as the operator pushes too fast), reported once when it ends: its start, its
duration, how many separate bites and ticks it held, and its peak (the speed asked for, the
contact wrench, the closest approach to a wall, the joints held at once). Faults are reported at
once, once per kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from wtp.config import as_given, param_number, param_vector
from wtp.errors import ConfigError
from wtp.jit import checked, kernel, prepare


EPISODE_GAP_S = 0.5
"""A limit that bites again within this time [s] after it let go continues its episode."""
JOINT_MARGIN_MAX_DEG = 28.0
"""The widest joint-limit margin [deg]: the LWR's narrowest joints (A2, A4, A6: +-120 deg) keep at least 184 deg
of their range inside it, and the inversion still brakes at half a margin in (wtp.control.ik)."""
TCP_SPEED_CAP_MAX_M_S = 2.0
"""The highest TCP speed cap a program may set [m/s]: the arm moves with the operator's hand, and
2 m/s is the hand speed ISO 13855 assumes (ISO 10218-1's reduced speed for teaching is 0.25 m/s;
the brisk shipped programs use 1.2). A cap above it caps nothing (100 m/s was accepted)."""
TCP_ANGULAR_SPEED_CAP_MAX_RAD_S = 2.0 * math.pi
"""The highest TCP angular speed cap [rad/s]: a turn a second, about twice the LWR's fastest joint
(A4, 204 deg/s); the brisk shipped programs use 3.0."""
WORKSPACE_EXTENT_MAX_M = 2.5
"""Every coordinate of the workspace box within this of the base [m]: the flange reaches 1.18 m
from it and a tool file's TCP at most 1 m beyond the sensor, so a wall farther out bounds nothing."""


@dataclass
class Episode:
    """One stretch of a limit biting: from `start_s` to `last_s` (the last tick it bit) [s]."""

    kind: str
    code: str
    message: str  # as at its first bite
    start_s: float
    last_s: float
    bites: int = 1  # separate times it bit (an event each before episodes)
    ticks: int = 0  # ticks it bit
    peak: dict = field(default_factory=dict)  # name -> the largest value (smallest for *_min_* names)

    def add(self, t: float, values: dict) -> None:
        self.ticks += 1
        self.last_s = t
        for name, value in values.items():
            old = self.peak.get(name)
            if old is None or (value < old if "_min_" in name else value > old):
                self.peak[name] = value

    def summary(self, dt: float) -> tuple[str, dict]:
        """(the message with duration and peak, the event's data) once the episode has ended."""
        duration = self.last_s - self.start_s + dt
        peaks = ", ".join(f"{name} {value:.4g}" for name, value in self.peak.items())
        message = (f"{self.message} ({self.bites} time{'s' if self.bites > 1 else ''} over {1e3 * duration:.0f} ms"
                   + (f"; peak {peaks})" if peaks else ")"))
        return message, {"start_s": self.start_s, "duration_s": duration, "bites": self.bites, "ticks": self.ticks,
                         "peak": dict(self.peak)}


@dataclass(frozen=True)
class SafetyParams:
    """Limits of a teach session (program `[safety]` table), SI units."""

    tcp_speed_max_m_s: float = 0.25
    tcp_angular_speed_max_rad_s: float = 1.5
    workspace_min_m: np.ndarray = field(default_factory=lambda: np.array([-0.3, -0.8, 0.02]))
    workspace_max_m: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.8, 1.3]))
    contact_force_max_N: float = 80.0
    contact_torque_max_Nm: float = 8.0
    sensor_stale_s: float = 0.01
    joint_margin_deg: float = 5.0

    def __post_init__(self):
        for name in ("workspace_min_m", "workspace_max_m"):
            object.__setattr__(self, name, param_vector("safety", name, getattr(self, name), 3))
        if np.any(self.workspace_min_m >= self.workspace_max_m):
            raise ConfigError("safety", "workspace_min_m", "must be below workspace_max_m on every axis")
        for name in ("workspace_min_m", "workspace_max_m"):
            far = np.flatnonzero(np.abs(getattr(self, name)) > WORKSPACE_EXTENT_MAX_M)
            if len(far):
                axis, value = "xyz"[far[0]], getattr(self, name)[far[0]]
                raise ConfigError("safety", name, f"{axis} = {as_given(value)} m is farther than {WORKSPACE_EXTENT_MAX_M:g} m "
                                  "from the base, beyond the arm's reach with any tool: a wall there bounds nothing")
        for name in ("tcp_speed_max_m_s", "tcp_angular_speed_max_rad_s", "contact_force_max_N",
                     "contact_torque_max_Nm", "sensor_stale_s"):
            object.__setattr__(self, name, param_number("safety", name, getattr(self, name), 0.0, low_open=True))
        for name, high, unit, why in (
                ("tcp_speed_max_m_s", TCP_SPEED_CAP_MAX_M_S, "m/s",
                 "the hand speed of ISO 13855; ISO 10218-1's reduced speed for teaching is 0.25 m/s"),
                ("tcp_angular_speed_max_rad_s", TCP_ANGULAR_SPEED_CAP_MAX_RAD_S, "rad/s",
                 "a turn a second, twice the LWR's fastest joint")):
            if getattr(self, name) > high:
                raise ConfigError("safety", name, f"{as_given(getattr(self, name))} {unit} is above {high:.3g} {unit} ({why}): "
                                  "a cap above what a hand-guided arm should do caps nothing")
        margin = param_number("safety", "joint_margin_deg", self.joint_margin_deg, 0.0)
        if not margin < JOINT_MARGIN_MAX_DEG:
            raise ConfigError("safety", "joint_margin_deg",
                              f"must be in [0, {JOINT_MARGIN_MAX_DEG:g}), got {self.joint_margin_deg!r}")
        object.__setattr__(self, "joint_margin_deg", margin)

    def box_margin_m(self, p_tcp: np.ndarray) -> np.ndarray:
        """How far inside the workspace box each TCP position (..., 3) is [m]: its distance to the nearest wall,
        negative outside (then the largest overshoot of a wall)."""
        p_tcp = np.asarray(p_tcp, dtype=float)
        return np.min(np.minimum(p_tcp - self.workspace_min_m, self.workspace_max_m - p_tcp), axis=-1)

    def joint_bounds(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint range the teach holds [rad]: the position limits `lower`, `upper` less the margin."""
        margin = math.radians(self.joint_margin_deg)
        return np.asarray(lower, dtype=float) + margin, np.asarray(upper, dtype=float) - margin


class SafetyMonitor:
    """Applies the caps to the admittance twist and watches the sensor; collects events (see `take_events`)."""

    def __init__(self, params: SafetyParams, dt: float):
        self.params = params
        self.dt = dt
        self.fault: str | None = None  # latched: once set, the arm holds until the session ends
        self.events: list[tuple[str, str, str, dict | None]] = []
        self._biting: dict[str, tuple[str, Callable[[], str], dict]] = {}  # this tick's: code -> kind, message, values
        self._bit_last_tick: set[str] = set()
        self._episodes: dict[str, Episode] = {}  # open episodes by code
        self._fault_kinds: set[str] = set()
        self._wall_commanded = False  # the twist was cut at a wall this tick (reported with the inversion's)

    def _report(self, key: str, active: bool, kind: str, message: Callable[[], str], values: dict | None = None) -> None:
        """Note that limit `key` bites this tick (the message is formatted only when an episode opens)."""
        if active:
            self._biting[key] = (kind, message, values or {})

    def check_sensor(self, t: float, wrench: np.ndarray, sample_time_s: float, saturated: bool) -> bool:
        """True if the sample can be used; otherwise latch a fault (stop-and-hold) with its reason.

        Once latched, the arm holds; further kinds of fault are still reported, once each.
        """
        kind = None
        if not math.isfinite(wrench[0] + wrench[1] + wrench[2] + wrench[3] + wrench[4] + wrench[5]):
            kind = "nan"
        elif t - sample_time_s > self.params.sensor_stale_s:
            kind = "stale"
        elif saturated:
            kind = "saturated"
        if kind is not None and kind not in self._fault_kinds:
            self._latch(kind, f"sensor fault at t = {t:.3f} s: " + {
                "nan": "the F/T sample is NaN",
                "stale": f"no new F/T sample for {1e3 * (t - sample_time_s):.0f} ms (stale)",
                "saturated": "the F/T sensor is saturated"}[kind])
        return self.fault is None

    def report_overpowered(self, t: float, what: str) -> None:
        """Latch the fault "overpowered": the measured arm shows a push its servo does not hold (`what`: where)."""
        if "overpowered" not in self._fault_kinds:
            self._latch("overpowered", f"the arm is overpowered at t = {t:.3f} s: {what}")

    def _latch(self, kind: str, reason: str) -> None:
        """A fault of `kind`, reported once: the first one latches the stop and hold (the arm's brakes)."""
        self._fault_kinds.add(kind)
        self.events.append(("fault", kind, reason + ("; stop and hold" if self.fault is None else "; holding"), None))
        if self.fault is None:
            self.fault = reason

    def limit_twist(self, twist: np.ndarray, F_c_S: np.ndarray, p_tcp_W: np.ndarray) -> None:
        """Cap the TCP twist in place: hold on excessive contact wrench, speed caps, workspace walls."""
        self._note_caps(*_cap_twist(*self._cap_arguments(twist, F_c_S, p_tcp_W)))

    def bound_limit_twist(self, twist: np.ndarray, F_c_S: np.ndarray, p_tcp_W: np.ndarray) -> Callable[[], None]:
        """`limit_twist` on these buffers, checked once here: each call of the function returned caps the
        twist's contents then (for a loop that refills the same buffers every tick, as the controller does)."""
        arguments, note = self._cap_arguments(twist, F_c_S, p_tcp_W), self._note_caps
        prepare(_cap_twist, *arguments)

        def limit_twist() -> None:
            note(*_cap_twist(*arguments))
        return limit_twist

    def _cap_arguments(self, twist, F_c_S, p_tcp_W) -> tuple:
        p = self.params
        return (checked(twist, (6,), "twist", in_place=True), checked(F_c_S, (6,), "F_c_S"),
                checked(p_tcp_W, (3,), "p_tcp_W"), self.dt, p.contact_force_max_N, p.contact_torque_max_Nm,
                p.tcp_speed_max_m_s, p.tcp_angular_speed_max_rad_s, p.workspace_min_m, p.workspace_max_m)

    def _note_caps(self, force: float, torque: float, speed: float, excessive: bool, capped: bool,
                   at_wall: bool) -> None:
        """The limits `_cap_twist` applied, noted for this tick's events."""
        p = self.params
        if excessive:
            self._report("wrench", True, "limit", lambda: f"contact {_over(force, torque, p)}: hold",
                         {"force_N": force, "torque_Nm": torque})
            return
        if capped:
            self._report("speed", True, "limit", lambda: f"TCP speed capped at {p.tcp_speed_max_m_s} m/s",
                         {"speed_asked_m_s": speed})
        self._wall_commanded = at_wall

    def report_wall(self, at_wall: bool, p_tcp_W: np.ndarray) -> None:
        """After the inversion: report the wall when the twist was cut at it or the achieved motion was."""
        active, self._wall_commanded = at_wall or self._wall_commanded, False
        if not active:
            return
        p = self.params
        distance = min(min(p_tcp_W[i] - p.workspace_min_m[i], p.workspace_max_m[i] - p_tcp_W[i]) for i in range(3))
        self._report("workspace", True, "limit", lambda:
                     f"TCP at the workspace box {np.round(p_tcp_W, 3).tolist()} m: stopped at the wall",
                     {"wall_distance_min_mm": 1e3 * distance})

    def report_joint_margin(self, at_margin: np.ndarray, joint_names) -> None:
        held = int(np.count_nonzero(at_margin))
        if not held:
            return
        names = [n for n, hit in zip(joint_names, at_margin) if hit]
        self._report("joints", True, "limit", lambda:
                     f"{', '.join(names)} held back at its joint-limit margin ({self.params.joint_margin_deg} deg)",
                     {"joints_held": held})

    def take_events(self, t: float, final: bool = False) -> list[tuple[str, str, str, dict | None]]:
        """At a tick's end (time t [s]): the events since the last call, (kind, code, message, data).

        Faults ("fault": nan, stale, saturated) come at once, data None. Limits ("limit": wrench,
        speed, workspace, joints) come once per episode, when it has ended (clear for
        EPISODE_GAP_S, or `final`: the session's end), with data {start_s, duration_s, bites,
        ticks, peak}; the event belongs at start_s.
        """
        if not (self._biting or self._episodes or self.events or self._bit_last_tick):
            return []
        for code, (kind, message, values) in self._biting.items():
            episode = self._episodes.get(code)
            if episode is None:
                episode = self._episodes[code] = Episode(kind, code, message(), start_s=t, last_s=t)
            elif code not in self._bit_last_tick:
                episode.bites += 1
            episode.add(t, values)
        for code in [c for c, e in self._episodes.items()
                     if final or (c not in self._biting and t - e.last_s >= EPISODE_GAP_S)]:
            episode = self._episodes.pop(code)
            message, data = episode.summary(self.dt)
            self.events.append((episode.kind, code, message, data))
        self._bit_last_tick = set(self._biting)
        self._biting.clear()
        events, self.events = self.events, []
        return events


@kernel
def _cap_twist(twist, F_c_S, p_tcp_W, dt, force_max, torque_max, speed_max, angular_speed_max, workspace_min,
               workspace_max):
    """`SafetyMonitor.limit_twist`'s arithmetic, in place on twist.

    Returns (contact force [N], torque [N m], linear speed asked [m/s], too large (twist zeroed),
    linear speed capped, stopped at a workspace wall).
    """
    force = math.sqrt(F_c_S[0] ** 2 + F_c_S[1] ** 2 + F_c_S[2] ** 2)
    torque = math.sqrt(F_c_S[3] ** 2 + F_c_S[4] ** 2 + F_c_S[5] ** 2)
    if force > force_max or torque > torque_max:
        for i in range(6):
            twist[i] = 0.0
        return force, torque, 0.0, True, False, False
    speed = math.sqrt(twist[0] ** 2 + twist[1] ** 2 + twist[2] ** 2)
    capped = speed > speed_max
    if capped:
        for i in range(3):
            twist[i] *= speed_max / speed
    angular = math.sqrt(twist[3] ** 2 + twist[4] ** 2 + twist[5] ** 2)
    if angular > angular_speed_max:
        for i in range(3, 6):
            twist[i] *= angular_speed_max / angular
    at_wall = False
    for i in range(3):
        next_p = p_tcp_W[i] + twist[i] * dt
        if (next_p > workspace_max[i] and twist[i] > 0) or (next_p < workspace_min[i] and twist[i] < 0):
            twist[i] = 0.0
            at_wall = True
    return force, torque, speed, False, capped, at_wall


def _over(force: float, torque: float, p) -> str:
    """Which of the contact force [N] and torque [N m] is over its maximum, with both figures."""
    over = [f"force {force:.1f} N above its maximum {p.contact_force_max_N:g} N" if force > p.contact_force_max_N else "",
            f"torque {torque:.2f} N m above its maximum {p.contact_torque_max_Nm:g} N m"
            if torque > p.contact_torque_max_Nm else ""]
    said = " and ".join(part for part in over if part)
    return said or f"wrench {force:.1f} N / {torque:.2f} N m at its maximum"
