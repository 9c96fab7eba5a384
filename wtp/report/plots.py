"""The report's figures (matplotlib, Agg backend: no display needed), rendered to PNG bytes in memory.

`render_one(name, figures, arrays)` -> one plot's PNG bytes, for each name of `wtp.report.checks.PLOT_NAMES`
(wtp.report.drawing says which the data allow, and draws them, maybe in a helper process). Drawn on
pyplot-free `Figure`s, saved by the Agg canvas. Colours follow the paper's Fig. 6
for the path (taught red, reproduced blue); per-axis plots use blue/orange/green for x/y/z.
"""

from __future__ import annotations

import io

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import LogFormatter

from wtp.report.checks import OFFLINE_MODES

DPI = 100
AXES = ("x", "y", "z")
AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")
MODE_STYLE = {"none": ("tab:red", "without compensation (none: raw - sensor offset)"),
              "tare": ("tab:orange", "tare only (raw - reading at rest)"),
              "static": ("tab:purple", "static (tool gravity)"),
              "full": ("tab:blue", "full (tool dynamics, eq. 10)")}
TAUGHT, REPRODUCED = "tab:red", "tab:blue"


# Drawing settings that save time without changing the picture: titles sit at the top of their axes
# (the automatic placement measures every tick label of every axes to find that the top is free),
# glyphs are rasterised without FreeType's auto-hinter (the same text, edges a shade softer: ~8 % of
# a report's drawing time), and PNGs are compressed less hard (zlib level 3 instead of 6: ~10 % larger
# files, encoded ~3x faster).
RC = {"axes.titley": 1.0, "text.hinting": "none"}
PNG_OPTIONS = {"compress_level": 3}


def _subplots(nrows: int = 1, ncols: int = 1, figsize=None, **kwargs):
    """(figure, axes) like pyplot.subplots, without pyplot (no figure manager, no global state)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def png_bytes(fig) -> bytes:
    """The figure as PNG bytes (DPI, PNG_OPTIONS): how every plot of a report or a study summary is saved."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, pil_kwargs=PNG_OPTIONS)
    return buffer.getvalue()


