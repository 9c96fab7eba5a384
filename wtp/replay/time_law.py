"""Time laws along a path segment: the path parameter s [rad] as a function of time [s].

- `ConstantAccelerationLaw`: TOPP-RA's solution, path velocities at grid points with a constant
  path acceleration between them (toppra's `ParametrizeConstAccel`), evaluated vectorised.
- `BoxFilteredLaw`: that law averaged over a sliding window of `width` seconds. Averaging s(t)
  keeps the motion ON the path (only the time law changes) and makes the path acceleration
  continuous with a bounded rate: the filtered jerk is (acceleration at t - acceleration at
  t - width) / width, so a window of (largest acceleration swing) / (jerk limit) bounds it. Each
  end gains width / 2 of ramp, so the segment lasts `width` longer; the arm starts and ends at
  rest with zero acceleration.
- `TimedSegment`: a law on a `PathSegment`, stretched uniformly (slowed by a factor 1 / rate <=
  1 + dt / duration) so that it lasts a whole number of samples; joint states at any time.

The uniform stretch replaces an earlier per-pose warp that delayed every via to the next sample:
with vias ~20 ms apart (pick_and_place) its curvature added up to 40 % of the acceleration
limit, which the re-timing then paid for by slowing the whole segment (acceleration factors
0.55-0.77, durations up to 23 % longer). A uniform stretch adds nothing: velocities scale by the
rate, accelerations by its square. The vias are then passed between samples, at their exact
times (`TimedSegment.knot_times`).
"""

from __future__ import annotations

import math

import numpy as np

from wtp.replay.path import PathSegment
from wtp.replay.trajectory import check_duration

TABLE_STEP_S = 0.0005
"""Time step of the table from which a filtered law's pose times are first interpolated [s]."""
NEWTON_STEPS = 3
"""Newton steps that then refine them (each squares the error: from ~1e-7 s to round-off)."""


class ConstantAccelerationLaw:
    """TOPP-RA's time law of a segment: path velocities `sd` [rad/s] at `grid` [rad], constant path
    acceleration between grid points; at rest before 0 and after `duration`."""

    def __init__(self, grid: np.ndarray, sd: np.ndarray):
        self.grid, self.sd = np.asarray(grid, float), np.asarray(sd, float)
        ds = np.diff(self.grid)
        self.tau = np.concatenate([[0.0], np.cumsum(2.0 * ds / (self.sd[:-1] + self.sd[1:]))])
        self.u = (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds)
        h = np.diff(self.tau)
        # S(tau) = integral of s from 0 to tau, at the grid times (for the box filter).
        self.area = np.concatenate([[0.0], np.cumsum(self.grid[:-1] * h + self.sd[:-1] * h ** 2 / 2
                                                     + self.u * h ** 3 / 6)])
        self.duration = float(self.tau[-1])

    def _interval(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        clipped = np.clip(tau, 0.0, self.duration)
        i = np.clip(np.searchsorted(self.tau, clipped, side="right") - 1, 0, len(self.u) - 1)
        return i, clipped - self.tau[i]

    def state(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s [rad], ds/dt [rad/s], d2s/dt2 [rad/s^2]) at times tau [s]."""
        return self._evaluate(np.asarray(tau, float), False)[:3]

    def _evaluate(self, tau: np.ndarray, with_integral: bool):
        """(s, sd, sdd, and the integral of s if asked) at times tau, from one interval search."""
        i, h = self._interval(tau)
        g, v0, u = self.grid, self.sd[i], self.u[i]
        s = np.clip(g[i] + v0 * h + 0.5 * u * h * h, g[i], g[i + 1])
        inside = (tau >= 0.0) & (tau <= self.duration)
        integral = None
        if with_integral:
            integral = (self.area[i] + g[i] * h + v0 * h ** 2 / 2 + u * h ** 3 / 6 + np.minimum(tau, 0.0) * g[0]
                        + np.maximum(tau - self.duration, 0.0) * g[-1])
        return s, np.where(inside, np.maximum(v0 + u * h, 0.0), 0.0), np.where(inside, u, 0.0), integral

    def integral(self, tau: np.ndarray) -> np.ndarray:
        """Integral of s from 0 to tau [rad s]; s is constant outside [0, duration]."""
        return self._evaluate(np.asarray(tau, float), True)[3]

    def knot_times(self, knot_grid_index: np.ndarray, s_knots: np.ndarray) -> np.ndarray:
        """When the law passes the poses (they are grid points) [s]."""
        return self.tau[knot_grid_index]


class BoxFilteredLaw:
    """`law` averaged over a window of `width` seconds (module docstring); lasts law.duration + width."""

    def __init__(self, law: ConstantAccelerationLaw, width: float):
        if not width > 0:
            raise ValueError(f"width must be positive, got {width}")
        self.law, self.width = law, float(width)
        self.duration = law.duration + self.width

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        law, w = self.law, self.width
        s_a, sd_a, _, integral_a = law._evaluate(t, True)
        s_b, sd_b, _, integral_b = law._evaluate(t - w, True)
        return (integral_a - integral_b) / w, (s_a - s_b) / w, (sd_a - sd_b) / w

    def knot_times(self, knot_grid_index: np.ndarray, s_knots: np.ndarray) -> np.ndarray:
        """When the filtered law reaches each pose's s (it increases strictly inside): interpolated
        on a fine table, then Newton steps (s and its rate are exact)."""
        s_knots = np.asarray(s_knots, float)
        table_t = np.linspace(0.0, self.duration, max(2, int(self.duration / TABLE_STEP_S) + 2))
        times = np.interp(s_knots, self.state(table_t)[0], table_t)
        for _ in range(NEWTON_STEPS):
            s, sd, _ = self.state(times)
            times = np.clip(times - np.where(sd > 1e-9, (s - s_knots) / np.maximum(sd, 1e-9), 0.0), 0.0, self.duration)
        times[0], times[-1] = 0.0, self.duration
        return times


class TimedSegment:
    """A time law on a path segment, stretched to a whole number of samples of `dt`.

    Attributes:
        segment: the `PathSegment`. law: its time law. rate: d(law time)/dt <= 1.
        n_samples: intervals of dt; duration = n_samples * dt [s].
        knot_times: (M,) when each pose of the segment is passed [s] (first 0, last duration).
    """

    def __init__(self, segment: PathSegment, law, knot_grid_index: np.ndarray, dt: float):
        self.segment, self.law, self.dt = segment, law, float(dt)
        # before any table or sample of the law is made (a long segment at a low speed override)
        check_duration(law.duration, "toppra", None, at_least=True)
        self.n_samples = max(1, int(math.ceil(law.duration / dt - 1e-9)))
        self.duration = self.n_samples * self.dt
        self.rate = law.duration / self.duration
        self.knot_times = law.knot_times(knot_grid_index, segment.s_knots) / self.rate
        self.knot_times[-1] = self.duration

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q [rad], qd [rad/s], qdd [rad/s^2]), each (len(t), 7), at times t [s]."""
        s, sd, sdd = self.law.state(self.rate * np.asarray(t, float))
        sd, sdd = self.rate * sd, self.rate ** 2 * sdd
        seg = self.segment
        p1 = seg(s, 1)
        return seg(s), p1 * sd[:, None], seg(s, 2) * (sd ** 2)[:, None] + p1 * sdd[:, None]

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at every sample, at rest at both ends."""
        q, qd, qdd = self.state(np.arange(self.n_samples + 1) * self.dt)
        qd[0] = qd[-1] = 0.0
        return q, qd, qdd
