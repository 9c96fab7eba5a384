"""The identified tool as a format-1 tool file (tools/README.md), written with tomli-w, atomically."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import tomli_w

from wtp.calibration.session import CalibrationResult
from wtp.calibration.summary import summary_lines
from wtp.errors import CalibrationError
from wtp.files import write_text_atomic

__all__ = ["tool_file_dict", "write_tool_file"]


def _identified_parameters(result: CalibrationResult) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], COM (3,) tool frame [m], inertia about the COM (3, 3) tool axes [kg m^2])."""
    tool, estimate = result.file_tool, result.estimate
    R, p = np.asarray(tool.mount_rotation), np.asarray(tool.mount_position_m)
    com_tool = R.T @ (estimate.com_sensor_m - p)
    if result.static:
        inertia_tool = np.asarray(tool.inertia_com_kgm2)
    else:
        inertia_tool = R.T @ estimate.inertia_com_sensor_kgm2 @ R
    return estimate.mass_kg, com_tool, 0.5 * (inertia_tool + inertia_tool.T)


def tool_file_dict(result: CalibrationResult) -> dict:
    """The identified tool as a format-1 tool-file structure: the input's keys, the estimate's
    mass, COM and inertia (tool frame, via the mount transform), its 3-sigma `[uncertainty]`."""
    raw = result.raw_file
    mass, com, inertia = _identified_parameters(result)
    mass = _within_payload(mass, float(result.uncertainty.mass_kg))
    how = ("static poses, inertia kept from the file" if result.static else
           f"dynamic excitation, {'least squares' if result.method == 'ls' else 'total least squares'}")
    description = (f"{raw.get('description', '')} | identified by wtp calibrate ({how}; "
                   f"condition number {result.conditioning.condition_number:.1f}) from {result.source}").lstrip(" |")
    out = {"format": 1, "name": raw["name"], "description": description, "mass_kg": mass, "com_m": list(com),
           "inertia": {"about_com_kgm2": [list(row) for row in inertia]}}
    for key in ("mount", "tcp", "grasp"):
        out[key] = raw[key]
    u = result.uncertainty
    out["uncertainty"] = {"mass_kg": float(u.mass_kg), "com_m": [float(v) for v in u.com_m],
                          "inertia_kgm2": [float(v) for v in u.inertia_kgm2]}
    return out


def _within_payload(mass_kg: float, uncertainty_kg: float) -> float:
    """The mass to write: a tool at the rated payload (the zoo's heavy gripper) is often estimated a few grams
    above it; within the estimate's 3-sigma uncertainty that is the payload (a file above it would not load).
    Farther above, the tool is too heavy for the arm: a CalibrationError, nothing written."""
    from wtp.model.tool import RATED_PAYLOAD_KG

    if mass_kg <= RATED_PAYLOAD_KG:
        return mass_kg
    if mass_kg <= RATED_PAYLOAD_KG + uncertainty_kg:
        return RATED_PAYLOAD_KG
    raise CalibrationError(f"the identified mass, {mass_kg:.6g} kg (3 sigma {uncertainty_kg:.3g} kg), is above the "
                           f"LWR 4+'s rated payload of {RATED_PAYLOAD_KG:g} kg: the tool is too heavy for the arm; "
                           f"no tool file written")


def _plain(value):
    """A tomli-w-ready copy: numpy numbers and arrays to Python ones; a non-finite number is an error."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise CalibrationError(f"cannot write a non-finite number ({float(value)}) to a tool file")
        return float(value)
    if isinstance(value, str):
        return value
    raise CalibrationError(f"cannot write {type(value).__name__} to a tool file")


def _toml_text(data: dict, header: list[str]) -> str:
    return "".join(f"# {line}\n" for line in header) + tomli_w.dumps(_plain(data))


def write_tool_file(result: CalibrationResult, out: str | Path) -> Path:
    """Writes the identified tool file atomically (a temporary file, checked by `load_tool`, renamed to OUT)."""
    from wtp.model.tool import load_tool

    out = Path(out)
    header = [f"Identified by `wtp calibrate` from {result.source}.",
              *(f"{line}" for line in summary_lines(result))]
    try:
        data = tool_file_dict(result)
    except CalibrationError as error:
        raise CalibrationError(f"{out}: {error}") from None
    estimated, written = _identified_parameters(result)[0], data["mass_kg"]
    if written != estimated:
        header.append(f"mass estimated {estimated:.6g} kg, above the rated payload by less than its uncertainty: "
                      f"written as {written:g} kg")
    write_text_atomic(out, _toml_text(data, header), check=load_tool)
    return out
