"""Physical consistency of the ten inertial parameters phi: the checks, and the projection onto the consistent set.

Mass > 0, inertia about the COM positive definite and satisfying the triangle inequality. An
estimate that is not is projected: the constrained fit minimises |R (x(theta) - x_hat)| over
theta = (log m, c, L, offset, drift), the inertia about the COM being tr(S) E - S with
S = L L^T the COM's second moment of mass (SPD and triangle-consistent by construction).
"""

from __future__ import annotations

import math

import numpy as np

from wtp.model.tool import GYRATION_MIN_M

__all__ = ["CONSISTENCY_MARGIN", "com_inertia", "consistency_problems", "project_consistent"]

CONSISTENCY_MARGIN = 1e-6
"""Relative margin of the consistency checks: smallest principal moment > margin * trace, and
the triangle inequality with that slack, so that `load_tool` accepts what is written."""

def com_inertia(phi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], COM (3,) [m], inertia about the COM (3, 3) [kg m^2]) from phi, sensor axes."""
    m = float(phi[0])
    c = np.asarray(phi[1:4]) / m if m != 0 else np.zeros(3)
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz = phi[4:10]
    I_o = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    return m, c, I_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c))


def consistency_problems(phi: np.ndarray) -> list[str]:
    """Why phi is not a physical rigid body (empty if it is): mass, SPD inertia about the COM, triangle inequality."""
    m, _, I_c = com_inertia(np.asarray(phi, dtype=float))
    if not m > 0:
        return [f"mass {m:.4g} kg is not positive"]
    moments = np.linalg.eigvalsh(0.5 * (I_c + I_c.T))
    slack = CONSISTENCY_MARGIN * abs(moments.sum())
    problems = []
    if moments[0] <= slack:
        problems.append(f"inertia about the COM is not positive definite (principal moments "
                        f"{', '.join(f'{v:.3g}' for v in moments)} kg m^2)")
    elif moments[0] < 1.001 * m * GYRATION_MIN_M ** 2:
        problems.append(f"smallest principal moment {moments[0]:.3g} kg m^2 is below mass * "
                        f"({1e3 * GYRATION_MIN_M:g} mm)^2 (thinner than any tool)")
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
    """phi with the COM second moment's eigenvalues raised to >= 2 CONSISTENCY_MARGIN x its trace and
    to what `load_tool` asks of the smallest principal moment (a projection converges onto the boundary of the consistent set; this steps just inside)."""
    from wtp.control.compensation import inertial_vector_from_parameters

    m, c, I_c = com_inertia(phi)
    second_moment = 0.5 * np.trace(I_c) * np.eye(3) - I_c
    w, U = np.linalg.eigh(0.5 * (second_moment + second_moment.T))
    # a principal moment is the sum of two of w: each w at least half the tool file's smallest moment too
    w = np.maximum(w, max(2.5 * CONSISTENCY_MARGIN * max(float(w.sum()), 1e-300), 0.51 * m * GYRATION_MIN_M ** 2))
    second_moment = (U * w) @ U.T
    return inertial_vector_from_parameters(m, c, np.trace(second_moment) * np.eye(3) - second_moment)


def _theta_from_phi(phi: np.ndarray, fallback_mass: float) -> np.ndarray:
    m, c, I_c = com_inertia(phi)
    if not m > 0:
        m, c = fallback_mass, np.zeros(3)
    second_moment = 0.5 * np.trace(I_c) * np.eye(3) - I_c
    w, U = np.linalg.eigh(0.5 * (second_moment + second_moment.T))
    floor = max(1e-3 * max(w.max(), 0.0), 1e-12)
    L = np.linalg.cholesky((U * np.maximum(w, floor)) @ U.T)
    return np.concatenate([[math.log(m)], c, L[np.tril_indices(3)]])


def project_consistent(x_hat: np.ndarray, R: np.ndarray, fallback_mass: float) -> np.ndarray:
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
