"""`wtp demo`: run what exists of the pipeline on the paper's tool, and say what does not exist yet."""

from __future__ import annotations

import time

import numpy as np
from rich.console import Console
from rich.table import Table

from wtp.robot import Kinematics
from wtp.sim import Cell, SimParams
from wtp.tool import load_tool

NOT_BUILT = ("teach (issue 4)", "replay (issue 5)", "report (issue 6)")


def servo_check(cell: Cell, seconds: float, amplitude_rad: float = 0.3, frequency_hz: float = 0.5) -> dict:
    """Drive every joint along home + A (1 - cos w t) (smooth start); return the servo's tracking figures."""
    n = int(round(seconds / cell.params.control_dt))
    w = 2 * np.pi * frequency_hz
    errors = np.empty(n)
    start = time.perf_counter()
    t0 = cell.time
    for k in range(n):
        t = cell.time - t0 + cell.params.control_dt
        cell.set_reference(cell.home + amplitude_rad * (1 - np.cos(w * t)), amplitude_rad * w * np.sin(w * t))
        cell.step()
        errors[k] = np.abs(cell.truth.q - (cell.home + amplitude_rad * (1 - np.cos(w * (cell.time - t0))))).max()
    wall = time.perf_counter() - start
    return {"max_error_rad": float(errors.max()), "realtime_factor": seconds / wall}


def run_demo(seed: int = 0, console: Console | None = None) -> None:
    """Load the paper's tool on the simulated LWR, check the sensor and the servo, print a summary."""
    console = console or Console()
    tool = load_tool("hollow_cylinder")
    cell = Cell(tool, SimParams(seed=seed))
    kinematics = Kinematics(tool)
    console.print(f"[bold]wtp demo[/bold]: KUKA LWR 4+ with IIT F/T sensor and {tool.name} ({tool.mass_kg} kg)")

    for _ in range(250):
        cell.step()
    weight_S = tool.mass_kg * cell.truth.g_S
    R, p = kinematics.frame_pose(cell.q_measured, "tcp")
    table = Table(title="The cell at home, at rest (0.5 s)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("TCP position (world) \\[m]", np.array2string(p, precision=4))
    table.add_row("sensor force, noisy, with offset \\[N]", np.array2string(cell.ft_reading[:3], precision=3))
    table.add_row("sensor force, true \\[N]", np.array2string(cell.truth.wrench_S[:3], precision=3))
    table.add_row("tool weight in sensor axes \\[N]", np.array2string(weight_S, precision=3))
    check = servo_check(cell, seconds=2.0)
    table.add_row("servo: max joint error on 0.3 rad, 0.5 Hz cosines \\[mrad]", f"{1e3 * check['max_error_rad']:.3f}")
    table.add_row("simulation speed (x real time)", f"{check['realtime_factor']:.1f}")
    console.print(table)
    console.print("[yellow]Not built yet:[/yellow] " + ", ".join(NOT_BUILT)
                  + ". The full demo (teach -> replay -> report) arrives with them.")
