"""`wtp report` on the terminal: write the report, print its summary, and with --check compare with [expect]."""

from __future__ import annotations

import gc
from pathlib import Path

from rich.markup import escape

from wtp.console import PipeSafeConsole
from wtp.errors import WtpError
from wtp.report.checks import check_expect_keys, check_report
from wtp.report.drawing import PlotDrawer
from wtp.report.summary import print_summary

__all__ = ["run_report_cli"]


def run_report_cli(directory: Path, check: bool = False, program: Path | None = None, console=None,
                   video: bool = False) -> int:
    """`wtp report`: write, print; with `check`, compare with the program's [expect] (or PROGRAM's). Exit code.
    `video`: the replay's animation too (wtp.report.video)."""
    if program is not None and not check:
        raise WtpError(f"--program {program}: only with --check (it names the program whose [expect] to check "
                       f"against); add --check, or leave --program out")
    # the plots' helper processes first, before the heavy imports below: the first imports matplotlib meanwhile
    drawer = PlotDrawer(parallel=True)
    collecting = gc.isenabled()
    gc.disable()  # the imports and the reading make few cycles; collecting them cost ~0.1 s of the command's time
    try:
        from wtp.report.build import write_report
        from wtp.report.video import VideoSettings
        from wtp.teach.scenario import load_scenario

        console = console or PipeSafeConsole()
        directory = Path(directory)
        scenario = None
        if check and program is not None:  # a bad --program is refused before anything is written
            scenario = load_scenario(program)
            check_expect_keys(scenario.expect, scenario.source)
        report = write_report(directory, video=VideoSettings() if video else None, drawer=drawer)
    finally:
        drawer.close()
        if collecting:
            gc.enable()
    if video and not report["video"]["rendered"]:
        console.print(escape(f"video: not rendered: {report['video']['note']}"), highlight=False)
    print_summary(report, console)
    console.print(escape(f"wrote {directory / 'report.json'}, {directory / 'report.html'} and "
                         f"{len(report['plots'])} plots in {directory / 'plots'}"), highlight=False)
    if not check:
        return 0
    source = report.get("program")
    if scenario is None and not source:
        raise WtpError(f"{directory / 'program.json'} names no teach program: give --program PATH for --check")
    if scenario is None:
        scenario = load_scenario(source)
        check_expect_keys(scenario.expect, scenario.source)
    if not scenario.expect:
        console.print(escape(f"check: {scenario.source} has no [expect] thresholds; nothing to check"))
        return 0
    failures = check_report(report, scenario.expect)
    if failures:
        console.print(f"[red]check: {len(failures)} of {len(scenario.expect)} thresholds of {escape(str(scenario.source))} "
                      f"fall short[/red]")
        for line in failures:
            console.print(f"  {line}", markup=False, highlight=False)
        return 1
    console.print(f"[green]check: all {len(scenario.expect)} thresholds of {escape(str(scenario.source))} hold[/green]")
    return 0
