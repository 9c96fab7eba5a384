"""Identification of the tool's inertial parameters and the sensor offset from a calibration run.

`calibrate(tool_file)` mounts the tool in the simulated cell, drives the arm, records the F/T
sensor and the Kalman estimate of the sensor frame's motion every tick, and estimates the ten
inertial parameters phi of eq. (6) together with the sensor's offset (and its thermal drift).
`write_tool_file` writes the estimate as a tool file (format 1, tools/README.md) whose
`[uncertainty]` feeds the adaptive threshold of eq. (11). The CLI is `wtp calibrate`.

Excitation (`design_excitation`). A finite Fourier series per joint about `home`
(Swevers et al.): q_j(t) = home_j + sum_l a_jl sin(l w t) + b_jl cos(l w t), l = 1..L, with
w = 2 pi f (default f = 0.1 Hz, L = 5 harmonics: 0.1-0.5 Hz). Per joint, sum_l l a_jl = 0 and
sum_l l^2 b_jl = 0, so that the series starts and ends every period at rest (qd = qdd = 0): the
arm gets there from `home` by a Ruckig `soft_start`, and back afterwards. Each joint's
coefficients are scaled to the largest amplitude that keeps it inside its position limits
(minus `position_margin_rad`), `max_amplitude_rad`, and `limit_fraction` of its velocity and
acceleration limits, checked on the samples at dt; where the TCP would dip within
`min_tcp_height_m` of the table, the amplitudes of joints 2-4 are shrunk until it does not. The
coefficients' shape is chosen by a seeded random search followed by a (1+1) hill climb that
minimises the condition number of the stacked, whitened and column-scaled regressor below,
evaluated on the commanded motion of one period (~1-2 s of design).

The stacked model (signs as in wtp.control.compensation and wtp.cell.sensor). Each sensor sample k gives
six rows of

    reading_k = -V(a_k, alpha_k, omega_k, g_k) phi + offset + drift (t_k - t_mid) + noise_k,

V the 6x10 regressor of eq. (7) (`wtp.control.compensation.regressor`), a_k, alpha_k, omega_k, g_k the
Kalman estimate from the MEASURED joint positions (the servo lags its reference), offset (6,)
[N, N m] the sensor's bias at mid-run and drift (6,) [N/s, N m/s] its linear thermal drift
(`drift=False` drops it: then keep runs short). Stacked: y = A x, A = [-V, I, (t - t_mid) I],
x = [phi, offset, drift] (22 unknowns, or 16 without drift). Rows are whitened by the
sensor's per-axis noise, estimated from the readings of the rest before the motion; the columns
are scaled to unit norm (D) for everything that concerns conditioning.

Identifiability. The numerical rank of the whitened, column-scaled A is the number of its
singular values above `RANK_TOLERANCE` times the largest; below full rank, the run is rejected
with a `CalibrationError` naming the parameters that the right singular vectors of the small
singular values (the null space) involve. The condition number (largest / smallest singular
value) and the smallest singular values with their parameter combinations are reported.

Estimators.
- Least squares (LS): x = argmin |W (A x - y)|, via the SVD of the scaled A; covariance
  C = s^2 (A^T W^2 A)^-1 with s^2 the residual variance per degree of freedom, inflated by the
  residuals' lag-one autocorrelation (the Kalman errors are coloured, so consecutive rows are
  not independent); `[uncertainty]` is 3 sigma of C.
- Total least squares (TLS, Kubus, Kroeger and Wahl): errors in V as well as in the readings.
  The offset and drift columns are exact, so it is the mixed LS-TLS problem (Van Huffel and
  Vandewalle): the exact columns are projected out, TLS is solved on the unit-norm-scaled
  [A_V, y] (the right singular vector of its smallest singular value), then offset and drift
  follow by LS.
- Physical consistency: mass > 0, inertia about the COM positive definite and satisfying the
  triangle inequality. An estimate that is not is projected: the constrained fit minimises
  |R (x(theta) - x_hat)| (R: the Cholesky factor of the whitened A^T A, so that for LS this IS
  the constrained least-squares fit) over theta = (log m, c, L, offset, drift), the inertia
  about the COM being tr(S) E - S with S = L L^T the COM's second moment of mass, which is
  SPD and satisfies the triangle inequality by construction (scipy.optimize.least_squares).

Static (`static=True`). The arm holds `static_poses` (>= 6, chosen greedily for a well
conditioned static regressor among wrist orientations), the readings of each hold are
averaged, and m, m c, offset (and drift) follow by LS on the gravity-only rows
reading = -V(0, 0, 0, g) phi + offset + drift (t - t_mid). The inertia is kept from the file.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from wtp.config import frozen_array
from wtp.errors import ConfigError, WtpError

__all__ = [
    "AXIS_NAMES",
    "PARAMETER_NAMES",
    "RANK_TOLERANCE",
    "CalibrationError",
    "CalibrationRecord",
    "CalibrationResult",
    "Conditioning",
    "ExcitationParams",
    "FourierExcitation",
    "ParameterEstimate",
    "StaticParams",
    "calibrate",
    "conditioning",
    "consistency_problems",
    "design_excitation",
    "excitation_reference",
    "identify_dynamic",
    "identify_static",
    "record_run",
    "report_lines",
    "run_calibration_cli",
    "static_poses",
    "tool_file_dict",
    "write_tool_file",
]

PARAMETER_NAMES = ("m", "m*cx", "m*cy", "m*cz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
"""Names of phi's entries (eq. 6; inertia about the sensor origin, sensor axes)."""
AXIS_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")
OFFSET_NAMES = tuple(f"offset {a}" for a in AXIS_NAMES)
DRIFT_NAMES = tuple(f"drift {a}" for a in AXIS_NAMES)
RANK_TOLERANCE = 1e-4
"""A singular value of the whitened, column-scaled stacked regressor counts towards its rank if it
exceeds this fraction of the largest one (i.e. condition numbers up to 1e4 are accepted)."""
NULL_SPACE_SHARE = 0.1
"""A parameter is named non-identifiable when the null space holds more than this share of it
(the norm of its unit vector's projection onto the null space, in scaled coordinates)."""
UNCERTAINTY_SIGMAS = 3.0
"""The written `[uncertainty]` is this many standard deviations of the LS estimate."""
NOISE_FLOOR = np.array([1e-3, 1e-3, 1e-3, 2e-5, 2e-5, 2e-5])
"""Lower bound of the per-axis noise used for whitening [N, N m] (an ideal sensor has none)."""
CONSISTENCY_MARGIN = 1e-6
"""Relative margin of the consistency checks: smallest principal moment > margin * trace, and
the triangle inequality with that slack, so that `load_tool` accepts what is written."""
TLS_CLOSENESS_WARNING = 0.9
"""TLS is flagged unreliable when the smallest singular value of the scaled [A, y] exceeds this
fraction of the smallest singular value of the scaled A (a nearly non-generic problem)."""
METHODS = ("ls", "tls")
MIN_DURATION_S = 2.0
"""Shortest dynamic excitation [s] (its base frequency is then 0.5 Hz, harmonics up to 2.5 Hz)."""


class CalibrationError(WtpError):
    """The calibration cannot be done as asked: a non-exciting motion, bad settings, an unusable record."""


# ---------------------------------------------------------------------------------------
# Excitation


@dataclass(frozen=True)
class ExcitationParams:
    """Settings of the Fourier excitation and of its design search.

    Attributes:
        duration_s: length of the excitation [s], rounded to a whole number of base periods
            (at least one); the base period is duration / round(duration * base_frequency_hz).
        base_frequency_hz: approximate base frequency f [Hz].
        harmonics: L, the number of harmonics per joint (>= 3: two are spent on starting at rest).
        limit_fraction: share of the joints' velocity and acceleration limits the excitation may use.
        position_margin_rad: distance kept from the joints' position limits [rad].
        max_amplitude_rad: largest deviation of a joint from home [rad].
        min_tcp_height_m: the TCP stays this high above the table (z = 0) [m].
        soft_start_speed: speed fraction of the Ruckig moves from home and back (0, 1].
        rest_s: rest at home before the motion (noise estimate) and after it [s].
        random_candidates: shapes tried at random by the design search.
        refinements: hill-climbing steps after the random search.
        design_samples: samples of one period at which the design evaluates the regressor.
        seed: seed of the design search (the same excitation every run unless changed).
    """

    duration_s: float = 10.0
    base_frequency_hz: float = 0.1
    harmonics: int = 5
    limit_fraction: float = 0.85
    position_margin_rad: float = 0.15
    max_amplitude_rad: float = 1.4
    min_tcp_height_m: float = 0.08
    soft_start_speed: float = 0.5
    rest_s: float = 0.5
    random_candidates: int = 80
    refinements: int = 160
    design_samples: int = 120
    seed: int = 0

    def __post_init__(self) -> None:
        where = "calibration"
        if not (math.isfinite(self.duration_s) and MIN_DURATION_S <= self.duration_s <= 600):
            raise ConfigError(where, "duration_s", f"must be in [{MIN_DURATION_S:g}, 600] s, got {self.duration_s!r}")
        if not (math.isfinite(self.base_frequency_hz) and 0.01 <= self.base_frequency_hz <= 2.0):
            raise ConfigError(where, "base_frequency_hz", f"must be in [0.01, 2] Hz, got {self.base_frequency_hz!r}")
        if not (isinstance(self.harmonics, int) and 3 <= self.harmonics <= 12):
            raise ConfigError(where, "harmonics", f"must be an integer in [3, 12], got {self.harmonics!r}")
        if not 0 < self.limit_fraction <= 1:
            raise ConfigError(where, "limit_fraction", f"must be in (0, 1], got {self.limit_fraction!r}")
        if not 0 < self.soft_start_speed <= 1:
            raise ConfigError(where, "soft_start_speed", f"must be in (0, 1], got {self.soft_start_speed!r}")
        for name in ("position_margin_rad", "rest_s"):
            if not getattr(self, name) >= 0:
                raise ConfigError(where, name, f"must be >= 0, got {getattr(self, name)!r}")
        if not self.max_amplitude_rad > 0:
            raise ConfigError(where, "max_amplitude_rad", f"must be positive, got {self.max_amplitude_rad!r}")
        if not (self.random_candidates >= 1 and self.refinements >= 0 and self.design_samples >= 20):
            raise ConfigError(where, "random_candidates/refinements/design_samples",
                              "need >= 1 candidate, >= 0 refinements and >= 20 design samples")

    @property
    def periods(self) -> int:
        """Whole base periods in the excitation."""
        return max(1, round(self.duration_s * self.base_frequency_hz))

    @property
    def period_s(self) -> float:
        """The base period [s]."""
        return self.duration_s / self.periods


@dataclass(frozen=True, eq=False)
class FourierExcitation:
    """q(t) = center + sum_l a[:, l] sin(l w t) + b[:, l] cos(l w t), l = 1..L, w = 2 pi / period_s.

    Attributes:
        center: (7,) [rad] (home).
        a, b: (7, L) coefficients [rad], meeting sum_l l a_jl = 0 and sum_l l^2 b_jl = 0 (at rest
            at t = 0 and every period).
        period_s: base period [s]. periods: how many are run.
        condition_number: of the design's whitened, column-scaled regressor (commanded motion).
    """

    center: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period_s: float
    periods: int
    condition_number: float = float("nan")

    @property
    def duration_s(self) -> float:
        return self.period_s * self.periods

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd), each (len(t), 7) [rad, rad/s, rad/s^2], at times t [s]."""
        t = np.asarray(t, dtype=float).reshape(-1)
        w = 2 * np.pi / self.period_s * np.arange(1, self.a.shape[1] + 1)
        S, C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        q = self.center + S @ self.a.T + C @ self.b.T
        qd = (C * w) @ self.a.T - (S * w) @ self.b.T
        qdd = -(S * w**2) @ self.a.T - (C * w**2) @ self.b.T
        return q, qd, qdd

    def samples(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The whole excitation sampled every dt [s] (both ends included, at rest)."""
        n = int(round(self.duration_s / dt))
        return self.sample(np.arange(n + 1) * dt)