def _inactive_spans(t: np.ndarray, guided: np.ndarray, min_s: float = 0.1) -> list[tuple[float, float]]:
    """Runs of not-guided samples lasting at least min_s [s], as (start, end) times."""
    spans, start = [], None
    for k, g in enumerate(guided):
        if not g and start is None:
            start = k
        elif g and start is not None:
            if t[k - 1] - t[start] >= min_s:
                spans.append((t[start], t[k - 1]))
            start = None
    if start is not None and t[-1] - t[start] >= min_s:
        spans.append((t[start], t[-1]))
    return spans


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over `width` samples, per column, of the finite samples (display only).

    Normalised by the number of finite samples in the window, so that the ends and the edges of a
    NaN run are not pulled towards zero; NaN stays NaN.
    """
    if width <= 1 or x.shape[0] < width:
        return x
    kernel = np.ones(width)
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat, dtype=float)
    for i in range(flat.shape[1]):
        column = flat[:, i]
        valid = np.isfinite(column)
        total = np.convolve(np.where(valid, column, 0.0), kernel, mode="same")
        count = np.convolve(valid.astype(float), kernel, mode="same")
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, i] = np.where(valid, total / count, np.nan)
    return out.reshape(x.shape)


MAX_POINTS = 2500  # per plotted line, after smoothing (the moving averages span more than the step)


def _step(n: int) -> int:
    return max(1, -(-n // MAX_POINTS))


ENVELOPE_BINS = 1000  # a plotted line of every tick keeps each bin's extremes: ~2 per pixel of the widest axes


def _envelope(t: np.ndarray, y: np.ndarray, bins: int = ENVELOPE_BINS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) thinned for display: y (N,) cut into `bins` runs of consecutive samples, each run kept as its
    lowest and highest sample in time order (a line drawn through them covers what the run's line covers,
    at a bin narrower than a pixel). Unchanged when N <= 2 bins; a run without a finite sample is a gap."""
    n = y.shape[0]
    if n <= 2 * bins:
        return t, y
    size = -(-n // bins)
    bins = -(-n // size)
    pad = bins * size - n
    runs = np.concatenate([y, np.full(pad, np.nan)]).reshape(bins, size)
    times = np.concatenate([t, np.full(pad, t[-1])]).reshape(bins, size)
    finite = np.isfinite(runs)
    low = np.where(finite, runs, np.inf).argmin(axis=1)
    high = np.where(finite, runs, -np.inf).argmax(axis=1)
    rows = np.arange(bins)[:, None]
    order = np.sort(np.stack([low, high], axis=1), axis=1)
    return times[rows, order].ravel(), runs[rows, order].ravel()


def _moving_rms(x: np.ndarray, keep: np.ndarray, width: int) -> np.ndarray:
    """Moving RMS of x (N,) over `width` samples counting only the `keep` samples; NaN where none is kept."""
    x = np.where(keep & np.isfinite(x), x, 0.0)
    kernel = np.ones(max(width, 1))
    total = np.convolve(x * x, kernel, mode="same")
    count = np.convolve((keep & np.isfinite(x)).astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(total / count)
    return np.where(keep, out, np.nan)


def _ticks(t: np.ndarray, seconds: float) -> int:
    return max(1, int(round(seconds / float(np.median(np.diff(t)))))) if t.shape[0] > 1 else 1


def _shade(ax, spans, label: bool = False) -> None:
    for i, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="0.88", zorder=0, lw=0, label="not guided (excluded)" if label and i == 0 else None)


class _PlainLogFormatter(LogFormatter):
    """Labels the ticks matplotlib's log formatter labels, in plain text ("0.06", "10", "1e-05"): its default
    10^x labels are mathtext, whose parser and layout cost more than the rest of the axis."""

    def __call__(self, x, pos=None):
        return f"{x:g}" if super().__call__(x, pos) else ""


def _log_y(ax) -> None:
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(_PlainLogFormatter())
    ax.yaxis.set_minor_formatter(_PlainLogFormatter())


def render_one(name: str, figures: dict, arrays: dict) -> bytes:
    """One plot's PNG bytes."""
    with matplotlib.rc_context(RC):
        return RENDERERS[name](figures, arrays)


# --------------------------------------------------------------------------------------------
# Tracking (Fig. 6)
# --------------------------------------------------------------------------------------------

def _error_magnitude(ax, x, error, colour: str, what: str, label: str, rms: float | None, peak: float | None,
                     unit: str) -> None:
    """One panel: the size of the position or orientation error over x, its RMS as a dashed line."""
    ax.plot(x, error, color=colour, lw=1.0, label=label)
    ax.axhline(rms or 0.0, color="tab:red", ls="--", lw=1.0, label=f"RMS {rms:.3f} {unit}, max {peak:.3f} {unit}")
    ax.set_ylabel(f"{what} error [{unit}]")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)


def tracking_position(figures: dict, s: dict) -> bytes:
    tr = figures["tracking"]
    timing = figures["replay"]["timing"] if figures.get("replay") else "?"
    fig, axes = _subplots(4, 2, figsize=(13, 10.5), sharex=True)
    fig.subplots_adjust(left=0.075, right=0.99, top=0.94, bottom=0.06, wspace=0.2, hspace=0.12)
    fig.suptitle(f"Tracking (paper Fig. 6): taught (red) and reproduced (blue) TCP - {timing} timing, "
                 f"{tr['alignment']}-aligned", fontsize=13)
    xr = s["x_replay"]
    for i, axis in enumerate(AXES):
        ax = axes[i, 0]
        ax.plot(s["x_taught"], s["taught"][:, i], color=TAUGHT, lw=3.0, alpha=0.55, label=s["taught_label"])
        ax.plot(xr, s["replay"][:, i], color=REPRODUCED, lw=1.1, label="reproduced")
        ax.set_ylabel(f"TCP {axis} [m]")
        ax.grid(alpha=0.3)
        ax = axes[i, 1]
        ax.plot(xr, s["error_mm"][:, i], color=AXIS_COLOURS[i], lw=1.0,
                label=f"reproduced - taught ({axis}), RMS {tr['position_axis_rms_mm'][i]:.3f} mm")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{axis} error [mm]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    _error_magnitude(axes[3, 0], xr, s["distance_mm"], "k", "position", "|position error|", tr["position_rms_mm"],
                     tr["position_max_mm"], "mm")
    _error_magnitude(axes[3, 1], xr, s["angle_deg"], "tab:purple", "orientation", "orientation error",
                     tr["orientation_rms_deg"], tr["orientation_max_deg"], "deg")
    stops = s["x_poses"][(s["kinds"] == "stop") & np.isfinite(s["x_poses"])]
    for ax in axes.flat:
        for x in stops:
            ax.axvline(x, color="0.6", lw=0.6, ls=":")
    for ax in axes[3]:
        ax.set_xlabel(s["x_label"] + " (dotted: stop poses)")
    return png_bytes(fig)


def tracking_keyframes(figures: dict, s: dict) -> bytes:
    tr = figures["tracking"]
    reach = np.nan_to_num(s["reach_mm"], nan=0.0)
    kinds = s["kinds"]
    fig, ax = _subplots(figsize=(12, 4.2))
    fig.subplots_adjust(left=0.075, right=0.99, top=0.9, bottom=0.13)
    index = np.arange(reach.shape[0])
    stop = kinds == "stop"
    ax.bar(index[~stop], reach[~stop], color="0.65", label=f"via (passed), max {_f(tr['via_error_max_mm'])} mm")
    ax.bar(index[stop], reach[stop], color="tab:blue", label=f"stop (halted), max {_f(tr['keyframe_error_max_mm'])} mm")
    for k, label in enumerate(s["labels"]):
        if label:
            ax.annotate(label, (k, reach[k]), textcoords="offset points", xytext=(0, 4), ha="center", fontsize=8)
    skipped = ~np.isfinite(s["reach_mm"])
    if skipped.any():
        ax.plot(index[skipped], np.zeros(skipped.sum()), "x", color="k", label="not passed (skipped via)")
    ax.set_xlabel("significant pose (index in program.json)")
    ax.set_ylabel("reach error [mm]")
    ax.set_title("Keyframe reach: closest approach of the reproduced TCP to each taught pose (within 0.1 s)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper right", fontsize=8)
    return png_bytes(fig)


def _f(value, fmt: str = "{:.3f}") -> str:
    return "-" if value is None else fmt.format(value)


# --------------------------------------------------------------------------------------------
# Compensation (Figs. 3-5)
# --------------------------------------------------------------------------------------------

SMOOTH_S = 0.02      # display smoothing of the wrench plots [s]
ERROR_WINDOW_S = 0.1  # window of the moving RMS in the error plot [s]


def compensation_wrenches(figures: dict, s: dict) -> bytes:
    """Figs. 3-5 from the recording: raw reading, estimated non-contact, estimated contact against the truth."""
    comp = figures["compensation"]
    t = s["t"]
    width = _ticks(t, SMOOTH_S)
    spans = _inactive_spans(t, s["guided"])
    step = _step(t.shape[0])
    fig, axes = _subplots(2, 3, figsize=(15, 8), sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.89, bottom=0.15, wspace=0.22, hspace=0.14)
    fig.suptitle(f"Teach recording ({comp['mode']} compensation, {comp['motion']} motion): sensor reading and "
                 f"estimates, world axes at the sensor origin\n"
                 f"light: every tick; bold: {1e3 * SMOOTH_S:.0f} ms moving averages; "
                 "grey: not guided (excluded from the errors)",
                 fontsize=12)
    titles = ("raw sensor reading (tool on sensor)", "estimated non-contact wrench (Fig. 5)",
              "estimated contact (solid) vs operator's true (dashed, Fig. 4)")
    for row, (part, unit) in enumerate((("force", "N"), ("torque", "N m"))):
        cols = slice(0, 3) if row == 0 else slice(3, 6)
        for col, key in enumerate(("raw", "noncontact", "contact")):
            ax = axes[row, col]
            _shade(ax, spans)
            data = s[key][:, cols]
            smooth = _smooth(data, width)[::step]
            for i in range(3):
                ax.plot(*_envelope(t, data[:, i]), color=AXIS_COLOURS[i], lw=0.5, alpha=0.3)
                ax.plot(t[::step], smooth[:, i], color=AXIS_COLOURS[i], lw=1.1, label=f"{AXES[i]}")
            if key == "contact":
                truth = _smooth(s["truth"][:, cols], width)[::step]
                for i in range(3):
                    ax.plot(t[::step], truth[:, i], color="k", lw=0.9, ls="--", zorder=5,
                            label="operator's true" if i == 0 else None)
            ax.set_ylabel(f"{part} [{unit}]")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(titles[col], fontsize=10)
            else:
                ax.set_xlabel("teach time [s]")
            ax.axvline(s["active_from_s"], color="k", lw=0.6, ls=":")
    handles = [Line2D([], [], color=c, lw=1.5) for c in AXIS_COLOURS] + [
        Line2D([], [], color="k", lw=1.0, ls="--"), Line2D([], [], color="k", lw=0.6, ls=":"),
        Rectangle((0, 0), 1, 1, color="0.88")]
    labels = ["world x", "world y", "world z", "operator's true wrench", "tare: the controller starts",
              "not guided"]
    fig.legend(handles, labels, loc="lower center", ncol=6, fontsize=9, frameon=False)
    fig.text(0.5, 0.045, f"contact estimate error (every guided tick, before the deadband): RMS "
                         f"{_f(comp['force_error_rms_N'])} N, {_f(comp['torque_error_rms_Nm'], '{:.4f}')} N m; max "
                         f"{_f(comp['force_error_max_N'])} N, {_f(comp['torque_error_max_Nm'], '{:.4f}')} N m",
             ha="center", fontsize=9)
    return png_bytes(fig)


def compensation_modes(figures: dict, s: dict) -> bytes:
    """Figs. 3-4: the contact wrench without compensation and with it, on the same motion, against the truth."""
    comp = figures["compensation"]
    t = s["t"]
    width = _ticks(t, SMOOTH_S)
    shown = [m for m in ("none", "tare", "full") if m in s["offline"]]
    spans = _inactive_spans(t, s["guided"])
    step = _step(t.shape[0])
    fig, axes = _subplots(2, 3, figsize=(15, 8), sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.89, bottom=0.15, wspace=0.22, hspace=0.2)
    fig.suptitle("Estimated contact wrench without and with tool compensation, recomputed on the same recorded "
                 "motion (cf. Figs. 3-4)\n"
                 f"world axes at the sensor origin; light: every tick, bold: {1e3 * SMOOTH_S:.0f} ms moving "
                 "averages; grey: not guided", fontsize=12)
    for row, (part, unit) in enumerate((("force", "N"), ("torque", "N m"))):
        for i in range(3):
            ax = axes[row, i]
            _shade(ax, spans)
            c = i if row == 0 else 3 + i
            for mode in shown:
                colour = MODE_STYLE[mode][0]
                ax.plot(*_envelope(t, s["offline"][mode][:, c]), color=colour, lw=0.5, alpha=0.25)
                ax.plot(t[::step], _smooth(s["offline"][mode][:, c], width)[::step], color=colour,
                        lw=1.1 if mode != "full" else 2.2)
            ax.plot(t[::step], _smooth(s["truth"][:, c], width)[::step], color="k", lw=1.0, ls="--", zorder=5)
            ax.set_title(f"{part} {AXES[i]}", fontsize=10)
            ax.set_ylabel(f"{part} {AXES[i]} [{unit}]")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("teach time [s]")
    handles = [Line2D([], [], color=MODE_STYLE[m][0], lw=1.5) for m in shown]
    labels = []
    for m in shown:
        o = comp["offline"][m]
        labels.append(f"{MODE_STYLE[m][1]}: error RMS {_f(o['force_error_rms_N'], '{:.3g}')} N, "
                      f"{_f(o['torque_error_rms_Nm'], '{:.3g}')} N m")
    handles.append(Line2D([], [], color="k", lw=1.0, ls="--"))
    labels.append("operator's true wrench")
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=9, frameon=False)
    return png_bytes(fig)


