"""`wtp urdf`: the cell (arm, sensor, tool) as a URDF generated from the model wtp simulates."""

from __future__ import annotations

from pathlib import Path

from wtp.errors import WtpError
from wtp.teach.outputs import prepare_user_output_file
from wtp.model.tool import load_tool
from wtp.model.urdf import write_cell_urdf


def run_urdf(out: Path, tool: Path | None) -> Path:
    """Generate and write the URDF (its folder created if missing); a WtpError names the file and the problem."""
    loaded = load_tool(tool) if tool is not None else None
    out = prepare_user_output_file(out)
    try:
        write_cell_urdf(out, loaded)
    except OSError as error:
        raise WtpError(f"{out}: cannot write: {error.strerror or error}") from None
    return out