def _project_to_rest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients with sum_l l a_l = 0 (qd(0) = 0) and sum_l l^2 b_l = 0 (qdd(0) = 0), per joint."""
    l = np.arange(1, a.shape[1] + 1, dtype=float)
    na, nb = l, l**2
    a = a - np.outer(a @ na, na) / (na @ na)
    b = b - np.outer(b @ nb, nb) / (nb @ nb)
    return a, b


class _ExcitationDesign:
    """Scaling of candidate shapes to the limits and their conditioning cost (see the module docstring)."""

    def __init__(self, kinematics, tool, params: ExcitationParams, dt: float, noise_std: np.ndarray):
        from wtp.control.estimation import SensorFrameKinematics

        self.params = params
        limits = kinematics.limits
        self.center = np.array(kinematics.home, dtype=float)
        self.upper_room = np.minimum(limits.position_upper - params.position_margin_rad - self.center,
                                     params.max_amplitude_rad)
        self.lower_room = np.minimum(self.center - limits.position_lower - params.position_margin_rad,
                                     params.max_amplitude_rad)
        if np.any(self.upper_room <= 0) or np.any(self.lower_room <= 0):
            raise CalibrationError("home is within the position margin of a joint limit: no room to excite")
        self.velocity = params.limit_fraction * limits.velocity
        self.acceleration = params.limit_fraction * limits.acceleration
        self.period_s = params.period_s
        L = params.harmonics
        w = 2 * np.pi / self.period_s * np.arange(1, L + 1)
        t = np.arange(int(round(self.period_s / dt))) * dt
        self._S, self._C, self._w = np.sin(np.outer(t, w)), np.cos(np.outer(t, w)), w
        self.frame = SensorFrameKinematics(kinematics)
        self.tcp_sensor = np.array(tool.tcp_sensor_position_m, dtype=float)
        self.design_times = np.arange(params.design_samples) * self.period_s / params.design_samples
        self.row_weights = np.tile(1.0 / np.maximum(noise_std, NOISE_FLOOR), params.design_samples)

    def scaled(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shape (a, b) scaled per joint to the largest amplitude within the limits."""
        S, C, w = self._S, self._C, self._w
        d = S @ a.T + C @ b.T
        dd = (C * w) @ a.T - (S * w) @ b.T
        ddd = -(S * w**2) @ a.T - (C * w**2) @ b.T
        with np.errstate(divide="ignore"):
            scale = np.minimum.reduce([
                self.upper_room / np.maximum(d.max(axis=0), 1e-12),
                self.lower_room / np.maximum(-d.min(axis=0), 1e-12),
                self.velocity / np.maximum(np.abs(dd).max(axis=0), 1e-12),
                self.acceleration / np.maximum(np.abs(ddd).max(axis=0), 1e-12),
            ])
        # 0.999: the limits hold between the samples too, and after round-off
        return a * (0.999 * scale[:, None]), b * (0.999 * scale[:, None])

    def _tcp_clears(self, q: np.ndarray) -> bool:
        frame, zero = self.frame, np.zeros(7)
        for qk in q:
            frame.compute(qk, zero, zero)
            height = frame.data.oMf[frame.frame_id].translation[2] + frame.R_world_sensor[2] @ self.tcp_sensor
            if height < self.params.min_tcp_height_m:
                return False
        return True

    def above_table(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(a, b) with the amplitudes of joints 2-4 (which lower the wrist) shrunk until the TCP
        clears the table at the design samples, or None if even a tenth does not."""
        for factor in (1.0, 0.8, 0.64, 0.5, 0.4, 0.3, 0.2, 0.1):
            shrink = np.ones((7, 1))
            shrink[1:4] = factor
            excitation = FourierExcitation(self.center, a * shrink, b * shrink, self.period_s, 1)
            if self._tcp_clears(excitation.sample(self.design_times)[0]):
                return a * shrink, b * shrink
        return None

    def cost(self, a: np.ndarray, b: np.ndarray) -> float:
        """Condition number of the whitened, column-scaled stacked regressor over one period."""
        from wtp.control.compensation import regressor_into

        excitation = FourierExcitation(self.center, a, b, self.period_s, 1)
        q, qd, qdd = excitation.sample(self.design_times)
        frame = self.frame
        n = len(self.design_times)
        V = np.empty((n, 6, 10))
        for k in range(n):
            frame.compute(q[k], qd[k], qdd[k])
            regressor_into(V[k], frame.a_S, frame.alpha_S, frame.omega_S, frame.g_S)
        A = _stacked_matrix(V, self.design_times - self.design_times.mean(), drift=True)
        A *= self.row_weights[:, None]
        return _condition_number(A)


def _condition_number(A: np.ndarray) -> float:
    """Condition number of A with unit-norm columns, from the eigenvalues of its Gram matrix
    (ten times cheaper than an SVD; accurate to well beyond the condition numbers that matter here)."""
    G = A.T @ A
    norms = np.sqrt(np.maximum(np.diag(G), 1e-300))
    eigenvalues = np.linalg.eigvalsh(G / np.outer(norms, norms))
    return float(math.sqrt(eigenvalues[-1] / eigenvalues[0])) if eigenvalues[0] > 0 else math.inf


def design_excitation(kinematics, tool, params: ExcitationParams | None = None, dt: float = 0.002,
                      noise_std: Sequence[float] | None = None) -> FourierExcitation:
    """The Fourier excitation about home with the best-conditioned regressor found (module docstring).

    Args:
        kinematics: `wtp.model.robot.Kinematics` of the cell (limits, home, the sensor frame).
        tool: the tool file's `Tool` (for the TCP height check).
        params: the excitation settings.
        dt: control period [s] at which the limits are checked.
        noise_std: (6,) nominal sensor noise [N, N m] for the whitening (default: the IIT sensor's).
    """
    from wtp.cell.sensor import IIT_NOISE_STD

    params = params or ExcitationParams()
    noise = np.asarray(IIT_NOISE_STD if noise_std is None else noise_std, dtype=float)
    design = _ExcitationDesign(kinematics, tool, params, dt, noise)
    rng = np.random.default_rng(params.seed)
    L = params.harmonics
    decay = 1.0 / np.arange(1, L + 1)

    def candidate(a0, b0):
        a, b = design.scaled(*_project_to_rest(a0, b0))
        clear = design.above_table(a, b)
        if clear is None:
            return math.inf, a, b
        return design.cost(*clear), *clear

    best = (math.inf, None, None, None)
    for _ in range(params.random_candidates):
        shape = (rng.standard_normal((7, L)) * decay, rng.standard_normal((7, L)) * decay)
        cost, a, b = candidate(*shape)
        if cost < best[0]:
            best = (cost, a, b, shape)
    if not math.isfinite(best[0]):
        raise CalibrationError("no excitation candidate kept the TCP above the table; lower min_tcp_height_m "
                               "or max_amplitude_rad")
    step = 0.3
    for _ in range(params.refinements):
        shape = best[3]
        trial = (shape[0] + step * rng.standard_normal((7, L)) * decay,
                 shape[1] + step * rng.standard_normal((7, L)) * decay)
        cost, a, b = candidate(*trial)
        if cost < best[0]:
            best = (cost, a, b, trial)
        else:
            step = max(0.03, step * 0.98)
    return FourierExcitation(design.center, best[1], best[2], params.period_s, params.periods, best[0])


# ---------------------------------------------------------------------------------------
# Recording


@dataclass
class CalibrationRecord:
    """Per-tick arrays of a calibration run (rows: ticks whose Kalman estimate is available).

    Attributes:
        dt: control period [s]. rest_ticks: rows at rest before the motion.
        time_s: (N,) sample time [s]. reading: (N, 6) sensor readings [N, N m].
        usable: (N,) the sample is fresh, finite and not saturated.
        a_S, alpha_S, omega_S, g_S: (N, 3) Kalman estimate of the sensor frame's motion, paired
            with the reading of the same instant (sensor axes, units of wtp.control.compensation).
        q_measured: (N, 7) encoder readings [rad].
        true_a_S, true_alpha_S, true_omega_S, true_g_S: (N, 3) the simulator's truth.
        true_wrench_S: (N, 6) the noiseless reading. sensor_bias: (N, 6) offset + drift [N, N m].
        q_ref: (N, 7) the reference commanded for each row's instant [rad].
    """

    dt: float
    rest_ticks: int
    time_s: np.ndarray
    reading: np.ndarray
    usable: np.ndarray
    a_S: np.ndarray
    alpha_S: np.ndarray
    omega_S: np.ndarray
    g_S: np.ndarray
    q_measured: np.ndarray
    true_a_S: np.ndarray
    true_alpha_S: np.ndarray
    true_omega_S: np.ndarray
    true_g_S: np.ndarray
    true_wrench_S: np.ndarray
    sensor_bias: np.ndarray
    q_ref: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0]) if len(self.time_s) else 0.0


def record_run(cell, estimator, q_ref: np.ndarray, qd_ref: np.ndarray, rest_ticks: int) -> CalibrationRecord:
    """Runs the cell along the reference and records readings and Kalman estimates per tick.

    Row k of (q_ref, qd_ref) is the reference for the END of tick k; row 0 must be where the arm
    rests (the cell and the estimator are reset there). With `estimator.delay_ticks` = d the
    estimate made at tick k describes tick k - d and is paired with that tick's reading; the
    last d ticks are dropped.
    """
    q_ref = np.asarray(q_ref, dtype=float)
    qd_ref = np.asarray(qd_ref, dtype=float)
    n = len(q_ref)
    cell.reset(q_ref[0])
    estimator.reset(cell.q_measured.copy())
    truth, sensor = cell.truth, cell.sensor
    delay = int(getattr(estimator, "delay_ticks", 0))
    cols = {name: np.zeros((n, width)) for name, width in (
        ("reading", 6), ("a_S", 3), ("alpha_S", 3), ("omega_S", 3), ("g_S", 3), ("q_measured", 7),
        ("true_a_S", 3), ("true_alpha_S", 3), ("true_omega_S", 3), ("true_g_S", 3), ("true_wrench_S", 6),
        ("sensor_bias", 6))}
    time_s = np.zeros(n)
    usable = np.zeros(n, dtype=bool)
    for k in range(n):
        cell.set_reference(q_ref[k], qd_ref[k])
        cell.step()
        estimator.update(cell.q_measured)
        time_s[k] = cell.time
        cols["reading"][k] = cell.ft_reading
        usable[k] = sensor.fresh and not sensor.saturated and bool(np.all(np.isfinite(cell.ft_reading)))
        cols["q_measured"][k] = cell.q_measured
        cols["true_a_S"][k] = truth.a_S
        cols["true_alpha_S"][k] = truth.alpha_S
        cols["true_omega_S"][k] = truth.omega_S
        cols["true_g_S"][k] = truth.g_S
        cols["true_wrench_S"][k] = truth.wrench_S
        cols["sensor_bias"][k] = sensor.bias_at(cell.time)
        j = k - delay
        if j >= 0:
            cols["a_S"][j] = estimator.a_S
            cols["alpha_S"][j] = estimator.alpha_S
            cols["omega_S"][j] = estimator.omega_S
            cols["g_S"][j] = estimator.g_S
    keep = slice(0, n - delay)
    return CalibrationRecord(dt=cell.params.control_dt, rest_ticks=min(rest_ticks, n - delay),
                             time_s=time_s[keep], usable=usable[keep], q_ref=q_ref[keep],
                             **{name: value[keep] for name, value in cols.items()})


def excitation_reference(excitation: FourierExcitation, kinematics, params: ExcitationParams,
                         dt: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The whole reference (q, qd) per tick: rest at home, soft start, the excitation, back home, rest.

    Returns (q_ref (N, 7), qd_ref (N, 7), rest_ticks). Raises a CalibrationError if a sample
    breaks the joints' position, velocity or acceleration limits.
    """
    from wtp.replay.timing import soft_start

    home = np.array(kinematics.home, dtype=float)
    limits = kinematics.limits
    q_e, qd_e, qdd_e = excitation.samples(dt)
    rest = max(1, int(round(params.rest_s / dt)))
    there = soft_start(home, q_e[0], limits, params.soft_start_speed, dt)
    back = soft_start(q_e[-1], home, limits, params.soft_start_speed, dt)
    hold = np.broadcast_to(home, (rest, 7))
    q = np.concatenate([hold, there.q[1:], q_e[1:], back.q[1:], hold])
    qd = np.concatenate([np.zeros((rest, 7)), there.qd[1:], qd_e[1:], back.qd[1:], np.zeros((rest, 7))])
    qdd = np.concatenate([np.zeros((rest, 7)), there.qdd[1:], qdd_e[1:], back.qdd[1:], np.zeros((rest, 7))])
    _check_samples(q, qd, qdd, limits)
    return q, qd, rest


def _check_samples(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, limits, tolerance: float = 1.0 + 1e-9) -> None:
    from wtp.model.robot import JOINT_NAMES

    for j, name in enumerate(JOINT_NAMES):
        if q[:, j].min() < limits.position_lower[j] or q[:, j].max() > limits.position_upper[j]:
            raise CalibrationError(f"the calibration motion leaves {name}'s position limits")
        if np.abs(qd[:, j]).max() > tolerance * limits.velocity[j]:
            raise CalibrationError(f"the calibration motion exceeds {name}'s velocity limit "
                                   f"({np.abs(qd[:, j]).max():.3f} > {limits.velocity[j]:.3f} rad/s)")
        if np.abs(qdd[:, j]).max() > tolerance * limits.acceleration[j]:
            raise CalibrationError(f"the calibration motion exceeds {name}'s acceleration limit "
                                   f"({np.abs(qdd[:, j]).max():.3f} > {limits.acceleration[j]:.3f} rad/s^2)")


# ---------------------------------------------------------------------------------------
# The stacked system, its conditioning, LS, TLS


def _stacked_matrix(V: np.ndarray, t_centered: np.ndarray, drift: bool) -> np.ndarray:
    """A = [-V, I, (t - t_mid) I] stacked over samples: (6 n, 16 or 22) from V (n, 6, 10)."""
    n = V.shape[0]
    A = np.zeros((n, 6, 22 if drift else 16))
    A[:, :, :10] = -V
    A[:, :, 10:16] = np.eye(6)
    if drift:
        A[:, :, 16:22] = np.eye(6)[None] * t_centered[:, None, None]
    return A.reshape(6 * n, -1)


def _unknown_names(n: int) -> tuple[str, ...]:
    """Names of the dynamic system's unknowns: phi, offset (16), drift (22)."""
    return (PARAMETER_NAMES + OFFSET_NAMES + DRIFT_NAMES)[:n]


@dataclass(frozen=True, eq=False)
class Conditioning:
    """How well the motion excites the parameters (whitened, column-scaled stacked regressor).

    Attributes:
        singular_values: all, descending. condition_number: largest / smallest.
        rank: singular values above `tolerance` * the largest. tolerance: `RANK_TOLERANCE`.
        names: the unknowns' names, in column order.
        smallest: the three smallest singular values with their (right singular vector's)
            dominant parameter combination, as text.
        not_identifiable: names of the unknowns the numerical null space involves.
    """

    singular_values: np.ndarray
    condition_number: float
    rank: int
    tolerance: float
    names: tuple[str, ...]
    smallest: tuple[str, ...]
    not_identifiable: tuple[str, ...]

    @property
    def full_rank(self) -> bool:
        return self.rank == len(self.names)


def _combination(vector: np.ndarray, names: Sequence[str], terms: int = 3) -> str:
    order = np.argsort(-np.abs(vector))[:terms]
    sign = 1.0 if vector[order[0]] >= 0 else -1.0
    return " ".join(f"{sign * vector[i]:+.2f} {names[i]}" for i in order if abs(vector[i]) > 0.05)


def _scaled_svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(column norms, U, s, Vt) of A with its columns scaled to unit norm (zero columns left as they are)."""
    norms = np.linalg.norm(A, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    U, s, Vt = np.linalg.svd(A / norms, full_matrices=False)
    return norms, U, np.nan_to_num(s), Vt


def conditioning(A_whitened: np.ndarray, names: Sequence[str], tolerance: float = RANK_TOLERANCE,
                 svd: tuple | None = None) -> Conditioning:
    """Rank, condition number and null space of the whitened stacked regressor after column scaling."""
    _, _, s, Vt = svd or _scaled_svd(A_whitened)
    rank = int(np.sum(s > tolerance * s[0])) if s[0] > 0 else 0
    null = Vt[rank:]
    share = np.linalg.norm(null, axis=0) if len(null) else np.zeros(len(names))
    not_identifiable = tuple(n for n, v in zip(names, share) if v > NULL_SPACE_SHARE)
    smallest = tuple(f"{s[i]:.3g}: {_combination(Vt[i], names)}" for i in range(len(s) - 1, max(len(s) - 4, -1), -1))
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    return Conditioning(singular_values=s, condition_number=cond, rank=rank, tolerance=tolerance,
                        names=tuple(names), smallest=smallest, not_identifiable=not_identifiable)


def _require_identifiable(cond: Conditioning, what: str) -> None:
    if cond.full_rank:
        return
    null_text = "; ".join(cond.smallest[: len(cond.names) - cond.rank])
    raise CalibrationError(
        f"{what} does not excite every parameter: numerical rank {cond.rank} of {len(cond.names)} (singular "
        f"values of the whitened, column-scaled regressor below {cond.tolerance:g} x the largest); not "
        f"identifiable: {', '.join(cond.not_identifiable) or 'combinations of all'} (null space: {null_text})")


def _inflation(residual: np.ndarray) -> float:
    """Variance inflation of the mean of coloured residuals, (1 + rho) / (1 - rho), rho the lag-one
    autocorrelation (the largest over the six axes; >= 1). residual: (n, 6), whitened."""
    r = residual - residual.mean(axis=0)
    rho = np.sum(r[1:] * r[:-1], axis=0) / np.maximum(np.sum(r * r, axis=0), 1e-300)
    rho = float(np.clip(rho.max(), 0.0, 0.99))
    return (1.0 + rho) / (1.0 - rho)


def _least_squares(A: np.ndarray, y: np.ndarray, svd: tuple | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LS of the whitened system: (x, covariance, residual (n, 6) whitened), with the coloured-residual inflation."""
    norms, U, s, Vt = svd or _scaled_svd(A)
    x = (Vt.T @ ((U.T @ y) / s)) / norms
    residual = y - A @ x
    dof = max(1, A.shape[0] - A.shape[1])
    variance = float(residual @ residual) / dof * _inflation(residual.reshape(-1, 6))
    covariance = variance * ((Vt.T / s**2) @ Vt) / np.outer(norms, norms)
    return x, covariance, residual.reshape(-1, 6)


def _total_least_squares(A: np.ndarray, y: np.ndarray, n_errors_in_variables: int) -> tuple[np.ndarray, float]:
    """Mixed LS-TLS: the first columns of A have errors (TLS), the rest are exact (LS).

    Returns (x, closeness): closeness = smallest singular value of the scaled [A_v, y] over that
    of the scaled A_v (< 1 by interlacing); near 1 the TLS problem is nearly non-generic and its
    solution unreliable.
    """
    A_v, A_x = A[:, :n_errors_in_variables], A[:, n_errors_in_variables:]
    Q, _ = np.linalg.qr(A_x)
    A_p = A_v - Q @ (Q.T @ A_v)
    y_p = y - Q @ (Q.T @ y)
    norms = np.linalg.norm(A_p, axis=0)
    y_norm = float(np.linalg.norm(y_p))
    M = np.column_stack([A_p / norms, y_p / y_norm])
    _, s, Vt = np.linalg.svd(M, full_matrices=False)
    v = Vt[-1]
    if abs(v[-1]) < 1e-12:
        raise CalibrationError("total least squares has no solution (the readings lie in the regressor's "
                               "null direction)")
    x_v = -v[:-1] / v[-1] * y_norm / norms
    x_x = np.linalg.lstsq(A_x, y - A_v @ x_v, rcond=None)[0]
    smallest_of_A = math.sqrt(max(float(np.linalg.eigvalsh(M[:, :-1].T @ M[:, :-1])[0]), 1e-300))
    return np.concatenate([x_v, x_x]), float(s[-1] / smallest_of_A)


# ---------------------------------------------------------------------------------------
# Physical consistency


def _com_inertia(phi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], COM (3,) [m], inertia about the COM (3, 3) [kg m^2]) from phi, sensor axes."""
    m = float(phi[0])
    c = np.asarray(phi[1:4]) / m if m != 0 else np.zeros(3)
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz = phi[4:10]
    I_o = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    return m, c, I_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c))


def consistency_problems(phi: np.ndarray) -> list[str]:
    """Why phi is not a physical rigid body (empty if it is): mass, SPD inertia about the COM, triangle inequality."""
    m, _, I_c = _com_inertia(np.asarray(phi, dtype=float))
    if not m > 0:
        return [f"mass {m:.4g} kg is not positive"]
    moments = np.linalg.eigvalsh(0.5 * (I_c + I_c.T))
    slack = CONSISTENCY_MARGIN * abs(moments.sum())
    problems = []
    if moments[0] <= slack:
        problems.append(f"inertia about the COM is not positive definite (principal moments "
                        f"{', '.join(f'{v:.3g}' for v in moments)} kg m^2)")
    if moments[2] >= moments[0] + moments[1] - slack:
        problems.append(f"principal moments break the triangle inequality ({moments[2]:.3g} > "
                        f"{moments[0]:.3g} + {moments[1]:.3g})")
    return problems


_LOWER = np.tril_indices(3)


def _phi_from_theta(theta: np.ndarray) -> np.ndarray:
    """phi from theta = (log m, c (3,), the lower triangle of L (6,)): COM second moment S = L L^T,
    inertia about the COM tr(S) E - S (SPD and triangle inequality by construction)."""
    m = math.exp(theta[0])
    c = theta[1:4]
    L = np.zeros((3, 3))
    L[_LOWER] = theta[4:10]
    about_origin = -(L @ L.T) - m * np.outer(c, c)
    about_origin[np.diag_indices(3)] += float(np.sum(L * L)) + m * float(c @ c)
    return np.array([m, m * c[0], m * c[1], m * c[2], about_origin[0, 0], about_origin[0, 1], about_origin[0, 2],
                     about_origin[1, 1], about_origin[1, 2], about_origin[2, 2]])


_SYMMETRIC = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _phi_jacobian(theta: np.ndarray) -> np.ndarray:
    """d phi / d theta (10, 10) of `_phi_from_theta`."""
    m = math.exp(theta[0])
    c = theta[1:4]
    L = np.zeros((3, 3))
    L[_LOWER] = theta[4:10]
    J = np.zeros((10, 10))
    E = np.eye(3)
    parallel = float(c @ c) * E - np.outer(c, c)
    J[0, 0] = m
    J[1:4, 0] = m * c
    J[1:4, 1:4] = m * E
    J[4:, 0] = [m * parallel[i, j] for i, j in _SYMMETRIC]
    for k in range(3):
        d = m * (2.0 * c[k] * E - np.outer(E[k], c) - np.outer(c, E[k]))
        J[4:, 1 + k] = [d[i, j] for i, j in _SYMMETRIC]
    for col, (a, b) in enumerate(zip(*_LOWER)):
        dS = np.outer(E[a], L[:, b]) + np.outer(L[:, b], E[a])  # d(L L^T) / dL_ab
        d = np.trace(dS) * E - dS
        J[4:, 4 + col] = [d[i, j] for i, j in _SYMMETRIC]
    return J


def _with_margin(phi: np.ndarray) -> np.ndarray:
    """phi with the COM second moment's eigenvalues raised to >= 2 CONSISTENCY_MARGIN x its trace
    (a projection converges onto the boundary of the consistent set; this steps just inside)."""
    from wtp.control.compensation import inertial_vector_from_parameters

    m, c, I_c = _com_inertia(phi)
    second_moment = 0.5 * np.trace(I_c) * np.eye(3) - I_c
    w, U = np.linalg.eigh(0.5 * (second_moment + second_moment.T))
    w = np.maximum(w, 2.5 * CONSISTENCY_MARGIN * max(float(w.sum()), 1e-300))
    second_moment = (U * w) @ U.T
    return inertial_vector_from_parameters(m, c, np.trace(second_moment) * np.eye(3) - second_moment)


def _theta_from_phi(phi: np.ndarray, fallback_mass: float) -> np.ndarray:
    m, c, I_c = _com_inertia(phi)
    if not m > 0:
        m, c = fallback_mass, np.zeros(3)
    second_moment = 0.5 * np.trace(I_c) * np.eye(3) - I_c
    w, U = np.linalg.eigh(0.5 * (second_moment + second_moment.T))
    floor = max(1e-3 * max(w.max(), 0.0), 1e-12)
    L = np.linalg.cholesky((U * np.maximum(w, floor)) @ U.T)
    return np.concatenate([[math.log(m)], c, L[np.tril_indices(3)]])


def _project_consistent(x_hat: np.ndarray, R: np.ndarray, fallback_mass: float) -> np.ndarray:
    """The physically consistent x nearest to x_hat in the metric |R (x - x_hat)| (module docstring).

    Offset and drift are unconstrained, so they are eliminated first: with H = R^T R, phi moves in
    the metric of the Schur complement H_pp - H_po H_oo^-1 H_op, and the offset and drift follow
    the phi correction by o = o_hat - H_oo^-1 H_op (phi - phi_hat).
    """
    from scipy.optimize import least_squares

    H = R.T @ R
    H_pp, H_po, H_oo = H[:10, :10], H[:10, 10:], H[10:, 10:]
    coupling = np.linalg.solve(H_oo, H_po.T) if H_oo.size else np.zeros((0, 10))
    schur = H_pp - H_po @ coupling
    scale = np.sqrt(np.maximum(np.diag(schur), 1e-300))
    metric = np.linalg.cholesky(schur / np.outer(scale, scale) + 1e-12 * np.eye(10)).T
    phi_hat = x_hat[:10]

    weighted = metric * scale[None, :]

    def residual(theta: np.ndarray) -> np.ndarray:
        return weighted @ (_phi_from_theta(theta) - phi_hat)

    fit = least_squares(residual, _theta_from_phi(phi_hat, fallback_mass), jac=lambda z: weighted @ _phi_jacobian(z),
                        method="lm", xtol=1e-10, ftol=1e-10, max_nfev=400)
    phi = _with_margin(_phi_from_theta(fit.x))
    return np.concatenate([phi, x_hat[10:] - coupling @ (phi - phi_hat)])


# ---------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True, eq=False)
class ParameterEstimate:
    """One estimate of the tool and the sensor's bias.

    Attributes:
        method: "ls", "tls" or "static".
        phi: (10,) inertial vector (eq. 6), physically consistent.
        offset: (6,) sensor offset at mid-run t_mid [N, N m]. drift: (6,) [N/s, N m/s] (zeros if not modelled).
        raw_phi: (10,) the estimate before the consistency projection.
        problems: what was inconsistent in raw_phi (empty: consistent as estimated).
        residual_rms: (6,) RMS of the readings' residual per axis [N, N m].
        note: remarks on the estimate (TLS: how well-posed it was).
    """

    method: str
    phi: np.ndarray
    offset: np.ndarray
    drift: np.ndarray
    raw_phi: np.ndarray
    problems: tuple[str, ...]
    residual_rms: np.ndarray
    note: str = ""

    @property
    def mass_kg(self) -> float:
        return float(self.phi[0])

    @property
    def com_sensor_m(self) -> np.ndarray:
        return _com_inertia(self.phi)[1]

    @property
    def inertia_com_sensor_kgm2(self) -> np.ndarray:
        return _com_inertia(self.phi)[2]

    @property
    def projected(self) -> bool:
        return bool(self.problems)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Everything a calibration produced (see `calibrate`).

    Attributes:
        source: the tool file. file_tool: the tool as the file describes it (the starting guess).
        true_tool: the tool the simulator mounted.
        static: static poses (True) or the dynamic excitation.
        method: the estimate written to the file, "ls" or "tls" (static: "static").
        estimates: {"ls": ..., "tls": ...} (dynamic) or {"static": ...}.
        covariance: (p, p) of the LS estimate of the unknowns `conditioning.names`.
        uncertainty: 3-sigma bounds for the tool file (`wtp.model.tool.ParameterUncertainty`).
        conditioning: of the stacked regressor of the run.
        noise_std: (6,) the sensor noise estimated at rest [N, N m].
        t_mid_s: the instant the offset refers to [s]. true_bias: (6,) the simulated sensor's
            offset + drift at t_mid [N, N m]. true_drift: (6,) [N/s, N m/s].
        excitation: the Fourier excitation (dynamic) or None. poses: (K, 7) static poses or None.
        duration_s: simulated time of the run [s]. samples: sensor samples used.
        wall_s: {"design": ..., "simulation": ..., "identification": ..., "total": ...} [s].
        drift_modelled: whether the linear drift term was estimated.
    """

    source: str
    raw_file: dict
    file_tool: object
    true_tool: object
    static: bool
    method: str
    estimates: dict
    covariance: np.ndarray
    uncertainty: object
    conditioning: Conditioning
    noise_std: np.ndarray
    t_mid_s: float
    true_bias: np.ndarray
    true_drift: np.ndarray
    excitation: FourierExcitation | None
    poses: np.ndarray | None
    duration_s: float
    samples: int
    wall_s: dict
    drift_modelled: bool
    record: CalibrationRecord | None = field(default=None, repr=False)

    @property
    def estimate(self) -> ParameterEstimate:
        """The estimate written to the tool file."""
        return self.estimates[self.method]


def _uncertainty(phi: np.ndarray, covariance: np.ndarray, inertia_bounds: np.ndarray | None):
    """3-sigma ParameterUncertainty: mass, COM per sensor axis (first-order in phi), inertia about the sensor origin."""
    from wtp.model.tool import ParameterUncertainty

    k = UNCERTAINTY_SIGMAS
    m = float(phi[0])
    J = np.zeros((3, covariance.shape[0]))
    J[:, 0] = -np.asarray(phi[1:4]) / m**2
    J[:, 1:4] = np.eye(3) / m
    com_sigma = np.sqrt(np.maximum(np.diag(J @ covariance @ J.T), 0.0))
    if inertia_bounds is None:
        inertia_bounds = k * np.sqrt(np.maximum(np.diag(covariance)[4:10], 0.0))
    return ParameterUncertainty(mass_kg=k * math.sqrt(max(covariance[0, 0], 0.0)), com_m=k * com_sigma,
                                inertia_kgm2=np.asarray(inertia_bounds, dtype=float))


# ---------------------------------------------------------------------------------------
# Identification


def _noise_std(reading: np.ndarray) -> np.ndarray:
    return np.maximum(reading.std(axis=0), NOISE_FLOOR) if len(reading) > 2 else NOISE_FLOOR.copy()


def identify_dynamic(record: CalibrationRecord, drift: bool = True, what: str = "the calibration motion",
                     fallback_mass: float = 1.0) -> tuple[dict, np.ndarray, Conditioning, np.ndarray, float]:
    """LS and TLS estimates, each made consistent, from a recorded run (module docstring).

    Returns ({"ls": ParameterEstimate, "tls": ParameterEstimate}, LS covariance of the unknowns,
    the conditioning, the noise std (6,) [N, N m] estimated at rest, t_mid [s]). Raises a
    CalibrationError naming the non-identifiable parameters if the motion does not excite them.
    """
    from wtp.control.compensation import regressor_into

    rows = np.flatnonzero(record.usable)
    if len(rows) < 50:
        raise CalibrationError(f"only {len(rows)} usable sensor samples in the record (fresh, finite, unsaturated)")
    rest_rows = rows[rows < record.rest_ticks]
    noise = _noise_std(record.reading[rest_rows])
    t = record.time_s[rows]
    t_mid = 0.5 * (t[0] + t[-1])
    V = np.empty((len(rows), 6, 10))
    for i, k in enumerate(rows):
        regressor_into(V[i], record.a_S[k], record.alpha_S[k], record.omega_S[k], record.g_S[k])
    weights = np.tile(1.0 / noise, len(rows))
    A = _stacked_matrix(V, t - t_mid, drift) * weights[:, None]
    y = record.reading[rows].reshape(-1) * weights
    names = _unknown_names(A.shape[1])
    svd = _scaled_svd(A)
    cond = conditioning(A, names, svd=svd)
    _require_identifiable(cond, what)

    x_ls, covariance, residual = _least_squares(A, y, svd)
    x_tls, closeness = _total_least_squares(A, y, 10)
    R = np.linalg.qr(A, mode="r")  # |R (x - x_hat)| = |A (x - x_hat)|: the LS metric
    estimates = {}
    tls_note = (f"nearly non-generic (smallest singular value of [A, y] {closeness:.2f} x that of A): unreliable"
                if closeness > TLS_CLOSENESS_WARNING else f"singular value ratio {closeness:.2f}")
    for method, x, note in (("ls", x_ls, ""), ("tls", x_tls, tls_note)):
        estimates[method] = _finish_estimate(method, x, R, A, y, noise, drift, fallback_mass, note)
    return estimates, covariance, cond, noise, t_mid


def _finish_estimate(method: str, x: np.ndarray, R: np.ndarray, A: np.ndarray, y: np.ndarray, noise: np.ndarray,
                     drift: bool, fallback_mass: float, note: str = "") -> ParameterEstimate:
    """The estimate x made physically consistent (projected if needed), with its residual per axis."""
    problems = consistency_problems(x[:10])
    x_final = _project_consistent(x, R, fallback_mass) if problems else x
    residual = (y - A @ x_final).reshape(-1, 6) * noise
    return ParameterEstimate(method=method, phi=frozen_array(x_final[:10]), offset=frozen_array(x_final[10:16]),
                             drift=frozen_array(x_final[16:22] if drift else np.zeros(6)), raw_phi=frozen_array(x[:10]),
                             problems=tuple(problems), residual_rms=frozen_array(np.sqrt(np.mean(residual**2, axis=0))),
                             note=note)


# ---------------------------------------------------------------------------------------
# Static poses


@dataclass(frozen=True)
class StaticParams:
    """Settings of the static calibration.

    Attributes:
        poses: how many static poses (>= 6).
        settle_s: wait after arriving at a pose before averaging [s].
        hold_s: averaging time per pose [s].
        move_speed: speed fraction of the Ruckig moves between poses (0, 1].
        candidates: random wrist orientations the pose choice picks from.
        min_tcp_height_m: TCP height above the table for every pose [m].
        drift: estimate the linear drift too (else the offset is taken as constant over the run).
        seed: seed of the candidate orientations.
    """

    poses: int = 8
    settle_s: float = 0.3
    hold_s: float = 1.0
    move_speed: float = 0.5
    candidates: int = 300
    min_tcp_height_m: float = 0.08
    drift: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.poses, int) and 6 <= self.poses <= 50):
            raise ConfigError("calibration", "static.poses", f"must be an integer in [6, 50], got {self.poses!r}")
        if not (self.settle_s >= 0 and self.hold_s > 0 and 0 < self.move_speed <= 1):
            raise ConfigError("calibration", "static", "settle_s >= 0, hold_s > 0 and move_speed in (0, 1] required")


