"""Per-tick cost of wtp's control-loop stages: `python -m wtp.bench <benchmark> [options]`.

Each benchmark is a function of this module and a sub-command of `main`; it times one
stage per tick with `time.perf_counter_ns`, over varied inputs prepared beforehand, and
prints the median and the 99th percentile in microseconds.

`estimation` is a benchmark of accuracy instead: the tuning sweep of the motion estimator
against the simulator's truth (wtp/estimation.md). The test motions it uses (`JointSinusoids`,
`JerkLimitedMoves`), `record_motion` and `replay_compensation` are shared with the tests.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from wtp.errors import WtpError

if TYPE_CHECKING:
    from wtp.robot import JointLimits
    from wtp.sim import Cell
    from wtp.tool import Tool

__all__ = ["JerkLimitedMoves", "JointSinusoids", "Recording", "compensation", "estimation", "main",
           "record_motion", "replay_compensation", "rms_norm", "timing"]

COMPENSATION_TARGET_MEDIAN_US = 15.0
"""Budget of `Compensator.update` per 2 ms tick (motion estimation is budgeted separately)."""

ESTIMATION_COMPENSATION_TARGET_MEDIAN_US = 25.0
"""Budget of the Kalman motion estimate (with Pinocchio) + `Compensator.update` per 2 ms tick."""


def compensation(ticks: int = 20_000, seed: int = 0, tool: str = "hollow_cylinder") -> dict[str, float]:
    """Times `Compensator.update` in mode full (regressor, V phi and V dphi, tare, threshold,
    deadband) per tick for `tool` (a name in tools/ or a path); prints and returns median,
    p99, mean and max in [us]. Then times the loop's whole estimation + compensation step
    (`KalmanMotionEstimator.update`, Pinocchio included, then `Compensator.update`), whose
    figures are added to the result as `estimation_compensation_*` and `estimation_*`."""
    from wtp.compensation import CompensationMode, Compensator
    from wtp.tool import load_tool

    if ticks < 1:
        raise ValueError(f"ticks must be >= 1, got {ticks}")
    comp = Compensator.for_tool(load_tool(tool), CompensationMode.FULL,
                                f_min=np.array([0.75, 0.75, 0.75, 0.015, 0.015, 0.015]))
    g_init = np.array([0.0, 0.0, -9.81])
    comp.zero(np.zeros(6), g_init)

    # Inputs as the loop hands them over: separate (3,)/(6,) float64 arrays per tick.
    rng = np.random.default_rng(seed)
    gravity = rng.normal(size=(ticks, 3))
    gravity *= 9.81 / np.linalg.norm(gravity, axis=1, keepdims=True)
    inputs = [(r.copy(), a.copy(), al.copy(), w.copy(), g.copy()) for r, a, al, w, g in zip(
        rng.normal(scale=[10, 10, 10, 0.5, 0.5, 0.5], size=(ticks, 6)),
        rng.normal(scale=5.0, size=(ticks, 3)), rng.normal(scale=20.0, size=(ticks, 3)),
        rng.normal(scale=1.0, size=(ticks, 3)), gravity)]

    update = comp.update
    clock = time.perf_counter_ns
    for reading, a, alpha, omega, g in inputs[: min(ticks, 1000)]:  # warm-up
        update(reading, a, alpha, omega, g)
    elapsed_ns = np.empty(ticks)
    for k, (reading, a, alpha, omega, g) in enumerate(inputs):
        t0 = clock()
        update(reading, a, alpha, omega, g)
        elapsed_ns[k] = clock() - t0
    overhead_ns = np.median([-(clock() - clock()) for _ in range(1000)])

    us = elapsed_ns / 1e3
    result = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
              "mean_us": float(us.mean()), "max_us": float(us.max())}
    verdict = "within" if result["median_us"] <= COMPENSATION_TARGET_MEDIAN_US else "OVER"
    print(f"compensation (Compensator.update, mode full, tool {tool}), {ticks} ticks, seed {seed}")
    print(f"  median {result['median_us']:.2f} us   p99 {result['p99_us']:.2f} us   "
          f"mean {result['mean_us']:.2f} us   max {result['max_us']:.1f} us")
    print(f"  target median <= {COMPENSATION_TARGET_MEDIAN_US:.0f} us: {verdict}   "
          f"(timer overhead ~{overhead_ns / 1e3:.2f} us, included)")
    result.update(_time_estimation_and_compensation(ticks, seed, tool))
    return result


def _time_estimation_and_compensation(ticks: int, seed: int, tool_name: str) -> dict[str, float]:
    """Times KalmanMotionEstimator.update (filter + Pinocchio) then Compensator.update (full) per tick."""
    from wtp.compensation import CompensationMode, Compensator
    from wtp.estimation import KalmanMotionEstimator
    from wtp.robot import Kinematics
    from wtp.sensor import EncoderParams
    from wtp.tool import load_tool

    tool = load_tool(tool_name)
    kinematics = Kinematics(tool)
    dt = 0.002
    estimator = KalmanMotionEstimator(kinematics, dt, EncoderParams())
    comp = Compensator.for_tool(tool, CompensationMode.FULL, f_min=np.array([0.75, 0.75, 0.75, 0.015, 0.015, 0.015]))
    comp.zero(np.zeros(6), estimator.g_S)
    # Encoder readings along a brisk motion, quantised as the encoders are; noisy readings.
    motion = JointSinusoids(kinematics.home, kinematics.limits)
    warm_up = min(ticks, 1000)
    resolution = EncoderParams().resolution_rad
    q_readings = [np.round(motion((k + 1) * dt)[0] / resolution) * resolution for k in range(ticks + warm_up)]
    rng = np.random.default_rng(seed)
    readings = [r.copy() for r in rng.normal(scale=[10, 10, 10, 0.5, 0.5, 0.5], size=(ticks + warm_up, 6))]

    estimate, update = estimator.update, comp.update
    a, alpha, omega, g = estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S
    clock = time.perf_counter_ns
    estimator.reset(q_readings[0])
    for k in range(warm_up):
        estimate(q_readings[k])
        update(readings[k], a, alpha, omega, g)
    total_ns, estimation_ns = np.empty(ticks), np.empty(ticks)
    for k in range(ticks):
        q, reading = q_readings[warm_up + k], readings[warm_up + k]
        t0 = clock()
        estimate(q)
        t1 = clock()
        update(reading, a, alpha, omega, g)
        t2 = clock()
        total_ns[k] = t2 - t0
        estimation_ns[k] = t1 - t0
    total, est = total_ns / 1e3, estimation_ns / 1e3
    result = {"estimation_compensation_median_us": float(np.median(total)),
              "estimation_compensation_p99_us": float(np.percentile(total, 99)),
              "estimation_median_us": float(np.median(est)), "estimation_p99_us": float(np.percentile(est, 99))}
    target = ESTIMATION_COMPENSATION_TARGET_MEDIAN_US
    verdict = "within" if result["estimation_compensation_median_us"] <= target else "OVER"
    print(f"estimation + compensation (KalmanMotionEstimator.update incl. Pinocchio FK, then "
          f"Compensator.update mode full with threshold), {ticks} ticks")
    print(f"  median {result['estimation_compensation_median_us']:.2f} us   "
          f"p99 {result['estimation_compensation_p99_us']:.2f} us   "
          f"(estimation alone: median {result['estimation_median_us']:.2f} us, p99 {result['estimation_p99_us']:.2f} us)")
    print(f"  target median <= {target:.0f} us: {verdict}")
    return result


# ---------------------------------------------------------------------------------------
# Test motions, recording and replay (shared with the tests)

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
    0.9 * jerk limit, times `speed`: piecewise-constant jerk, as replayed programs have.
    """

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
            request.max_jerk = 0.9 * limits.jerk * speed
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
    wrench, operator's wrench at the sensor), units as in wtp.sim.Truth.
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


