"""A jerk-bounded path velocity profile along a segment, by linear programming on TOPP-RA's grid.

TOPP-RA's time-optimal profile switches between full acceleration and full braking; box
filtering its time law bounds the jerk of the switching but not where the path bends: at a
corner among closely taught vias the filter averages the path speed across the valley that the
acceleration limit dictates, which then overshoots both the acceleration and the jerk, and
capping the speed there until the samples hold cost up to 30 % of the duration on the shipped
programs. Here the profile is instead chosen with the jerk as a constraint:

Variables x_i = sd^2 at the grid points (u_i = (x_{i+1} - x_i) / (2 h_i) the constant path
acceleration of interval i, as TOPP-RA's time law), x_0 = x_N = 0, and

- velocity: 0 <= x_i <= TOPP-RA's x_i (its profile is the pointwise largest one that holds the
  velocity and acceleration limits, so this bound costs nothing and keeps the jerk constraint
  below conservative);
- acceleration (toppra's interpolation discretisation): |q'(s_i) u_i + q''(s_i) x_i| <= a and
  |q'(s_{i+1}) u_i + q''(s_{i+1}) x_{i+1}| <= a, per joint;
- jerk: the joint acceleration of interval i, A_i (the mean of those two), changes between
  consecutive intervals by at most J tau_i, tau_i = (h_{i-1} + h_i) / 2 / sqrt(x_ref) the
  shortest time between the intervals' middles with x <= x_ref (x_ref the largest TOPP-RA x of
  the three grid points around), so the constraint is linear and never optimistic;
- objective: the first-order decrease of the duration sum(h / sqrt(x)) at TOPP-RA's profile.

The LP is solved with rows generated lazily (those that TOPP-RA's profile comes near, then
those the solution violates; HiGHS, scipy.optimize.linprog). Its profile is then played with
`BoxFilteredLaw` (a short window that smooths the steps of the piecewise-constant path
acceleration at the grid points) and checked on the samples by `wtp.replay.toppra_timing`,
which scales the bounds of this LP down around a sample that still exceeds a limit
(`JerkProfile.tighten`) and solves again.
"""

from __future__ import annotations

import numpy as np

NEAR_ACTIVE = 0.9
"""Rows whose value reaches this fraction of their bound at the last solution (first: at TOPP-RA's
profile) start in the LP; so do those a solution comes near, with the violated ones."""
ROW_ROUNDS = 12
"""Row generation rounds at most (the rows violated by the solution are added each round)."""