def _static_matrix(g: np.ndarray, t_centered: np.ndarray, drift: bool) -> np.ndarray:
    """Rows reading = -V(0, 0, 0, g) [m, m c] + offset (+ drift t): (6 K, 10 or 16)."""
    from wtp.control.compensation import regressor

    K = len(g)
    A = np.zeros((K, 6, 16 if drift else 10))
    for k in range(K):
        A[k, :, :4] = -regressor((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), g[k])[:, :4]
        A[k, :, 4:10] = np.eye(6)
        if drift:
            A[k, :, 10:16] = np.eye(6) * t_centered[k]
    return A.reshape(6 * K, -1)


def static_poses(kinematics, tool, params: StaticParams | None = None) -> np.ndarray:
    """(K, 7) wrist orientations about home [rad] for a well-conditioned static regressor.

    Candidates: home with joints 5-7 drawn uniformly within their limits (minus 0.2 rad), the TCP
    above the table. Greedy: start at home, add the candidate that gives the smallest condition
    number of the column-scaled static regressor [-V(0, 0, 0, g), I], then order the poses by
    nearest neighbour from home (short moves).
    """
    from wtp.control.estimation import SensorFrameKinematics

    params = params or StaticParams()
    limits = kinematics.limits
    home = np.array(kinematics.home, dtype=float)
    rng = np.random.default_rng(params.seed)
    frame = SensorFrameKinematics(kinematics)
    zero = np.zeros(7)
    tcp = np.array(tool.tcp_sensor_position_m, dtype=float)
    candidates, gravity = [home], []
    for _ in range(params.candidates):
        q = home.copy()
        q[4:] = rng.uniform(limits.position_lower[4:] + 0.2, limits.position_upper[4:] - 0.2)
        candidates.append(q)
    kept_q = []
    for q in candidates:
        frame.compute(q, zero, zero)
        if frame.data.oMf[frame.frame_id].translation[2] + frame.R_world_sensor[2] @ tcp < params.min_tcp_height_m:
            continue
        kept_q.append(q)
        gravity.append(frame.g_S.copy())
    gravity = np.array(gravity)
    chosen = [0]

    def cost(indices):
        A = _static_matrix(gravity[indices], np.zeros(len(indices)), drift=False)
        s = np.linalg.svd(A / np.maximum(np.linalg.norm(A, axis=0), 1e-300), compute_uv=False)
        return s[0] / s[-1] if s[-1] > 1e-12 else 1e12 / max(s[-1], 1e-300)

    while len(chosen) < params.poses:
        best = min((i for i in range(len(kept_q)) if i not in chosen), key=lambda i: cost(chosen + [i]))
        chosen.append(best)
    poses = [kept_q[i] for i in chosen]
    ordered, remaining = [poses[0]], poses[1:]
    while remaining:
        nearest = int(np.argmin([np.abs(p - ordered[-1]).max() for p in remaining]))
        ordered.append(remaining.pop(nearest))
    return np.array(ordered)