def replay_compensation(recording: Recording, tool: Tool, mode: str, source: str,
                        estimator=None, kinematics=None) -> np.ndarray:
    """Contact-wrench error F_c_unthresholded - operator_S (rows: ticks after the rest) [N, N m].

    The compensator is tared with the mean reading over the rest (mode none gets the sensor's
    bias without the tool instead). `source`: "truth", "reference" (the commanded motion) or
    "kalman" (`estimator`, a KalmanMotionEstimator, or a default one; its outputs describe
    the instant `estimator.delay_ticks` ago and are paired with that instant's reading).
    """
    from wtp.compensation import Compensator
    from wtp.estimation import KalmanMotionEstimator, ReferenceMotion
    from wtp.robot import Kinematics

    rest = recording.rest_ticks
    comp = Compensator.for_tool(tool, mode, f_min=np.zeros(6), sensor_bias=recording.sensor_bias[rest - 1])
    comp.zero(recording.reading[:rest].mean(axis=0), recording.g_S[rest - 1])
    delay = 0
    if source == "kalman":
        estimator = estimator or KalmanMotionEstimator(kinematics or Kinematics(tool), recording.dt)
        estimator.reset(recording.q_measured[0])
        delay = estimator.delay_ticks
    elif source == "reference":
        estimator = ReferenceMotion(kinematics or Kinematics(tool))
    elif source != "truth":
        raise ValueError(f"source must be truth, reference or kalman, got {source!r}")
    errors = np.zeros((len(recording.reading) - rest, 6))
    for k in range(len(recording.reading)):
        if source == "kalman":
            estimator.update(recording.q_measured[k])
        elif source == "reference":
            estimator.update(recording.q_ref[k], recording.qd_ref[k], recording.qdd_ref[k])
        j = k - delay
        if j < rest:
            continue
        if source == "truth":
            a, alpha, omega, g = recording.a_S[j], recording.alpha_S[j], recording.omega_S[j], recording.g_S[j]
        else:
            a, alpha, omega, g = estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S
        comp.update(recording.reading[j], a, alpha, omega, g)
        np.subtract(comp.F_c_unthresholded, recording.operator_S[j], out=errors[j - rest])
    return errors


def rms_norm(rows: np.ndarray) -> float:
    """RMS over rows of the Euclidean norm of each row."""
    return float(np.sqrt(np.mean(np.sum(rows * rows, axis=1))))


# ---------------------------------------------------------------------------------------
# The estimator's tuning sweep

SWEEP = ((3, (3.0, 10.0, 30.0, 100.0)), (4, (1e4, 3e4, 5e4, 1e5, 3e5)), (5, (1e7, 1e8)))
"""(order, process PSDs) tried by `estimation`."""


def estimation(tool: str = "gripper", seed: int = 0, sweep=SWEEP, delays: Sequence[int] = (0,),
               quiet: bool = False) -> list[dict]:
    """The motion estimator's tuning sweep against the truth; prints a table and returns its rows.

    Three runs of the cell with the default sensor and encoders (SimParams(seed=seed)):
    brisk sinusoids (2 rad/s, 10 rad/s^2), moderate ones (x 0.3) and jerk-limited moves at
    the joint limits. For each filter (order, PSD, delay): the RMS force and torque error of
    full compensation, and the lag and gain of the joint acceleration estimate at 1 and 10 Hz.
    """
    from wtp.estimation import KalmanMotionEstimator
    from wtp.robot import Kinematics
    from wtp.sim import Cell, SimParams
    from wtp.tool import load_tool

    the_tool = load_tool(tool)
    kinematics = Kinematics(the_tool)
    params = SimParams(seed=seed)
    cell = Cell(the_tool, params)
    moves = JerkLimitedMoves(kinematics.home, kinematics.limits)
    runs = {
        "sines 2 rad/s": record_motion(cell, JointSinusoids(kinematics.home, kinematics.limits), 2.0),
        "sines 0.6 rad/s": record_motion(cell, JointSinusoids(kinematics.home, kinematics.limits, 0.3), 2.0),
        "jerk-limited": record_motion(cell, moves, moves.duration_s),
    }
    floor_f = float(np.sqrt(np.sum(params.sensor.noise_std[:3] ** 2)))
    floor_t = float(np.sqrt(np.sum(params.sensor.noise_std[3:] ** 2)))
    rows = []
    header = "".join(f" | {name:>22s}" for name in runs)
    if not quiet:
        print(f"estimator sweep, tool {tool}, seed {seed}: RMS contact-wrench error of full compensation "
              f"[N / N m] (noise floor {floor_f:.3f} N / {floor_t:.4f} N m)")
        print(f"{'filter':>28s}{header} | qdd lag 1 Hz, 10 Hz; gain 10 Hz")
        for name, run in runs.items():
            errors = {key: replay_compensation(run, the_tool, mode, source, kinematics=kinematics)
                      for key, mode, source in (("truth", "full", "truth"), ("reference", "full", "reference"),
                                                ("static", "static", "truth"))}
            print(f"  {name}: with true motion {rms_norm(errors['truth'][:, :3]):.3f} / "
                  f"{rms_norm(errors['truth'][:, 3:]):.4f}, reference {rms_norm(errors['reference'][:, :3]):.3f} / "
                  f"{rms_norm(errors['reference'][:, 3:]):.4f}, static {rms_norm(errors['static'][:, :3]):.2f} / "
                  f"{rms_norm(errors['static'][:, 3:]):.3f}")
    for order, psds in sweep:
        for psd in psds:
            for delay in delays:
                row = {"order": order, "process_psd": psd, "delay_ticks": delay}
                line = f"order {order} psd {psd:7.0e} delay {delay}"
                for name, run in runs.items():
                    estimator = KalmanMotionEstimator(kinematics, params.control_dt, params.encoder,
                                                      process_psd=psd, order=order, delay_ticks=delay)
                    errors = replay_compensation(run, the_tool, "full", "kalman", estimator)
                    row[name] = (rms_norm(errors[:, :3]), rms_norm(errors[:, 3:]))
                    line += f" | {row[name][0]:11.3f} {row[name][1]:10.4f}"
                lag = [-np.angle(estimator.acceleration_response(f)) / (2 * np.pi * f) * 1e3 for f in (1.0, 10.0)]
                row["lag_ms"] = lag
                line += f" | {lag[0]:5.2f} ms {lag[1]:5.2f} ms; {abs(estimator.acceleration_response(10.0)):.3f}"
                rows.append(row)
                if not quiet:
                    print(line)
    return rows


TIMING_TARGET_S = 1.0
"""Budget of `time_toppra` for a 60 s taught program (~50 significant poses)."""


def timing(runs: int = 5, poses: int = 50, seed: int = 0, tool: str = "hollow_cylinder") -> dict[str, float]:
    """Times the parameterisation of a 60 s taught program of `poses` significant poses (home +
    joint deltas of +-0.2..0.8 rad inside 75 % of the range, every third pose a stop) with
    `time_toppra`, `time_ruckig` and `time_recorded` (sampled at 2 ms); prints and returns the
    median wall time [s] of each over `runs` runs, after one warm-up run (which imports toppra)."""
    from wtp.robot import Kinematics
    from wtp.timing import check_limits, time_recorded, time_ruckig, time_toppra
    from wtp.tool import load_tool

    if runs < 1 or poses < 2:
        raise WtpError(f"--runs must be >= 1 and --poses >= 2, got {runs} and {poses}")
    kinematics = Kinematics(load_tool(tool))
    limits = kinematics.limits
    rng = np.random.default_rng(seed)
    deltas = rng.uniform(0.2, 0.8, size=(poses - 1, 7)) * rng.choice([-1.0, 1.0], size=(poses - 1, 7))
    Q = np.vstack([kinematics.home, np.clip(kinematics.home + deltas, 0.75 * limits.position_lower,
                                            0.75 * limits.position_upper)])
    kinds = ["stop" if k % 3 == 0 or k == poses - 1 else "via" for k in range(poses)]
    taught_s = np.linspace(0.0, 60.0, poses) + np.r_[0.0, rng.uniform(-0.3, 0.3, poses - 2), 0.0]
    timers = {"toppra": lambda: time_toppra(Q, kinds, limits), "ruckig": lambda: time_ruckig(Q, kinds, limits),
              "recorded": lambda: time_recorded(taught_s, Q, kinds, limits)}
    print(f"timing: a 60 s taught program, {poses} significant poses ({kinds.count('stop')} stops), "
          f"tool {tool}, seed {seed}; median of {runs} runs after a warm-up")
    result: dict[str, float] = {}
    for name, timer in timers.items():
        t0 = time.perf_counter()
        trajectory = timer()
        first_s = time.perf_counter() - t0
        elapsed = []
        for _ in range(runs):
            t0 = time.perf_counter()
            timer()
            elapsed.append(time.perf_counter() - t0)
        result[f"{name}_median_s"] = float(np.median(elapsed))
        problems = check_limits(trajectory, limits)
        print(f"  {name:9s} median {result[name + '_median_s'] * 1e3:7.1f} ms   (first run {first_s * 1e3:7.1f} ms)   "
              f"trajectory {trajectory.duration_s:6.2f} s, {trajectory.n_samples} samples, "
              f"{'limits held' if not problems else f'{len(problems)} limit violations'}")
    verdict = "within" if result["toppra_median_s"] < TIMING_TARGET_S else "OVER"
    print(f"  target toppra median < {TIMING_TARGET_S:.0f} s: {verdict}")
    return result