def compensation_vibration(figures: dict, s: dict) -> bytes:
    """The TCP's motion in the 8-40 Hz band over the session, guided ticks marked."""
    comp = figures["compensation"]
    t, v, guided = s["vibration_t"], s["vibration_um"], s["vibration_guided"]
    fig, ax = _subplots(figsize=(14, 4))
    fig.subplots_adjust(left=0.07, right=0.99, top=0.85, bottom=0.14)

    def fmt(x):
        return "-" if x is None else f"{x:.1f} um"
    fig.suptitle(f"TCP vibration (measured TCP position band-passed 8-40 Hz, zero phase): RMS guided "
                 f"{fmt(comp.get('vibration_guided_um'))}, hands off {fmt(comp.get('vibration_hands_off_um'))}",
                 fontsize=12)
    step = _step(t.shape[0])
    ax.plot(t[::step], v[::step], color="C0", lw=0.8, label="|band-passed TCP displacement|")
    ax.fill_between(t[::step], 0, v.max() if v.size else 1.0, where=guided[::step], color="0.9", zorder=0,
                    label="guided")
    ax.set_xlabel("teach time [s]")
    ax.set_ylabel("[um]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return png_bytes(fig)


def compensation_errors(figures: dict, s: dict) -> bytes:
    """Error of every mode on the same motion: over the guided ticks, or the hands-off ones if none was guided."""
    comp = figures["compensation"]
    t = s["t"]
    guided = s["guided"].any()
    keep = s["guided"] if guided else s["resting"]
    which = "guided" if guided else "hands-off (no guided tick)"
    width = _ticks(t, ERROR_WINDOW_S)
    step = _step(t.shape[0])
    modes = [m for m in OFFLINE_MODES if m in s["offline"]]
    fig, axes = _subplots(2, 2, figsize=(14, 8.5), gridspec_kw={"height_ratios": [1.3, 1]})
    fig.subplots_adjust(left=0.07, right=0.99, top=0.9, bottom=0.08, wspace=0.18, hspace=0.38)
    ratio = comp.get("full_vs_static_ratio")
    fig.suptitle("Contact-wrench estimation error of each compensation mode on the same recorded motion, "
                 f"{which} ticks" + (f"\nstatic / full force error RMS = {ratio:.2f}" if ratio else ""), fontsize=12)
    for col, (part, unit, cols) in enumerate((("force", "N", slice(0, 3)), ("torque", "N m", slice(3, 6)))):
        ax = axes[0, col]
        for mode in modes:
            error = np.linalg.norm(s["offline"][mode][:, cols] - s["truth"][:, cols], axis=1)
            ax.plot(t[::step], _moving_rms(error, keep, width)[::step], color=MODE_STYLE[mode][0], lw=1.2,
                    label=mode)
        if keep.any():
            _log_y(ax)
        ax.set_xlabel(f"teach time [s] (gaps: not {which.split(' ')[0]})")
        ax.set_ylabel(f"|{part} error| [{unit}]")
        ax.set_title(f"{part} error norm, moving RMS over {ERROR_WINDOW_S:g} s", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="upper right", fontsize=8, ncol=len(modes))
        ax.margins(y=0.15)
        ax = axes[1, col]
        key = "force_error_rms_N" if col == 0 else "torque_error_rms_Nm"
        key_max = "force_error_max_N" if col == 0 else "torque_error_max_Nm"
        source = [comp["offline"][m] if guided else comp["offline"][m]["hands_off"] for m in modes]
        rms = [o[key] or 0.0 for o in source]
        peak = [o[key_max] or 0.0 for o in source]
        x = np.arange(len(modes))
        colours = [MODE_STYLE[m][0] for m in modes]
        ax.bar(x - 0.2, rms, 0.4, color=colours)
        ax.bar(x + 0.2, peak, 0.4, color=colours, alpha=0.4)
        for xi, (r, p) in enumerate(zip(rms, peak)):
            ax.annotate(f"{r:.3g}", (xi - 0.2, r), textcoords="offset points", xytext=(0, 2), ha="center", fontsize=8)
            ax.annotate(f"{p:.3g}", (xi + 0.2, p), textcoords="offset points", xytext=(0, 2), ha="center", fontsize=8)
        ax.set_xticks(x, modes)
        if any(v > 0 for v in rms + peak):
            _log_y(ax)
        ax.set_ylabel(f"{part} error [{unit}]")
        ax.set_xlabel("compensation mode (offline, same motion)")
        ax.set_title(f"{part} error over the {which} ticks: RMS (solid), max (light)", fontsize=10)
        ax.grid(alpha=0.3, axis="y", which="both")
        ax.margins(y=0.3)
    return png_bytes(fig)


# --------------------------------------------------------------------------------------------
# Replay timing
# --------------------------------------------------------------------------------------------

def replay_timing(figures: dict, s: dict) -> bytes:
    rep = figures["replay"]
    fig, axes = _subplots(3, 1, figsize=(12, 10), gridspec_kw={"height_ratios": [1, 1.2, 1.2]})
    fig.subplots_adjust(left=0.07, right=0.99, top=0.93, bottom=0.06, hspace=0.42)
    fig.suptitle(f"Replay timing: {rep['timing']} at speed {rep['speed']}, {rep['duration_s']:.2f} s "
                 f"(taught {rep['taught_duration_s']:.2f} s)", fontsize=13)
    ax = axes[0]
    x = np.arange(len(s["names"]))
    ax.bar(x - 0.2, np.nan_to_num(s["velocity_ratio"]), 0.4, color="tab:blue", label="peak |velocity| / limit")
    ax.bar(x + 0.2, np.nan_to_num(s["acceleration_ratio"]), 0.4, color="tab:orange",
           label="peak |acceleration| / limit")
    ax.axhline(1.0, color="tab:red", ls="--", lw=1.0, label="limit")
    ax.set_xticks(x, s["names"])
    ax.set_ylabel("fraction of the limit [-]")
    ax.set_title("per-joint peaks of the planned trajectory (limits as planned, speed override applied)",
                 fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    for ax, key, what in ((axes[1], "qd_ratio", "velocity"), (axes[2], "qdd_ratio", "acceleration")):
        for j, name in enumerate(s["names"]):
            ax.plot(s["t"], s[key][:, j], lw=0.9, label=name)
        ax.axhline(1.0, color="tab:red", ls="--", lw=1.0)
        ax.set_ylabel(f"|{what}| / limit [-]")
        ax.set_xlabel("program time on the replay clock [s] (soft start excluded)")
        ax.set_title(f"joint {what} over time, as a fraction of its limit", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=7)
    return png_bytes(fig)


RENDERERS = {"tracking_position": tracking_position, "tracking_keyframes": tracking_keyframes,
             "compensation_wrenches": compensation_wrenches, "compensation_modes": compensation_modes,
             "compensation_errors": compensation_errors, "compensation_vibration": compensation_vibration,
             "replay_timing": replay_timing}