def _run_static(cell, estimator, poses: np.ndarray, params: StaticParams, kinematics):
    """Moves through the poses, holds and averages each, then returns home.

    Returns (t (K,) [s], mean readings (K, 6) [N, N m], mean g_S (K, 3) [m/s^2], noise std per axis
    (6,) within the holds, the run's duration [s], samples averaged per pose)."""
    from wtp.replay.timing import soft_start

    dt = cell.params.control_dt
    home = np.array(kinematics.home, dtype=float)
    cell.reset(home)
    estimator.reset(cell.q_measured.copy())
    settle, hold = int(round(params.settle_s / dt)), max(3, int(round(params.hold_s / dt)))
    q_now = home
    times, means, gravity, deviations = [], [], [], []

    def tick(q, qd):
        cell.set_reference(q, qd)
        cell.step()
        estimator.update(cell.q_measured)

    for pose in poses:
        move = soft_start(q_now, pose, kinematics.limits, params.move_speed, dt)
        for q, qd in zip(move.q[1:], move.qd[1:]):
            tick(q, qd)
        for _ in range(settle):
            tick(pose, np.zeros(7))
        samples, g, t = [], [], []
        for _ in range(hold):
            tick(pose, np.zeros(7))
            if cell.sensor.fresh and not cell.sensor.saturated and np.all(np.isfinite(cell.ft_reading)):
                samples.append(cell.ft_reading.copy())
                g.append(estimator.g_S.copy())
                t.append(cell.time)
        if len(samples) < 3:
            raise CalibrationError(f"static pose {len(times)}: fewer than 3 usable sensor samples while holding")
        samples = np.array(samples)
        times.append(float(np.mean(t)))
        means.append(samples.mean(axis=0))
        gravity.append(np.mean(g, axis=0))
        deviations.append(samples - samples.mean(axis=0))
        q_now = pose
    back = soft_start(q_now, home, kinematics.limits, params.move_speed, dt)
    for q, qd in zip(back.q[1:], back.qd[1:]):
        tick(q, qd)
    noise = np.maximum(np.sqrt(np.mean(np.concatenate(deviations) ** 2, axis=0)), NOISE_FLOOR)
    return np.array(times), np.array(means), np.array(gravity), noise, cell.time, hold


