"""OUT/summary.html: a study's figures by axis, one self-contained page like the report's (wtp.report.html).

Per figure: for each axis, the figure of every case that ran against the axis's value (numbers on a
numeric axis, one column per value otherwise), coloured by another varied axis, with the median per
value joined; where the study has two
numeric axes in a grid, a map of the median over the first two (e.g. Lambda_d x D_d). Then the study's [expect]
verdicts and every case's row. Numeric figures only are plotted; list figures show in the table.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wtp.files import write_text_atomic  # noqa: E402
from wtp.report.html import CSS, data_uri  # noqa: E402
from wtp.report.plots import png_bytes  # noqa: E402
from wtp.sweep.results import columns  # noqa: E402
from wtp.sweep.study import Study  # noqa: E402

MAX_TABLE_ROWS = 2000


def _number(value) -> float | None:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return None


def _label(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def numeric_axes(study: Study) -> list[str]:
    return [axis for axis, values in study.axes.items() if len(values) > 1 and all(_number(v) is not None
                                                                                   for v in values)]


def _colour_axis(study: Study, axis: str) -> str | None:
    """The other varied axis that colours the points (the first with at most 10 values), or None."""
    for other, values in study.axes.items():
        if other != axis and 1 < len(values) <= 10:
            return other
    return None


def figure_by_axis(study: Study, rows: list[dict], figure: str, axis: str) -> bytes:
    """The figure of each case that ran against the axis's value, coloured by another axis, medians joined."""
    ok = [r for r in rows if r.get("status") == "ok" and _number(r.get(figure)) is not None]
    numeric = axis in numeric_axes(study)
    values = study.axes[axis]
    fig, ax = plt.subplots(figsize=(5.2, 3.4), layout="constrained")
    if numeric:
        x = [float(r[axis]) for r in ok]
        positions = sorted({float(v) for v in values})
    else:
        labels = [_label(v) for v in values]
        where = {label: i for i, label in enumerate(labels)}
        x = [where[_label(r[axis])] for r in ok]
        positions = list(range(len(labels)))
        ax.set_xticks(positions, [label if len(label) <= 18 else label[:16] + ".." for label in labels],
                      rotation=30 if len(labels) > 3 else 0, ha="right" if len(labels) > 3 else "center")
    y = [float(r[figure]) for r in ok]
    group = _colour_axis(study, axis)
    groups = sorted({_label(r[group]) for r in ok}, key=[_label(v) for v in study.axes[group]].index) if group \
        else [None]
    for i, name in enumerate(groups):
        member = [group is None or _label(r[group]) == name for r in ok]
        gx = [xx for xx, m in zip(x, member) if m]
        gy = [yy for yy, m in zip(y, member) if m]
        colour = f"C{i % 10}"
        ax.plot(gx, gy, "o", alpha=0.5, color=colour, label=f"{group} = {name}" if group else "cases")
        medians = [(p, float(np.median([yy for xx, yy in zip(gx, gy) if xx == p]))) for p in positions if p in gx]
        if medians:
            ax.plot(*zip(*medians), "-", color=colour, label=None if group else "median")
    if numeric and len(positions) > 2 and positions[0] > 0 and positions[-1] / positions[0] > 20:
        ax.set_xscale("log")
    if numeric and len(positions) <= 12:  # ticks at the values studied
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xticks(positions, [f"{p:.3g}" for p in positions])
    ax.set_xlabel(axis)
    ax.set_ylabel(figure if len(figure) < 36 else "..." + figure[-33:])
    ax.grid(True, alpha=0.3)
    if ok:
        ax.legend(fontsize=7)
    failed = sum(1 for r in rows if r.get("status") != "ok")
    ax.set_title(f"{figure} by {axis}" + (f" ({failed} failed)" if failed else ""), fontsize=9)
    return png_bytes(fig)


