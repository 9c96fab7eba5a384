"""`wtp export --format csv`: one row per trajectory sample, a header with the units.

Columns: `time [s]`, `joint1 position [rad]`..`joint7 position [rad]`, the velocities [rad/s] and the
accelerations [rad/s^2] in the same joint order. Numbers are Python's shortest exact form (`repr`),
so a reader gets back the very float64 that wtp computed.
"""

from __future__ import annotations

import numpy as np

from wtp.export.source import ExportSource
from wtp.names import JOINT_NAMES

QUANTITIES = (("position", "rad"), ("velocity", "rad/s"), ("acceleration", "rad/s^2"))


def csv_header() -> list[str]:
    """The column names, with units in brackets."""
    return ["time [s]"] + [f"{joint} {quantity} [{unit}]" for quantity, unit in QUANTITIES for joint in JOINT_NAMES]


def csv_text(source: ExportSource) -> str:
    """The whole CSV file (comma separated, '\\n' line ends)."""
    table = np.column_stack([source.time_s, source.q, source.qd, source.qdd])
    lines = [",".join(csv_header())]
    lines += [",".join(map(repr, row)) for row in table.tolist()]
    return "\n".join(lines) + "\n"
