"""TOPP-RA's two passes (controllable sets backward, greedy forward), compiled: toppra's algorithm on its own constraint data.

toppra 0.6's `TOPPRA.compute_parameterization` runs its per-grid-point loop in Python (two
stage LPs per point backward, one forward, through its Cython "seidel" wrapper); on a 60 s
program of ~9000 grid points that loop was ~90 % of the planning time. Here the same passes run
in one numba kernel on the same stage LPs:

- the constraint data come from toppra itself (each constraint's `compute_constraint_params` on
  the segment and grid), assembled as its seidel wrapper does into rows `a u + b x + c <= 0` per
  grid point (u the path acceleration, x the squared path velocity), plus bounds on u and x;
- each stage LP has two variables and is solved by Seidel's incremental method (the optimum of
  the box, then each violated row in turn: a one-variable LP along that row's line), warm-started
  with the previous optimum's active rows, with toppra's tolerances (1e-10 feasibility, 1e-8
  parallel-row infeasibility, |u|, |x| <= 1e8);
- the passes keep toppra's numerics: the backward pass computes [min, max] of x_i over the stage
  LP with x_i + 2 delta_i u_i in K_{i+1} (the max with a 1e-9 tie-break on u), clips the lower
  end at 0; the forward pass takes the largest u at x_i, then x_{i+1} = max(x - 1e-8,
  0.9999 x) clipped into K_{i+1}, and on a failed step lowers x_i (by 0.1 % or 1e-8) up to 10
  times.

The result equals toppra's to round-off (a test compares the path velocities on random
segments); the stage LPs' optima are unique, so only the order of floating-point operations can
differ.
"""

from __future__ import annotations

import numpy as np

from wtp.jit import kernel

_TINY = 1e-10
_SMALL = 1e-8
_VAR_MIN, _VAR_MAX = -1e8, 1e8
_INF = 1e10
# The passes' own tolerances (toppra.constants), not the stage LPs'.
_PASS_TINY = 1e-8
_PASS_SMALL = 1e-5
_MAX_TRIES = 10


@kernel
def _line_lp(direction, rows_a, rows_b, n, low, high):
    """max direction * t s.t. rows_a[k] t + rows_b[k] <= 0 (k < n), low <= t <= high.
    Returns (feasible, t, index of the bounding row: -1 low, -2 high)."""
    lo, hi = low, high
    lo_row, hi_row = -1, -2
    for k in range(n):
        if rows_a[k] > _TINY:
            t = -rows_b[k] / rows_a[k]
            if t < hi:
                hi, hi_row = t, k
        elif rows_a[k] < -_TINY:
            t = -rows_b[k] / rows_a[k]
            if t > lo:
                lo, lo_row = t, k
    if lo > hi:
        return False, 0.0, 0
    if abs(direction) < _TINY or direction < 0:
        return True, lo, lo_row
    return True, hi, hi_row


@kernel
def _stage_lp(v0, v1, a, b, c, low0, low1, high0, high1, active, order, line_a, line_b):
    """max v0 u + v1 x s.t. a u + b x + c <= 0 (rows), low <= (u, x) <= high.

    `active` (2,) the rows active at the previous optimum (tried first; updated), `order`,
    `line_a`, `line_b` scratch. Returns (feasible, u, x)."""
    m = a.shape[0]
    if low0 > high0 or low1 > high1:
        return False, 0.0, 0.0
    u = high0 if v0 > _TINY else low0
    x = high1 if v1 > _TINY else low1
    lows = (low0, low1)
    highs = (high0, high1)
    if 0 <= active[0] < m and 0 <= active[1] < m and active[0] != active[1]:
        order[0], order[1] = active[1], active[0]
        k = 2
        for i in range(m):
            if i != active[0] and i != active[1]:
                order[k] = i
                k += 1
    else:
        for i in range(m):
            order[i] = i
    # The box's optimum is active until a row is (as toppra records it: -1 / -2 low / high u, -3 / -4 x).
    new_active0 = -2 if v0 > _TINY else -1
    new_active1 = -4 if v1 > _TINY else -3
    for k in range(m):
        i = order[k]
        if a[i] * u + b[i] * x + c[i] < _TINY:
            continue
        new_active0 = i
        norm = a[i] * a[i] + b[i] * b[i]
        # The line a u + b x + c = 0: its point nearest the origin and its direction.
        p0, p1 = -a[i] * c[i] / norm, -b[i] * c[i] / norm
        d0, d1 = -b[i], a[i]
        direction = d0 * v0 + d1 * v1
        n = k + 4
        for j in range(n):
            if j == k:
                aj, bj, cj = -1.0, 0.0, lows[0]
            elif j == k + 1:
                aj, bj, cj = 1.0, 0.0, -highs[0]
            elif j == k + 2:
                aj, bj, cj = 0.0, -1.0, lows[1]
            elif j == k + 3:
                aj, bj, cj = 0.0, 1.0, -highs[1]
            else:
                r = order[j]
                aj, bj, cj = a[r], b[r], c[r]
            along = d0 * aj + d1 * bj
            offset = cj + p1 * bj + p0 * aj
            if along > _TINY:
                line_a[j], line_b[j] = 1.0, offset / along
            elif along < -_TINY:
                line_a[j], line_b[j] = -1.0, -offset / along
            else:
                if offset > _SMALL:
                    return False, 0.0, 0.0
                line_a[j], line_b[j] = 0.0, -1.0
        ok, t, row = _line_lp(direction, line_a, line_b, n, -_INF, _INF)
        if not ok:
            return False, 0.0, 0.0
        u, x = p0 + t * d0, p1 + t * d1
        if row < k:
            new_active1 = order[row] if row >= 0 else row
        elif row == k:
            new_active1 = -1
        elif row == k + 1:
            new_active1 = -2
        elif row == k + 2:
            new_active1 = -3
        elif row == k + 3:
            new_active1 = -4
        else:
            return False, 0.0, 0.0
    active[0], active[1] = new_active0, new_active1
    return True, u, x


