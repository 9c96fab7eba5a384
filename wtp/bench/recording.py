"""Cost of the recorder per control tick (`python -m wtp.bench recording` prints it)."""

from __future__ import annotations

import os
import time
import tracemalloc
from pathlib import Path

import numpy as np

from wtp.names import WRENCH_NAMES
from wtp.recording.channels import TEACH_CHANNELS, RecordingParams
from wtp.recording.writer import Recorder

__all__ = ["measure_read_cost", "measure_record_cost"]


def measure_record_cost(directory: str | os.PathLike, ticks: int = 20_000, seed: int = 0,
                        params: RecordingParams | None = None, form: str = "dict",
                        loop_work_us: float = 50.0) -> dict[str, float]:
    """Times `Recorder.record` per tick with all teach channels into DIRECTORY/bench.mcap.

    Between ticks the loop busy-waits `loop_work_us` [us] (the rest of a control tick, not
    counted), so that a background writer works as it would in the teach loop. Returns [us]
    per tick: median and p99 of the record calls, `amortised_us` (median over chunks of the
    chunk's record time, its flush included, per tick) and `mean_us` (everything, close
    included, per tick); `flush_ms` (median cost of the flushing tick), `close_ms`, and the file
    size per simulated second `file_kib_per_s`.

    form: "dict" (wrenches as a name -> (6,) dict, tcp as (pos, quat)), "array" (wrenches (5, 6),
    tcp (7,)) or "row" (`record_row`).
    """
    params = params or RecordingParams()
    if form not in ("dict", "array", "row"):
        raise ValueError(f"form must be dict, array or row, got {form!r}")
    rng = np.random.default_rng(seed)
    # Inputs as the loop hands them over: separate arrays per tick, prepared beforehand.
    q, qd = rng.uniform(-2.5, 2.5, (ticks, 7)), rng.normal(scale=0.5, size=(ticks, 7))
    tau = rng.normal(scale=30.0, size=(ticks, 7))
    position, quaternion = rng.uniform(-0.8, 0.8, (ticks, 3)), rng.normal(size=(ticks, 4))
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    wrench = rng.normal(scale=[20, 20, 20, 1, 1, 1], size=(ticks, len(WRENCH_NAMES), 6))
    links = rng.uniform(-1, 1, (ticks, len(params.tf_frames), 7))
    q_reference, qd_reference = rng.uniform(-2.5, 2.5, (ticks, 7)), rng.normal(scale=0.5, size=(ticks, 7))
    inputs = [(q[k].copy(), qd[k].copy(), tau[k].copy(), (position[k].copy(), quaternion[k].copy()),
               {name: wrench[k, i].copy() for i, name in enumerate(WRENCH_NAMES)}, links[k].copy())
              for k in range(ticks)]
    if form == "array":
        inputs = [(a, b, c, np.concatenate(p), np.stack([w[n] for n in WRENCH_NAMES]), lp)
                  for a, b, c, p, w, lp in inputs]
    path = Path(directory) / "bench.mcap"
    clock = time.perf_counter_ns
    work_ns = int(loop_work_us * 1e3)
    elapsed = np.empty(ticks)
    dt = 1.0 / params.tick_rate_hz
    with Recorder(path, TEACH_CHANNELS, params) as recorder:
        rows = None
        if form == "row":
            rows = np.zeros((ticks, recorder.row_width))
            sources = {"q": q, "qd": qd, "tau": tau, "tcp_position": position, "tcp_quaternion_xyzw": quaternion,
                       "q_reference": q_reference, "qd_reference": qd_reference}
            for name, where in recorder.row_layout.items():
                rows[:, where] = sources[name] if name in sources else wrench[:, WRENCH_NAMES.index(name[7:])]
        record, record_row = recorder.record, recorder.record_row
        for k in range(ticks):
            a, b, c, pose, w, lp = inputs[k]
            due = recorder.tf_due
            t0 = clock()
            if rows is not None:
                record_row(k * dt, rows[k], lp if due else None)
            else:
                record(k * dt, a, b, c, pose, w, lp if due else None, q_reference=q_reference[k],
                       qd_reference=qd_reference[k])
            t1 = clock()
            elapsed[k] = t1 - t0
            while clock() - t1 < work_ns:
                pass
        t0 = clock()
    close_ns = clock() - t0
    per_chunk = params.flush_every_ticks
    whole = ticks // per_chunk * per_chunk
    chunk_us = elapsed[:whole].reshape(-1, per_chunk).sum(axis=1) / per_chunk / 1e3 if whole else elapsed / 1e3
    flush_ticks = elapsed[per_chunk - 1:whole:per_chunk]
    us = elapsed / 1e3
    size = path.stat().st_size
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "amortised_us": float(np.median(chunk_us)), "mean_us": float((elapsed.sum() + close_ns) / ticks / 1e3),
            "flush_ms": float(np.median(flush_ticks) / 1e6) if len(flush_ticks) else float("nan"),
            "close_ms": close_ns / 1e6, "file_kib_per_s": size / 1024 / (ticks * dt)}


def measure_read_cost(path: str | os.PathLike, runs: int = 3) -> dict[str, float]:
    """`read_recording` of the file `runs` times: median wall time per recorded tick [us] and the peak
    of the memory it allocates (numpy's and Python's, traced) per tick [bytes] and in all [MB]."""
    from wtp.recording.reader import read_recording

    read_recording(path)  # the kernels loaded (or compiled) first
    seconds = []
    for _ in range(runs):
        t0 = time.perf_counter()
        ticks = read_recording(path).n_ticks
        seconds.append(time.perf_counter() - t0)
    tracemalloc.start()
    try:
        read_recording(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return {"read_us_per_tick": float(np.median(seconds)) / ticks * 1e6, "read_peak_bytes_per_tick": peak / ticks,
            "read_peak_MB": peak / 1e6, "file_bytes_per_tick": Path(path).stat().st_size / ticks}
