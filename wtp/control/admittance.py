"""Admittance (paper eq. 2) on SE(3): Lambda_d xdd + D_d xd = F_c, one mass-damper per axis.

Control point: the TCP. Input: the contact wrench F_c (operator's wrench on the tool at the
ft_sensor origin, in sensor axes), moved to the TCP and expressed in world axes. Output: the
TCP's reference twist [v; omega] in world axes [m/s, rad/s], which the kinematic inversion turns
into joint motion; the reference pose is the forward kinematics of the reference joints, so
there is no separate pose integral to drift.

Input shaping (optional, off by default): before the mass-damper, the wrench goes through a
2nd-order Butterworth low-pass per axis (`input_filter_hz`, 0: none on that axis). The sensor's white noise would otherwise
reach the TCP up to the light admittance's corner D / Lambda (200 rad/s, 32 Hz, with the paper's
values) and shake it at 8-32 Hz, where no operator commands anything; below the cutoff the
operator feels the paper's Lambda_d and D_d in amplitude, with a lag of about
sqrt(2) / (2 pi f_c) (the filter's group delay). Measured figures and why it is not the default:
wtp/control/estimation.md ("Vibration from the sensor's noise: the admittance's input filter").

Discretisation: exact for a wrench held over the control period (zero-order hold), for the
filter and for the mass-damper: per axis v+ = e^(-dt/tau) v + (1 - e^(-dt/tau)) F / D,
tau = Lambda / D, stable for every dt. The velocity the arm actually took (after speed caps,
limits, IK) is fed back with `accept`, so that a capped motion does not wind up; per axis no more than was
asked and never against it: the limits' own motion (a recede, a held joint's neighbours swinging through their
singularity) taken up as the state would be carried on by the mass-damper, hands off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg import expm

from wtp.config import param_vector
from wtp.control.compensation import _soft_threshold
from wtp.errors import ConfigError
from wtp.jit import checked, kernel, prepare

PAPER_MASS = (0.3, 0.3, 0.3, 0.005, 0.005, 0.005)
PAPER_DAMPING = (60.0, 60.0, 60.0, 0.2, 0.2, 0.2)
MASS_MAX = (1000.0,) * 3 + (100.0,) * 3
"""Beyond these [kg, kg m^2] the arm would not move under a hand's push: a typo, refused."""
DAMPING_MAX = (1e5,) * 3 + (1e4,) * 3
"""Beyond these [N s/m, N m s/rad] a 40 N push moves the TCP less than half a millimetre a second: refused."""
INPUT_FILTER_HZ = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
"""Default cutoffs [Hz] of the input low-pass (x, y, z, rx, ry, rz; 0: no filter on that axis): none. 3 Hz on
x, y, z brings a light tool's guided vibration to static compensation's on gentle and precise guiding, but
makes brisk guiding ring more (wtp/control/estimation.md); the moments are best left unfiltered."""
MIN_FILTER_HZ = 0.5
"""A lower cutoff [Hz] lags the push by 0.45 s or more: the arm would barely follow a hand (a typo, refused)."""
FILTER_DAMPING = math.sqrt(0.5)
"""Damping ratio of the input low-pass (Butterworth)."""


@dataclass(frozen=True)
class AdmittanceParams:
    """Lambda_d [kg, kg m^2] and D_d [N s/m, N m s/rad] per axis (x, y, z, rx, ry, rz), the paper's by default;
    the input low-pass's cutoff per axis [Hz] (0: none)."""

    mass: np.ndarray = field(default_factory=lambda: np.array(PAPER_MASS))
    damping: np.ndarray = field(default_factory=lambda: np.array(PAPER_DAMPING))
    input_filter_hz: np.ndarray = field(default_factory=lambda: np.array(INPUT_FILTER_HZ))

    def __post_init__(self):
        for name, high, units in (("mass", MASS_MAX, "kg, kg m^2"), ("damping", DAMPING_MAX, "N s/m, N m s/rad")):
            value = param_vector("admittance", name, getattr(self, name), 6)
            if np.any(value <= 0) or np.any(value > high):
                raise ConfigError("admittance", name, f"expected 6 numbers in (0, {high[0]:g}] for x, y, z and "
                                  f"(0, {high[3]:g}] for rx, ry, rz [{units}], got {value.tolist()}")
            object.__setattr__(self, name, value)
        cutoff = param_vector("admittance", "input_filter_hz", self.input_filter_hz, 6)
        if np.any(cutoff < 0) or np.any(cutoff > MAX_FILTER_HZ) or np.any((cutoff > 0) & (cutoff < MIN_FILTER_HZ)):
            raise ConfigError("admittance", "input_filter_hz", f"expected 6 numbers, each 0 (no filter) or in "
                              f"[{MIN_FILTER_HZ:g}, {MAX_FILTER_HZ:g}] Hz, got {cutoff.tolist()}")
        object.__setattr__(self, "input_filter_hz", cutoff)


