"""Tool compensation: regressor, inertial vector, tare, adaptive threshold (paper eq. 3-12).

Sign convention (the one convention of wtp for the sensor wrench):

    The sensor reading F_ext = [f; tau] is the wrench the TOOL (and whatever holds it)
    exerts ON the sensor, at the ft_sensor origin, in ft_sensor axes: a tool at rest reads
    its own weight m*g_S and the moment c x m*g_S of its weight (g_S = gravity in sensor
    axes, (0,0,-9.81) in world). Equation (3) / V phi is the wrench the sensor must apply
    to the tool to give it its motion, so the tool's non-contact load on the sensor is
    F_nc = -V phi, F_g_init = -V(0,0,0,g_init) phi (this is exactly the paper's eq. 9,
    which is written with this sign), and the paper's eq. (10) holds as written:
    F_c = F_ext - F_nc + F_g_init, where F_c is the operator's wrench on the tool moved to
    the sensor origin, in sensor axes. (Physics: reading = F_op_at_sensor - V phi.)

All vectors are in the ft_sensor frame: a [m/s^2] the linear acceleration of the sensor
origin WITHOUT gravity, alpha [rad/s^2], omega [rad/s], g [m/s^2] gravity (|g| = 9.81).
Wrenches are [fx, fy, fz, tx, ty, tz] in [N] and [N m], torques about the sensor origin.
phi (eq. 6) = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz] in [kg],
[kg m], [kg m^2], inertia about the sensor origin, products of inertia as tensor
elements (I_xy = -integral(x y dm)).

`regressor` is written from eq. (3). The paper's eq. (7), as printed in shared/paper.txt,
agrees with eq. (3) entry by entry (derived by hand and checked numerically in
tests/test_compensation.py against both eq. (7) as typeset and a Newton-Euler oracle).

The per-tick functions (`regressor_into`, `threshold_into`, `apply_deadband_into`,
`Compensator.update`) write into caller-owned buffers; the regressor and `Compensator.update`
run compiled (wtp/jit.py), 2.6 us per tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from wtp.errors import CompensationError
from wtp.jit import checked, kernel, matmul, prepare
from wtp.names import COMPENSATION_MODES

if TYPE_CHECKING:
    from wtp.model.tool import Tool

__all__ = [
    "CompensationError",
    "CompensationMode",
    "Compensator",
    "CompensatorParams",
    "Tare",
    "apply_deadband",
    "apply_deadband_into",
    "inertial_vector",
    "inertial_vector_from_parameters",
    "parameter_uncertainty",
    "regressor",
    "regressor_into",
    "threshold",
    "threshold_into",
]

Vector = np.ndarray | Sequence[float]


def _floats(v: Vector) -> Sequence[float]:
    # ndarray.tolist() is ~7x faster than iterating the array, and yields Python floats.
    return v.tolist() if isinstance(v, np.ndarray) else v


def _check_out(out: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    if not (isinstance(out, np.ndarray) and out.shape == shape and out.dtype == np.float64
            and out.flags.c_contiguous and out.flags.writeable):
        raise CompensationError(f"{name} must be a writeable C-contiguous float64 array of shape {shape}, "
                                f"got {type(out).__name__} {getattr(out, 'shape', None)} "
                                f"{getattr(out, 'dtype', None)}")


# ---------------------------------------------------------------------------------------
# Regressor (eq. 3, 5, 7)


@kernel
def _write_regressor(V, ax, ay, az, bx, by, bz, wx, wy, wz, gx, gy, gz):
    """Writes all 60 entries of V (flat (60,) float64, row-major) so that V phi is eq. (3); b = alpha."""
    dx, dy, dz = ax - gx, ay - gy, az - gz
    wxx, wyy, wzz = wx * wx, wy * wy, wz * wz
    wxy, wxz, wyz = wx * wy, wx * wz, wy * wz
    # force = m (a - g) + alpha x mc + omega x (omega x mc)
    V[0] = dx
    V[1] = -wyy - wzz
    V[2] = wxy - bz
    V[3] = wxz + by
    V[10] = dy
    V[11] = wxy + bz
    V[12] = -wxx - wzz
    V[13] = wyz - bx
    V[20] = dz
    V[21] = wxz - by
    V[22] = wyz + bx
    V[23] = -wxx - wyy
    for row in range(3):
        for k in range(10 * row + 4, 10 * row + 10):
            V[k] = 0.0
    # torque = I alpha + omega x I omega - (a - g) x mc
    V[30] = 0.0
    V[31] = 0.0
    V[32] = dz
    V[33] = -dy
    V[34] = bx
    V[35] = by - wxz
    V[36] = bz + wxy
    V[37] = -wyz
    V[38] = wyy - wzz
    V[39] = wyz
    V[40] = 0.0
    V[41] = -dz
    V[42] = 0.0
    V[43] = dx
    V[44] = wxz
    V[45] = bx + wyz
    V[46] = wzz - wxx
    V[47] = by
    V[48] = bz - wxy
    V[49] = -wxz
    V[50] = 0.0
    V[51] = dy
    V[52] = -dx
    V[53] = 0.0
    V[54] = -wxy
    V[55] = wxx - wyy
    V[56] = bx - wyz
    V[57] = wxy
    V[58] = by + wxz
    V[59] = bz


def regressor_into(out: np.ndarray, a: Vector, alpha: Vector, omega: Vector, g: Vector) -> np.ndarray:
    """Fills `out` (6, 10) with V(a, alpha, omega, g) of eq. (7) and returns it.

    Every entry is written (the structural zeros too), so `out` may hold anything on entry.
    No numpy temporaries: suited to the 500 Hz loop.

    Args:
        out: writeable C-contiguous float64 array of shape (6, 10).
        a: (3,) linear acceleration of the sensor origin, gravity excluded [m/s^2].
        alpha: (3,) angular acceleration [rad/s^2].
        omega: (3,) angular velocity [rad/s].
        g: (3,) gravity [m/s^2]. All in sensor axes.
    """
    _check_out(out, (6, 10), "out")
    ax, ay, az = _floats(a)
    bx, by, bz = _floats(alpha)
    wx, wy, wz = _floats(omega)
    gx, gy, gz = _floats(g)
    _write_regressor(out.reshape(60), float(ax), float(ay), float(az), float(bx), float(by), float(bz),
                     float(wx), float(wy), float(wz), float(gx), float(gy), float(gz))
    return out


def regressor(a: Vector, alpha: Vector, omega: Vector, g: Vector) -> np.ndarray:
    """V(a, alpha, omega, g) of eq. (7): (6, 10), with V phi = eq. (3); see `regressor_into`."""
    return regressor_into(np.empty((6, 10)), a, alpha, omega, g)


# ---------------------------------------------------------------------------------------
# Inertial vector (eq. 4, 6) and its uncertainty (eq. 11)


def inertial_vector_from_parameters(mass_kg: float, com_m: Vector, inertia_com_kgm2: np.ndarray) -> np.ndarray:
    """phi (10,) of eq. (6) from mass [kg], COM (3,) [m] and inertia (3, 3) about the COM [kg m^2].

    COM and inertia axes must be the sensor's; the inertia is moved to the sensor origin
    with the parallel-axis (Huygens-Steiner) theorem: I_O = I_com + m (|c|^2 E - c c^T).
    """
    m = float(mass_kg)
    c = np.asarray(com_m, dtype=float).reshape(3)
    I_com = np.asarray(inertia_com_kgm2, dtype=float).reshape(3, 3)
    I_o = I_com + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([m, m * c[0], m * c[1], m * c[2],
                     I_o[0, 0], I_o[0, 1], I_o[0, 2], I_o[1, 1], I_o[1, 2], I_o[2, 2]])


def inertial_vector(tool: Tool) -> np.ndarray:
    """phi (10,) of eq. (6) for `tool`: inertia about the sensor origin, sensor axes."""
    return inertial_vector_from_parameters(tool.mass_kg, tool.com_sensor_m, tool.inertia_com_sensor_kgm2)


def parameter_uncertainty(tool: Tool) -> np.ndarray:
    """Delta-phi (10,) >= 0 of eq. (11) from `tool.uncertainty`, a first-order bound.

    - mass: |dm|;
    - first moments: |d(m c_i)| <= |dm| |c_i| + m |dc_i| (the dm*dc product is neglected);
    - inertia about the sensor origin: the six given |dI| entries (the uncertainty of the
      distribution of mass, taken as independent of the mass and COM errors) plus the
      first-order change of the parallel-axis term m (|c|^2 E - c c^T) under dm and dc,
      e.g. |d(m (c_y^2 + c_z^2))| <= |dm| (c_y^2 + c_z^2) + 2 m (|c_y| |dc_y| + |c_z| |dc_z|)
      and |d(-m c_x c_y)| <= |dm| |c_x c_y| + m (|dc_x| |c_y| + |c_x| |dc_y|).

    c is the COM in sensor axes [m]; dc is per sensor axis.
    """
    u = tool.uncertainty
    m = tool.mass_kg
    dm = abs(float(u.mass_kg))
    cx, cy, cz = (abs(v) for v in np.asarray(tool.com_sensor_m, dtype=float).tolist())
    ex, ey, ez = (abs(v) for v in np.asarray(u.com_m, dtype=float).tolist())
    dIxx, dIxy, dIxz, dIyy, dIyz, dIzz = (abs(v) for v in np.asarray(u.inertia_kgm2, dtype=float).tolist())
    return np.array([
        dm,
        dm * cx + m * ex,
        dm * cy + m * ey,
        dm * cz + m * ez,
        dIxx + dm * (cy * cy + cz * cz) + 2.0 * m * (cy * ey + cz * ez),
        dIxy + dm * cx * cy + m * (ex * cy + cx * ey),
        dIxz + dm * cx * cz + m * (ex * cz + cx * ez),
        dIyy + dm * (cx * cx + cz * cz) + 2.0 * m * (cx * ex + cz * ez),
        dIyz + dm * cy * cz + m * (ey * cz + cy * ez),
        dIzz + dm * (cx * cx + cy * cy) + 2.0 * m * (cx * ex + cy * ey),
    ])


# ---------------------------------------------------------------------------------------
# Tare with the tool attached (eq. 8-10)


class Tare:
    """Zeroing of the sensor with the tool on, at rest, in a known orientation (eq. 8-10).

    `zero(reading_at_rest, g_sensor_init)` stores the reading as the bias and computes
    F_g_init = -V(0, 0, 0, g_init) phi (eq. 9: the tool's own load at rest); `apply(reading)`
    returns reading - bias + F_g_init, the reading with sensor offset and drift removed but
    the tool's load kept. Call `zero` again to re-tare (e.g. after thermal drift).

    With phi None it is the plain tare many users do: F_g_init = 0, so `apply` removes the
    tool's weight at the tare orientation together with the offset.

    Attributes:
        phi: (10,) inertial vector, or None for the plain tare.
        bias: (6,) the reading at rest stored by `zero` [N, N m].
        f_g_init: (6,) F_g_init of eq. (9) [N, N m].
        is_zeroed: whether `zero` has been called.
    """

    def __init__(self, phi: np.ndarray | None = None):
        self.phi = None if phi is None else _read_only(_vector(phi, 10, "phi"))
        self.bias = np.zeros(6)
        self.f_g_init = np.zeros(6)
        self.is_zeroed = False

    def zero(self, reading_at_rest: Vector, g_sensor_init: Vector | None = None) -> None:
        """Stores the reading at rest [N, N m] and, given phi, F_g_init for gravity g_sensor_init [m/s^2]."""
        reading = _vector(reading_at_rest, 6, "reading_at_rest")
        if self.phi is not None:
            if g_sensor_init is None:
                raise CompensationError("Tare.zero: g_sensor_init is required when the tare knows the tool's phi")
            g = _vector(g_sensor_init, 3, "g_sensor_init")
            # the regressor kernel's Python source (the same values): a tare, rare, then needs no compiled code,
            # and the report's offline re-run none at all (loading it costs ~0.3 s)
            V = np.empty(60)
            _write_regressor.py_func(V, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *g.tolist())
            f_g_init = -(V.reshape(6, 10) @ self.phi)
        else:
            f_g_init = np.zeros(6)
        self.bias[:] = reading
        self.f_g_init[:] = f_g_init
        self.is_zeroed = True

    def apply_into(self, out: np.ndarray, reading: Vector) -> np.ndarray:
        """Writes reading - bias + F_g_init into `out` (6,) and returns it; `out` may be `reading`."""
        if not self.is_zeroed:
            raise CompensationError("Tare.apply: zero() has not been called")
        np.subtract(reading, self.bias, out=out)
        np.add(out, self.f_g_init, out=out)
        return out

    def apply(self, reading: Vector) -> np.ndarray:
        """reading - bias + F_g_init (6,) [N, N m], a new array."""
        return self.apply_into(np.empty(6), _vector(reading, 6, "reading"))


# ---------------------------------------------------------------------------------------
# Adaptive threshold and deadband (eq. 11-12)


def threshold_into(out: np.ndarray, V: np.ndarray, delta_phi: np.ndarray, f_min: np.ndarray) -> np.ndarray:
    """Writes F_th = |V delta_phi| + F_min (eq. 11, element-wise |.|) into `out` (6,), returns it."""
    np.dot(V, delta_phi, out=out)
    np.abs(out, out=out)
    np.add(out, f_min, out=out)
    return out


def threshold(V: np.ndarray, delta_phi: Vector, f_min: Vector) -> np.ndarray:
    """F_th (6,) = |V delta_phi| + F_min of eq. (11) [N, N m]; V (6, 10), delta_phi (10,), f_min (6,)."""
    V = np.asarray(V, dtype=float)
    if V.shape != (6, 10):
        raise CompensationError(f"threshold: V must have shape (6, 10), got {V.shape}")
    return threshold_into(np.empty(6), V, _vector(delta_phi, 10, "delta_phi"), _vector(f_min, 6, "f_min"))


@kernel
def _soft_threshold(f, th):
    """f shrunk towards zero by th >= 0, zero inside [-th, th]."""
    if f > th:
        return f - th
    if f < -th:
        return f + th
    return f if f != f else 0.0  # NaN passes through, so that a fault check downstream sees it


def apply_deadband_into(out: np.ndarray, F_c: Vector, F_th: Vector) -> np.ndarray:
    """Writes the eq. (12) soft-threshold of F_c by F_th (>= 0) into `out` (6,) and returns it.

    Zero inside [-F_th, F_th], shrunk towards zero by F_th outside; NaN passes through.
    `out` may be `F_c`.
    """
    fs, ths = _floats(F_c), _floats(F_th)
    for i in range(6):
        out[i] = _soft_threshold(fs[i], ths[i])
    return out


def apply_deadband(F_c: Vector, F_th: Vector) -> np.ndarray:
    """Eq. (12): each F_c component inside +-F_th is 0, outside it is shrunk by F_th (new (6,) array)."""
    return apply_deadband_into(np.empty(6), _vector(F_c, 6, "F_c"), _vector(F_th, 6, "F_th"))


# ---------------------------------------------------------------------------------------
# Compensation modes and the per-tick compensator


CompensationMode = StrEnum("CompensationMode", [(mode.upper(), mode) for mode in COMPENSATION_MODES],
                           module=__name__)
CompensationMode.__doc__ = """What is removed from the sensor reading to estimate the operator's wrench F_c
(members NONE, TARE, STATIC, FULL: the strings of wtp.names.COMPENSATION_MODES).

    - none: the sensor's own bias measured without the tool (given by the caller); no model.
    - tare: the reading taken at rest with the tool on; no model, no F_g_init.
    - static: the eq. 8-10 tare and the tool's gravity, F_nc = -V(0, 0, 0, g) phi.
    - full: eq. (10) with the full V(a, alpha, omega, g).
    """


@dataclass(frozen=True, eq=False)
class CompensatorParams:
    """Frozen, validated parameters of a `Compensator`; arrays are read-only float64 copies.

    Attributes:
        mode: the compensation mode.
        phi: (10,) inertial vector of eq. (6) (unused in modes none and tare).
        delta_phi: (10,) >= 0 parameter uncertainty for eq. (11) (unused in none and tare).
        f_min: (6,) >= 0 safety margin F_min of eq. (11) [N, N m].
        sensor_bias: (6,) the sensor's reading without the tool [N, N m], used by mode none.
    """

    mode: CompensationMode
    phi: np.ndarray
    delta_phi: np.ndarray
    f_min: np.ndarray
    sensor_bias: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        try:
            mode = CompensationMode(self.mode)
        except ValueError:
            raise CompensationError(f"unknown compensation mode {self.mode!r}; valid modes: "
                                    f"{', '.join(m.value for m in CompensationMode)}") from None
        object.__setattr__(self, "mode", mode)
        for name, n in (("phi", 10), ("delta_phi", 10), ("f_min", 6), ("sensor_bias", 6)):
            arr = _vector(getattr(self, name), n, name)
            if name in ("delta_phi", "f_min") and np.any(arr < 0.0):
                raise CompensationError(f"{name} must be >= 0, got {arr.tolist()}")
            object.__setattr__(self, name, _read_only(arr))
        if self.phi[0] < 0.0:
            raise CompensationError(f"phi[0] is the mass and must be >= 0, got {self.phi[0]}")

    @classmethod
    def for_tool(cls, tool: Tool, mode: CompensationMode | str, f_min: Vector,
                 sensor_bias: Vector | None = None) -> CompensatorParams:
        """Parameters for `tool`: phi and delta-phi from the tool file, F_min [N, N m] given."""
        return cls(mode=CompensationMode(mode), phi=inertial_vector(tool), delta_phi=parameter_uncertainty(tool),
                   f_min=f_min, sensor_bias=np.zeros(6) if sensor_bias is None else sensor_bias)


_MODEL_NONE, _MODEL_STATIC, _MODEL_FULL = 0, 1, 2


class Compensator:
    """Per-tick contact-wrench estimation F_c (eq. 10-12) with preallocated buffers.

    `update(reading, a, alpha, omega, g)` fills the buffers and returns `F_c` (the same array
    object every call):

    - `F_nc` (6,): the model's non-contact load of the tool on the sensor, -V phi in full,
      -V(0, 0, 0, g) phi in static, zeros in none and tare (no model) [N, N m];
    - `F_c_unthresholded` (6,): reading + offset - F_nc, offset being -sensor_bias (none),
      -reading at rest (tare) or F_g_init - reading at rest (static, full);
    - `F_th` (6,): |V dphi| + F_min with the V of the mode, F_min alone in none and tare;
    - `F_c` (6,): `F_c_unthresholded` soft-thresholded by `F_th` (eq. 12).

    Modes tare, static and full need `zero(reading_at_rest, g_sensor_init)` before the first
    `update`; mode none ignores `zero`. Inputs are sensor-frame (3,)/(6,) arrays or float
    sequences, units as in the module docstring.
    """

    def __init__(self, params: CompensatorParams):
        self.params = params
        self.mode = params.mode
        self.V = np.zeros((6, 10))
        self.F_nc = np.zeros(6)
        self.F_c_unthresholded = np.zeros(6)
        self.F_c = np.zeros(6)
        self.F_th = params.f_min.copy()
        self._tare = Tare(params.phi if self.mode in (CompensationMode.STATIC, CompensationMode.FULL) else None)
        self._model = {CompensationMode.FULL: _MODEL_FULL,
                       CompensationMode.STATIC: _MODEL_STATIC}.get(self.mode, _MODEL_NONE)
        # V @ [phi, dphi] in one product: column 0 is V phi, column 1 is V dphi.
        self._phi_dphi = np.ascontiguousarray(np.stack([params.phi, params.delta_phi], axis=1))
        self._V_phi_dphi = np.zeros((6, 2))
        self._V_flat = self.V.reshape(60)  # a view
        self._f_min = params.f_min.copy()
        self._buffers = (self._V_flat, self.V, self._phi_dphi, self._V_phi_dphi, self.F_nc, self.F_th,
                         self.F_c_unthresholded, self.F_c)
        if self.mode is CompensationMode.NONE:
            self._offset = -params.sensor_bias
            self._ready = True
        else:
            self._offset = np.zeros(6)
            self._ready = False

    @classmethod
    def for_tool(cls, tool: Tool, mode: CompensationMode | str, f_min: Vector,
                 sensor_bias: Vector | None = None) -> Compensator:
        """A compensator for `tool` (see `CompensatorParams.for_tool`)."""
        return cls(CompensatorParams.for_tool(tool, mode, f_min, sensor_bias))

    @property
    def is_zeroed(self) -> bool:
        """Whether `update` may be called (mode none is always ready)."""
        return self._ready

    @property
    def bias(self) -> np.ndarray:
        """(6,) the reading at rest stored by the last `zero` (copy) [N, N m]."""
        return self._tare.bias.copy()

    @property
    def f_g_init(self) -> np.ndarray:
        """(6,) F_g_init of the last `zero` (copy; zeros in modes none and tare) [N, N m]."""
        return self._tare.f_g_init.copy()

    def zero(self, reading_at_rest: Vector, g_sensor_init: Vector) -> None:
        """Tares at rest: reading with the tool on [N, N m], gravity in sensor axes [m/s^2].

        Call again to re-tare. Ignored in mode none (its bias is a parameter).
        """
        if self.mode is CompensationMode.NONE:
            return
        self._tare.zero(reading_at_rest, g_sensor_init)
        self._offset = self._tare.f_g_init - self._tare.bias
        self._ready = True

    def update(self, reading: Vector, a: Vector, alpha: Vector, omega: Vector, g: Vector) -> np.ndarray:
        """Estimates the operator's wrench from one reading; returns the `F_c` buffer (6,).

        Args:
            reading: (6,) raw sensor wrench F_ext [N, N m].
            a: (3,) linear acceleration of the sensor origin, gravity excluded [m/s^2].
            alpha: (3,) angular acceleration [rad/s^2].
            omega: (3,) angular velocity [rad/s].
            g: (3,) gravity [m/s^2]. All in sensor axes; motion ignored unless mode is full,
                gravity ignored in modes none and tare.
        """
        if not self._ready:
            raise CompensationError(f"Compensator ({self.mode.value}): call zero() at rest before update()")
        _compensate(self._model, checked(reading, (6,), "reading", CompensationError), self._offset, self._f_min,
                    *self._motion_inputs(a, alpha, omega, g), *self._buffers)
        return self.F_c

    def bound_update(self, a: Vector, alpha: Vector, omega: Vector, g: Vector) -> Callable[[Vector], np.ndarray]:
        """`update` with the motion read from these buffers, checked once here: the function returned takes
        a reading and uses the buffers' contents then (for a loop that refills the same buffers every tick,
        as the controller's motion estimate does)."""
        motion, buffers, model, F_c = self._motion_inputs(a, alpha, omega, g), self._buffers, self._model, self.F_c
        prepare(_compensate, model, np.zeros(6), self._offset, self._f_min, *motion, *buffers)

        def update(reading: Vector) -> np.ndarray:
            if not self._ready:
                raise CompensationError(f"Compensator ({self.mode.value}): call zero() at rest before update()")
            _compensate(model, checked(reading, (6,), "reading", CompensationError), self._offset, self._f_min,
                        *motion, *buffers)
            return F_c
        return update

    def _motion_inputs(self, a, alpha, omega, g) -> tuple[np.ndarray, ...]:
        moving = self._model == _MODEL_FULL  # the motion is used; gravity is used unless the mode has no model
        return (_motion_input(a, "a", moving), _motion_input(alpha, "alpha", moving),
                _motion_input(omega, "omega", moving), _motion_input(g, "g", self._model != _MODEL_NONE))

    def unthresholded_many(self, readings: np.ndarray, a: np.ndarray, alpha: np.ndarray, omega: np.ndarray,
                           g: np.ndarray) -> np.ndarray:
        """(N, 6) the `F_c_unthresholded` that `update` would give for each row, with the present tare, bit
        for bit (the same operations in the same order, on columns); the buffers are left alone. For
        offline re-runs over a recording (numpy only: no kernel to load).

        Args: readings (N, 6) [N, N m]; a, alpha, omega, g (N, 3), as in `update`.
        """
        if not self._ready:
            raise CompensationError(f"Compensator ({self.mode.value}): call zero() at rest before update()")
        readings = np.asarray(readings, dtype=float)
        if readings.ndim != 2 or readings.shape[1] != 6:
            raise CompensationError(f"readings must have shape (N, 6), got {readings.shape}")
        n = readings.shape[0]
        if self._model == _MODEL_NONE:
            return readings + self._offset
        try:
            a, alpha, omega, g = (np.broadcast_to(np.asarray(m, dtype=float), (n, 3)).T for m in (a, alpha, omega, g))
        except ValueError as e:
            raise CompensationError(f"a, alpha, omega and g must have shape (N, 3) with N = {n}: {e}") from None
        if self._model == _MODEL_STATIC:
            a = alpha = omega = np.zeros((3, n))
        V = np.empty((60, n))
        _write_regressor.py_func(V, *a, *alpha, *omega, *g)  # the kernel's Python source, on columns
        out = np.empty((n, 6))
        for i in range(6):
            total = np.zeros(n)  # summed as jit.matmul sums V phi
            for p in range(10):
                total = total + V[10 * i + p] * self.params.phi[p]
            out[:, i] = readings[:, i] + self._offset[i] - (-total)
        return out


_NO_MOTION = np.zeros(3)
_NO_MOTION.setflags(write=False)


def _motion_input(value: Vector | None, name: str, used: bool) -> np.ndarray:
    """A (3,) input of `update` for the kernel; one the mode ignores may be None."""
    if value is None and not used:
        return _NO_MOTION
    return checked(value, (3,), name, CompensationError)


@kernel
def _compensate(model, reading, offset, f_min, a, alpha, omega, g, V_flat, V, phi_dphi, V_phi_dphi,
                F_nc, F_th, F_c_unthresholded, F_c):
    """`Compensator.update`'s arithmetic: the buffers of its docstring from one reading."""
    if model == _MODEL_NONE:
        for i in range(6):
            F_c_unthresholded[i] = reading[i] + offset[i]
            F_c[i] = _soft_threshold(F_c_unthresholded[i], f_min[i])
        return
    if model == _MODEL_FULL:
        _write_regressor(V_flat, a[0], a[1], a[2], alpha[0], alpha[1], alpha[2], omega[0], omega[1], omega[2],
                         g[0], g[1], g[2])
    else:
        _write_regressor(V_flat, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, g[0], g[1], g[2])
    matmul(V, phi_dphi, V_phi_dphi)  # column 0: V phi, column 1: V dphi
    for i in range(6):
        F_nc[i] = -V_phi_dphi[i, 0]
        F_th[i] = abs(V_phi_dphi[i, 1]) + f_min[i]
        F_c_unthresholded[i] = reading[i] + offset[i] - F_nc[i]
        F_c[i] = _soft_threshold(F_c_unthresholded[i], F_th[i])


# ---------------------------------------------------------------------------------------


def _vector(value: Vector, n: int, name: str) -> np.ndarray:
    """A finite float64 (n,) copy of `value`."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise CompensationError(f"{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise CompensationError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CompensationError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr

