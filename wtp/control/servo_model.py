"""A model of the joint position servo's response, for motion estimation from the known command.

The arm's joint position controller (the industrial inner loop) is modelled per joint as a
second-order system driven by the reference it interpolates between the control ticks:

    q'' = omega_n^2 (u(t) - q) - 2 zeta omega_n q',   omega_n = 2 pi natural_hz,

u(t) the cubic Hermite curve through the reference samples (q_ref, qd_ref) of consecutive
ticks. The parameters are identified from data (`identify_servo`: the measured joint positions
against the commanded references, a least-squares fit), never read from the simulator; the
identified model of the shipped cell is `robots/lwr4plus/servo.toml`.

Per tick the model advances exactly (matrix exponential of the system with the cubic input):
x_{k+1} = Phi x_k + Gamma [q_ref_k, qd_ref_k, q_ref_{k+1}, qd_ref_{k+1}] for x = [q, q'], and
its acceleration at the tick's end follows from the equation above. Units: [rad], [rad/s],
[rad/s^2], [s], [Hz].
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from wtp.config import check_keys, read_array, require
from wtp.errors import ConfigError, WtpError
from wtp.files import read_input_text
from wtp.paths import LWR_DIR

__all__ = ["SERVO_MODEL_FILE", "ServoModel", "identify_servo", "load_servo_model", "simulate_servo"]

SERVO_MODEL_FILE = LWR_DIR / "servo.toml"


@dataclass(frozen=True)
class ServoModel:
    """The servo's identified response per joint: natural frequency [Hz] and damping ratio."""

    natural_hz: float
    damping_ratio: float

    def __post_init__(self):
        for name in ("natural_hz", "damping_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError("servo", name, f"must be a positive number, got {value!r}")

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.natural_hz

    def discrete(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi (2, 2), Gamma (2, 4)) of one tick of dt [s] (module docstring)."""
        w, z = self.omega, self.damping_ratio
        # state [q, q', u, u', u'', u'''] over the tick, u a cubic (u'''' = 0)
        A = np.zeros((6, 6))
        A[0, 1] = 1.0
        A[1, 0], A[1, 1], A[1, 2] = -w * w, -2.0 * z * w, w * w
        A[2, 3] = A[3, 4] = A[4, 5] = 1.0
        E = expm(A * dt)
        # u, u', u'', u''' at the tick's start from the Hermite knots (q0, v0, q1, v1)
        T = dt
        H = np.array([[1.0, 0.0, 0.0, 0.0],
                      [0.0, 1.0, 0.0, 0.0],
                      [-6.0 / T**2, -4.0 / T, 6.0 / T**2, -2.0 / T],
                      [12.0 / T**3, 6.0 / T**2, -12.0 / T**3, 6.0 / T**2]])
        return E[:2, :2].copy(), E[:2, 2:] @ H

    def acceleration(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """The model's joint acceleration [rad/s^2] at state (q, qd) with the reference at q_ref."""
        w = self.omega
        return w * w * (q_ref - q) - 2.0 * self.damping_ratio * w * qd


def load_servo_model(path: str | Path = SERVO_MODEL_FILE) -> ServoModel:
    """The identified servo model from its TOML file (keys natural_hz, damping_ratio)."""
    path = Path(path)
    try:
        data = tomllib.loads(read_input_text(path))
    except ConfigError as error:
        raise ConfigError(str(path), "", f"cannot read the servo model: {error.problem}") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(str(path), "", f"cannot read the servo model: {error}") from None
    check_keys(data, ("natural_hz", "damping_ratio", "identified"), str(path), "")
    try:
        return ServoModel(*(float(read_array(require(data, k, str(path), ""), (), str(path), k))
                            for k in ("natural_hz", "damping_ratio")))
    except ConfigError as error:
        raise ConfigError(str(path), error.key, error.problem) from None


def simulate_servo(model: ServoModel, dt: float, q_ref: np.ndarray, qd_ref: np.ndarray,
                   q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's (q, qd, qdd) at every tick for the references (n, joints) sent tick by tick.

    Row k of the result is the tick's end that row k of the reference was sent for (row 0: at
    rest at q0, default q_ref[0]); the knots of tick k are rows k-1 and k.
    """
    q_ref, qd_ref = np.atleast_2d(q_ref), np.atleast_2d(qd_ref)
    Phi, Gamma = model.discrete(dt)
    n = q_ref.shape[0]
    q, qd = np.zeros_like(q_ref), np.zeros_like(q_ref)
    q[0] = q_ref[0] if q0 is None else q0
    for k in range(1, n):
        knots = np.stack([q_ref[k - 1], qd_ref[k - 1], q_ref[k], qd_ref[k]])
        q[k] = Phi[0, 0] * q[k - 1] + Phi[0, 1] * qd[k - 1] + Gamma[0] @ knots
        qd[k] = Phi[1, 0] * q[k - 1] + Phi[1, 1] * qd[k - 1] + Gamma[1] @ knots
    return q, qd, model.acceleration(q, qd, q_ref)


def identify_servo(dt: float, q_ref: np.ndarray, qd_ref: np.ndarray, q_measured: np.ndarray,
                   initial: ServoModel = ServoModel(30.0, 1.0)) -> tuple[ServoModel, float]:
    """Least-squares fit of the model to measured joint positions under known references.

    Args:
        dt: control period [s].
        q_ref, qd_ref: (n, joints) the references sent, row k for the end of tick k [rad, rad/s].
        q_measured: (n, joints) the encoders at the end of each tick [rad].
        initial: the fit's starting point.

    Returns:
        The identified model and the RMS position residual [rad].
    """
    q_ref, qd_ref, q_measured = (np.asarray(x, dtype=float) for x in (q_ref, qd_ref, q_measured))
    if not (q_ref.shape == qd_ref.shape == q_measured.shape and q_ref.ndim == 2 and q_ref.shape[0] >= 50):
        raise WtpError(f"identify_servo: need matching (n >= 50, joints) arrays, got {q_ref.shape}, "
                       f"{qd_ref.shape}, {q_measured.shape}")

    from scipy.optimize import least_squares  # ~0.3 s to import: only where a servo is identified, not in a report

    def residual(x):
        q, _, _ = simulate_servo(ServoModel(float(x[0]), float(x[1])), dt, q_ref, qd_ref, q_measured[0])
        return (q - q_measured).ravel()

    fit = least_squares(residual, [initial.natural_hz, initial.damping_ratio], bounds=([1.0, 0.05], [500.0, 5.0]),
                        x_scale=[10.0, 0.1])
    model = ServoModel(float(fit.x[0]), float(fit.x[1]))
    return model, float(np.sqrt(np.mean(fit.fun ** 2)))
