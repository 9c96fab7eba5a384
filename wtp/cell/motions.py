"""Test motions of the cell and their recordings: the oracle for estimation and compensation.

`JointSinusoids` and `JerkLimitedMoves` drive the joint servo along known motions;
`record_motion` keeps each tick's readings with the simulator's truth (`Recording`);
`wtp.control.offline.replay_compensation` runs the estimator and compensator over such a
recording. Shared by the benchmarks (`python -m wtp.bench estimation`), calibration's checks and
the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:
    from wtp.cell.sim import Cell
    from wtp.model.robot import JointLimits

__all__ = ["JerkLimitedMoves", "JointSinusoids", "Motion", "Recording", "record_motion", "rms_norm"]

Motion = Callable[[float], "tuple[np.ndarray, np.ndarray, np.ndarray]"]
"""t [s] -> (q, qd, qdd) [rad, rad/s, rad/s^2]."""

SINE_FREQUENCIES_RAD_S = (3.1, 3.7, 4.3, 5.0, 5.7, 6.4, 7.1)


class JointSinusoids:
    """Every joint swings about q0: q = q0 + A e(t) sin(w t), faded in over `ramp_s`.

    e is the septic smoothstep (velocity, acceleration and jerk zero at both ends of the ramp).
    Amplitudes A = min(v / w, a / w^2) put the peak joint velocity at v = min(max_velocity,
    0.9 * velocity limit) and the peak acceleration at a = min(max_acceleration, 0.9 *
    acceleration limit), times `speed`. At speed 1: up to 2 rad/s and 10 rad/s^2.
    """

    def __init__(self, q0: np.ndarray, limits: JointLimits, speed: float = 1.0,
                 frequencies_rad_s: Sequence[float] = SINE_FREQUENCIES_RAD_S, ramp_s: float = 0.5,
                 max_velocity: float = 2.0, max_acceleration: float = 10.0):
        self.q0 = np.array(q0, dtype=float)
        self.w = np.array(frequencies_rad_s, dtype=float)
        velocity = np.minimum(max_velocity, 0.9 * limits.velocity) * speed
        acceleration = np.minimum(max_acceleration, 0.9 * limits.acceleration) * speed
        self.amplitude = np.minimum(velocity / self.w, acceleration / self.w**2)
        self.ramp_s = float(ramp_s)
        if np.any(self.q0 - self.amplitude < limits.position_lower) or np.any(
                self.q0 + self.amplitude > limits.position_upper):
            raise ValueError("JointSinusoids: the swing leaves the joint limits")

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = min(max(t / self.ramp_s, 0.0), 1.0)
        e = s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)
        de = 140 * s**3 * (1 - s) ** 3 / self.ramp_s
        dde = 420 * s**2 * (1 - s) ** 2 * (1 - 2 * s) / self.ramp_s**2
        A, w = self.amplitude, self.w
        sin, cos = np.sin(w * t), np.cos(w * t)
        q = self.q0 + A * e * sin
        qd = A * (de * sin + e * w * cos)
        qdd = A * (dde * sin + 2 * de * w * cos - e * w * w * sin)
        return q, qd, qdd


class JerkLimitedMoves:
    """A jerk-limited point-to-point move q0 -> q0 + delta and back (Ruckig, offline), 0.1 s apart.

    Limits: min(2 rad/s, 0.9 * velocity limit), min(10 rad/s^2, 0.9 * acceleration limit) and
    0.9 * acceleration limit / `RAMP_S` of jerk, times `speed`: piecewise-constant jerk, as
    jerk-limited replays have. The jerk is the elastic-arm rule (acceleration reached in 0.1 s,
    robots/lwr4plus/README.md), the motion the motion estimator's tuning was measured on
    (wtp/control/estimation.md), not the robot's jerk limit (acceleration in 10 ms).
    """

    RAMP_S = 0.1

    DEFAULT_DELTA = (0.8, -0.5, 0.7, -0.6, 0.9, 0.7, 1.0)

    def __init__(self, q0: np.ndarray, limits: JointLimits, speed: float = 1.0,
                 delta: Sequence[float] = DEFAULT_DELTA, pause_s: float = 0.1):
        from ruckig import InputParameter, Result, Ruckig, Trajectory

        q0 = np.array(q0, dtype=float)
        goal = q0 + np.asarray(delta, dtype=float)
        self.segments = []
        t0 = 0.0
        for start, end in ((q0, goal), (goal, q0)):
            request = InputParameter(len(q0))
            request.current_position, request.target_position = start, end
            request.max_velocity = np.minimum(2.0, 0.9 * limits.velocity) * speed
            request.max_acceleration = np.minimum(10.0, 0.9 * limits.acceleration) * speed
            request.max_jerk = 0.9 * limits.acceleration / self.RAMP_S * speed
            trajectory = Trajectory(len(q0))
            if Ruckig(len(q0)).calculate(request, trajectory) not in (Result.Working, Result.Finished):
                raise ValueError("JerkLimitedMoves: Ruckig found no trajectory")
            self.segments.append((t0, trajectory))
            t0 += trajectory.duration + pause_s
        self.duration_s = t0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t0, trajectory = self.segments[0]
        for start, segment in self.segments:
            if t >= start:
                t0, trajectory = start, segment
        q, qd, qdd = trajectory.at_time(min(max(t - t0, 0.0), trajectory.duration))
        return np.array(q), np.array(qd), np.array(qdd)


@dataclass
class Recording:
    """Per-tick arrays of a simulated run, rows = ticks; the first `rest_ticks` are at rest.

    Every row describes one tick's end: reference (q, qd, qdd) commanded for it, encoder
    readings, sensor readings, and the truth (sensor frame a, alpha, omega, g, noiseless
    wrench, operator's wrench at the sensor), units as in wtp.cell.sim.Truth.
    """

    dt: float
    rest_ticks: int
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    q_measured: np.ndarray
    reading: np.ndarray
    sensor_bias: np.ndarray
    a_S: np.ndarray
    alpha_S: np.ndarray
    omega_S: np.ndarray
    g_S: np.ndarray
    wrench_S: np.ndarray
    operator_S: np.ndarray


def record_motion(cell: Cell, motion: Motion, duration_s: float, rest_s: float = 0.2,
                  operator: tuple[np.ndarray, np.ndarray] | None = None, operator_rise_s: float = 0.0) -> Recording:
    """Runs `cell` at rest at motion(0) for `rest_s`, then along `motion` for `duration_s`.

    The servo gets `set_reference(q(t + dt), qd(t + dt))` before each tick. `operator`: a
    (force [N], torque [N m]) in world axes applied at the grasp from the motion's start on,
    rising over `operator_rise_s` [s] along a quintic smoothstep (0: a step).
    """
    dt = cell.params.control_dt
    rest_ticks = int(round(rest_s / dt))
    n = rest_ticks + int(round(duration_s / dt))
    columns = {name: np.zeros((n, width)) for name, width in (
        ("q_ref", 7), ("qd_ref", 7), ("qdd_ref", 7), ("q_measured", 7), ("reading", 6), ("sensor_bias", 6),
        ("a_S", 3), ("alpha_S", 3), ("omega_S", 3), ("g_S", 3), ("wrench_S", 6), ("operator_S", 6))}
    q0, _, _ = motion(0.0)
    cell.reset(q0)
    truth = cell.truth
    for k in range(n):
        t = max(0.0, (k + 1 - rest_ticks) * dt)
        q, qd, qdd = motion(t)
        if k < rest_ticks:
            qd, qdd = np.zeros_like(qd), np.zeros_like(qdd)
        elif operator is not None:
            rise = 1.0 if t >= operator_rise_s else (t / operator_rise_s) ** 3 * (10 - 15 * t / operator_rise_s
                                                                                  + 6 * (t / operator_rise_s) ** 2)
            cell.set_operator_wrench(rise * np.asarray(operator[0]), rise * np.asarray(operator[1]))
        cell.set_reference(q, qd)
        cell.step()
        for name, value in (("q_ref", q), ("qd_ref", qd), ("qdd_ref", qdd), ("q_measured", cell.q_measured),
                            ("reading", cell.ft_reading), ("sensor_bias", cell.sensor.bias_at(cell.time)),
                            ("a_S", truth.a_S), ("alpha_S", truth.alpha_S), ("omega_S", truth.omega_S),
                            ("g_S", truth.g_S), ("wrench_S", truth.wrench_S), ("operator_S", truth.operator_S)):
            columns[name][k] = value
    return Recording(dt=dt, rest_ticks=rest_ticks, **columns)


def rms_norm(rows: np.ndarray) -> float:
    """RMS over rows of the Euclidean norm of each row."""
    return float(np.sqrt(np.mean(np.sum(rows * rows, axis=1))))