@kernel
def _set_next(a, b, c, i, n_stages, delta, x_next_min, x_next_max):
    """Rows 0 and 1 of stage i: x_next_min <= x + 2 delta u <= x_next_max (none at the last stage)."""
    if i < n_stages:
        a[i, 0], b[i, 0], c[i, 0] = -2.0 * delta, -1.0, x_next_min
        a[i, 1], b[i, 1], c[i, 1] = 2.0 * delta, 1.0, -x_next_max
    else:
        a[i, 0], b[i, 0], c[i, 0] = 0.0, 0.0, -1.0
        a[i, 1], b[i, 1], c[i, 1] = 0.0, 0.0, -1.0


@kernel
def passes(a, b, c, low, high, deltas, x_end):
    """TOPP-RA on assembled stage data (module docstring), at rest at the start (x_0 = 0).

    a, b, c: (N+1, m) rows, their first two columns reserved for the next-stage constraint;
    low, high: (N+1, 2) bounds of (u, x); deltas: (N,) grid steps; x_end: x at the end.
    Returns (ok, xs (N+1,), us (N,)); ok is 0 if the path is not controllable, -1 if the forward
    pass failed (as toppra's return codes)."""
    n_stages = deltas.shape[0]
    m = a.shape[1]
    order = np.zeros(m, dtype=np.int64)
    line_a = np.zeros(m + 4)
    line_b = np.zeros(m + 4)
    up = np.zeros(2, dtype=np.int64)
    down = np.zeros(2, dtype=np.int64)
    K = np.zeros((n_stages + 1, 2))
    K[n_stages, 0] = K[n_stages, 1] = x_end
    xs = np.zeros(n_stages + 1)
    us = np.zeros(n_stages)
    for i in range(n_stages - 1, -1, -1):
        _set_next(a, b, c, i, n_stages, deltas[i], K[i + 1, 0], K[i + 1, 1])
        # The largest x (a hair of u breaks ties), then the smallest.
        ok_hi, _, x_hi = _stage_lp(-1e-9, 1.0, a[i], b[i], c[i], low[i, 0], low[i, 1], high[i, 0], high[i, 1],
                                   down, order, line_a, line_b)
        ok_lo, _, x_lo = _stage_lp(1e-9, -1.0, a[i], b[i], c[i], low[i, 0], low[i, 1], high[i, 0], high[i, 1],
                                   up, order, line_a, line_b)
        if not (ok_hi and ok_lo):
            return 0, xs, us
        K[i, 0], K[i, 1] = max(x_lo, 0.0), x_hi
    if K[0, 0] > _PASS_SMALL or K[0, 1] + _PASS_SMALL < 0.0:
        return 0, xs, us
    tries = 0  # the forward pass warm-starts from the backward pass's last active rows, as toppra's
    i = 0
    while i < n_stages:
        _set_next(a, b, c, i, n_stages, deltas[i], K[i + 1, 0], K[i + 1, 1])
        lo_x = max(low[i, 1], xs[i])
        hi_x = min(high[i, 1], xs[i])
        ok, u, _ = _stage_lp(2.0 * deltas[i], 1.0, a[i], b[i], c[i], low[i, 0], lo_x, high[i, 0], hi_x,
                             down, order, line_a, line_b)
        if not ok:
            if tries < _MAX_TRIES:
                xs[i] = max(xs[i] - _PASS_TINY, 0.999 * xs[i])
                tries += 1
                continue
            return -1, xs, us
        tries = 0
        us[i] = u
        x_next = xs[i] + 2.0 * deltas[i] * u
        x_next = max(x_next - _PASS_TINY, 0.9999 * x_next)
        xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
        i += 1
    return 1, xs, us


def stage_data(constraints: list, path, grid: np.ndarray) -> tuple[np.ndarray, ...]:
    """(a, b, c, low, high) of every grid point from toppra's canonical linear constraints, assembled
    as its seidel wrapper does (rows F a u + F b x + F c - g <= 0 after two reserved rows)."""
    n = len(grid)
    a_parts, b_parts, c_parts = [np.zeros((n, 2))], [np.zeros((n, 2))], [np.zeros((n, 2))]
    low = np.full((n, 2), _VAR_MIN)
    high = np.full((n, 2), _VAR_MAX)
    for constraint in constraints:
        a, b, c, F, g, ubound, xbound = constraint.compute_constraint_params(path, grid)
        if a is not None:
            if constraint.identical:
                a_parts.append(a.dot(F.T))
                b_parts.append(b.dot(F.T))
                c_parts.append(c.dot(F.T) - g)
            else:
                a_parts.append(np.einsum("imk,ik->im", F, a))
                b_parts.append(np.einsum("imk,ik->im", F, b))
                c_parts.append(np.einsum("imk,ik->im", F, c) - g)
        if ubound is not None:
            low[:, 0] = np.maximum(low[:, 0], ubound[:, 0])
            high[:, 0] = np.minimum(high[:, 0], ubound[:, 1])
        if xbound is not None:
            low[:, 1] = np.maximum(low[:, 1], xbound[:, 0])
            high[:, 1] = np.minimum(high[:, 1], xbound[:, 1])
    return (np.ascontiguousarray(np.hstack(a_parts)), np.ascontiguousarray(np.hstack(b_parts)),
            np.ascontiguousarray(np.hstack(c_parts)), low, high)
