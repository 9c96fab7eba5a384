"""The calibration motions: the dynamic Fourier excitation (designed for a well-conditioned regressor) and the static poses.

See the package docstring (wtp.calibration) for the excitation's design and the static poses' choice.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from wtp.errors import CalibrationError, ConfigError
from wtp.names import JOINT_NAMES
from wtp.calibration.identification import NOISE_FLOOR, static_matrix, stacked_matrix

__all__ = ["ExcitationParams", "FourierExcitation", "MIN_DURATION_S", "StaticParams", "design_excitation",
           "excitation_reference", "lifted_center", "static_poses"]

MIN_DURATION_S = 2.0
"""Shortest dynamic excitation [s] (its base frequency is then 0.5 Hz, harmonics up to 2.5 Hz)."""
LIFT_ABOVE_MIN_M = 0.1
"""When no excitation about home keeps the TCP above the table (a long tool whose TCP hangs within
`min_tcp_height_m` of it at home), the excitation is centred on home's orientation with the TCP lifted to
this much above `min_tcp_height_m` [m] (0.18 m by default), as `wtp teach` starts such a tool inside its box."""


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
        max_amplitude_rad: largest deviation of a joint from the excitation's centre (home) [rad].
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
        center: (7,) [rad] (home, or `lifted_center` for a tool whose TCP hangs low at home).
        a, b: (7, L) coefficients [rad], meeting sum_l l a_jl = 0 and sum_l l^2 b_jl = 0 (at rest
            at t = 0 and every period).
        period_s: base period [s]. periods: how many are run.
        condition_number: of the design's whitened, column-scaled regressor (commanded motion).
        home_tcp_height_m: set when the centre is `lifted_center`: the TCP's height above the table at home [m]
            (None: about home).
    """

    center: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period_s: float
    periods: int
    condition_number: float = float("nan")
    home_tcp_height_m: float | None = None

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
    """Scaling of candidate shapes to the limits and their conditioning cost (see the package docstring, wtp.calibration)."""

    def __init__(self, kinematics, tool, params: ExcitationParams, dt: float, noise_std: np.ndarray,
                 center: np.ndarray | None = None):
        from wtp.control.estimation import SensorFrameKinematics

        self.params = params
        limits = kinematics.limits
        self.center = np.array(kinematics.home if center is None else center, dtype=float)
        self.upper_room = np.minimum(limits.position_upper - params.position_margin_rad - self.center,
                                     params.max_amplitude_rad)
        self.lower_room = np.minimum(self.center - limits.position_lower - params.position_margin_rad,
                                     params.max_amplitude_rad)
        if np.any(self.upper_room <= 0) or np.any(self.lower_room <= 0):
            raise CalibrationError(f"{'home' if center is None else 'the lifted centre'} is within the position "
                                   f"margin of a joint limit: no room to excite")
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
            height = frame.p_world_sensor[2] + frame.R_world_sensor[2] @ self.tcp_sensor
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
        A = stacked_matrix(V, self.design_times - self.design_times.mean(), drift=True)
        A *= self.row_weights[:, None]
        return condition_number(A)


def condition_number(A: np.ndarray) -> float:
    """Condition number of A with unit-norm columns, from the eigenvalues of its Gram matrix
    (ten times cheaper than an SVD; accurate to well beyond the condition numbers that matter here)."""
    G = A.T @ A
    norms = np.sqrt(np.maximum(np.diag(G), 1e-300))
    eigenvalues = np.linalg.eigvalsh(G / np.outer(norms, norms))
    return float(math.sqrt(eigenvalues[-1] / eigenvalues[0])) if eigenvalues[0] > 0 else math.inf