def figure_map(study: Study, rows: list[dict], figure: str, x_axis: str, y_axis: str) -> bytes:
    """The median of the figure over the grid of two numeric axes (empty cells: no case ran there)."""
    xs, ys = sorted({float(v) for v in study.axes[x_axis]}), sorted({float(v) for v in study.axes[y_axis]})
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            cell = [_number(r.get(figure)) for r in rows if r.get("status") == "ok"
                    and _number(r.get(x_axis)) == xv and _number(r.get(y_axis)) == yv]
            cell = [c for c in cell if c is not None]
            if cell:
                grid[j, i] = float(np.median(cell))
    fig, ax = plt.subplots(figsize=(5.6, 4.2), layout="constrained")
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=figure if len(figure) < 36 else "..." + figure[-33:])
    ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys])
    for j in range(len(ys)):
        for i in range(len(xs)):
            if np.isfinite(grid[j, i]):
                ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=7, color="w")
    ax.set_xlabel(x_axis)
    ax.set_ylabel(y_axis)
    ax.set_title(f"median {figure}", fontsize=9)
    return png_bytes(fig)


def render_summary(study: Study, rows: list[dict], shortfalls: list[str]) -> str:
    e = html.escape
    ok = sum(1 for r in rows if r.get("status") == "ok")
    title = f"wtp sweep: {study.name}"
    parts = ["<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">", f"<title>{e(title)}</title>",
             f"<style>{CSS}</style>\n</head>\n<body>", f"<h1>{e(title)}</h1>",
             f"<p>{e(study.description)}</p>",
             f"<p>study {e(study.source)}; {len(study.cases)} cases ({study.sample}), {len(rows)} finished, {ok} ran, "
             f"{len(rows) - ok} failed; axes: {e(', '.join(study.axes) or 'none')}</p>"]
    if len(rows) < len(study.cases):
        parts.append(f'<div class="note">{len(study.cases) - len(rows)} cases have not run yet (interrupted): '
                     f'run the same command again to complete them.</div>')
    if study.expect:
        parts.append("<h2>Expectations</h2>")
        verdict = ("<span class=\"fail\">fell short</span>" if shortfalls else "<span class=\"pass\">held</span>")
        parts.append(f"<p>The study's [expect]: {verdict}</p>")
        parts.append("<ul>" + "".join(f"<li class=\"fail\">{e(s)}</li>" for s in shortfalls) + "</ul>")
    numeric = numeric_axes(study)
    varied = [axis for axis, values in study.axes.items() if len(values) > 1]
    for figure in study.figures:
        if not any(_number(r.get(figure)) is not None for r in rows):
            continue
        parts.append(f"<h2>{e(figure)}</h2>")
        if len(numeric) >= 2 and study.sample == "grid":
            parts.append(f'<img alt="{e(figure)} map" src="{data_uri(figure_map(study, rows, figure, *numeric[:2]))}">')
        for axis in varied:
            png = figure_by_axis(study, rows, figure, axis)
            parts.append(f'<img alt="{e(figure)} by {e(axis)}" src="{data_uri(png)}">')
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        parts.append("<h2>Failed cases</h2><table><tr><th>case</th><th>error</th></tr>")
        parts.extend(f"<tr><td>{e(r['case'])}</td><td>{e(str(r.get('error')))}</td></tr>" for r in failed)
        parts.append("</table>")
    names = [c for c in columns(study) if c not in ("wtp_version",)]
    parts.append("<h2>Cases</h2><table><tr>" + "".join(f"<th>{e(n)}</th>" for n in names) + "</tr>")
    for r in rows[:MAX_TABLE_ROWS]:
        parts.append("<tr>" + "".join(f"<td>{e(_cell(r.get(n)))}</td>" for n in names) + "</tr>")
    parts.append("</table>")
    if len(rows) > MAX_TABLE_ROWS:
        parts.append(f"<p>... {len(rows) - MAX_TABLE_ROWS} more rows in results.csv</p>")
    parts.append("</body>\n</html>\n")
    return "\n".join(parts)


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return ", ".join(_cell(v) for v in value)
    return str(value)


def write_summary(out: Path, study: Study, rows: list[dict], shortfalls: list[str]) -> Path:
    path = Path(out) / "summary.html"
    write_text_atomic(path, render_summary(study, rows, shortfalls))
    return path
