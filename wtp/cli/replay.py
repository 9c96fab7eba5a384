"""`wtp replay` on the terminal: progress while replaying, a short summary after."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn

from wtp.console import PipeSafeConsole, escape
from wtp.replay.session import ReplayResult, run_replay
from wtp.teach.program import load_program, tool_file_changed


def run_replay_cli(directory: Path, timing: str, speed: float, torque: bool, seed: int,
                   console: Console | None = None, jerk_limited: bool = False) -> ReplayResult:
    console = console or PipeSafeConsole()
    with Progress(TextColumn("[bold]replay[/bold] {task.description}"), BarColumn(),
                  TextColumn("{task.completed:.1f} s simulated"), console=console, transient=True,
                  disable=not console.is_terminal) as progress:
        task = progress.add_task(f"{escape(str(directory))} ({timing})", total=None)
        result = run_replay(directory, timing=timing, speed=speed, torque=torque, seed=seed,
                            jerk_limited=jerk_limited,
                            on_tick=lambda t: progress.update(task, completed=t))
    method = f"{timing} --jerk-limited" if jerk_limited and timing == "toppra" else timing
    console.print(f"replayed {escape(str(directory))} with {method} timing: program {result.duration_s:.2f} s "
                  f"(+ soft start {result.soft_start_s:.2f} s), {result.realtime_factor:.1f}x real time")
    console.print(f"recording: {escape(str(directory / 'replay.mcap'))}   "
                  f"trajectory: {escape(str(directory / 'trajectory.json'))}")
    changed = tool_file_changed(load_program(Path(directory) / "program.json"))
    if changed is not None:
        console.print(f"note: {escape(changed)}")
    return result
