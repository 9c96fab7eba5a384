"""Significant poses: the taught path reduced to stops and vias (the program file: wtp.teach.program).

After a teach session the recorder holds, every control tick, the time, the measured joint
positions q and the TCP pose, plus the operator's explicit "mark this pose" events.
`extract_significant_poses` reduces that path to a few SIGNIFICANT POSES; `write_program` /
`load_program` keep them in `OUT/program.json` (format "wtp.program", version 1).

The rule (all figures are `ExtractionParams` fields; defaults in brackets):

1. STOPS, where the replay halts:
   - the first and the last sample of the session;
   - every pause: a run of samples where the TCP speed is below `pause_speed_m_s` [5 mm/s]
     AND every joint's speed is below `pause_joint_speed_rad_s` [0.02 rad/s] (so that turning
     the tool about a fixed TCP is not a pause), lasting at least `pause_min_s` [0.3 s]. The
     speeds are central differences over `speed_window_s` [40 ms], which smooths the encoder
     quantisation noise of the measured path (1e-6 rad gives ~1 um, i.e. ~0.03 mm/s). The stop
     is the sample nearest the pause's middle in time; a pause that touches the start or the
     end of the session is that start or end stop;
   - every mark event, at the sample nearest its time, with its label. A mark inside a pause
     (widened by `mark_merge_s` [0.1 s] on each side) labels that pause's stop; a mark within
     `mark_merge_s` of another stop merges with it. Several labels on one stop are joined with
     "+" in time order.
2. VIAS, the poses the replay passes through: between consecutive stops, a Ramer-Douglas-Peucker
   simplification in joint space. An interval between kept samples i and j is accepted when,
   for every taught sample k in it, with s_k the projection of q_k onto the joint-space chord
   q_i -> q_j (clipped to [0, 1]) and q_lin = q_i + s_k (q_j - q_i):
   - |fk(q_lin) - p_k| <= `linear_tolerance_m` [1 mm], p_k the taught TCP position (Cartesian);
   - max over joints |q_lin - q_k| <= `joint_tolerance_rad` [0.01 rad], which bounds what the
     TCP position alone cannot see: the tool's orientation and the elbow's null-space motion;
   otherwise the sample of largest deviation becomes a via and both halves are checked again.
   Since every taught sample is compared with a point of the interpolation and the projections
   cover [0, 1], this bounds the distance between the two paths in both directions.
3. SPLINE CHECK (`spline_check` [True]). The replay moves along a C2 curve through the poses,
   not along straight lines, so `path_tolerance_m` [1 mm] is then checked against THE
   REFERENCE CURVE: per stop-to-stop segment, `scipy.interpolate.CubicSpline(u, q_poses,
   bc_type="not-a-knot")` with u the cumulative joint-space chord length between consecutive
   poses of the segment (a straight line for two poses; also TOPP-RA's `SplineInterpolator`
   default boundary condition). Taught sample k between poses a and b is compared with the
   curve at u_a + s_k (u_b - u_a). Where the deviation is too large, the worst sample becomes
   a via, and steps 2 and 3 repeat until both hold. A replay that uses this curve (not a
   uniform or time parameter) keeps the promised `path_tolerance_m`. With the defaults both
   the joint-space polyline and the reference curve stay within 1 mm of the taught path; the
   spline is usually the closer (its error grows with the 4th power of the pose spacing, the
   polyline's with the 2nd), so raising `linear_tolerance_m` gives fewer vias that still meet
   `path_tolerance_m` on the reference curve.
4. BOUNDS (given `bounds`: the teach's joint range less its margin and its workspace box). A
   spline through poses taught at a margin or a wall swings past it between them (0.05 deg into
   the margin on the shipped joint_limit), and the replay would move the arm where the teach did
   not let it go. So the reference curve must also stay inside the joint range and the box
   wherever the taught path did: at each taught sample's point of the curve, every joint and the
   TCP no farther out than both the bound and that sample (within `BOUND_SLACK_RAD`,
   `BOUND_SLACK_M`). Where it is not, the sample that is farthest out becomes a via and steps 2-4
   repeat, as for step 3 (with two poses the curve is the joint-space line, inside the joint
   range but not always inside the box).

The result figures (`extraction` dict): the parameters, the numbers of stops, vias, pauses and
marks, the largest deviations achieved (linear and spline, [mm]; joint, [rad]), the curve's
closest approach to the bounds (with `bounds`) and, per stop, why it is one.

Conventions: q in [rad] in `JOINT_NAMES` order; positions in [m] in world; quaternions x-y-z-w
(Foxglove, Pinocchio order), unlike MuJoCo's w-x-y-z.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from wtp.errors import ConfigError, ProgramError
from wtp.names import N_JOINTS
from wtp.teach.program import SignificantPose

__all__ = ["RULE", "ExtractionParams", "PathBounds", "extract_significant_poses"]

RULE = "stops (start, end, pauses, marks) + joint-space RDP checked in Cartesian space, linear and spline"
BOUNDED_RULE = RULE + "; the spline inside the joint margins and the workspace box where the taught path was"

BOUND_SLACK_RAD = 1e-5
"""How far past the joint range less its margin [rad] the reference curve may go where the taught path did not
(0.0006 deg: ten encoder counts of the measured path), at the taught samples' points of it; between two consecutive
samples, where no via can go, a cubic through samples 2 ms apart goes a few 1e-5 rad farther where the taught path
brakes onto its margin line (the rule's figures include those points)."""
BOUND_SLACK_M = 1e-5
"""How far outside the workspace box [m] the reference curve's TCP may go where the taught path did not."""


@dataclass(frozen=True)
class PathBounds:
    """Where the replay's path must stay wherever the taught path did (rule, step 4).

    Attributes:
        joint_lower, joint_upper: (7,) the joint range less the teach's margin [rad].
        box_min, box_max: (3,) the workspace box of the TCP in world [m].
    """

    joint_lower: np.ndarray
    joint_upper: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray

    @classmethod
    def of(cls, safety, position_lower: np.ndarray, position_upper: np.ndarray) -> "PathBounds":
        """The bounds a teach with `safety` (a `SafetyParams`) holds, for an arm with these limits [rad]."""
        lower, upper = safety.joint_bounds(position_lower, position_upper)
        return cls(lower, upper, np.asarray(safety.workspace_min_m, dtype=float),
                   np.asarray(safety.workspace_max_m, dtype=float))

    def joint_excess(self, q: np.ndarray) -> np.ndarray:
        """(N, 7) how far past the range each joint is [rad] (0 inside)."""
        return np.maximum(np.maximum(self.joint_lower - q, q - self.joint_upper), 0.0)

    def box_excess(self, p: np.ndarray) -> np.ndarray:
        """(N,) how far outside the box each TCP position is [m] (0 inside)."""
        return np.maximum(np.max(np.maximum(self.box_min - p, p - self.box_max), axis=-1), 0.0)


@dataclass(frozen=True)
class ExtractionParams:
    """Parameters of the significant-pose rule (module docstring).

    Attributes:
        pause_speed_m_s: TCP speed below which the arm counts as still [m/s].
        pause_joint_speed_rad_s: every joint's speed must also be below this [rad/s].
        pause_min_s: shortest stillness that is a pause (a stop) [s].
        speed_window_s: the speeds are differences over this centred window [s].
        mark_merge_s: a mark this close to a pause or another stop merges with it [s].
        path_tolerance_m: largest distance between the taught TCP path and the reference
            spline through the poses [m] (and the linear tolerance without `spline_check`).
        linear_tolerance_m: largest distance between the taught TCP path and the joint-space
            linear interpolation between the poses [m].
        joint_tolerance_rad: largest joint-space distance (per joint) between the taught path
            and the linear interpolation [rad].
        spline_check: also hold `path_tolerance_m` for the reference spline.
    """

    pause_speed_m_s: float = 0.005
    pause_joint_speed_rad_s: float = 0.02
    pause_min_s: float = 0.3
    speed_window_s: float = 0.04
    mark_merge_s: float = 0.1
    path_tolerance_m: float = 0.001
    linear_tolerance_m: float = 0.001
    joint_tolerance_rad: float = 0.01
    spline_check: bool = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "spline_check":
                if not isinstance(value, bool):
                    raise ConfigError("extraction", f.name, f"must be true or false, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError("extraction", f.name, f"must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and f.name not in ("pause_min_s", "mark_merge_s")):
                raise ConfigError("extraction", f.name, f"must be positive, got {value!r}")
            object.__setattr__(self, f.name, float(value))


def extract_significant_poses(
    time_s: np.ndarray,
    q: np.ndarray,
    tcp_position: np.ndarray,
    tcp_quaternion_xyzw: np.ndarray,
    marks: Sequence[tuple[float, str | None]],
    *,
    fk: Callable[[np.ndarray], np.ndarray],
    params: ExtractionParams = ExtractionParams(),
    bounds: PathBounds | None = None,
) -> tuple[list[SignificantPose], dict]:
    """Reduces a taught path to its significant poses by the rule of the module docstring.

    Args:
        time_s: (N,) strictly increasing sample times [s].
        q: (N, 7) measured joint positions [rad].
        tcp_position: (N, 3) TCP positions in world [m] (fk of q as the recorder saw it).
        tcp_quaternion_xyzw: (N, 4) TCP orientations in world, x-y-z-w.
        marks: the operator's "mark this pose" events, (time [s], label or None).
        fk: q (7,) -> TCP position (3,) in world [m], for the tool used while teaching.
        params: the rule's parameters.
        bounds: the joint range and box the reference curve must keep where the taught path did
            (step 4; None: not checked).

    Returns:
        The poses in time order (stops and vias, `index` 0..n-1), and the `extraction` dict:
        {"rule", "params", "n_samples", "n_poses", "n_stops", "n_vias", "n_pauses", "n_marks",
        "max_deviation_mm" (the larger of the two below), "max_deviation_linear_mm",
        "max_deviation_spline_mm" (None without the spline check), "max_joint_deviation_rad",
        "reference_spline", "stops": [{"pose", "time_s", "sources", "still_s"}]}; with `bounds`
        also "bounds": {"joint_margin_min_rad", "box_margin_min_mm"}: the reference curve's
        closest approach to the joint range less the margin and to the box's walls at the taught
        samples' points (negative: that far past, where the taught path was too).

    Raises:
        ProgramError (a ValueError): the arrays do not fit together, times do not increase, a mark lies outside
            the session, or tcp_position does not match fk(q) (a wrong tool or model).
    """
    t = np.asarray(time_s, dtype=float)
    q = np.asarray(q, dtype=float)
    p = np.asarray(tcp_position, dtype=float)
    quat = np.asarray(tcp_quaternion_xyzw, dtype=float)
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 1:
        raise ProgramError(f"time_s: expected a non-empty 1-D array, got shape {t.shape}")
    for name, array, width in (("q", q, N_JOINTS), ("tcp_position", p, 3), ("tcp_quaternion_xyzw", quat, 4)):
        if array.shape != (n, width):
            raise ProgramError(f"{name}: shape {array.shape}, expected {(n, width)}")
    for name, array in (("time_s", t), ("q", q), ("tcp_position", p), ("tcp_quaternion_xyzw", quat)):
        if not np.all(np.isfinite(array)):
            raise ProgramError(f"{name}: contains non-finite values")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ProgramError("time_s: must increase strictly")

    _check_fk_residual(q, p, fk, min(params.path_tolerance_m, params.linear_tolerance_m))
    stop_sources, pauses, still_s = _find_stops(t, q, p, marks, params)
    stop_indices = sorted(stop_sources)
    search = _ViaSearch(q, p, fk, params, bounds)
    kept, linear_max, spline_max, joint_max = search.run(stop_indices)

    stops = set(stop_indices)
    poses = []
    stop_figures = []
    for pose_index, k in enumerate(kept):
        kind = "stop" if k in stops else "via"
        label = None
        if kind == "stop":
            sources, labels = stop_sources[k]
            label = "+".join(labels) if labels else None
            stop_figures.append({"pose": pose_index, "time_s": float(t[k]), "sources": sources,
                                 "still_s": round(float(still_s.get(k, 0.0)), 6)})
        poses.append(SignificantPose(index=pose_index, kind=kind, time_s=float(t[k]), q=q[k],
                                     tcp_position_m=p[k], tcp_quaternion_xyzw=quat[k], label=label))
    n_stops = len(stop_indices)
    extraction = {
        "rule": RULE if bounds is None else BOUNDED_RULE,
        "params": dataclasses.asdict(params),
        "n_samples": int(n),
        "n_poses": len(poses),
        "n_stops": n_stops,
        "n_vias": len(poses) - n_stops,
        "n_pauses": len(pauses),
        "n_marks": len(marks),
        "max_deviation_mm": _mm(max(linear_max, spline_max if spline_max is not None else 0.0)),
        "max_deviation_linear_mm": _mm(linear_max),
        "max_deviation_spline_mm": None if spline_max is None else _mm(spline_max),
        "max_joint_deviation_rad": float(joint_max),
        "reference_spline": "per stop-to-stop segment: scipy CubicSpline(u, q, bc_type='not-a-knot'), "
                            "u = cumulative joint-space chord length between the segment's poses",
        "stops": stop_figures,
    }
    if bounds is not None:
        joint_margin, box_margin = search.closest_to_bounds(kept)
        extraction["bounds"] = {"joint_margin_min_rad": joint_margin, "box_margin_min_mm": _mm(box_margin)}
    return poses, extraction


def _mm(value_m: float) -> float:
    return round(float(value_m) * 1e3, 6)


def _check_fk_residual(q: np.ndarray, p: np.ndarray, fk: Callable, tolerance_m: float) -> None:
    """fk(q) must reproduce the taught TCP positions, or no tolerance can be met (checked on a subsample)."""
    step = max(1, len(q) // 200)
    worst = max(float(np.linalg.norm(np.asarray(fk(q[k]), dtype=float) - p[k])) for k in range(0, len(q), step))
    if worst > 0.25 * tolerance_m:
        raise ProgramError(f"tcp_position differs from fk(q) by up to {worst * 1e3:.3f} mm "
                         f"(more than a quarter of the tolerance): fk is not the taught tool's kinematics")


def _find_stops(t: np.ndarray, q: np.ndarray, p: np.ndarray, marks: Sequence[tuple[float, str | None]],
                params: ExtractionParams) -> tuple[dict[int, tuple[list[str], list[str]]], list[tuple[int, int]], dict]:
    """Stops by sample index -> (sources, labels); the pauses (first, last sample); stillness per stop [s]."""
    n = len(t)
    stops: dict[int, tuple[list[str], list[str]]] = {0: (["start"], []), n - 1: (["end"], [])}
    if n == 1:
        stops = {0: (["start", "end"], [])}
    still_s: dict[int, float] = {}
    pauses: list[tuple[int, int]] = []
    pause_stop: list[int] = []
    if n > 2:
        dt = float(np.median(np.diff(t)))
        h = max(1, int(round(params.speed_window_s / (2 * dt))))
        hi = np.minimum(np.arange(n) + h, n - 1)
        lo = np.maximum(np.arange(n) - h, 0)
        span = t[hi] - t[lo]
        tcp_speed = np.linalg.norm(p[hi] - p[lo], axis=1) / span
        joint_speed = np.max(np.abs(q[hi] - q[lo]), axis=1) / span
        still = (tcp_speed < params.pause_speed_m_s) & (joint_speed < params.pause_joint_speed_rad_s)
        edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1):
            if t[b] - t[a] < params.pause_min_s:
                continue
            if a == 0:
                k = 0
            elif b == n - 1:
                k = n - 1
            else:
                k = int(np.argmin(np.abs(t[a:b + 1] - 0.5 * (t[a] + t[b])))) + a
            stops.setdefault(k, ([], []))[0].append("pause")
            pauses.append((int(a), int(b)))
            pause_stop.append(k)
            still_s[k] = still_s.get(k, 0.0) + float(t[b] - t[a])
    tick = float(t[1] - t[0]) if n > 1 else 0.0
    for time, label in sorted(marks, key=lambda m: m[0]):
        time = float(time)
        if not (math.isfinite(time) and t[0] - tick <= time <= t[-1] + tick):
            raise ProgramError(f"mark at {time} s lies outside the session [{t[0]}, {t[-1]}] s")
        if label is not None and not isinstance(label, str):
            raise ProgramError(f"mark at {time} s: label must be a string or None, got {label!r}")
        k = _nearest(t, time)
        target = next((s for (a, b), s in zip(pauses, pause_stop)
                       if t[a] - params.mark_merge_s <= time <= t[b] + params.mark_merge_s), None)
        if target is None:
            near = min(stops, key=lambda s: abs(t[s] - time))
            target = near if abs(t[near] - time) <= params.mark_merge_s else k
        sources, labels = stops.setdefault(target, ([], []))
        if "mark" not in sources:
            sources.append("mark")
        if label and label not in labels:
            labels.append(label)
    return stops, pauses, still_s


def _nearest(t: np.ndarray, time: float) -> int:
    k = int(np.searchsorted(t, time))
    if k >= len(t):
        return len(t) - 1
    if k > 0 and time - t[k - 1] <= t[k] - time:
        return k - 1
    return k


class _ViaSearch:
    """Steps 2, 3 and 4 of the rule on the segments between stops."""

    def __init__(self, q: np.ndarray, p: np.ndarray, fk: Callable, params: ExtractionParams,
                 bounds: PathBounds | None = None):
        self.q = q
        self.p = p
        self.fk = fk
        self.tol = params.linear_tolerance_m if params.spline_check else min(
            params.linear_tolerance_m, params.path_tolerance_m)
        self.spline_tol = params.path_tolerance_m
        self.joint_tol = params.joint_tolerance_rad
        self.spline_check = params.spline_check
        self.bounds = bounds
        # Coarse first look at every `stride`-th sample: splits far from tolerance cost little fk.
        self.stride = 8
        # Intervals (i, j) that met the linear tolerances -> (Cartesian, joint) deviation [m, rad].
        self.accepted: dict[tuple[int, int], tuple[float, float]] = {}
        # The final curve's closest approach to the bounds (step 4) [rad, m].
        self.joint_margin_min = math.inf
        self.box_margin_min = math.inf

    def run(self, stop_indices: list[int]) -> tuple[list[int], float, float | None, float]:
        kept_all: list[int] = [stop_indices[0]]
        spline_max = 0.0
        check_curve = self.spline_check or self.bounds is not None
        for a, b in zip(stop_indices[:-1], stop_indices[1:]):
            kept = self._simplify(a, b)
            for _ in range(100 if check_curve else 0):
                curve = self._check_curve(kept)
                if not curve.bad:
                    break
                # The worst samples become vias; step 2 again on the split intervals.
                kept = sorted(set(kept) | set(curve.bad))
                refined = [kept[0]]
                for i, j in zip(kept[:-1], kept[1:]):
                    refined.extend(self._simplify(i, j)[1:])
                kept = refined
            else:  # not reached in practice: every split brings the curve closer
                curve = self._check_curve(kept) if check_curve else None
            if curve is not None:
                spline_max = max(spline_max, curve.worst)
                self.joint_margin_min = min(self.joint_margin_min, curve.joint_margin)
                self.box_margin_min = min(self.box_margin_min, curve.box_margin)
            kept_all.extend(kept[1:])
        final = list(zip(kept_all[:-1], kept_all[1:]))
        linear_max = max((self.accepted[i][0] for i in final if i in self.accepted), default=0.0)
        joint_max = max((self.accepted[i][1] for i in final if i in self.accepted), default=0.0)
        return kept_all, linear_max, (spline_max if self.spline_check else None), joint_max

    def closest_to_bounds(self, kept: list[int]) -> tuple[float, float]:
        """The final curve's closest approach to the joint range less the margin [rad] and to the box [m],
        over the taught samples' points of it and the poses."""
        poses = _CurveCheck(joint_margin=self.joint_margin_min, box_margin=self.box_margin_min)
        poses.closest(self.bounds, self.q[kept], self.p[kept])
        return poses.joint_margin, poses.box_margin

    def _chord(self, i: int, j: int, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s_k, q_lin_k): projection of q_k onto the chord q_i -> q_j, and the point there."""
        d = self.q[j] - self.q[i]
        dd = float(d @ d)
        if dd <= 1e-24:
            s = np.zeros(len(ks))
        else:
            s = np.clip((self.q[ks] - self.q[i]) @ d / dd, 0.0, 1.0)
        return s, self.q[i] + s[:, None] * d

    def _positions(self, q_path: np.ndarray) -> np.ndarray:
        fk = self.fk
        return np.array([fk(x) for x in q_path], dtype=float).reshape(len(q_path), 3)

    def _cartesian(self, q_path: np.ndarray, ks: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self._positions(q_path) - self.p[ks], axis=1)

    def _simplify(self, a: int, b: int) -> list[int]:
        """Kept samples a..b (both included) so that every interval meets the linear tolerances."""
        kept = [a, b]
        todo = [(a, b)]
        while todo:
            i, j = todo.pop()
            if j - i < 2:
                continue
            ks = np.arange(i + 1, j)
            _, q_lin = self._chord(i, j, ks)
            joint_dev = np.max(np.abs(q_lin - self.q[ks]), axis=1)
            worst_joint = int(np.argmax(joint_dev))
            split = None
            if joint_dev[worst_joint] > self.joint_tol:
                split = int(ks[worst_joint])
            else:
                coarse = np.arange(0, len(ks), self.stride) if len(ks) > 4 * self.stride else None
                if coarse is not None:
                    dev = self._cartesian(q_lin[coarse], ks[coarse])
                    w = int(np.argmax(dev))
                    if dev[w] > self.tol:
                        split = int(ks[coarse[w]])
                if split is None:
                    dev = self._cartesian(q_lin, ks)
                    w = int(np.argmax(dev))
                    if dev[w] > self.tol:
                        split = int(ks[w])
                    else:
                        self.accepted[(i, j)] = (float(dev[w]), float(joint_dev[worst_joint]))
            if split is not None:
                kept.append(split)
                todo.append((i, split))
                todo.append((split, j))
        return sorted(kept)

    def _check_curve(self, kept: list[int]) -> "_CurveCheck":
        """The reference spline of a segment against the taught samples (step 3) and the bounds (step 4): the
        largest deviation, the sample to add in each bad interval, the closest approach to the bounds."""
        check = _CurveCheck()
        if len(kept) < 3 and self.bounds is None:
            return check  # two poses: the spline is the straight line, already checked
        from scipy.interpolate import CubicSpline

        q_kept = self.q[kept]
        u = np.concatenate([[0.0], np.cumsum(np.maximum(np.linalg.norm(np.diff(q_kept, axis=0), axis=1), 1e-9))])
        spline = CubicSpline(u, q_kept, axis=0, bc_type="not-a-knot")  # two poses: the line
        for m, (i, j) in enumerate(zip(kept[:-1], kept[1:])):
            if j - i < 2:
                if self.bounds is not None:
                    self._closest_between(spline(u[m] + _BETWEEN * (u[m + 1] - u[m])), check)
                continue
            ks = np.arange(i + 1, j)
            s, _ = self._chord(i, j, ks)
            q_curve = spline(u[m] + s * (u[m + 1] - u[m]))
            p_curve = self._positions(q_curve)
            if self.spline_check and len(kept) >= 3:
                dev = np.linalg.norm(p_curve - self.p[ks], axis=1)
                w = int(np.argmax(dev))
                check.worst = max(check.worst, float(dev[w]))
                if dev[w] > self.spline_tol:
                    check.bad.append(int(ks[w]))
            if self.bounds is not None:
                check.bad.extend(self._past_bounds(ks, q_curve, p_curve, check))
        check.bad = sorted(set(check.bad))
        return check

    def _past_bounds(self, ks: np.ndarray, q_curve: np.ndarray, p_curve: np.ndarray, check: "_CurveCheck") -> list[int]:
        """The samples of an interval whose curve points are farthest past the bounds where the taught samples were
        not (one for the joints, one for the box; none if within the slack)."""
        b = self.bounds
        check.closest(b, q_curve, p_curve)
        joint_past = np.max(b.joint_excess(q_curve) - b.joint_excess(self.q[ks]), axis=1) - BOUND_SLACK_RAD
        box_past = b.box_excess(p_curve) - b.box_excess(self.p[ks]) - BOUND_SLACK_M
        return [int(ks[np.argmax(past)]) for past in (joint_past, box_past) if np.max(past) > 0]


    def _closest_between(self, q_curve: np.ndarray, check: "_CurveCheck") -> None:
        """The curve between two consecutive taught samples, for the figures only: no sample there can become a via
        (a cubic through samples 2 ms apart can go a few 1e-5 rad past the bounds where the taught path brakes
        onto them, as the samples at each end do not)."""
        check.closest(self.bounds, q_curve, self._positions(q_curve))


_BETWEEN = np.array([0.25, 0.5, 0.75])
"""Where the curve between two consecutive taught samples is checked against the bounds (fractions of the way)."""


@dataclass
class _CurveCheck:
    """What `_ViaSearch._check_curve` found on one segment's curve [m, rad]."""

    worst: float = 0.0
    bad: list[int] = dataclasses.field(default_factory=list)
    joint_margin: float = math.inf
    box_margin: float = math.inf

    def closest(self, bounds: PathBounds, q_curve: np.ndarray, p_curve: np.ndarray) -> None:
        """Takes in the closest approach of these curve points to the joint range and to the box's walls."""
        self.joint_margin = min(self.joint_margin, float(np.min(np.minimum(q_curve - bounds.joint_lower,
                                                                           bounds.joint_upper - q_curve))))
        self.box_margin = min(self.box_margin, float(np.min(np.minimum(p_curve - bounds.box_min,
                                                                       bounds.box_max - p_curve))))
