"""The controller's estimators run offline over recorded ticks.

- `session_motion`: the sensor frame's motion at every tick of a teach recording, as the session's own
  motion source estimated it (the report's offline re-run, wtp.report.compensation);
- `replay_compensation`: the estimator and the compensator over a recorded test motion
  (wtp.cell.motions), against its truth.
"""

from __future__ import annotations

import numpy as np

from wtp.cell.motions import Recording
from wtp.cell.sensor import EncoderParams
from wtp.control.compensation import Compensator
from wtp.control.estimation import CommandedMotionEstimator, KalmanMotionEstimator, ReferenceMotion
from wtp.control.servo_model import ServoModel, load_servo_model
from wtp.model.robot import Kinematics
from wtp.model.tool import Tool

__all__ = ["replay_compensation", "session_motion"]


def session_motion(kinematics: Kinematics, dt: float, motion: str, q_measured: np.ndarray,
                   q_reference: np.ndarray | None = None, qd_reference: np.ndarray | None = None,
                   encoder: EncoderParams | None = None, servo: ServoModel | None = None
                   ) -> tuple[str, dict[str, np.ndarray]]:
    """The sensor frame's motion at every tick of a session, by the estimator its controller ran.

    Rows are the session's ticks from its first (the controller's start): `q_measured` (N, 7) the
    encoders [rad]; `q_reference`, `qd_reference` (N, 7) the reference the servo tracked for each
    tick's instant [rad, rad/s] (teach.mcap's /joint_reference; its first row is where the
    controller started, at rest). `motion` is the session's source (ControllerParams.motion):

    - "command": `CommandedMotionEstimator` (the identified servo model, default
      robots/lwr4plus/servo.toml as the controller loads it, plus the residual's Kalman filter),
      started at rest at the first reference, fed tick by tick as `Controller.step` feeds it;
    - "reference": `ReferenceMotion` of the references, qdd_ref their difference over dt as
      `Controller.step` forms it (zero velocity before the first tick);
    - "kalman", or either of the above without references (None, not of q_measured's shape, or
      not finite): `KalmanMotionEstimator` on the encoders (Pinocchio and numpy: one pass does not
      pay for loading the kernels).

    Returns the source used and a, alpha, omega, g (N, 3) in sensor axes [m/s^2, rad/s^2, rad/s, m/s^2].
    """
    q_measured = np.asarray(q_measured, dtype=float)
    n = q_measured.shape[0]
    out = {name: np.zeros((n, 3)) for name in ("a", "alpha", "omega", "g")}
    a, alpha, omega, g = out["a"], out["alpha"], out["omega"], out["g"]
    references = (q_reference is not None and qd_reference is not None and n > 0
                  and np.shape(q_reference) == np.shape(qd_reference) == q_measured.shape
                  and bool(np.all(np.isfinite(q_reference)) and np.all(np.isfinite(qd_reference))))
    source = motion if motion in ("command", "reference") and references else "kalman"
    if source == "kalman":
        estimator = KalmanMotionEstimator(kinematics, dt, encoder, compiled=False)
        if n:
            estimator.reset(q_measured[0])
    else:
        q_ref, qd_ref = np.asarray(q_reference, dtype=float), np.asarray(qd_reference, dtype=float)
        if source == "command":
            estimator = CommandedMotionEstimator(kinematics, dt, servo or load_servo_model(), encoder)
        else:
            estimator = ReferenceMotion(kinematics)
            qdd_ref = np.diff(qd_ref, axis=0, prepend=np.zeros((1, qd_ref.shape[1]))) / dt
        estimator.reset(q_ref[0])
    for k in range(n):
        if source == "command":
            estimator.update(q_measured[k], q_ref[k], qd_ref[k])
        elif source == "reference":
            estimator.update(q_ref[k], qd_ref[k], qdd_ref[k])
        else:
            estimator.update(q_measured[k])
        a[k], alpha[k], omega[k], g[k] = estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S
    return source, out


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