def recording(ticks: int = 20_000, seed: int = 0, tf_rate_hz: float = 50.0,
              loop_work_us: float = 50.0) -> dict[str, dict[str, float]]:
    """Times `Recorder.record` per tick, all teach channels, tf at `tf_rate_hz`, flushes (encoding,
    compression, writes) amortised, for the three input forms, with background and foreground
    writes; between ticks the loop busy-waits `loop_work_us` (the rest of a tick, not counted).
    Prints and returns the figures [us] (see wtp.recording.measure_record_cost)."""
    import tempfile

    from wtp.recording import RecordingParams, measure_record_cost

    if ticks < 1:
        raise ValueError(f"ticks must be >= 1, got {ticks}")
    print(f"recording (Recorder.record, all teach channels, tf {tf_rate_hz:g} Hz, 1 s chunks, zstd 1), "
          f"{ticks} ticks, seed {seed}, {loop_work_us:g} us of other work per tick")
    results = {}
    for background in (True, False):
        for form in ("dict", "array", "row"):
            with tempfile.TemporaryDirectory() as directory:
                r = measure_record_cost(directory, ticks, seed, RecordingParams(
                    tf_rate_hz=tf_rate_hz, background_writes=background), form, loop_work_us)
            name = f"{'background' if background else 'foreground'} writes, {form}"
            results[name] = r
            verdict = "within" if r["amortised_us"] <= RECORDING_TARGET_US else "OVER"
            print(f"  {name:27s} amortised {r['amortised_us']:5.1f} us ({verdict} {RECORDING_TARGET_US:.0f})   "
                  f"record median {r['median_us']:4.1f} p99 {r['p99_us']:4.1f} us   flush tick "
                  f"{r['flush_ms']:4.1f} ms   file {r['file_kib_per_s']:.0f} KiB per simulated s")
    return results


RECORDING_TARGET_US = 15.0
"""Budget of the recorder per 2 ms tick, its flushes amortised."""


TEACH_TARGETS = {"realtime_factor": 10.0, "tick_median_us": 100.0, "tick_p99_us": 200.0}


