"""Where a teach tick's wall time goes: one session with each part of the loop timed (`python -m wtp.bench teach`)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["PARTS", "tick_breakdown"]

PARTS = (("read", "cell", "read", "the plant's measurement (encoders, F/T sample)"),
         ("step", "controller", "step", "Controller.step: estimation ... inversion"),
         ("write", "cell", "write", "the reference to the servo"),
         ("operate", "session", "_operate", "the operator's hand (feels the simulator's truth)"),
         ("record", "session", "_record", "session log and teach.mcap"),
         ("advance", "cell", "advance", "physics (2 x 1 ms), servo, truth, sensor and encoder models"))


def tick_breakdown(scenario, out: Path) -> tuple[dict[str, tuple[float, float]], float]:
    """Per part of the loop (PARTS): (median, mean) wall time [us] per tick; and the loop's wall time per tick [us].

    Each part is wrapped by a timer on the session's own objects (about 0.2 us added to each).
    The loop's time is the session's own (its realtime_factor: the tick loop alone, without the
    set-up, the summary and the outputs). Periodic costs (the recorder's chunk flush every second,
    the collector) show in the means, not in the medians; what the parts' means do not cover is the
    loop's own glue (events, marks, the checks between ticks) and, pinned to one CPU, the recorder's
    writer thread compressing a chunk while a part runs is counted in that part.
    """
    from wtp.teach.session import TeachSession

    session = TeachSession(scenario)
    owners = {"cell": session.cell, "controller": session.controller, "session": session}
    samples: dict[str, list[int]] = {name: [] for name, *_ in PARTS}
    clock = time.perf_counter_ns

    def timed(name, function):
        kept = samples[name]

        def wrapper(*args, **kwargs):
            start = clock()
            result = function(*args, **kwargs)
            kept.append(clock() - start)
            return result
        return wrapper

    for name, owner, method, _ in PARTS:
        setattr(owners[owner], method, timed(name, getattr(owners[owner], method)))
    summary = session.run(out).summary
    per_tick_us = session.dt / summary["realtime_factor"] * 1e6
    return {name: (float(np.median(values)) / 1e3, float(np.mean(values)) / 1e3) if values else (0.0, 0.0)
            for name, values in samples.items()}, per_tick_us