def design_excitation(kinematics, tool, params: ExcitationParams | None = None, dt: float = 0.002,
                      noise_std: Sequence[float] | None = None) -> FourierExcitation:
    """The Fourier excitation with the best-conditioned regressor found (wtp.calibration docstring), about home;
    for a tool whose TCP no excitation about home keeps `min_tcp_height_m` above the table, about home's
    orientation with the TCP lifted `LIFT_ABOVE_MIN_M` above that height (`lifted_center`).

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
    excitation = _search(design, params)
    if excitation is not None:
        return excitation
    home_height = float(kinematics.frame_pose(kinematics.home, "tcp")[1][2])
    center = lifted_center(kinematics, params)
    if center is not None:
        excitation = _search(_ExcitationDesign(kinematics, tool, params, dt, noise, center), params)
        if excitation is not None:
            return dataclasses.replace(excitation, home_tcp_height_m=home_height)
    raise CalibrationError(
        f"no calibration excitation keeps this tool's TCP {params.min_tcp_height_m:g} m above the table (at home "
        f"it is {home_height:.3f} m above it{'' if center is None else ', and lifted it still dips'}): "
        f"`wtp calibrate --static` identifies the mass and centre of mass from static poses instead")


def lifted_center(kinematics, params: ExcitationParams) -> np.ndarray | None:
    """Joints [rad] with home's TCP orientation and its TCP `LIFT_ABOVE_MIN_M` above `min_tcp_height_m`, straight
    above home's TCP; None when no such pose is found within the joints' limits less `position_margin_rad`."""
    from wtp.teach.start_pose import pose_ik

    home = np.array(kinematics.home, dtype=float)
    rotation, target = kinematics.frame_pose(home, "tcp")
    target = np.array(target, dtype=float)
    target[2] = params.min_tcp_height_m + LIFT_ABOVE_MIN_M
    q = pose_ik(kinematics, home, rotation, target)
    limits = kinematics.limits
    if q is None or np.any(q < limits.position_lower + params.position_margin_rad) \
            or np.any(q > limits.position_upper - params.position_margin_rad):
        return None
    return q


def _search(design: _ExcitationDesign, params: ExcitationParams) -> FourierExcitation | None:
    """The seeded random search and hill climb about `design.center`; None when no candidate clears the table."""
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
        return None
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


def excitation_reference(excitation: FourierExcitation, kinematics, params: ExcitationParams,
                         dt: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The whole reference (q, qd) per tick: rest at home, soft start, the excitation (about home, or about the
    lifted centre), back home, rest.

    Returns (q_ref (N, 7), qd_ref (N, 7), rest_ticks). Raises a CalibrationError if a sample
    breaks the joints' position, velocity or acceleration limits.
    """
    home = np.array(kinematics.home, dtype=float)
    limits = kinematics.limits
    q_e, qd_e, qdd_e = excitation.samples(dt)
    rest = max(1, int(round(params.rest_s / dt)))
    # about a lifted centre, by way of it: a move straight from home (the TCP just above the table) to the
    # excitation's first pose dipped the TCP below the table
    via = [] if excitation.home_tcp_height_m is None else [np.asarray(excitation.center, dtype=float)]
    there = _moves([home, *via, q_e[0]], limits, params.soft_start_speed, dt)
    back = _moves([q_e[-1], *via, home], limits, params.soft_start_speed, dt)
    hold = np.broadcast_to(home, (rest, 7))
    q = np.concatenate([hold, there[0], q_e[1:], back[0], hold])
    qd = np.concatenate([np.zeros((rest, 7)), there[1], qd_e[1:], back[1], np.zeros((rest, 7))])
    qdd = np.concatenate([np.zeros((rest, 7)), there[2], qdd_e[1:], back[2], np.zeros((rest, 7))])
    _check_samples(q, qd, qdd, limits)
    return q, qd, rest


def _moves(poses: list[np.ndarray], limits, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ruckig soft starts from rest to rest through `poses` [rad], as (q, qd, qdd) without the first sample."""
    from wtp.replay.timing import soft_start

    parts = [soft_start(start, end, limits, speed, dt) for start, end in zip(poses[:-1], poses[1:])]
    return tuple(np.concatenate([getattr(part, name)[1:] for part in parts]) for name in ("q", "qd", "qdd"))


def _check_samples(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, limits, tolerance: float = 1.0 + 1e-9) -> None:
    for j, name in enumerate(JOINT_NAMES):
        if q[:, j].min() < limits.position_lower[j] or q[:, j].max() > limits.position_upper[j]:
            raise CalibrationError(f"the calibration motion leaves {name}'s position limits")
        if np.abs(qd[:, j]).max() > tolerance * limits.velocity[j]:
            raise CalibrationError(f"the calibration motion exceeds {name}'s velocity limit "
                                   f"({np.abs(qd[:, j]).max():.3f} > {limits.velocity[j]:.3f} rad/s)")
        if np.abs(qdd[:, j]).max() > tolerance * limits.acceleration[j]:
            raise CalibrationError(f"the calibration motion exceeds {name}'s acceleration limit "
                                   f"({np.abs(qdd[:, j]).max():.3f} > {limits.acceleration[j]:.3f} rad/s^2)")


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
        if frame.p_world_sensor[2] + frame.R_world_sensor[2] @ tcp < params.min_tcp_height_m:
            continue
        kept_q.append(q)
        gravity.append(frame.g_S.copy())
    gravity = np.array(gravity)
    chosen = [0]

    def cost(indices):
        A = static_matrix(gravity[indices], np.zeros(len(indices)), drift=False)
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