def teach(runs: int = 5, program: str = "pick_and_place") -> dict[str, float]:
    """Whole teach sessions (recording included), `runs` times, on one core: real-time factor, tick cost.

    The process (the recorder's writer thread too) is pinned to one CPU, as the targets ask.
    Prints the median over the runs of each session's figures (its RTF = simulated / wall time
    of the tick loop, and its tick median and p99 over every tick), against the issue's targets.
    """
    import os
    import tempfile

    from wtp.scenario import load_scenario
    from wtp.teach import TeachSession

    scenario = load_scenario(program)
    figures: dict[str, list[float]] = {name: [] for name in TEACH_TARGETS}
    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        for run in range(runs):
            with tempfile.TemporaryDirectory() as out:
                summary = TeachSession(scenario).run(Path(out)).summary
            for name in figures:
                figures[name].append(summary[name])
            print(f"run {run + 1}/{runs}: {summary['realtime_factor']:.1f}x real time, tick median "
                  f"{summary['tick_median_us']:.0f} us, p99 {summary['tick_p99_us']:.0f} us")
    finally:
        os.sched_setaffinity(0, cpus)
    result = {name: float(np.median(values)) for name, values in figures.items()}
    print(f"teach {program} ({scenario.script_duration_s:.1f} s script), median of {runs} runs "
          f"on CPU {min(cpus)} alone:")
    print(f"  real-time factor {result['realtime_factor']:.1f}x (target >= {TEACH_TARGETS['realtime_factor']:.0f}x)")
    print(f"  control tick median {result['tick_median_us']:.0f} us (target <= {TEACH_TARGETS['tick_median_us']:.0f}), "
          f"p99 {result['tick_p99_us']:.0f} us (target <= {TEACH_TARGETS['tick_p99_us']:.0f})")
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the benchmark named on the command line; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m wtp.bench", description=__doc__.splitlines()[0])
    benchmarks = parser.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")

    p = benchmarks.add_parser("compensation", help="Compensator.update in mode full, then Kalman estimation + "
                                                   "Compensator.update, per tick")
    p.add_argument("--ticks", type=int, default=20_000, help="number of timed ticks (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random inputs (default 0)")
    p.add_argument("--tool", default="hollow_cylinder", help="tool name in tools/ or path (default hollow_cylinder)")
    p.set_defaults(run=lambda args: compensation(args.ticks, args.seed, args.tool))

    p = benchmarks.add_parser("estimation", help="the motion estimator's tuning sweep against the truth")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument("--tool", default="gripper", help="tool name in tools/ or path (default gripper)")
    p.add_argument("--delays", type=int, nargs="+", default=[0], help="fixed lags to try, in ticks (default 0)")
    p.set_defaults(run=lambda args: estimation(args.tool, args.seed, delays=args.delays))

    p = benchmarks.add_parser("timing", help="time_toppra / time_ruckig / time_recorded of a 60 s program")
    p.add_argument("--runs", type=int, default=5, help="number of timed runs (default 5)")
    p.add_argument("--poses", type=int, default=50, help="significant poses of the program (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random poses (default 0)")
    p.add_argument("--tool", default="hollow_cylinder", help="tool name in tools/ or path (default hollow_cylinder)")
    p.set_defaults(run=lambda args: timing(args.runs, args.poses, args.seed, args.tool))

    p = benchmarks.add_parser("recording", help="Recorder.record per tick, all teach channels, flushes amortised")
    p.add_argument("--ticks", type=int, default=20_000, help="number of timed ticks (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random inputs (default 0)")
    p.add_argument("--tf-rate", type=float, default=50.0, help="/tf rate [Hz] (default 50)")
    p.add_argument("--loop-work-us", type=float, default=50.0,
                   help="busy time between ticks, the rest of the loop [us] (default 50)")
    p.set_defaults(run=lambda args: recording(args.ticks, args.seed, args.tf_rate, args.loop_work_us))

    p = benchmarks.add_parser("teach", help="whole teach sessions, recording included: real-time factor, tick cost")
    p.add_argument("--runs", type=int, default=5, help="number of sessions (default 5)")
    p.add_argument("--program", default="pick_and_place", help="teach program (default pick_and_place)")
    p.set_defaults(run=lambda args: teach(args.runs, args.program))

    args = parser.parse_args(argv)
    if getattr(args, "ticks", 1) < 1:
        parser.error("--ticks must be >= 1")
    try:
        args.run(args)
    except WtpError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
