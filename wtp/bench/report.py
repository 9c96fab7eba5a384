"""`python -m wtp.bench report`: wall time of the whole `wtp report DIR` command (a fresh process each run,
imports included), the median of several runs, with the machine's load beside it.

DIR is taught and replayed once first (pick_and_place by default) unless given. The runs are
timed from outside (`subprocess`), as a user sees them; the CPU time of the command and its plot
helpers is printed too, which a busy machine inflates less than the wall time.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["REPORT_TARGET_S", "report"]

REPORT_TARGET_S = 2.0
"""Target wall time of `wtp report DIR` on pick_and_place, on a quiet machine (issue 11)."""


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "wtp.cli", *args]


def report(runs: int = 5, program: str = "pick_and_place", directory: Path | None = None) -> dict[str, float]:
    """Times `wtp report DIR` `runs` times; prints and returns the median wall and CPU time [s]."""
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    with tempfile.TemporaryDirectory() as scratch:
        if directory is None:
            directory = Path(scratch) / program
            print(f"teaching and replaying {program} into {directory} (not timed) ...", flush=True)
            for args in (("teach", program, "--out", str(directory)), ("replay", str(directory))):
                subprocess.run(_command(*args), check=True, stdout=subprocess.DEVNULL)
        subprocess.run(_command("report", str(directory)), check=True, stdout=subprocess.DEVNULL)  # warm the disk cache
        walls, cpus, loads = [], [], []
        for run in range(runs):
            loads.append(os.getloadavg()[0])
            cpu, start = _children_cpu_s(), time.perf_counter()
            subprocess.run(_command("report", str(directory)), check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - start)
            cpus.append(_children_cpu_s() - cpu)
            print(f"run {run + 1}/{runs}: {walls[-1]:.2f} s wall, {cpus[-1]:.2f} s CPU (load {loads[-1]:.1f})",
                  flush=True)
    result = {"wall_median_s": float(np.median(walls)), "cpu_median_s": float(np.median(cpus)),
              "wall_min_s": float(np.min(walls)), "load_median": float(np.median(loads))}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"wtp report {directory}: median of {runs} runs {result['wall_median_s']:.2f} s wall (min "
          f"{result['wall_min_s']:.2f}, target < {REPORT_TARGET_S:.0f} s on a quiet machine), "
          f"{result['cpu_median_s']:.2f} s CPU; load average {result['load_median']:.1f} on {cores} cores")
    return result
