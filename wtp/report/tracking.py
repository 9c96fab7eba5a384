"""Tracking error: how closely a replay reproduced what was taught.

- Path-aligned (any timing): each replayed TCP sample's distance to the taught TCP path, the
  polyline through the taught samples (exact point-to-segment distance).
- Time-aligned (`recorded` timing): the replayed TCP at time t against the taught TCP at the
  same time since the program's start, per axis.
- Keyframe reach: for each stop pose, the closest the replayed TCP came to it while the
  trajectory was at that pose (within `reach_window_s` of its time).
Orientation errors are the angle of R_taught^T R_replayed [deg].
"""

from __future__ import annotations

import numpy as np


def _quaternion_angle_deg(qa_xyzw: np.ndarray, qb_xyzw: np.ndarray) -> np.ndarray:
    dot = np.abs(np.sum(qa_xyzw * qb_xyzw, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, -1.0, 1.0)))


def distance_to_path(points: np.ndarray, path: np.ndarray, window: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] of each point (N,3) to the polyline `path` (M,3), and the index of the nearest segment.

    The nearest vertex is found for every point (in chunks that keep the temporary arrays near
    16 MB), then the segments around it (`window` on each side) are searched exactly.
    """
    points, path = np.asarray(points, float), np.asarray(path, float)
    if path.shape[0] == 1:
        return np.linalg.norm(points - path[0], axis=1), np.zeros(points.shape[0], dtype=int)
    nearest = np.empty(points.shape[0], dtype=int)
    chunk_size = max(1, int(16e6 / (24 * path.shape[0])))
    for start in range(0, points.shape[0], chunk_size):
        chunk = points[start:start + chunk_size]
        d2 = ((chunk[:, None, :] - path[None, :, :]) ** 2).sum(axis=2)
        nearest[start:start + chunk_size] = np.argmin(d2, axis=1)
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
    angle = _quaternion_angle_deg(replay_quaternion, taught_quaternion[segment])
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
    angle = _quaternion_angle_deg(replay_quaternion[inside], taught_quaternion[index])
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