def identify_static(times: np.ndarray, readings: np.ndarray, gravity: np.ndarray, noise: np.ndarray,
                    samples_per_pose: int, drift: bool = True):
    """LS of m, m c, offset (and drift) from averaged static readings (module docstring).

    Returns (x, covariance, conditioning, t_mid [s], whitened residual (K, 6)) with
    x = [m, m cx, m cy, m cz, offset (6)(, drift (6))].
    """
    t_mid = 0.5 * (times[0] + times[-1])
    weights = np.tile(np.sqrt(samples_per_pose) / noise, len(times))
    A = _static_matrix(gravity, times - t_mid, drift) * weights[:, None]
    y = readings.reshape(-1) * weights
    names = PARAMETER_NAMES[:4] + OFFSET_NAMES + (DRIFT_NAMES if drift else ())
    cond = conditioning(A, names)
    _require_identifiable(cond, "the static poses")
    x, covariance, residual = _least_squares(A, y)
    return x, covariance, cond, t_mid, residual


# ---------------------------------------------------------------------------------------
# The whole calibration


def _load(tool_file) -> tuple[dict, object, str]:
    from wtp.config import read_toml, resolve_named_file
    from wtp.paths import TOOLS_DIR
    from wtp.model.tool import tool_from_dict

    path = resolve_named_file(tool_file, TOOLS_DIR, "tool")
    raw = read_toml(path)
    return raw, tool_from_dict(raw, str(path)), str(path)


