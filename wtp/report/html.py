"""DIR/report.html: one self-contained page (inline CSS, PNGs as data URIs; no URL of any kind).

In the data URIs four characters of the base64 text are percent-encoded: "/" (%2F), "h" (%68),
"H" (%48) and the padding "=" (%3D). A data: URL's body may hold percent-escapes: the Fetch
standard percent-decodes it before the base64 decoding (browsers do; so does Node's fetch, which
decodes these pages' images byte for byte). So the page holds no "//", no "http" in any case and
no "src=" but the attributes', and a search of it for URLs finds none, not even by chance in an
image's bytes.
"""

from __future__ import annotations

import base64
import html
import math
from typing import Any

from wtp.errors import WtpError
from wtp.report.checks import DEFINITIONS, OFFLINE_MODES, check_report, lookup

CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1400px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; font-size: 0.92em; }
td:first-child, th:first-child { text-align: left; }
th { background: #f0f0f0; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.note { background: #fff6d5; border: 1px solid #e5c64a; padding: 0.5em 0.8em; margin: 0.5em 0; }
.fail { color: #b00000; font-weight: bold; } .pass { color: #006000; }
dt { font-weight: bold; margin-top: 0.5em; } dd { margin-left: 1.5em; font-size: 0.92em; }
"""


_ESCAPES = ((b"/", b"%2F"), (b"h", b"%68"), (b"H", b"%48"), (b"=", b"%3D"))  # no replacement holds a later one's key


def data_uri(png: bytes) -> str:
    """A data: URI of the PNG; see the module docstring for the escapes (undo with urllib.parse.unquote).

    The escapes are bytes replacements, one pass each (str.translate with multi-character values took ~0.2 s for
    a report's 1.7 MB of PNGs)."""
    text = base64.b64encode(png)
    for character, escape in _ESCAPES:
        text = text.replace(character, escape)
    return "data:image/png;base64," + text.decode("ascii")


def _v(value: Any, fmt: str = "{:.4g}") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            return "-"
        return str(value) if isinstance(value, int) else fmt.format(value)
    if isinstance(value, list):
        return ", ".join(_v(v, fmt) for v in value)
    return str(value)


def _table(rows: list[tuple], header: tuple | None = None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(_v(c) if not isinstance(c, str) else c)}</td>" for c in row)
                   + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(plots: dict, name: str, alt: str) -> str:
    if name not in plots:
        return ""
    return f'<img alt="{html.escape(alt)}" src="{data_uri(plots[name])}">'


def render_html(report: dict, plots: dict[str, bytes], expect: dict | None, gif: bytes | None = None) -> str:
    """The page for report.json's content `report`, the rendered `plots`, the program's [expect] (or None) and the
    replay's animation (`wtp report --video`; report["video"] says why there is none)."""
    title = f"wtp report: {report.get('program_name') or report['directory']}"
    parts = ["<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">",
             f"<title>{html.escape(title)}</title>",
             f"<style>{CSS}</style>\n</head>\n<body>", f"<h1>{html.escape(title)}</h1>",
             f"<p>folder {html.escape(report['directory'])}; teach program {html.escape(str(report.get('program')))}; "
             f"wtp {html.escape(str(report.get('wtp_version')))}</p>"]
    for note in report.get("notes", []):
        parts.append(f'<div class="note">{html.escape(note)}</div>')
    parts.append(_expect_html(report, expect))

    tr = report.get("tracking")
    parts.append("<h2>Tracking (paper Fig. 6)</h2>")
    if tr is None:
        parts.append('<div class="note">No replay yet: run <code>wtp replay DIR</code>, then the report again.</div>')
    else:
        parts.append(f"<p>Alignment: <b>{tr['alignment']}</b>. {html.escape(DEFINITIONS['tracking.alignment'])}</p>")
        parts.append(_table([
            ("position error RMS [mm]", tr["position_rms_mm"]), ("position error max [mm]", tr["position_max_mm"]),
            ("per world axis x, y, z RMS [mm]", tr["position_axis_rms_mm"]),
            ("per world axis x, y, z max [mm]", tr["position_axis_max_mm"]),
            ("orientation error RMS [deg]", tr["orientation_rms_deg"]),
            ("orientation error max [deg]", tr["orientation_max_deg"]),
            ("stop pose reach max [mm]", tr["keyframe_error_max_mm"]),
            ("stop pose reach RMS [mm]", tr["keyframe_error_rms_mm"]),
            ("via pose reach max [mm]", tr["via_error_max_mm"]), ("compared ticks", tr["samples"])]))
        parts.append(_img(plots, "tracking_position", "taught and reproduced TCP per axis and the errors"))
        parts.append(_img(plots, "tracking_keyframes", "reach error per significant pose"))

    comp = report["compensation"]
    parts.append("<h2>Compensation (paper Figs. 3-5)</h2>")
    parts.append(f"<p>Mode <b>{comp['mode']}</b>, motion from <b>{comp['motion']}</b>. "
                 f"Guided samples: {comp['guided_samples']} ({100 * comp['guided_fraction']:.1f} % of the ticks). "
                 f"{html.escape(DEFINITIONS['compensation.guided'])}</p>")
    parts.append(_table([
        ("force error RMS [N]", comp["force_error_rms_N"], comp["thresholded"]["force_error_rms_N"]),
        ("force error max [N]", comp["force_error_max_N"], comp["thresholded"]["force_error_max_N"]),
        ("torque error RMS [N m]", comp["torque_error_rms_Nm"], comp["thresholded"]["torque_error_rms_Nm"]),
        ("torque error max [N m]", comp["torque_error_max_Nm"], comp["thresholded"]["torque_error_max_Nm"]),
        ("force error RMS per world axis x, y, z [N]", comp["force_error_axis_rms_N"], "-"),
        ("torque error RMS per world axis x, y, z [N m]", comp["torque_error_axis_rms_Nm"], "-"),
        (f"hands off ({comp['hands_off']['samples']} ticks): force error RMS [N]",
         comp["hands_off"]["force_error_rms_N"], comp["hands_off"]["thresholded_force_error_rms_N"]),
        ("hands off: torque error RMS [N m]", comp["hands_off"]["torque_error_rms_Nm"],
         comp["hands_off"]["thresholded_torque_error_rms_Nm"])],
        header=("recorded estimate vs truth", "before the deadband", "after the deadband")))
    parts.append(f"<p>{html.escape(DEFINITIONS['compensation.error'])} "
                 f"{html.escape(DEFINITIONS['compensation.world_axes'])}</p>")
    parts.append(_img(plots, "compensation_wrenches", "raw, non-contact and contact wrench"))
    parts.append("<h3>Every mode on the same recorded motion (offline)</h3>")
    parts.append(f"<p>{html.escape(DEFINITIONS['compensation.offline'])}</p>")
    rows = []
    for mode in OFFLINE_MODES:
        m = comp["offline"].get(mode)
        if m is None:
            rows.append((mode, "left out", "", "", ""))
        else:
            rows.append((mode, m["force_error_rms_N"], m["force_error_max_N"], m["torque_error_rms_Nm"],
                         m["torque_error_max_Nm"]))
    parts.append(_table(rows, header=("mode", "force RMS [N]", "force max [N]", "torque RMS [N m]",
                                      "torque max [N m]")))
    if comp.get("offline_none_omitted"):
        parts.append(f'<div class="note">mode none left out: {html.escape(comp["offline_none_omitted"])}</div>')
    parts.append(f"<p>static / full force error RMS: <b>{_v(comp['full_vs_static_ratio'], '{:.2f}')}</b>. "
                 f"Offline {comp['mode']} ({html.escape(str(comp.get('offline_motion')))} motion estimate) "
                 f"against the recorded estimate: max difference "
                 f"{_v(comp['offline_reproduces_recorded_max'])} (N, N m).</p>")
    parts.append(_img(plots, "compensation_modes", "contact wrench without and with compensation"))
    parts.append(_img(plots, "compensation_errors", "error of each compensation mode"))
    parts.append(_img(plots, "compensation_vibration", "TCP vibration, 8-40 Hz"))

    rep = report.get("replay")
    parts.append("<h2>Replay timing</h2>")
    if rep is None:
        parts.append('<div class="note">No replay yet.</div>')
    else:
        parts.append(_table([("timing", rep["timing"]), ("speed override", rep["speed"]),
                             ("program duration [s]", rep["duration_s"]),
                             ("taught duration [s]", rep["taught_duration_s"]),
                             ("replay / taught", rep["duration_ratio"]), ("soft start [s]", rep["soft_start_s"]),
                             ("peak joint velocity / limit", rep["max_velocity_ratio"]),
                             ("peak joint acceleration / limit", rep["max_acceleration_ratio"]),
                             ("measured peak joint velocity / limit", rep["measured_max_velocity_ratio"]),
                             ("jerk-limited", "yes" if rep.get("jerk_limited") else "no"),
                             ("TOPP-RA time-optimal duration, same path [s]", rep.get("time_optimal_duration_s")),
                             ("duration / time-optimal", rep.get("duration_vs_time_optimal")),
                             ("peak joint jerk / limit", rep.get("max_jerk_ratio")),
                             ("planned path deviation [mm]", rep.get("path_deviation_max_mm")),
                             ("closest to a joint limit [deg]", rep.get("joint_limit_distance_min_deg")),
                             ("closest to the workspace box's walls [mm]", rep.get("workspace_margin_min_mm"))]))
        parts.append(_table([(j["name"], j["peak_velocity_rad_s"], j["velocity_limit_rad_s"], j["velocity_ratio"],
                              j["peak_acceleration_rad_s2"], j["acceleration_limit_rad_s2"], j["acceleration_ratio"])
                             for j in rep["joints"]],
                            header=("joint", "peak |qd| [rad/s]", "limit [rad/s]", "ratio", "peak |qdd| [rad/s2]",
                                    "limit [rad/s2]", "ratio")))
        parts.append(_img(plots, "replay_timing", "joint velocity and acceleration against the limits"))

    if "video" in report:
        parts.append("<h2>Replay animation</h2>")
        if gif is not None:
            v = report["video"]
            parts.append(f"<p>{v['frames']} frames at {v['fps']:g} frames/s, MuJoCo's renderer (headless); the "
                         "program's path in green, stops red, vias blue.</p>")
            parts.append('<img alt="the replay, animated" src="data:image/gif;base64,'
                         + base64.b64encode(gif).decode("ascii") + '">')
        else:
            parts.append(f'<div class="note">video not rendered: {html.escape(str(report["video"]["note"]))}</div>')

    perf = report["performance"]
    parts.append("<h2>Performance</h2>")
    parts.append(_table([("teach real-time factor [x]", perf["teach_realtime_factor"]),
                         ("control tick median [us]", perf["tick_median_us"]),
                         ("control tick p99 [us]", perf["tick_p99_us"]),
                         ("this report took [s]", perf.get("report_s"))]))

    teach = report["teach"]
    parts.append("<h2>Teach session (teach.json)</h2>")
    parts.append(_table([(k, v) for k, v in teach.items() if k != "events"]))
    events = teach.get("events") or []
    if events:
        parts.append(_table([(f"{e.get('time_s', 0):.3f}", e.get("kind"), e.get("code", ""), e.get("message"))
                             for e in events], header=("time [s]", "event", "code", "message")))

    parts.append("<h2>Definitions</h2>\n<dl>")
    for key, text in report.get("definitions", {}).items():
        parts.append(f"<dt>{html.escape(key)}</dt><dd>{html.escape(text)}</dd>")
    parts.append("</dl>\n</body>\n</html>\n")
    return "\n".join(p for p in parts if p)


def _expect_html(report: dict, expect: dict | None) -> str:
    """The program's [expect] thresholds with the report's values (as `wtp report --check` judges them)."""
    if not expect:
        return ""
    rows = []
    for key, bound in expect.items():
        try:
            value = lookup(report, key)
            failures = check_report(report, {key: bound})
            verdict = '<span class="fail">falls short</span>' if failures else '<span class="pass">holds</span>'
        except (KeyError, WtpError):  # an unknown key or a non-number: --check says so (exit 2)
            value, verdict = None, '<span class="fail">not in the report</span>'
        bounds = ", ".join(f"{side} {bound[side]}" for side in ("min", "max") if side in bound)
        rows.append(f"<tr><td>{html.escape(key)}</td><td>{html.escape(_v(value))}</td>"
                    f"<td>{html.escape(bounds)}</td><td>{verdict}</td></tr>")
    return ("<h2>Thresholds of the program ([expect])</h2>\n<table><tr><th>figure</th><th>value</th><th>bound</th>"
            "<th>verdict</th></tr>\n" + "\n".join(rows) + "\n</table>")
