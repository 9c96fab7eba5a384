"""`wtp demo`: the paper's pick-and-place, teach -> replay -> report, with progress and a summary."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from wtp.console import PipeSafeConsole, escape
from wtp.replay.session import run_replay
from wtp.signals import Interrupted, signal_name
from wtp.teach.scenario import load_scenario
from wtp.teach.session import TeachSession

DEMO_PROGRAM = "pick_and_place"


def run_demo(out: Path = Path("runs/demo"), seed: int | None = None, console: Console | None = None) -> Path:
    """Teach the paper's pick-and-place with the compensated steel cylinder, replay it, report; return report.html."""
    from wtp.report.build import write_report
    from wtp.report.summary import print_summary

    console = console or PipeSafeConsole()
    scenario = load_scenario(DEMO_PROGRAM)
    console.print(f"[bold]wtp demo[/bold]: {escape(scenario.description)}")
    session = TeachSession(scenario, seed=seed)
    with Progress(TextColumn("{task.description:<8}"), BarColumn(), TextColumn("{task.fields[status]}"),
                  TimeElapsedColumn(), console=console, disable=not console.is_terminal) as progress:
        teach = progress.add_task("teach", total=session.expected_duration_s(), status="")
        taught = session.run(out, on_tick=lambda t: progress.update(teach, completed=t, status=f"{t:5.1f} s simulated"),
                             replace=True)  # the demo's folder is its own
        if taught.ended_by == "interrupt":
            raise Interrupted(f"interrupted ({signal_name(taught.signum)}); what was taught is in {out}", taught.signum)
        progress.update(teach, completed=session.expected_duration_s(), status="done")
        replay = progress.add_task("replay", total=None, status="")
        result = run_replay(out, on_tick=lambda t: progress.update(replay, status=f"{t:5.1f} s simulated"))
        progress.update(replay, total=1, completed=1, status=f"{result.duration_s:.2f} s trajectory")
        reporting = progress.add_task("report", total=1, status="")
        report = write_report(out)
        progress.update(reporting, completed=1, status="done")
    if not console.is_terminal:
        console.print(f"taught {DEMO_PROGRAM} into {escape(str(out))}, replayed with toppra timing, reported")
    print_summary(report, console)
    html = out / "report.html"
    console.print(f"report: {escape(str(html.resolve()))}")
    return html