MAX_FILTER_HZ = 200.0
"""Highest cutoff accepted [Hz] (beyond the 250 Hz Nyquist frequency of the 2 ms tick a filter means nothing)."""


def input_filter_discrete(cutoff_hz: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (6, 2, 2), Gamma (6, 2)): one exact ZOH tick of the input low-pass per axis, state [y, y'];
    an axis with cutoff 0 passes its input through (y+ = u)."""
    Phi, Gamma = np.zeros((6, 2, 2)), np.zeros((6, 2))
    for i, f in enumerate(np.asarray(cutoff_hz, dtype=float)):
        if f <= 0.0:
            Gamma[i, 0] = 1.0
            continue
        w = 2.0 * math.pi * f
        A = np.zeros((3, 3))
        A[0, 1] = 1.0
        A[1, 0], A[1, 1], A[1, 2] = -w * w, -2.0 * FILTER_DAMPING * w, w * w
        E = expm(A * dt)
        Phi[i], Gamma[i] = E[:2, :2], E[:2, 2]
    return Phi, Gamma


class Admittance:
    """The mass-damper at the TCP; `update` fills and returns `twist` (a reused buffer)."""

    def __init__(self, params: AdmittanceParams, dt: float):
        self.params = params
        self.dt = dt
        rate = dt * params.damping / params.mass
        self._decay = np.exp(-rate)
        self._gain = -np.expm1(-rate) / params.damping  # 1 - e^-x without cancellation for small x
        self._filter_phi, self._filter_gamma = input_filter_discrete(params.input_filter_hz, dt)
        self.twist = np.zeros(6)
        self.wrench_tcp_W = np.zeros(6)  # the admittance's input: at the TCP, world axes, filtered, thresholded
        self.filter_state = np.zeros((6, 2))  # the filtered wrench (world axes, at the TCP) and its rate
        self._no_threshold = np.zeros(6)
        prepare(_accept, self.twist, self.twist)

    def reset(self) -> None:
        """At rest, nothing pushed: the twist and the filter's state zero."""
        self.twist.fill(0.0)
        self.filter_state.fill(0.0)

    def update(self, F_c_S: np.ndarray, R_world_sensor: np.ndarray, p_sensor_W: np.ndarray,
               p_tcp_W: np.ndarray, F_unthresholded_S: np.ndarray | None = None,
               threshold_S: np.ndarray | None = None) -> np.ndarray:
        """The next reference twist of the TCP [m/s, rad/s] (world axes) under the contact wrench F_c_S
        (thresholded, eq. 12, sensor axes).

        With `F_unthresholded_S` and `threshold_S` (eq. 11's F_th) the force is low-passed before the
        deadband, which is then applied to the filtered force, and the filter forgets its memory
        whenever the thresholded F_c_S's force is zero: a release stops the arm at once (no
        coasting on the filter's ~75 ms of memory), and the sensor's noise, filtered, seldom
        crosses the deadband hands off. Without them F_c_S's force is filtered as it is.
        """
        _admittance_step(*self._arguments(F_c_S, R_world_sensor, p_sensor_W, p_tcp_W, F_unthresholded_S, threshold_S))
        return self.twist

    def bound_update(self, F_c_S: np.ndarray, R_world_sensor: np.ndarray, p_sensor_W: np.ndarray,
                     p_tcp_W: np.ndarray, F_unthresholded_S: np.ndarray | None = None,
                     threshold_S: np.ndarray | None = None) -> Callable[[], np.ndarray]:
        """`update` on these buffers, checked once here: each call of the function returned runs the tick
        on their contents then (for a loop that refills the same buffers every tick, as the controller does)."""
        arguments, twist = self._arguments(F_c_S, R_world_sensor, p_sensor_W, p_tcp_W, F_unthresholded_S,
                                           threshold_S), self.twist
        prepare(_admittance_step, *arguments)

        def update() -> np.ndarray:
            _admittance_step(*arguments)
            return twist
        return update

    def _arguments(self, F_c_S, R_world_sensor, p_sensor_W, p_tcp_W, F_unthresholded_S, threshold_S) -> tuple:
        F_c_S = checked(F_c_S, (6,), "F_c_S")
        if F_unthresholded_S is None:
            F_unthresholded_S, threshold_S = F_c_S, self._no_threshold
        return (F_c_S, checked(F_unthresholded_S, (6,), "F_unthresholded_S"), checked(threshold_S, (6,), "threshold_S"),
                checked(R_world_sensor, (3, 3), "R_world_sensor"), checked(p_sensor_W, (3,), "p_sensor_W"),
                checked(p_tcp_W, (3,), "p_tcp_W"), self._decay, self._gain, self._filter_phi, self._filter_gamma,
                self.filter_state, self.wrench_tcp_W, self.twist)

    def accept(self, achieved_twist: np.ndarray) -> None:
        """The twist the arm really took (after caps and limits) becomes the admittance's state, per axis no
        more than the twist asked and never against it (the limits' own motion is not taken up)."""
        _accept(self.twist, achieved_twist)


@kernel
def _admittance_step(F_S, F_unthresholded_S, threshold_S, R, p_sensor_W, p_tcp_W, decay, gain, phi, gamma, state,
                     wrench_tcp_W, twist):
    """One tick (in place): the wrench at the TCP in world axes (module docstring), one exact ZOH step of
    the low-pass per axis, one of the mass-damper.

    The force is low-passed BEFORE the deadband: the unthresholded force, world axes, filtered, back in
    sensor axes through the deadband (eq. 12), to world axes. When the thresholded force F_S is zero
    (inside the deadband on all three axes: the hands are off) the filter forgets at once: a release
    stops the arm as without the filter instead of coasting on the filter's memory. The moment about the TCP is the thresholded
    one moved there (tau_S + (p_S - p_tcp) x f), low-passed after (only if its cutoff is not 0): filtering
    tau_S and f apart would lag the two large, cancelling parts of a long tool's moment differently.
    """
    if F_S[0] == 0.0 and F_S[1] == 0.0 and F_S[2] == 0.0:  # the unfiltered force inside the deadband: no push
        for i in range(3):
            state[i, 0] = 0.0
            state[i, 1] = 0.0
    for i in range(3):  # the unthresholded force in world axes
        wrench_tcp_W[i] = R[i, 0] * F_unthresholded_S[0] + R[i, 1] * F_unthresholded_S[1] + R[i, 2] * F_unthresholded_S[2]
    for i in range(3):
        y, yd, u = state[i, 0], state[i, 1], wrench_tcp_W[i]
        state[i, 0] = phi[i, 0, 0] * y + phi[i, 0, 1] * yd + gamma[i, 0] * u
        state[i, 1] = phi[i, 1, 0] * y + phi[i, 1, 1] * yd + gamma[i, 1] * u
    fx = _soft_threshold(R[0, 0] * state[0, 0] + R[1, 0] * state[1, 0] + R[2, 0] * state[2, 0], threshold_S[0])
    fy = _soft_threshold(R[0, 1] * state[0, 0] + R[1, 1] * state[1, 0] + R[2, 1] * state[2, 0], threshold_S[1])
    fz = _soft_threshold(R[0, 2] * state[0, 0] + R[1, 2] * state[1, 0] + R[2, 2] * state[2, 0], threshold_S[2])
    for i in range(3):
        wrench_tcp_W[i] = R[i, 0] * fx + R[i, 1] * fy + R[i, 2] * fz
    # the thresholded force and moment in world axes; the moment about the TCP: tau_S + (p_S - p_tcp) x f
    for i in range(3):
        wrench_tcp_W[3 + i] = R[i, 0] * F_S[3] + R[i, 1] * F_S[4] + R[i, 2] * F_S[5]
    gx = R[0, 0] * F_S[0] + R[0, 1] * F_S[1] + R[0, 2] * F_S[2]
    gy = R[1, 0] * F_S[0] + R[1, 1] * F_S[1] + R[1, 2] * F_S[2]
    gz = R[2, 0] * F_S[0] + R[2, 1] * F_S[1] + R[2, 2] * F_S[2]
    rx, ry, rz = p_sensor_W[0] - p_tcp_W[0], p_sensor_W[1] - p_tcp_W[1], p_sensor_W[2] - p_tcp_W[2]
    wrench_tcp_W[3] += ry * gz - rz * gy
    wrench_tcp_W[4] += rz * gx - rx * gz
    wrench_tcp_W[5] += rx * gy - ry * gx
    for i in range(3, 6):
        y, yd, u = state[i, 0], state[i, 1], wrench_tcp_W[i]
        state[i, 0] = phi[i, 0, 0] * y + phi[i, 0, 1] * yd + gamma[i, 0] * u
        state[i, 1] = phi[i, 1, 0] * y + phi[i, 1, 1] * yd + gamma[i, 1] * u
        wrench_tcp_W[i] = state[i, 0]
    for i in range(6):
        twist[i] = decay[i] * twist[i] + gain[i] * wrench_tcp_W[i]


@kernel
def _accept(twist, achieved):
    """twist[i] <- achieved[i] clipped to the interval between 0 and twist[i]."""
    for i in range(6):
        asked = twist[i]
        twist[i] = min(max(achieved[i], min(asked, 0.0)), max(asked, 0.0))
