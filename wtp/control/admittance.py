"""Admittance (paper eq. 2) on SE(3): Lambda_d xdd + D_d xd = F_c, one mass-damper per axis.

Control point: the TCP. Input: the contact wrench F_c (operator's wrench on the tool at the
ft_sensor origin, in sensor axes), moved to the TCP and expressed in world axes. Output: the
TCP's reference twist [v; omega] in world axes [m/s, rad/s], which the kinematic inversion turns
into joint motion; the reference pose is the forward kinematics of the reference joints, so
there is no separate pose integral to drift.

Discretisation: exact for a wrench held over the control period (zero-order hold): per axis
v+ = e^(-dt/tau) v + (1 - e^(-dt/tau)) F / D, tau = Lambda / D, stable for every dt. The
velocity the arm actually took (after speed caps, limits, IK) is fed back with `accept`, so that
a capped motion does not wind up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wtp.config import param_vector
from wtp.errors import ConfigError
from wtp.jit import checked, kernel

PAPER_MASS = (0.3, 0.3, 0.3, 0.005, 0.005, 0.005)
PAPER_DAMPING = (60.0, 60.0, 60.0, 0.2, 0.2, 0.2)
MASS_MAX = (1000.0,) * 3 + (100.0,) * 3
"""Beyond these [kg, kg m^2] the arm would not move under a hand's push: a typo, refused."""
DAMPING_MAX = (1e5,) * 3 + (1e4,) * 3
"""Beyond these [N s/m, N m s/rad] a 40 N push moves the TCP less than half a millimetre a second: refused."""


@dataclass(frozen=True)
class AdmittanceParams:
    """Lambda_d [kg, kg m^2] and D_d [N s/m, N m s/rad] per axis (x, y, z, rx, ry, rz); the paper's by default."""

    mass: np.ndarray = field(default_factory=lambda: np.array(PAPER_MASS))
    damping: np.ndarray = field(default_factory=lambda: np.array(PAPER_DAMPING))

    def __post_init__(self):
        for name, high, units in (("mass", MASS_MAX, "kg, kg m^2"), ("damping", DAMPING_MAX, "N s/m, N m s/rad")):
            value = param_vector("admittance", name, getattr(self, name), 6)
            if np.any(value <= 0) or np.any(value > high):
                raise ConfigError("admittance", name, f"expected 6 numbers in (0, {high[0]:g}] for x, y, z and "
                                  f"(0, {high[3]:g}] for rx, ry, rz [{units}], got {value.tolist()}")
            object.__setattr__(self, name, value)


class Admittance:
    """The mass-damper at the TCP; `update` fills and returns `twist` (a reused buffer)."""

    def __init__(self, params: AdmittanceParams, dt: float):
        self.params = params
        self.dt = dt
        rate = dt * params.damping / params.mass
        self._decay = np.exp(-rate)
        self._gain = -np.expm1(-rate) / params.damping  # 1 - e^-x without cancellation for small x
        self.twist = np.zeros(6)
        self.wrench_tcp_W = np.zeros(6)

    def reset(self) -> None:
        self.twist.fill(0.0)

    def update(self, F_c_S: np.ndarray, R_world_sensor: np.ndarray, p_sensor_W: np.ndarray,
               p_tcp_W: np.ndarray) -> np.ndarray:
        """The next reference twist of the TCP [m/s, rad/s] (world axes) under the contact wrench F_c_S."""
        _admittance_step(checked(F_c_S, (6,), "F_c_S"), checked(R_world_sensor, (3, 3), "R_world_sensor"),
                         checked(p_sensor_W, (3,), "p_sensor_W"), checked(p_tcp_W, (3,), "p_tcp_W"), self._decay,
                         self._gain, self.wrench_tcp_W, self.twist)
        return self.twist

    def accept(self, achieved_twist: np.ndarray) -> None:
        """The twist the arm really took (after caps and limits) becomes the admittance's state."""
        self.twist[:] = achieved_twist


@kernel
def _admittance_step(F_c_S, R_world_sensor, p_sensor_W, p_tcp_W, decay, gain, wrench_tcp_W, twist):
    """The wrench at the TCP in world axes, then one exact ZOH step of the mass-damper (in place)."""
    R = R_world_sensor
    for i in range(3):
        wrench_tcp_W[i] = R[i, 0] * F_c_S[0] + R[i, 1] * F_c_S[1] + R[i, 2] * F_c_S[2]
        wrench_tcp_W[3 + i] = R[i, 0] * F_c_S[3] + R[i, 1] * F_c_S[4] + R[i, 2] * F_c_S[5]
    # moment about the TCP: tau_tcp = tau_S + (p_S - p_tcp) x f
    rx, ry, rz = p_sensor_W[0] - p_tcp_W[0], p_sensor_W[1] - p_tcp_W[1], p_sensor_W[2] - p_tcp_W[2]
    fx, fy, fz = wrench_tcp_W[0], wrench_tcp_W[1], wrench_tcp_W[2]
    wrench_tcp_W[3] += ry * fz - rz * fy
    wrench_tcp_W[4] += rz * fx - rx * fz
    wrench_tcp_W[5] += rx * fy - ry * fx
    for i in range(6):
        twist[i] = decay[i] * twist[i] + gain[i] * wrench_tcp_W[i]
