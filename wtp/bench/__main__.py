"""Per-tick cost of wtp's control-loop stages: `python -m wtp.bench <benchmark> [options]`.

Each benchmark is a function of this module and a sub-command of `main`; it times one
stage per tick with `time.perf_counter_ns`, over varied inputs prepared beforehand, and
prints the median and the 99th percentile in microseconds.

`estimation` is a benchmark of accuracy instead: the tuning sweep of the motion estimator
against the simulator's truth (wtp/control/estimation.md). The test motions it uses (`JointSinusoids`,
`JerkLimitedMoves`) live in `wtp.cell.motions`, shared with the tests.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from wtp.cell.motions import JerkLimitedMoves, JointSinusoids, record_motion, rms_norm
from wtp.control.offline import replay_compensation
from wtp.errors import WtpError


__all__ = ["compensation", "estimation", "main", "recording", "teach", "timing"]


def _sweep(*args):
    from wtp.bench.sweep import sweep

    return sweep(*args)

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
    from wtp.control.compensation import CompensationMode, Compensator
    from wtp.model.tool import load_tool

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
    from wtp.control.compensation import CompensationMode, Compensator
    from wtp.control.estimation import KalmanMotionEstimator
    from wtp.model.robot import Kinematics
    from wtp.cell.sensor import EncoderParams
    from wtp.model.tool import load_tool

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
    from wtp.control.estimation import KalmanMotionEstimator
    from wtp.model.robot import Kinematics
    from wtp.cell.sim import Cell, SimParams
    from wtp.model.tool import load_tool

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


TIMING_TARGET_S = 0.3
"""Budget of each timing method for a 60 s taught program (~50 significant poses)."""


def timing(runs: int = 5, poses: int = 50, seed: int = 0, tool: str = "hollow_cylinder") -> dict[str, float]:
    """Times the parameterisation of a 60 s taught program of `poses` significant poses (home +
    joint deltas of +-0.2..0.8 rad inside 75 % of the range, every third pose a stop) with
    `time_toppra` (without and with the jerk bound), `time_ruckig` (TCP tolerance on, as `wtp replay`
    runs it) and `time_recorded` (sampled at 2 ms); prints and returns the
    median wall time [s] of each over `runs` runs, after one warm-up run (which imports toppra),
    and the median CPU time of the process [s] ("NAME_cpu_median_s": on a shared machine the wall
    time also counts other processes' turns; the target is on the wall time)."""
    from wtp.model.robot import Kinematics
    from wtp.replay.session import tcp_positions
    from wtp.replay.timing import check_limits, time_recorded, time_ruckig, time_toppra
    from wtp.model.tool import load_tool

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
    tcp = tcp_positions(kinematics)
    timers = {"toppra": lambda: time_toppra(Q, kinds, limits),
              "toppra --jerk-limited": lambda: time_toppra(Q, kinds, limits, jerk_limited=True),
              "ruckig": lambda: time_ruckig(Q, kinds, limits, tcp=tcp),
              "recorded": lambda: time_recorded(taught_s, Q, kinds, limits)}
    print(f"timing: a 60 s taught program, {poses} significant poses ({kinds.count('stop')} stops), "
          f"tool {tool}, seed {seed}; median of {runs} runs after a warm-up")
    result: dict[str, float] = {}
    for name, timer in timers.items():
        t0 = time.perf_counter()
        trajectory = timer()
        first_s = time.perf_counter() - t0
        elapsed, cpu = [], []
        for _ in range(runs):
            t0, c0 = time.perf_counter(), time.process_time()
            timer()
            elapsed.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        result[f"{name}_median_s"] = float(np.median(elapsed))
        result[f"{name}_cpu_median_s"] = float(np.median(cpu))
        problems = check_limits(trajectory, limits)
        print(f"  {name:21s} median {result[name + '_median_s'] * 1e3:7.1f} ms, CPU {result[name + '_cpu_median_s'] * 1e3:6.1f} ms"
              f"   (first run {first_s * 1e3:7.1f} ms)   "
              f"trajectory {trajectory.duration_s:6.2f} s, {trajectory.n_samples} samples, "
              f"{'limits held' if not problems else f'{len(problems)} limit violations'}")
    over = [name for name in timers if result[f"{name}_median_s"] >= TIMING_TARGET_S]
    print(f"  target median < {TIMING_TARGET_S:g} s for each method: "
          f"{'within' if not over else 'OVER for ' + ', '.join(over)}")
    return result


def recording(ticks: int = 20_000, seed: int = 0, tf_rate_hz: float = 50.0,
              loop_work_us: float = 50.0) -> dict[str, dict[str, float]]:
    """Times `Recorder.record` per tick, all teach channels, tf at `tf_rate_hz`, flushes (encoding,
    compression, writes) amortised, for the three input forms, with background and foreground
    writes; between ticks the loop busy-waits `loop_work_us` (the rest of a tick, not counted).
    Prints and returns the figures [us] (see wtp.bench.recording.measure_record_cost)."""
    import tempfile

    from pathlib import Path

    from wtp.bench.recording import measure_read_cost, measure_record_cost
    from wtp.recording.channels import RecordingParams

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
                if background and form == "dict":
                    read = measure_read_cost(Path(directory) / "bench.mcap")
            name = f"{'background' if background else 'foreground'} writes, {form}"
            results[name] = r
            verdict = "within" if r["amortised_us"] <= RECORDING_TARGET_US else "OVER"
            print(f"  {name:27s} amortised {r['amortised_us']:5.1f} us ({verdict} {RECORDING_TARGET_US:.0f})   "
                  f"record median {r['median_us']:4.1f} p99 {r['p99_us']:4.1f} us   flush tick "
                  f"{r['flush_ms']:4.1f} ms   file {r['file_kib_per_s']:.0f} KiB per simulated s")
    results["read"] = read
    print(f"  reading it back (read_recording)  {read['read_us_per_tick']:5.1f} us per tick, memory peak "
          f"{read['read_peak_bytes_per_tick']:.0f} bytes per tick ({read['read_peak_MB']:.0f} MB; the file "
          f"{read['file_bytes_per_tick']:.0f} bytes per tick)")
    return results


RECORDING_TARGET_US = 15.0
"""Budget of the recorder per 2 ms tick, its flushes amortised."""


TEACH_TARGETS = {"realtime_factor": 30.0, "tick_median_us": 25.0, "tick_p99_us": 60.0}
"""Issue 11's aims: full-rate recording at >= 30x real time, the tick (one Controller.step) <= 25 us median, <= 60 us p99."""


def teach(runs: int = 5, program: str = "pick_and_place") -> dict[str, float]:
    """Whole teach sessions (recording included), `runs` times, on one core: real-time factor, tick cost.

    The process (the recorder's writer thread too) is pinned to one CPU, as the targets ask.
    Prints the median over the runs of each session's figures (its RTF = simulated / wall time
    of the tick loop, and its tick median and p99 over every tick: the tick is one
    `Controller.step`), against the issue's targets; then, from one more session, where a
    tick's wall time goes (wtp.bench.breakdown).
    """
    import os
    import tempfile

    from wtp.bench.breakdown import PARTS, tick_breakdown
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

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
        with tempfile.TemporaryDirectory() as out:
            parts, per_tick_us = tick_breakdown(scenario, Path(out))
    finally:
        os.sched_setaffinity(0, cpus)
    result = {name: float(np.median(values)) for name, values in figures.items()}
    print(f"teach {program} ({scenario.script_duration_s:.1f} s script), median of {runs} runs "
          f"on CPU {min(cpus)} alone:")
    print(f"  real-time factor {result['realtime_factor']:.1f}x (target >= {TEACH_TARGETS['realtime_factor']:.0f}x)")
    print(f"  control tick median {result['tick_median_us']:.0f} us (target <= {TEACH_TARGETS['tick_median_us']:.0f}), "
          f"p99 {result['tick_p99_us']:.0f} us (target <= {TEACH_TARGETS['tick_p99_us']:.0f})")
    print(f"  where a tick's wall time goes (one more session, each part timed; its loop {per_tick_us:.0f} us per tick):")
    for name, _, _, what in PARTS:
        print(f"    {name:8s} median {parts[name][0]:6.1f} us   mean {parts[name][1]:6.1f} us   {what}")
    print(f"    {'rest':8s}                    {per_tick_us - sum(mean for _, mean in parts.values()):6.1f} us   "
          f"the loop minus the parts' means: its glue, the timers, and on a shared machine the other processes")
    return result


def _report(runs: int, program: str, directory: Path | None) -> dict[str, float]:
    from wtp.bench.report import report

    return report(runs, program, directory)


def _planned_check(minutes: float, seed: int, tool: str) -> dict[str, float]:
    from wtp.bench.planned_check import planned_check

    return planned_check(minutes, seed, tool)


def _live(runs: int, program: str) -> dict[str, float]:
    from wtp.bench.live import live

    return live(runs, program)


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

    p = benchmarks.add_parser("timing", help="each timing method on a 60 s program (toppra, jerk-limited, ruckig, recorded)")
    p.add_argument("--runs", type=int, default=5, help="number of timed runs (default 5)")
    p.add_argument("--poses", type=int, default=50, help="significant poses of the program (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random poses (default 0)")
    p.add_argument("--tool", default="hollow_cylinder", help="tool name in tools/ or path (default hollow_cylinder)")
    p.set_defaults(run=lambda args: timing(args.runs, args.poses, args.seed, args.tool))

    p = benchmarks.add_parser("planned-check", help="the replay's box check of its planned motion: forward "
                                                    "kinematics on every sample vs on few")
    p.add_argument("--minutes", type=float, default=10.0, help="length of the planned motion [min] (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random poses (default 0)")
    p.add_argument("--tool", default="hollow_cylinder", help="tool name in tools/ or path (default hollow_cylinder)")
    p.set_defaults(run=lambda args: _planned_check(args.minutes, args.seed, args.tool))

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

    p = benchmarks.add_parser("live", help="teach sessions with and without --live (and a Foxglove client): "
                                           "real-time factor")
    p.add_argument("--runs", type=int, default=5, help="sessions of each kind (default 5)")
    p.add_argument("--program", default="pick_and_place", help="teach program (default pick_and_place)")
    p.set_defaults(run=lambda args: _live(args.runs, args.program))

    p = benchmarks.add_parser("report", help="the whole `wtp report DIR` command, a fresh process each run: wall "
                                             "and CPU time")
    p.add_argument("--runs", type=int, default=5, help="number of timed runs; the median is printed (default 5)")
    p.add_argument("--program", default="pick_and_place", help="teach program taught and replayed first "
                                                               "(default pick_and_place)")
    p.add_argument("--dir", type=Path, default=None, help="a taught and replayed folder to report on instead")
    p.set_defaults(run=lambda args: _report(args.runs, args.program, args.dir))

    p = benchmarks.add_parser("sweep", help="cases per minute of a study, local engine vs dask, overhead per case")
    p.add_argument("--study", default="zoo_compensation", help="study name or path (default zoo_compensation)")
    p.add_argument("--cases", type=int, default=8, help="cases taken, spread over the study (default 8)")
    p.add_argument("--jobs", type=int, default=2, help="workers (default 2)")
    p.add_argument("--runs", type=int, default=1, help="runs per engine; the median is printed (default 1)")
    p.add_argument("--engines", nargs="+", default=["local", "dask"], help="engines (default local dask)")
    p.set_defaults(run=lambda args: _sweep(args.study, args.cases, args.jobs, args.runs, tuple(args.engines)))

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