class JerkProfile:
    """The LP of one segment (module docstring); `solve()` -> x at the grid points, or None."""

    def __init__(self, seg, grid: np.ndarray, x_topp: np.ndarray, alim: np.ndarray, jlim: np.ndarray):
        import scipy.sparse as sp

        self.grid, self.x_topp = np.asarray(grid, float), np.asarray(x_topp, float)
        n = len(grid) - 1
        h = np.diff(self.grid)
        q1, q2 = seg(self.grid, 1), seg(self.grid, 2)
        k = np.arange(n)
        U = sp.csr_matrix((np.r_[-0.5 / h, 0.5 / h], (np.r_[k, k], np.r_[k, k + 1])), shape=(n, n + 1))
        X0 = sp.csr_matrix((np.ones(n), (k, k)), shape=(n, n + 1))
        X1 = sp.csr_matrix((np.ones(n), (k, k + 1)), shape=(n, n + 1))
        D = sp.csr_matrix((np.r_[-np.ones(n - 1), np.ones(n - 1)], (np.r_[k[:-1], k[:-1]], np.r_[k[:-1], k[1:]])),
                          shape=(max(n - 1, 0), n))
        start = [sp.diags(q1[:-1, j]) @ U + sp.diags(q2[:-1, j]) @ X0 for j in range(q1.shape[1])]
        end = [sp.diags(q1[1:, j]) @ U + sp.diags(q2[1:, j]) @ X1 for j in range(q1.shape[1])]
        acceleration = sp.vstack(start + end).tocsr()
        mean = [0.5 * (a + b) for a, b in zip(start, end)]  # A_i, the acceleration of interval i
        # Jerk rows: A_{i+1} - A_i between intervals, and A_0, A_{n-1} from and to rest at the stops.
        first = sp.csr_matrix(([1.0], ([0], [0])), shape=(1, n))
        last = sp.csr_matrix(([1.0], ([0], [n - 1])), shape=(1, n))
        # ... and the step of the acceleration at the grid point between intervals, q'(s_i) (u_i - u_{i-1}),
        # by itself: a solution may zigzag u against the path's own change of acceleration, which the
        # difference of the means hides but the samples see.
        steps = [sp.diags(q1[1:-1, j]) @ (D @ U) for j in range(q1.shape[1])]
        jerk = sp.vstack([sp.vstack([D @ A, first @ A, last @ A, step]) for A, step in zip(mean, steps)]).tocsr()
        self.rows = sp.vstack([acceleration, -acceleration, jerk, -jerk]).tocsr()
        self.ndof, self.h, self.jlim = q1.shape[1], h, np.asarray(jlim, float)
        # Where each row acts (its grid point) and its nominal bound.
        acc_at = np.r_[np.tile(k, self.ndof), np.tile(k + 1, self.ndof)]
        jerk_at = np.tile(np.r_[k[1:], 1, n - 1, k[1:]], self.ndof)
        self.at = np.r_[acc_at, acc_at, jerk_at, jerk_at]
        self.is_jerk = np.r_[np.zeros(2 * len(acc_at), bool), np.ones(2 * len(jerk_at), bool)]
        self.acc_bound = np.r_[np.repeat(alim, n), np.repeat(alim, n)]
        self.scale = np.ones((2, len(self.grid)))  # per grid point: acceleration, jerk bounds acting there
        self.x_cap = self.x_topp.copy()  # velocity bounds (tightened where the samples exceed it)
        self.x_cap[0] = self.x_cap[-1] = 0.0
        self.x_last = None  # the last solution (its near-active rows start the next solve)
        self.reference(self.x_topp)

    def reference(self, x_ref: np.ndarray) -> None:
        """Linearise the jerk rows at x <= x_ref (module docstring); the objective too."""
        self.x_ref = np.minimum(np.asarray(x_ref, float), self.x_topp)
        x, h = self.x_ref, self.h
        ref = np.maximum.reduce([x[:-2], x[1:-1], x[2:]]) if len(h) > 1 else np.zeros(0)
        between = 0.5 * (h[:-1] + h[1:]) / np.sqrt(np.maximum(ref, 1e-12))
        tau = np.r_[between,
                    # from rest to the middle of the first interval (constant path acceleration), and back
                    np.sqrt(2.0) * h[0] / np.sqrt(max(x[min(1, len(x) - 1)], 1e-12)),
                    np.sqrt(2.0) * h[-1] / np.sqrt(max(x[max(len(x) - 2, 0)], 1e-12)), between]
        jerk_bound = (self.jlim[:, None] * tau[None, :]).ravel()
        self.nominal = np.r_[self.acc_bound, self.acc_bound, jerk_bound, jerk_bound]
        hbar = np.r_[h[:1] / 2, 0.5 * (h[:-1] + h[1:]), h[-1:] / 2]
        self.cost = -hbar / np.maximum(x, 1e-3) ** 1.5

    def tighten(self, s: float, radius: float, factor: float, quantity: str) -> None:
        """Scale the "velocity" (x), "acceleration" or "jerk" bounds acting within `radius` [rad] of
        path parameter `s` by `factor` < 1 (of the quantity itself)."""
        near = np.abs(self.grid - s) <= radius
        if quantity == "velocity":
            self.x_cap[near] *= factor ** 2
        else:
            self.scale[int(quantity == "jerk"), near] *= factor

    def solve(self) -> np.ndarray | None:
        from scipy.optimize import linprog

        bounds = np.column_stack([np.zeros(len(self.grid)), np.minimum(self.x_cap, self.x_ref)])
        bound = self.nominal * self.scale[self.is_jerk.astype(int), self.at]
        # The rows near their bound at the last solution start (a tightened LP binds mostly where the
        # last one did; the first starts from those TOPP-RA's profile comes near or violates).
        start = self.x_last if self.x_last is not None else self.x_ref
        active = np.flatnonzero(self.rows @ start > NEAR_ACTIVE * bound)
        for _ in range(ROW_ROUNDS):
            result = linprog(self.cost, A_ub=self.rows[active], b_ub=bound[active], bounds=bounds,
                             method="highs", options={"presolve": False})
            if result.status != 0:
                return None
            x = np.clip(result.x, bounds[:, 0], bounds[:, 1])
            value = self.rows @ x
            outside = np.ones(len(bound), bool)
            outside[active] = False  # the solver holds those to its tolerance (the samples are checked later)
            if not np.any(outside & (value > bound * (1 + 1e-6) + 1e-9)):
                self.x_last = x
                return x
            # The violated rows and those the solution comes near join (fewer rounds than the violated alone).
            active = np.union1d(active, np.flatnonzero(value > NEAR_ACTIVE * bound))
        return None
