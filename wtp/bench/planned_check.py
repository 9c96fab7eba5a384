"""`python -m wtp.bench planned-check`: the replay's box check of its planned motion, every sample vs few.

A long planned motion (the `timing` benchmark's 50 poses, time-optimal, played forth and back for `minutes`) is
checked against boxes whose walls are 50, 5 and 1 mm from its own TCP path (1 mm: near a wall everywhere, the
worst case), with forward kinematics on every 2 ms sample (the check before) and with
`wtp.replay.planned_motion.first_box_overshoot`. Prints the seconds and forward kinematics of each and whether
they agree.
"""

from __future__ import annotations

import time

import numpy as np


def planned_check(minutes: float = 10.0, seed: int = 0, tool: str = "hollow_cylinder") -> dict[str, float]:
    """Times both checks; prints and returns {"walls_<mm>mm_every_s", "..._sparse_s", "..._fk_calls"}."""
    from wtp.control.safety import SafetyParams
    from wtp.model.robot import Kinematics
    from wtp.model.tool import load_tool
    from wtp.replay.planned_motion import PLANNED_WALL_SLACK_M, first_box_overshoot, tcp_positions
    from wtp.replay.timing import time_toppra

    kinematics = Kinematics(load_tool(tool))
    limits, rng = kinematics.limits, np.random.default_rng(seed)
    deltas = rng.uniform(0.2, 0.8, size=(49, 7)) * rng.choice([-1.0, 1.0], size=(49, 7))
    Q = np.vstack([kinematics.home, np.clip(kinematics.home + deltas, 0.75 * limits.position_lower,
                                            0.75 * limits.position_upper)])
    one = time_toppra(Q, ["stop"] * len(Q), limits).q
    n = int(minutes * 60 / 0.002)
    q = np.concatenate([one if i % 2 == 0 else one[::-1] for i in range(n // len(one) + 1)])[:n]
    t0 = time.perf_counter()
    p = tcp_positions(kinematics)(q)
    every_s = time.perf_counter() - t0
    boxes = {f"walls {mm} mm from the path": SafetyParams(workspace_min_m=p.min(axis=0) - mm / 1e3,
                                                          workspace_max_m=p.max(axis=0) + mm / 1e3)
             for mm in (50, 5, 1)}
    print(f"planned-check: {n} samples ({n * 0.002 / 60:.0f} min at 2 ms), tool {tool}; forward kinematics on every "
          f"sample: {every_s:.2f} s")
    result: dict[str, float] = {}
    for name, box in boxes.items():
        calls = [0]

        def tcp(row):
            calls[0] += 1
            return kinematics.frame_position(row, "tcp")  # as check_planned_motion

        t0 = time.perf_counter()
        found = first_box_overshoot(q, tcp, box.box_margin_m, kinematics.reach_bounds_m("tcp"), PLANNED_WALL_SLACK_M)
        sparse_s = time.perf_counter() - t0
        agree = (found is None) == bool(np.all(box.box_margin_m(p) >= -PLANNED_WALL_SLACK_M))
        print(f"  {name}: {sparse_s:.3f} s, forward kinematics on {calls[0]} samples ({100 * calls[0] / n:.1f} %), "
              f"{every_s / sparse_s:.0f}x faster; {'refused' if found is not None else 'accepted'}, "
              f"{'as' if agree else 'NOT as'} the check of every sample")
        key = f"walls_{name.split()[1]}mm"
        result.update({f"{key}_every_s": every_s, f"{key}_sparse_s": sparse_s, f"{key}_fk_calls": calls[0]})
    return result
