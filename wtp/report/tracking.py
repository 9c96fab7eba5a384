"""Tracking error: how closely a replay reproduced what was taught.

- Path-aligned (any timing): each replayed TCP sample's distance to the taught TCP path, the
  polyline through the taught samples (exact point-to-segment distance).
- Time-aligned (`recorded` timing): the replayed TCP at time t against the taught TCP at the
  same time since the program's start, per axis.
- Keyframe reach: for each stop pose, the closest the replayed TCP came to it while the
  trajectory was at that pose (within `reach_window_s` of its time).
Orientation errors are the angle of R_taught^T R_replayed [deg].

`tracking_section` makes the report's tracking section (paper Fig. 6) from these.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from wtp.report.figures import largest, rms
from wtp.report.inputs import Inputs

__all__ = ["closest_on_path", "distance_to_path", "keyframe_reach_m", "path_errors", "quaternion_angle_deg", "slerp",
           "time_errors", "tracking_section"]


def quaternion_angle_deg(qa_xyzw: np.ndarray, qb_xyzw: np.ndarray) -> np.ndarray:
    dot = np.abs(np.sum(qa_xyzw * qb_xyzw, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, -1.0, 1.0)))


def distance_to_path(points: np.ndarray, path: np.ndarray, window: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] of each point (N,3) to the polyline `path` (M,3), and the index of the nearest segment.

    The nearest vertex of every point is found with a k-d tree (scipy's cKDTree: no (N, M)
    temporary), then the segments around it (`window` on each side) are searched exactly.
    """
    points, path = np.asarray(points, float), np.asarray(path, float)
    if path.shape[0] == 1:
        return np.linalg.norm(points - path[0], axis=1), np.zeros(points.shape[0], dtype=int)
    nearest = cKDTree(path).query(points)[1].astype(int) if points.shape[0] else np.zeros(0, dtype=int)
    a, b = path[:-1], path[1:]
    ab = b - a
    length2 = np.maximum((ab * ab).sum(axis=1), 1e-30)
    best = np.full(points.shape[0], np.inf)
    best_segment = np.zeros(points.shape[0], dtype=int)
    for offset in range(-window, window + 1):
        seg = np.clip(nearest + offset, 0, path.shape[0] - 2)
        ap = points - a[seg]
        s = np.clip((ap * ab[seg]).sum(axis=1) / length2[seg], 0.0, 1.0)
        d = np.linalg.norm(ap - s[:, None] * ab[seg], axis=1)
        better = d < best
        best[better], best_segment[better] = d[better], seg[better]
    return best, best_segment


