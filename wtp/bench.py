"""Per-tick cost of wtp's control-loop stages: `python -m wtp.bench <benchmark> [options]`.

Each benchmark is a function of this module and a sub-command of `main`; it times one
stage per tick with `time.perf_counter_ns`, over varied inputs prepared beforehand, and
prints the median and the 99th percentile in microseconds.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

import numpy as np

from wtp.errors import WtpError

__all__ = ["compensation", "main"]

COMPENSATION_TARGET_MEDIAN_US = 15.0
"""Budget of `Compensator.update` per 2 ms tick (motion estimation is budgeted separately)."""


def compensation(ticks: int = 20_000, seed: int = 0, tool: str = "hollow_cylinder") -> dict[str, float]:
    """Times `Compensator.update` in mode full (regressor, V phi and V dphi, tare, threshold,
    deadband) per tick for `tool` (a name in tools/ or a path); prints and returns median,
    p99, mean and max in [us]."""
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
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the benchmark named on the command line; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m wtp.bench", description=__doc__.splitlines()[0])
    benchmarks = parser.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")

    p = benchmarks.add_parser("compensation", help="Compensator.update in mode full, per tick")
    p.add_argument("--ticks", type=int, default=20_000, help="number of timed ticks (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random inputs (default 0)")
    p.add_argument("--tool", default="hollow_cylinder", help="tool name in tools/ or path (default hollow_cylinder)")
    p.set_defaults(run=lambda args: compensation(args.ticks, args.seed, args.tool))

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
