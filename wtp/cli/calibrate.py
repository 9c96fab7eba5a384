"""`wtp calibrate` on the terminal: check the options, calibrate, print the report, write the tool file."""

from __future__ import annotations

import math
from pathlib import Path

from wtp.calibration.excitation import MIN_DURATION_S
from wtp.calibration.session import CalibrationResult, calibrate
from wtp.calibration.summary import report_lines
from wtp.calibration.toolfile import write_tool_file
from wtp.errors import CalibrationError
from wtp.teach.outputs import prepare_user_output_file


def run_calibration_cli(tool_file: Path, out: Path, static: bool, seed: int, duration_s: float, method: str,
                        true_mass_scale: float, echo=print, replace: bool = False) -> CalibrationResult:
    """`wtp calibrate`: calibrate, print the report, write OUT atomically (an existing OUT only if `replace`)."""
    if not (math.isfinite(true_mass_scale) and true_mass_scale > 0):
        raise CalibrationError(f"--true-mass-scale must be a positive number, got {true_mass_scale!r}")
    if not (math.isfinite(duration_s) and MIN_DURATION_S <= duration_s <= 600):
        raise CalibrationError(f"--duration must be between {MIN_DURATION_S:g} and 600 s, got {duration_s!r}")
    if Path(out).is_dir():
        raise CalibrationError(f"--out {out}: is a folder; name the tool file to write")
    if (Path(out).exists() or Path(out).is_symlink()) and not replace:
        raise CalibrationError(f"--out {out}: exists; give --force to replace it")
    prepare_user_output_file(out, "--out")  # its folder made if missing, as export and urdf do
    result = calibrate(tool_file, static=static, seed=seed, duration_s=duration_s, method=method,
                       true_mass_scale=true_mass_scale)
    for line in report_lines(result):
        echo(line)
    path = write_tool_file(result, out)
    echo(f"  wrote {path}")
    return result