def path_errors(replay_position: np.ndarray, replay_quaternion: np.ndarray,
                taught_position: np.ndarray, taught_quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Path-aligned position [m] and orientation [deg] errors of every replayed sample."""
    distance, segment = distance_to_path(replay_position, taught_position)
    angle = quaternion_angle_deg(replay_quaternion, taught_quaternion[segment])
    return distance, angle


def time_errors(replay_t: np.ndarray, replay_position: np.ndarray, replay_quaternion: np.ndarray,
                taught_t: np.ndarray, taught_position: np.ndarray, taught_quaternion: np.ndarray):
    """Time-aligned errors: per-axis position error (N,3) [m] and orientation error (N,) [deg].

    Both clocks start at the program's start; replay samples beyond the taught span are dropped.
    """
    inside = (replay_t >= taught_t[0]) & (replay_t <= taught_t[-1])
    t = replay_t[inside]
    taught = np.column_stack([np.interp(t, taught_t, taught_position[:, i]) for i in range(3)])
    index = np.clip(np.searchsorted(taught_t, t), 0, taught_t.shape[0] - 1)
    angle = quaternion_angle_deg(replay_quaternion[inside], taught_quaternion[index])
    return replay_position[inside] - taught, angle, inside


def keyframe_reach_m(replay_t: np.ndarray, replay_position: np.ndarray, pose_times_s: np.ndarray,
                     pose_positions: np.ndarray, reach_window_s: float = 0.1) -> np.ndarray:
    """For each pose, the closest the replayed TCP came to it within +-reach_window_s of its time [m]."""
    reach = np.full(pose_positions.shape[0], np.nan)
    for k, (t_k, p_k) in enumerate(zip(pose_times_s, pose_positions)):
        if not np.isfinite(t_k):
            continue
        window = np.abs(replay_t - t_k) <= reach_window_s
        if window.any():
            reach[k] = float(np.min(np.linalg.norm(replay_position[window] - p_k, axis=1)))
    return reach


def slerp(qa_xyzw: np.ndarray, qb_xyzw: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Row-wise spherical interpolation of unit quaternions (x, y, z, w) at fractions s in [0, 1] (scipy)."""
    start = Rotation.from_quat(qa_xyzw)
    step = (start.inv() * Rotation.from_quat(qb_xyzw)).as_rotvec()  # the shorter way, angle in [0, pi]
    return (start * Rotation.from_rotvec(step * np.asarray(s, dtype=float)[:, None])).as_quat()


def closest_on_path(points: np.ndarray, path: np.ndarray, quaternions: np.ndarray, replay_quaternions: np.ndarray):
    """Per point: the nearest point of the polyline, its arc length along it, the distance and the orientation error.

    The distance is wtp.report.tracking.distance_to_path's; the orientation error is against the taught
    orientation interpolated (slerp) at the nearest point, not the orientation of the segment's first
    sample as in wtp.report.tracking.path_errors, which adds up to the taught rotation of one tick to the error,
    or against a taught sample as near (`_closest_orientation_nearby`) whose orientation is closer.
    """
    cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    distance, nearest = distance_to_path(points, path)
    if path.shape[0] == 1:
        closest, arc = np.repeat(path[:1], points.shape[0], axis=0), np.zeros(points.shape[0])
        angle = quaternion_angle_deg(replay_quaternions, quaternions[nearest])
    else:
        a, b = path[nearest], path[nearest + 1]
        ab = b - a
        fraction = np.clip(np.sum((points - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-30), 0.0, 1.0)
        closest = a + fraction[:, None] * ab
        arc = cumulative[nearest] + fraction * np.linalg.norm(ab, axis=1)
        angle = quaternion_angle_deg(replay_quaternions, slerp(quaternions[nearest], quaternions[nearest + 1], fraction))
    angle = _closest_orientation_nearby(points, distance, angle, path, quaternions, replay_quaternions)
    return closest, arc, distance, angle, cumulative


ORIENTATION_BAND_M = 1e-4
"""Where the tool turned in place every taught sample of the turn is as near in position, and the nearest one's
orientation is any of the turn's: a replayed sample's orientation error is against the closest taught orientation
among the taught samples at most this much farther from it than the path's nearest point [m], if closer than the
one at that point."""

ORIENTATION_WEIGHT_M = 0.0115
"""The length a unit of quaternion distance weighs in the search for that sample [m]: 1 deg as 0.1 mm."""


def _closest_orientation_nearby(points, distance, angle, path, quaternions, replay_quaternions) -> np.ndarray:
    """`angle` [deg], lowered where a taught sample within ORIENTATION_BAND_M of `distance` [m] has an orientation
    closer to the replayed one: the nearest taught pose in position and weighted orientation (both signs of each
    quaternion, which are one orientation)."""
    w = ORIENTATION_WEIGHT_M
    taught = np.vstack([np.hstack([path, w * quaternions]), np.hstack([path, -w * quaternions])])
    _, j = cKDTree(taught).query(np.hstack([points, w * replay_quaternions]))
    j = j % path.shape[0]
    near = np.linalg.norm(path[j] - points, axis=1) <= distance + ORIENTATION_BAND_M
    return np.where(near, np.minimum(angle, quaternion_angle_deg(replay_quaternions, quaternions[j])), angle)


def tracking_section(inputs: Inputs) -> tuple[dict | None, dict]:
    if inputs.replay is None:
        return None, {}
    teach, replay, trajectory, program = inputs.teach, inputs.replay, inputs.trajectory, inputs.program
    poses = program.poses
    t0, t1 = float(poses[0].time_s), float(poses[-1].time_s)
    eps = 1e-6
    taught = (teach.time_s >= t0 - eps) & (teach.time_s <= t1 + eps)
    if not taught.any():
        taught = np.zeros(teach.n_ticks, dtype=bool)
        taught[np.argmin(np.abs(teach.time_s - t0))] = True
    tt = teach.time_s[taught]
    tp, tq = teach.tcp_position[taught], teach.tcp_quaternion_xyzw[taught]
    program_start = float(trajectory["soft_start"]["duration_s"])
    duration = float(trajectory["duration_s"])
    rt = replay.time_s - program_start
    inside = (rt >= -eps) & (rt <= duration + eps)
    rp, rq, rt_in = replay.tcp_position[inside], replay.tcp_quaternion_xyzw[inside], rt[inside]
    timing = trajectory["method"]
    pose_times = np.array(trajectory["pose_times_s"], dtype=float)
    series: dict = {"alignment": None}
    if timing == "recorded":
        alignment = "time"
        known = np.isfinite(pose_times)
        teach_times = np.array([p.time_s for p in poses])[known]
        mapped = np.interp(rt_in, pose_times[known], teach_times) if known.sum() > 1 else t0 + rt_in
        error, _, kept = time_errors(mapped, rp, rq, tt, tp, tq)
        distance = np.linalg.norm(error, axis=1)
        # orientation: the taught one interpolated (slerp) at the mapped time (time_errors takes the next sample)
        when = mapped[kept]
        k = np.clip(np.searchsorted(tt, when, side="right") - 1, 0, max(tt.shape[0] - 2, 0))
        k1 = np.minimum(k + 1, tt.shape[0] - 1)
        span = np.where(k1 > k, tt[k1] - tt[k], 1.0)
        taught_q = slerp(tq[k], tq[k1], np.clip((when - tt[k]) / span, 0.0, 1.0))
        angle = quaternion_angle_deg(rq[kept], taught_q)
        series.update(x_taught=tt - t0, taught=tp, x_replay=mapped[kept] - t0, replay=rp[kept],
                      x_label="program time on the teach clock [s]",
                      x_poses=np.array([p.time_s for p in poses]) - t0, taught_label="taught")
    else:
        alignment = "path"
        closest, _, distance, angle, _ = closest_on_path(rp, tp, tq, rq)
        error = rp - closest
        # plotted on the replay clock, against the taught path's point nearest each reproduced sample
        series.update(x_taught=rt_in, taught=closest, x_replay=rt_in, replay=rp,
                      x_label="program time on the replay clock [s]", x_poses=pose_times,
                      taught_label="taught (its point nearest the reproduced TCP)")
    series.update(alignment=alignment, error_mm=1e3 * error, distance_mm=1e3 * distance, angle_deg=angle)
    positions = np.array([p.tcp_position_m for p in poses])
    reach_mm = 1e3 * keyframe_reach_m(rt, replay.tcp_position, pose_times, positions)
    kinds = np.array([p.kind for p in poses])
    passed = np.isfinite(reach_mm)
    stops, vias = reach_mm[(kinds == "stop") & passed], reach_mm[(kinds == "via") & passed]
    section = {
        "alignment": alignment,
        "samples": int(distance.shape[0]),
        "position_rms_mm": rms(1e3 * distance),
        "position_max_mm": largest(1e3 * distance),
        "position_axis_rms_mm": [rms(1e3 * error[:, i]) for i in range(3)],
        "position_axis_max_mm": [largest(np.abs(1e3 * error[:, i])) for i in range(3)],
        "orientation_rms_deg": rms(angle),
        "orientation_max_deg": largest(angle),
        "keyframe_error_max_mm": largest(stops),
        "keyframe_error_rms_mm": rms(stops),
        "via_error_max_mm": largest(vias),
        "keyframes": [{"index": p.index, "kind": p.kind, "label": p.label, "error_mm": r}
                      for p, r in zip(poses, reach_mm)],
    }
    series.update(reach_mm=reach_mm, kinds=kinds, labels=[p.label for p in poses])
    return section, series
