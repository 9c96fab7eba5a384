"""The hand-guiding loop's stability margin, predicted at set-up from the tool, the motion estimate
and the admittance.

The loop, linearised about rest (gravity tared out, velocity products and the deadband left
out, which only remove gain): per tick the admittance's input low-pass (per axis of the wrench
at the TCP, exact ZOH) and its mass-damper (eq. 2, exact ZOH) turn the contact estimate into the
TCP twist v; the inversion integrates it into the reference (trapezoidal); the
joint servo (the identified `ServoModel`) follows it; the sensor reads the tool's inertial load
-M a; the compensation adds back M a_hat, so the admittance sees F_c = F_operator + M (a_hat - a).
M is the tool's 6x6 spatial inertia about the TCP. Every joint has the same servo and the same
filter, so in Cartesian coordinates each of the six components sees the same scalar estimator
transfer, and the six couple only through M. When a_hat overshoots a (the order-4 Kalman
filter above ~5 Hz), the tool looks like a negative mass M (1 - |H|) and the loop can ring.

`loop_margin` builds the closed loop's transition matrix (its columns: one tick applied to each
unit state) and reports its spectral radius, the least damped oscillatory pole, and the
inertia margin: the largest factor on the tool's M that keeps the loop stable (bisection).
With the command-based estimate the prediction assumes the servo model off by `SERVO_MODEL_ERROR`
(the true servo faster and slower), since a perfect model would cancel exactly.
The prediction is the hands-off loop's: the operator's hand is not in the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wtp.cell.sensor import EncoderParams
from wtp.control.admittance import AdmittanceParams, input_filter_discrete
from wtp.control.estimation import (DEFAULT_PROCESS_PSD, RESIDUAL_PROCESS_PSD, encoder_measurement_variance,
                                    steady_state_filter)
from wtp.control.servo_model import ServoModel
from wtp.model.tool import Tool

__all__ = ["LoopMargin", "POORLY_DAMPED", "SERVO_MODEL_ERROR", "loop_margin", "tool_inertia_at_tcp"]

SERVO_MODEL_ERROR = 0.01
"""Relative error of the servo model assumed for the command-based estimate (identifications on other
tools and seeds agree within 1 %, tests/test_servo_model.py)."""
POORLY_DAMPED = 0.1
"""Damping ratio below which an oscillatory closed-loop pole (above 2 Hz) counts as poorly damped."""
MARGIN_CAP = 100.0
"""Inertia margins are searched up to this factor (beyond: reported as this value)."""
_DYNAMIC_MOTIONS = ("kalman", "command", "reference")


@dataclass(frozen=True)
class LoopMargin:
    """The predicted loop: margin [-], spectral radius [-], least damped oscillatory pole [Hz, -], verdict."""

    inertia_margin: float
    spectral_radius: float
    frequency_hz: float | None
    damping_ratio: float | None
    verdict: str  # "stable", "poorly damped", "unstable"

    def advice(self, tool_name: str, motion: str) -> str | None:
        """One line for the operator when the loop is predicted unstable or poorly damped (None otherwise)."""
        if self.verdict == "stable":
            return None
        pole = (f", least damped pole {self.frequency_hz:.0f} Hz at damping {self.damping_ratio:.2f}"
                if self.frequency_hz is not None else "")
        change = ('use the command-based motion estimate (motion = "command")' if motion != "command" else
                  "raise [admittance] mass on the rotational axes or check the tool file's inertia")
        return (f"tool {tool_name}: the hand-guiding loop is predicted {self.verdict} with {motion} motion "
                f"(inertia margin {self.inertia_margin:.2f}x{pole}); {change}")

    def as_dict(self) -> dict:
        return {"inertia_margin": self.inertia_margin, "spectral_radius": self.spectral_radius,
                "frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio, "verdict": self.verdict}


def tool_inertia_at_tcp(tool: Tool) -> np.ndarray:
    """The tool's 6x6 spatial inertia [kg, kg m, kg m^2] about the TCP, sensor axes, order (linear, angular):
    the inertial wrench about the TCP is M [a_tcp; alpha] (velocity terms left out)."""
    m = tool.mass_kg
    c = tool.com_sensor_m - tool.tcp_sensor_position_m
    C = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * C
    M[3:, :3] = m * C
    M[3:, 3:] = tool.inertia_com_sensor_kgm2 - m * C @ C
    return M


def loop_margin(tool: Tool, admittance: AdmittanceParams, motion: str, compensation: str, dt: float,
                servo: ServoModel, encoder: EncoderParams | None = None) -> LoopMargin | None:
    """The predicted margin of the hand-guiding loop (module docstring) for these settings.

    None unless the compensation is full with a dynamic motion estimate: the check is about the
    inertial term fed back. (Without it the same linear model calls heavy tools unstable through the
    servo's lag, which the simulated cell does not show: its inversion's acceleration limit bounds it.)
    """
    M = tool_inertia_at_tcp(tool)
    if compensation != "full" or motion not in _DYNAMIC_MOTIONS:
        return None
    truths = [servo] if motion != "command" else [
        ServoModel(servo.natural_hz * (1 + s), servo.damping_ratio * (1 + s)) for s in (-SERVO_MODEL_ERROR, SERVO_MODEL_ERROR)]
    worst = None
    for truth in truths:
        A0, A1 = _transition_parts(M, admittance, motion, dt, truth, servo, encoder)
        margin = _inertia_margin(lambda scale: _spectral_radius(A0 + scale * A1))
        assessed = _assess(A0 + A1, margin, dt)
        if worst is None or (assessed.inertia_margin, -assessed.spectral_radius) < (worst.inertia_margin, -worst.spectral_radius):
            worst = assessed
    return worst


def _inertia_margin(radius) -> float:
    """The largest factor on the tool's inertia with radius(factor) < 1 (bisection in log scale, 1 %)."""
    if radius(MARGIN_CAP) < 1.0:
        return MARGIN_CAP
    lo, hi = 1e-3, MARGIN_CAP
    if radius(lo) >= 1.0:
        return 0.0
    while hi / lo > 1.01:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    return lo


