"""Identification: the stacked regressor of a calibration record, its conditioning, LS and TLS estimates, results.

See the package docstring (wtp.calibration) for the model, the estimators and identifiability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from wtp.calibration.consistency import com_inertia, consistency_problems, project_consistent
from wtp.config import frozen_array
from wtp.errors import CalibrationError

__all__ = ["AXIS_NAMES", "PARAMETER_NAMES", "RANK_TOLERANCE", "CalibrationRecord", "Conditioning",
           "ParameterEstimate", "conditioning", "identify_dynamic", "identify_static",
           "stacked_matrix", "static_matrix", "uncertainty_of", "widened_for_tls"]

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
TLS_CLOSENESS_WARNING = 0.9
"""TLS is flagged unreliable when the smallest singular value of the scaled [A, y] exceeds this
fraction of the smallest singular value of the scaled A (a nearly non-generic problem)."""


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


def stacked_matrix(V: np.ndarray, t_centered: np.ndarray, drift: bool) -> np.ndarray:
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
        return com_inertia(self.phi)[1]

    @property
    def inertia_com_sensor_kgm2(self) -> np.ndarray:
        return com_inertia(self.phi)[2]

    @property
    def projected(self) -> bool:
        return bool(self.problems)


def uncertainty_of(phi: np.ndarray, covariance: np.ndarray, inertia_bounds: np.ndarray | None):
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


def widened_for_tls(uncertainty, tls_phi: np.ndarray, ls_phi: np.ndarray):
    """The bound to write beside a TLS estimate: per parameter, the LS bound plus |TLS - LS| (mass, COM per sensor
    axis, inertia about the sensor origin).

    The covariance is the LS one; TLS has no covariance of its own and can sit many of those sigmas from LS (a
    0.1 kg tool: mass 6-7 g off with a 1 g bound). LS is unbiased within its bound, so the truth lies within
    3 sigma_LS of theta_LS, and then within |theta_TLS - theta_LS| + 3 sigma_LS of theta_TLS (the triangle
    inequality): the sum, not the larger of the two, covers the estimate written."""
    from wtp.model.tool import ParameterUncertainty

    tls_phi, ls_phi = np.asarray(tls_phi, dtype=float), np.asarray(ls_phi, dtype=float)
    com_difference = np.abs(tls_phi[1:4] / tls_phi[0] - ls_phi[1:4] / ls_phi[0])
    return ParameterUncertainty(mass_kg=float(uncertainty.mass_kg) + abs(float(tls_phi[0] - ls_phi[0])),
                                com_m=np.asarray(uncertainty.com_m, dtype=float) + com_difference,
                                inertia_kgm2=np.asarray(uncertainty.inertia_kgm2, dtype=float)
                                + np.abs(tls_phi[4:10] - ls_phi[4:10]))


def _noise_std(reading: np.ndarray) -> np.ndarray:
    return np.maximum(reading.std(axis=0), NOISE_FLOOR) if len(reading) > 2 else NOISE_FLOOR.copy()


def identify_dynamic(record: CalibrationRecord, drift: bool = True, what: str = "the calibration motion",
                     fallback_mass: float = 1.0) -> tuple[dict, np.ndarray, Conditioning, np.ndarray, float]:
    """LS and TLS estimates, each made consistent, from a recorded run (wtp.calibration docstring).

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
    A = stacked_matrix(V, t - t_mid, drift) * weights[:, None]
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
    x_final = project_consistent(x, R, fallback_mass) if problems else x
    residual = (y - A @ x_final).reshape(-1, 6) * noise
    return ParameterEstimate(method=method, phi=frozen_array(x_final[:10]), offset=frozen_array(x_final[10:16]),
                             drift=frozen_array(x_final[16:22] if drift else np.zeros(6)), raw_phi=frozen_array(x[:10]),
                             problems=tuple(problems), residual_rms=frozen_array(np.sqrt(np.mean(residual**2, axis=0))),
                             note=note)


def static_matrix(g: np.ndarray, t_centered: np.ndarray, drift: bool) -> np.ndarray:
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


def identify_static(times: np.ndarray, readings: np.ndarray, gravity: np.ndarray, noise: np.ndarray,
                    samples_per_pose: int, drift: bool = True):
    """LS of m, m c, offset (and drift) from averaged static readings (wtp.calibration docstring).

    Returns (x, covariance, conditioning, t_mid [s], whitened residual (K, 6)) with
    x = [m, m cx, m cy, m cz, offset (6)(, drift (6))].
    """
    t_mid = 0.5 * (times[0] + times[-1])
    weights = np.tile(np.sqrt(samples_per_pose) / noise, len(times))
    A = static_matrix(gravity, times - t_mid, drift) * weights[:, None]
    y = readings.reshape(-1) * weights
    names = PARAMETER_NAMES[:4] + OFFSET_NAMES + (DRIFT_NAMES if drift else ())
    cond = conditioning(A, names)
    _require_identifiable(cond, "the static poses")
    x, covariance, residual = _least_squares(A, y)
    return x, covariance, cond, t_mid, residual