def calibrate(tool_file: str | Path, *, static: bool = False, seed: int = 0, duration_s: float = 10.0,
              method: str = "ls", true_tool=None, true_mass_scale: float = 1.0,
              excitation_params: ExcitationParams | None = None, static_params: StaticParams | None = None,
              sim_params=None, joint_motion: tuple[np.ndarray, np.ndarray] | None = None,
              drift: bool = True, keep_record: bool = False) -> CalibrationResult:
    """Runs a calibration in the simulated cell and identifies the tool and the sensor's bias.

    Args:
        tool_file: the tool file (path or bare name in tools/): geometry, mount, TCP, grasp and
            the starting guess of the inertial parameters.
        static: static poses (mass, COM, offset; inertia kept from the file) instead of the
            dynamic excitation.
        seed: seed of the simulated sensor and encoder noise (the excitation's design has its own,
            `ExcitationParams.seed`, so that every run drives the same motion).
        duration_s: length of the dynamic excitation [s] (whole base periods).
        method: the dynamic estimate written: "ls" or "tls" (both are computed).
        true_tool: the tool the simulator mounts (default: the file's, mass and inertia scaled by
            `true_mass_scale`).
        excitation_params, static_params: settings (defaults as documented there).
        sim_params: `wtp.cell.sim.SimParams` (default: default sensor and encoders with `seed`).
        joint_motion: (q_ref, qd_ref) per tick, replacing the designed excitation (row 0 the
            resting start): to test what a given motion identifies.
        drift: model the sensor's linear drift (else the offset is constant over the run).
        keep_record: keep the per-tick record in the result.
    """
    from wtp.control.estimation import KalmanMotionEstimator
    from wtp.model.robot import Kinematics
    from wtp.cell.sim import Cell, SimParams
    from wtp.model.tool import with_mass_scaled

    if method not in METHODS:
        raise CalibrationError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    started = time.perf_counter()
    raw, file_tool, source = _load(tool_file)
    if true_tool is None:
        true_tool = file_tool if true_mass_scale == 1.0 else with_mass_scaled(file_tool, true_mass_scale)
    params = sim_params or SimParams(seed=seed)
    kinematics = Kinematics(file_tool)
    cell = Cell(true_tool, params)
    estimator = KalmanMotionEstimator(kinematics, params.control_dt, params.encoder)
    wall = {}
    if static:
        sp = static_params or StaticParams()
        t0 = time.perf_counter()
        poses = static_poses(kinematics, file_tool, sp)
        wall["design"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        times, readings, gravity, noise, duration, per_pose = _run_static(cell, estimator, poses, sp, kinematics)
        wall["simulation"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        x, covariance, cond, t_mid, residual = identify_static(times, readings, gravity, noise, per_pose, sp.drift)
        estimate = _static_estimate(x, file_tool, residual, noise, per_pose, sp.drift)
        uncertainty = _uncertainty(estimate.phi, _pad_covariance(covariance),
                                   np.asarray(file_tool.uncertainty.inertia_kgm2))
        wall["identification"] = time.perf_counter() - t0
        estimates, chosen, excitation, samples, drift_modelled = {"static": estimate}, "static", None, \
            len(poses) * per_pose, sp.drift
        record = None
    else:
        ep = excitation_params or ExcitationParams(duration_s=duration_s)
        t0 = time.perf_counter()
        if joint_motion is None:
            excitation = design_excitation(kinematics, file_tool, ep, params.control_dt,
                                           np.asarray(params.sensor.noise_std))
            q_ref, qd_ref, rest = excitation_reference(excitation, kinematics, ep, params.control_dt)
            what = "the calibration excitation"
        else:
            excitation = None
            q_ref, qd_ref = (np.asarray(v, dtype=float) for v in joint_motion)
            rest = max(1, int(round(ep.rest_s / params.control_dt)))
            what = "the given joint motion"
        wall["design"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        record = record_run(cell, estimator, q_ref, qd_ref, rest)
        wall["simulation"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        estimates, covariance, cond, noise, t_mid = identify_dynamic(record, drift, what, file_tool.mass_kg)
        uncertainty = _uncertainty(estimates["ls"].phi, covariance, None)
        wall["identification"] = time.perf_counter() - t0
        chosen, poses, duration, samples, drift_modelled = method, None, record.duration_s, \
            int(record.usable.sum()), drift
    wall["total"] = time.perf_counter() - started
    return CalibrationResult(
        source=source, raw_file=raw, file_tool=file_tool, true_tool=true_tool, static=static, method=chosen,
        estimates=estimates, covariance=covariance, uncertainty=uncertainty, conditioning=cond,
        noise_std=noise, t_mid_s=float(t_mid), true_bias=cell.sensor.bias_at(t_mid),
        true_drift=np.array(params.sensor.drift_per_s), excitation=excitation, poses=poses,
        duration_s=float(duration), samples=int(samples), wall_s=wall, drift_modelled=drift_modelled,
        record=record if keep_record else None)


def _pad_covariance(covariance: np.ndarray) -> np.ndarray:
    """A static covariance of [m, m c, ...] placed in the phi layout (inertia rows zero)."""
    out = np.zeros((10, 10))
    out[:4, :4] = covariance[:4, :4]
    return out


def _static_estimate(x: np.ndarray, file_tool, residual: np.ndarray, noise: np.ndarray, per_pose: int,
                     drift: bool) -> ParameterEstimate:
    """phi from the static m, m c and the file's inertia about the COM (tool frame, rotated to sensor axes)."""
    from wtp.control.compensation import inertial_vector_from_parameters

    m = float(x[0])
    if not m > 0:
        raise CalibrationError(f"the static poses give a non-positive mass ({m:.4g} kg)")
    c = np.asarray(x[1:4]) / m
    phi = inertial_vector_from_parameters(m, c, file_tool.inertia_com_sensor_kgm2)
    residual_rms = np.sqrt(np.mean((residual * noise / math.sqrt(per_pose)) ** 2, axis=0))
    return ParameterEstimate(method="static", phi=frozen_array(phi), offset=frozen_array(x[4:10]),
                             drift=frozen_array(x[10:16] if drift else np.zeros(6)), raw_phi=frozen_array(phi),
                             problems=(), residual_rms=frozen_array(residual_rms))


# ---------------------------------------------------------------------------------------
# The tool file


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


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise CalibrationError(f"cannot write a non-finite number ({v}) to a tool file")
        return repr(v)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple, np.ndarray)):
        items = [_toml_value(v) for v in value]
        if len(value) and isinstance(value[0], (list, tuple, np.ndarray)):
            return "[\n" + "".join(f"    {item},\n" for item in items) + "]"
        return "[" + ", ".join(items) + "]"
    raise CalibrationError(f"cannot write {type(value).__name__} to a tool file")


def _toml_text(data: dict, header: Sequence[str]) -> str:
    lines = [f"# {line}" for line in header]
    tables = [(k, v) for k, v in data.items() if isinstance(v, dict)]
    lines += [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in tables:
        lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def write_tool_file(result: CalibrationResult, out: str | Path) -> Path:
    """Writes the identified tool file atomically (OUT.part, checked by `load_tool`, renamed to OUT)."""
    from wtp.model.tool import load_tool

    out = Path(out)
    part = out.with_name(out.name + ".part")
    header = [f"Identified by `wtp calibrate` from {result.source}.",
              *(f"{line}" for line in _summary_lines(result))]
    try:
        part.write_text(_toml_text(tool_file_dict(result), header), encoding="utf-8")
        load_tool(part)  # physically consistent and readable, or a ConfigError
        os.replace(part, out)
    except OSError as e:
        part.unlink(missing_ok=True)
        raise CalibrationError(f"cannot write {out}: {e.strerror or e}") from e
    except WtpError:
        part.unlink(missing_ok=True)
        raise
    return out


# ---------------------------------------------------------------------------------------
# Reporting


def _summary_lines(result: CalibrationResult) -> list[str]:
    c = result.conditioning
    if result.static:
        what = (f"static: {len(result.poses)} poses (inertia kept from the input file), "
                f"{result.duration_s:.1f} s simulated")
    else:
        ex = result.excitation
        what = ("dynamic: given joint motion" if ex is None else
                f"dynamic: Fourier excitation, {ex.a.shape[1]} harmonics of {1 / ex.period_s:.3f} Hz, "
                f"{ex.periods} period(s) of {ex.period_s:.1f} s") + f", {result.duration_s:.1f} s simulated"
    offset = "offset + linear drift" if result.drift_modelled else "constant offset (no drift term)"
    return [what + f", {result.samples} sensor samples, {offset}",
            f"estimate written: {result.method}; uncertainty: {UNCERTAINTY_SIGMAS:g} sigma of the LS covariance",
            f"condition number {c.condition_number:.1f}, rank {c.rank}/{len(c.names)} (tolerance "
            f"{c.tolerance:g} x the largest singular value)"]


def report_lines(result: CalibrationResult) -> list[str]:
    """Human-readable report: conditioning, estimates vs the file (and the simulated truth), timing."""
    c = result.conditioning
    lines = [f"wtp calibrate {result.source}"] + [f"  {line}" for line in _summary_lines(result)]
    lines.append("  smallest singular values of the whitened, column-scaled regressor (and their direction):")
    lines += [f"    {text}" for text in c.smallest]
    file_tool, true_tool = result.file_tool, result.true_tool
    true_differs = true_tool is not file_tool
    columns = ["file"] + (["simulated true"] if true_differs else []) + list(result.estimates)

    def quantities(mass, com, inertia):
        I = inertia
        return [mass, *(com * 1e3), I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]]

    rows = {"file": quantities(file_tool.mass_kg, np.asarray(file_tool.com_sensor_m),
                               np.asarray(file_tool.inertia_com_sensor_kgm2))}
    if true_differs:
        rows["simulated true"] = quantities(true_tool.mass_kg, np.asarray(true_tool.com_sensor_m),
                                            np.asarray(true_tool.inertia_com_sensor_kgm2))
    for name, est in result.estimates.items():
        rows[name] = quantities(est.mass_kg, est.com_sensor_m, est.inertia_com_sensor_kgm2)
    labels = ["mass [kg]", "com x [mm]", "com y [mm]", "com z [mm]", "Ixx [kg m^2]", "Ixy", "Ixz", "Iyy", "Iyz", "Izz"]
    lines.append("  estimate vs the file (sensor axes; inertia about the COM):")
    lines.append("    " + f"{'':14s}" + "".join(f"{col:>16s}" for col in columns))
    for i, label in enumerate(labels):
        fmt = "{:16.4f}" if i < 4 else "{:16.3e}"
        lines.append("    " + f"{label:14s}" + "".join(fmt.format(rows[col][i]) for col in columns))
    if result.static:
        lines.append("    (static: the inertia is the file's)")
    lines.append("  sensor offset at mid-run [N, N m]" + (" and drift [N/s, N m/s]" if result.drift_modelled else ""))
    lines.append("    " + f"{'':14s}" + "".join(f"{a:>10s}" for a in AXIS_NAMES))
    lines.append("    " + f"{'simulated':14s}" + "".join(f"{v:10.4f}" for v in result.true_bias))
    for name, est in result.estimates.items():
        lines.append("    " + f"{name:14s}" + "".join(f"{v:10.4f}" for v in est.offset))
    if result.drift_modelled:
        lines.append("    " + f"{'drift sim.':14s}" + "".join(f"{v:10.2e}" for v in result.true_drift))
        for name, est in result.estimates.items():
            lines.append("    " + f"{'drift ' + name:14s}" + "".join(f"{v:10.2e}" for v in est.drift))
    for name, est in result.estimates.items():
        state = ("physically consistent as estimated" if not est.problems else
                 "projected onto the physically consistent set (" + "; ".join(est.problems) + ")")
        lines.append(f"  {name}: {state}; residual RMS " + ", ".join(f"{v:.3g}" for v in est.residual_rms)
                     + (f"; {est.note}" if est.note else ""))
    u = result.uncertainty
    lines.append(f"  uncertainty ({UNCERTAINTY_SIGMAS:g} sigma): mass {u.mass_kg:.2g} kg, COM "
                 + ", ".join(f"{v * 1e3:.2g}" for v in u.com_m) + " mm, inertia "
                 + ", ".join(f"{v:.2g}" for v in u.inertia_kgm2) + " kg m^2"
                 + (" (the file's)" if result.static else ""))
    w = result.wall_s
    lines.append(f"  wall time {w['total']:.1f} s (design {w['design']:.1f} s, simulation {w['simulation']:.1f} s, "
                 f"identification {w['identification']:.1f} s)")
    return lines


def run_calibration_cli(tool_file: Path, out: Path, static: bool, seed: int, duration_s: float, method: str,
                        true_mass_scale: float, echo=print) -> CalibrationResult:
    """`wtp calibrate`: calibrate, print the report, write OUT atomically."""
    if not (math.isfinite(true_mass_scale) and true_mass_scale > 0):
        raise CalibrationError(f"--true-mass-scale must be a positive number, got {true_mass_scale!r}")
    if not (math.isfinite(duration_s) and MIN_DURATION_S <= duration_s <= 600):
        raise CalibrationError(f"--duration must be between {MIN_DURATION_S:g} and 600 s, got {duration_s!r}")
    if not Path(out).parent.is_dir():
        raise CalibrationError(f"cannot write {out}: the folder {Path(out).parent} does not exist")
    result = calibrate(tool_file, static=static, seed=seed, duration_s=duration_s, method=method,
                       true_mass_scale=true_mass_scale)
    for line in report_lines(result):
        echo(line)
    path = write_tool_file(result, out)
    echo(f"  wrote {path}")
    return result