def _moving_poles(A: np.ndarray) -> np.ndarray:
    """The eigenvalues without the neutral ones at 1: a shift of every position (the admittance has no
    spring, the filters are shift-invariant) is a pole at exactly 1 that is no instability."""
    eig = np.linalg.eigvals(A)
    return eig[np.abs(eig - 1.0) > 1e-6]


def _spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(_moving_poles(A))))


def _assess(A: np.ndarray, margin: float, dt: float = 0.002) -> LoopMargin:
    eig = _moving_poles(A)
    radius = float(np.max(np.abs(eig)))
    worst_f, worst_z = None, None
    for lam in eig:
        if abs(lam) < 1e-9 or abs(lam.imag) < 1e-9:
            continue
        s = np.log(lam) / dt
        f = abs(s.imag) / (2 * math.pi)
        if f < 2.0:
            continue
        zeta = float(-s.real / abs(s))
        if worst_z is None or zeta < worst_z:
            worst_f, worst_z = float(f), zeta
    if radius >= 1.0 or margin < 1.0:
        verdict = "unstable"
    elif (worst_z is not None and worst_z < POORLY_DAMPED) or margin < 1.5:
        verdict = "poorly damped"
    else:
        verdict = "stable"
    return LoopMargin(inertia_margin=float(margin), spectral_radius=radius, frequency_hz=worst_f,
                      damping_ratio=worst_z, verdict=verdict)


def _transition_parts(M: np.ndarray, admittance: AdmittanceParams, motion: str, dt: float, truth: ServoModel,
                      model: ServoModel, encoder: EncoderParams | None) -> tuple[np.ndarray, np.ndarray]:
    """The closed loop's one-tick transition A0 + A1 (module docstring), built column by column; the
    tool's inertia enters linearly, so scaling it by s gives A0 + s A1."""
    decay = np.exp(-dt * admittance.damping / admittance.mass)
    gain = (1.0 - decay) / admittance.damping
    Phi_f, Gamma_f = input_filter_discrete(admittance.input_filter_hz, dt)
    Phi_t, Gamma_t = truth.discrete(dt)
    Phi_m, Gamma_m = model.discrete(dt)
    variance = encoder_measurement_variance(encoder or EncoderParams())
    psd = RESIDUAL_PROCESS_PSD if motion == "command" else DEFAULT_PROCESS_PSD
    T, _, _ = steady_state_filter(dt, psd, variance)
    A_f, B_f = T[:, :4], T[:, 4]
    base = 8  # v, v_prev, x_ref, x_ref_prev, x, x', filter y, y'
    blocks = base + (4 if motion == "kalman" else 6 if motion == "command" else 0)  # groups of 6 states
    n = 6 * blocks

    def tick(state: np.ndarray) -> np.ndarray:
        v, v_prev, xr, xr_prev, xs, xds, y, yd = state[:48].reshape(8, 6)
        rest = state[48:].reshape(-1, 6)
        out = np.zeros_like(state)
        if motion == "kalman":
            z = A_f @ rest + np.outer(B_f, xs)
            a_hat = z[2]
            out[48:] = z.ravel()
        elif motion == "command":
            m, md, z = rest[0], rest[1], rest[2:]
            knots = np.stack([xr_prev, v_prev, xr, v])
            m_new = Phi_m[0, 0] * m + Phi_m[0, 1] * md + Gamma_m[0] @ knots
            md_new = Phi_m[1, 0] * m + Phi_m[1, 1] * md + Gamma_m[1] @ knots
            z = A_f @ z + np.outer(B_f, xs - m_new)
            a_hat = model.acceleration(m_new, md_new, xr) + z[2]
            out[48:] = np.concatenate([m_new, md_new, z.ravel()])
        elif motion == "reference":
            a_hat = (v - v_prev) / dt
        else:
            a_hat = np.zeros(6)
        a = truth.acceleration(xs, xds, xr)
        F = M @ (a_hat - a)  # the low-pass acts on it per axis at the TCP
        y_new = Phi_f[:, 0, 0] * y + Phi_f[:, 0, 1] * yd + Gamma_f[:, 0] * F
        yd_new = Phi_f[:, 1, 0] * y + Phi_f[:, 1, 1] * yd + Gamma_f[:, 1] * F
        v_new = decay * v + gain * y_new
        xr_new = xr + 0.5 * dt * (v + v_new)
        knots = np.stack([xr, v, xr_new, v_new])
        xs_new = Phi_t[0, 0] * xs + Phi_t[0, 1] * xds + Gamma_t[0] @ knots
        xds_new = Phi_t[1, 0] * xs + Phi_t[1, 1] * xds + Gamma_t[1] @ knots
        out[:48] = np.concatenate([v_new, v, xr_new, xr, xs_new, xds_new, y_new, yd_new])
        return out

    A = np.column_stack([tick(e) for e in np.eye(n)])
    M = np.zeros_like(M)
    A0 = np.column_stack([tick(e) for e in np.eye(n)])
    return A0, A - A0
