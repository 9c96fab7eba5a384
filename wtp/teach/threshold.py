"""The adaptive threshold's dead band (eq. 11-12) made visible: at the start pose (a set-up warning) and over the
session (teach.json `threshold_force_N`, `threshold_torque_Nm`).

A push is felt only where it exceeds F_th = |V dphi| + F_min on a sensor axis. With the tool's `[uncertainty]`
bounds (tools/README.md's defaults where the file has none: 5 % of the mass) a heavy tool's threshold is several
newtons along the axes gravity loads: a 7 kg tool without the table swallows every push below about 4.2 N
(0.05 x 7 kg x 9.81 m/s^2 + 0.75 N), which nothing said before.
"""

from __future__ import annotations

import tomllib
from typing import TYPE_CHECKING

import numpy as np

from wtp.control.compensation import CompensationMode, parameter_uncertainty, regressor, threshold

if TYPE_CHECKING:
    from wtp.model.robot import Kinematics
    from wtp.model.tool import Tool

__all__ = ["EASY_PUSH_N", "dead_band_warning", "start_threshold", "threshold_figures"]

EASY_PUSH_N = 2.0
"""A push a hand makes without effort [N]: the fingertip nudge that places a tool the last millimetres. With a
threshold above it on some axis such a push along that axis moves nothing. (At rest at home, probe 9's 5-7 kg
tools without [uncertainty] have 3.3-4.2 N on the axis gravity loads and moved 0.0-0.5 mm under 2 N and 3 N
pushes; with the bounds `wtp calibrate` wrote, 0.76-0.77 N, F_min nearly alone, and the same pushes passed 1.0-1.1
and 2.0 N; a 0.3 kg tool with the default bounds has 0.89 N.)"""

_GRAVITY_W = np.array([0.0, 0.0, -9.81])
_AXES = ("x", "y", "z")


def start_threshold(tool: Tool, kinematics: Kinematics, q: np.ndarray, mode: str, adaptive: bool,
                    f_min: np.ndarray) -> np.ndarray:
    """F_th (6,) [N, N m] the controller applies with the arm at rest at q [rad]: |V(0, 0, 0, g) dphi| + F_min
    in modes static and full with the adaptive threshold, F_min alone otherwise (as wtp.control.compensation)."""
    f_min = np.asarray(f_min, dtype=float)
    if not adaptive or CompensationMode(mode) not in (CompensationMode.STATIC, CompensationMode.FULL):
        return f_min.copy()
    R_world_sensor = kinematics.frame_pose(np.asarray(q, dtype=float), "ft_sensor")[0]
    g_sensor = R_world_sensor.T @ _GRAVITY_W
    zero = np.zeros(3)
    return threshold(regressor(zero, zero, zero, g_sensor), parameter_uncertainty(tool), f_min)


def dead_band_warning(tool: Tool, kinematics: Kinematics, q: np.ndarray, mode: str, adaptive: bool,
                      f_min: np.ndarray) -> str | None:
    """One line when the threshold at the start pose exceeds EASY_PUSH_N on a force axis because of the tool's
    uncertainty bounds (not when the floor F_min the program set is above it there: that is its choice, and a
    calibration would not lower it); None otherwise."""
    f_min = np.asarray(f_min, dtype=float)
    th = start_threshold(tool, kinematics, q, mode, adaptive, f_min)
    from_bounds = th[:3] - f_min[:3]
    # an axis whose floor the program set above the easy push is its choice (a calibration would not lower it)
    candidates = np.where(f_min[:3] <= EASY_PUSH_N, th[:3], -np.inf)
    axis = int(np.argmax(candidates))
    if candidates[axis] <= EASY_PUSH_N:
        return None
    bounds = ("the default bounds of a file without [uncertainty], 5 % of the mass (tools/README.md)"
              if _has_no_uncertainty_table(tool) else "its [uncertainty] bounds")
    return (f"{tool.source}: uncertainty: the adaptive threshold at the start pose is {th[axis]:.1f} N along the "
            f"sensor's {_AXES[axis]} axis ({from_bounds[axis]:.1f} N from {bounds}, + f_min {f_min[axis]:g} N): a "
            f"push below it along that axis moves nothing (teach.json threshold_force_N: the session's); `wtp "
            f"calibrate {tool.source} --out FILE` writes tighter [uncertainty] bounds, which let 1-2 N of a 2-3 N "
            f"push through")


def _has_no_uncertainty_table(tool: Tool) -> bool:
    if tool.text is None:
        return False
    try:
        return "uncertainty" not in tomllib.loads(tool.text)
    except tomllib.TOMLDecodeError:  # it loaded once: not expected
        return False


def threshold_figures(thresholds: np.ndarray, controlling: np.ndarray) -> dict:
    """teach.json's `threshold_force_N` and `threshold_torque_Nm`: over the ticks the controller ran (after the
    tare), the median and the max of the threshold's largest force [N] (torque [N m]) component, sensor axes: a
    push along that axis below it moved nothing. Nulls when the controller never ran."""
    th = np.asarray(thresholds, dtype=float)[np.asarray(controlling, dtype=bool)]
    out = {}
    for key, columns in (("threshold_force_N", slice(0, 3)), ("threshold_torque_Nm", slice(3, 6))):
        largest = th[:, columns].max(axis=1) if th.shape[0] else np.zeros(0)
        out[key] = {"median": float(np.median(largest)) if largest.size else None,
                    "max": float(np.max(largest)) if largest.size else None}
    return out
