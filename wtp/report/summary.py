"""The report's headline figures as a table on the terminal (`wtp report`, `wtp demo`)."""

from __future__ import annotations

from rich.markup import escape

from wtp.report.checks import OFFLINE_MODES

__all__ = ["print_summary"]


def _fmt(value, unit: str = "", fmt: str = "{:.3f}") -> str:
    if value is None:
        return "-"
    return fmt.format(value) + (f" {unit}" if unit else "")


def print_summary(report: dict, console=None) -> None:
    """The headline figures as a table."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(title=escape(f"wtp report {report.get('program_name') or report['directory']}"), show_header=False)
    table.add_column("figure")
    table.add_column("value", justify="right")
    tr, comp, rep, perf, teach = (report.get(k) for k in ("tracking", "compensation", "replay", "performance", "teach"))
    if tr is None:
        table.add_row("tracking", "no replay yet")
    else:
        table.add_row(f"TCP position error RMS / max ({tr['alignment']}-aligned)",
                      f"{_fmt(tr['position_rms_mm'])} / {_fmt(tr['position_max_mm'], 'mm')}")
        table.add_row("TCP orientation error RMS / max",
                      f"{_fmt(tr['orientation_rms_deg'])} / {_fmt(tr['orientation_max_deg'], 'deg')}")
        table.add_row("stop pose reach max / via max",
                      f"{_fmt(tr['keyframe_error_max_mm'])} / {_fmt(tr['via_error_max_mm'], 'mm')}")
    table.add_row(f"contact force error RMS / max ({comp['mode']}, guided)",
                  f"{_fmt(comp['force_error_rms_N'])} / {_fmt(comp['force_error_max_N'], 'N')}")
    table.add_row("contact torque error RMS / max",
                  f"{_fmt(comp['torque_error_rms_Nm'], fmt='{:.4f}')} / "
                  f"{_fmt(comp['torque_error_max_Nm'], 'N m', '{:.4f}')}")
    offline = comp["offline"]
    table.add_row("offline force RMS " + "/".join(m for m in OFFLINE_MODES if offline.get(m)),
                  " / ".join(_fmt(offline[m]["force_error_rms_N"], fmt="{:.2f}") for m in OFFLINE_MODES
                             if offline.get(m)) + " N")
    table.add_row("static / full force error", _fmt(comp["full_vs_static_ratio"], "x", "{:.1f}"))
    table.add_row("hands-off stop / drift at rest", f"{_fmt(teach.get('release_stop_mm'))} / "
                  f"{_fmt(teach.get('hold_drift_mm'), 'mm')}")
    if rep is None:
        table.add_row("replay", "no replay yet")
    else:
        table.add_row(f"replay ({rep['timing']}) / taught duration",
                      f"{_fmt(rep['duration_s'], fmt='{:.2f}')} / {_fmt(rep['taught_duration_s'], 's', '{:.2f}')}")
        table.add_row("peak joint velocity / acceleration of limit",
                      f"{_fmt(rep['max_velocity_ratio'], fmt='{:.0%}')} / "
                      f"{_fmt(rep['max_acceleration_ratio'], fmt='{:.0%}')}")
        table.add_row("duration / time-optimal, peak jerk of limit",
                      f"{_fmt(rep.get('duration_vs_time_optimal'), 'x', '{:.3f}')}, "
                      f"{_fmt(rep.get('max_jerk_ratio'), fmt='{:.0%}')}"
                      f"{'' if rep.get('jerk_limited') else ' (not jerk-limited)'}")
        table.add_row("planned path deviation", _fmt(rep.get("path_deviation_max_mm"), "mm", "{:.3f}"))
    table.add_row("teach real-time factor", _fmt(perf["teach_realtime_factor"], "x", "{:.1f}"))
    table.add_row("control tick median / p99",
                  f"{_fmt(perf['tick_median_us'], fmt='{:.0f}')} / {_fmt(perf['tick_p99_us'], 'us', '{:.0f}')}")
    console.print(table)
    for note in report.get("notes", []):
        console.print(f"[yellow]note:[/yellow] {escape(note)}")
