"""The estimator and the compensator run offline over a recorded test motion (wtp.cell.motions), against its truth."""

from __future__ import annotations

import numpy as np

from wtp.cell.motions import Recording
from wtp.control.compensation import Compensator
from wtp.control.estimation import KalmanMotionEstimator, ReferenceMotion
from wtp.model.robot import Kinematics
from wtp.model.tool import Tool

__all__ = ["replay_compensation"]


def replay_compensation(recording: Recording, tool: Tool, mode: str, source: str,
                        estimator=None, kinematics=None) -> np.ndarray:
    """Contact-wrench error F_c_unthresholded - operator_S (rows: ticks after the rest) [N, N m].

    The compensator is tared with the mean reading over the rest (mode none gets the sensor's
    bias without the tool instead). `source`: "truth", "reference" (the commanded motion) or
    "kalman" (`estimator`, a KalmanMotionEstimator, or a default one; its outputs describe
    the instant `estimator.delay_ticks` ago and are paired with that instant's reading).
    """
    rest = recording.rest_ticks
    comp = Compensator.for_tool(tool, mode, f_min=np.zeros(6), sensor_bias=recording.sensor_bias[rest - 1])
    comp.zero(recording.reading[:rest].mean(axis=0), recording.g_S[rest - 1])
    delay = 0
    if source == "kalman":
        estimator = estimator or KalmanMotionEstimator(kinematics or Kinematics(tool), recording.dt)
        estimator.reset(recording.q_measured[0])
        delay = estimator.delay_ticks
    elif source == "reference":
        estimator = ReferenceMotion(kinematics or Kinematics(tool))
    elif source != "truth":
        raise ValueError(f"source must be truth, reference or kalman, got {source!r}")
    errors = np.zeros((len(recording.reading) - rest, 6))
    for k in range(len(recording.reading)):
        if source == "kalman":
            estimator.update(recording.q_measured[k])
        elif source == "reference":
            estimator.update(recording.q_ref[k], recording.qd_ref[k], recording.qdd_ref[k])
        j = k - delay
        if j < rest:
            continue
        if source == "truth":
            a, alpha, omega, g = recording.a_S[j], recording.alpha_S[j], recording.omega_S[j], recording.g_S[j]
        else:
            a, alpha, omega, g = estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S
        comp.update(recording.reading[j], a, alpha, omega, g)
        np.subtract(comp.F_c_unthresholded, recording.operator_S[j], out=errors[j - rest])
    return errors
