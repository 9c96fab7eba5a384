"""`wtp teach` on the terminal: a progress bar while the session runs, a one-screen summary after."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from wtp.console import PipeSafeConsole
from wtp.errors import Interrupted, RecordingError, SimulationDiverged, WtpError
from wtp.report.checks import check_expect_keys
from wtp.signals import signal_name
from wtp.teach.outputs import INTERRUPTED_TEACH
from wtp.teach.scenario import load_scenario
from wtp.teach.script_targets import missed_lines
from wtp.teach.session import TeachResult, TeachSession

MAX_INTERACTIVE_S = 3600.0  # an interactive session ends by itself after an hour


def run_teach(program: Path, out: Path | None, operator: str, compensation: str | None, motion: str | None,
              seed: int | None, console: Console | None = None, live_port: int | None = None,
              replace: bool = False, on_out: Callable[[Path], None] | None = None) -> TeachResult:
    """Load the program, teach, write the outputs, print the summary; `live_port`: serve it live (wtp.recording.live).

    `replace`: OUT may hold an earlier session, which is removed first (wtp.teach.outputs);
    otherwise that is refused. A signal ends the session cleanly and raises Interrupted.
    `on_out(folder)`: told the output folder once it is known (the default, runs/NAME, needs the program)."""
    console = console or PipeSafeConsole()
    scenario = load_scenario(program)
    check_expect_keys(scenario.expect, scenario.source)
    out = out or Path("runs") / scenario.name
    if on_out is not None:
        on_out(out)
    factory = None
    if operator == "keyboard":
        from wtp.operators.keyboard import keyboard_operator_factory
        factory = keyboard_operator_factory(console)
    elif operator == "viewer":
        from wtp.operators.viewer import viewer_operator_factory
        factory = viewer_operator_factory()
    session = TeachSession(scenario, compensation=compensation, motion=motion, seed=seed, operator_factory=factory)
    for warning in session.warnings:  # before the session: the operator may stop and fix the program
        print(f"wtp: warning: {warning}", file=sys.stderr, flush=True)
    advice = None if session.stability is None else session.stability.advice(session.tool.name, session.motion)
    if advice is not None:
        print(f"wtp: warning: {advice}", file=sys.stderr, flush=True)
    if live_port is None:
        return _teach(session, out, operator, console, replace)
    from wtp.recording.live import live_view

    session.live = live_view(session.cell.model, live_port)
    console.print(f"live view: {session.live.url} (in Foxglove: Open connection, Foxglove WebSocket)", markup=False)
    try:
        return _teach(session, out, operator, console, replace)
    finally:
        session.live.close()


def _teach(session: TeachSession, out: Path, operator: str, console: Console, replace: bool) -> TeachResult:
    scenario = session.scenario
    part = Path(out) / INTERRUPTED_TEACH
    part_before = part.exists()  # an earlier session's, which the folder rule refuses
    try:
        if operator == "scripted":
            with Progress(TextColumn("[bold]teach[/bold] {task.description}"), BarColumn(),
                          TextColumn("{task.completed:.1f}/{task.total:.1f} s simulated"), TimeRemainingColumn(),
                          console=console, transient=True, disable=not console.is_terminal) as progress:
                task = progress.add_task(escape(scenario.name), total=session.expected_duration_s())
                result = session.run(out, on_tick=lambda t: progress.update(task, completed=t), replace=replace)
        else:
            result = session.run(out, max_duration_s=MAX_INTERACTIVE_S, replace=replace)
        print_summary(console, session, result)
    except (WtpError, OSError) as error:  # the session failed (the disk filled up): its recording is the .part
        if part_before or not part.is_file() or isinstance(error, Interrupted):
            raise
        if isinstance(error, RecordingError):
            where, problem = error.path, error.problem
        elif isinstance(error, OSError):
            where = error.filename or part
            problem = f"cannot write: {error.strerror or error}"
        else:
            where, problem = None, str(error)
        line = f"{where}: {problem}" if where else problem
        if part.stat().st_size == 0:  # not even its header was written: no session to recover
            part.unlink()
            raise WtpError(f"{line}; nothing was recorded") from None
        raise WtpError(f"{line}; what was recorded until then is kept in {part}: run `wtp recover {out}` (after "
                       f"making room, if the disk is full)") from None
    except KeyboardInterrupt:  # a second Ctrl-C after the session ended: its outputs are complete
        raise Interrupted(f"interrupted; what was taught is in {out}") from None
    if result.ended_by == "diverged":
        raise SimulationDiverged(f"{result.diverged}: the session stopped; what was taught before it is in {out}")
    if result.ended_by == "fault":
        first = next((e for e in result.summary["events"] if e["kind"] == "fault"), None)
        what = "the arm overpowered" if first is not None and first.get("code") == "overpowered" else "a sensor fault"
        raise WtpError(f"the session ended on a fault ({what}: stop and hold on the brakes); what was taught before "
                       f"it is in {out}")
    if result.ended_by == "interrupt":
        raise Interrupted(f"interrupted ({signal_name(result.signum)}); what was taught is in {out}", result.signum)
    return result


def print_summary(console: Console, session: TeachSession, result: TeachResult) -> None:
    s = result.summary
    table = Table(title=f"wtp teach {escape(session.scenario.name)}: {s['ended_by']}", show_header=False)
    table.add_column("figure")
    table.add_column("value", justify="right")

    def row(name: str, value, unit: str = "", fmt: str = "{:.3f}") -> None:
        table.add_row(name, "-" if value is None else fmt.format(value) + (f" {unit}" if unit else ""))

    row("compensation / motion", f"{s['compensation']} / {s['motion']}", fmt="{}")
    row("taught", s["duration_s"], "s", "{:.2f}")
    row("significant poses", s.get("poses"), fmt="{}")
    row("marked poses", s["marks"], fmt="{}")
    row("contact force error RMS (vs truth)", s["force_error_rms_N"], "N")
    row("contact torque error RMS (vs truth)", s["torque_error_rms_Nm"], "N m", "{:.4f}")
    row("hands-off stop after letting go / drift at rest",
        None if s["hold_drift_mm"] is None else f"{s['release_stop_mm']:.3f} / {s['hold_drift_mm']:.3f} mm", fmt="{}")
    row("TCP vibration 8-40 Hz guided / hands off",
        None if s["vibration_guided_um"] is None else
        f"{s['vibration_guided_um']:.1f} / " + ("-" if s["vibration_hands_off_um"] is None else f"{s['vibration_hands_off_um']:.1f}"),
        "um", "{}")
    threshold = s.get("threshold_force_N") or {}
    if threshold.get("median") is not None:
        row("dead band: largest force threshold median / max", f"{threshold['median']:.2f} / {threshold['max']:.2f}",
            "N", "{}")
    if s["stability"] is not None:
        row("loop stability (inertia margin)", f"{s['stability']['verdict']} ({s['stability']['inertia_margin']:.1f}x)",
            fmt="{}")
    row("real-time factor", s["realtime_factor"], "x", "{:.1f}")
    row("control tick median / p99", f"{s['tick_median_us']:.0f} / {s['tick_p99_us']:.0f}", "us", "{}")
    if s.get("script") and s["script"]["position_error_max_mm"] is not None:
        row("script targets: worst position / orientation error",
            f"{s['script']['position_error_max_mm']:.1f} mm / {s['script']['orientation_error_max_deg']:.1f} deg", fmt="{}")
    console.print(table)
    if s.get("script"):
        for line in missed_lines(s["script"]):
            console.print(f"[yellow]warning:[/yellow] {escape(line)}")
    for event in s["events"]:
        if event["kind"] in ("fault", "limit"):
            console.print(f"  [yellow]{event['time_s']:7.3f} s {event['kind']}:[/yellow] {escape(event['message'])}")
    if result.program_path:
        console.print(f"program: {escape(str(result.program_path))}")
    if result.mcap_path:
        console.print(f"recording: {escape(str(result.mcap_path))}")
