"""wtp.report.tracking's path distance (k-d tree for the nearest vertex, exact point-to-segment search around
it) against the brute force: every segment of the polyline, over seeded random paths and points; and the curve
wtp.report.inputs checks trajectory.json's poses on, against scipy's."""

import numpy as np
import pytest

from wtp.report.tracking import closest_on_path, distance_to_path


def _brute_force(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Exact distance of each point to each segment, the smallest."""
    a, ab = path[:-1], np.diff(path, axis=0)
    ap = points[:, None, :] - a[None]
    s = np.clip(np.sum(ap * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=1), 1e-30), 0.0, 1.0)
    return np.min(np.linalg.norm(ap - s[..., None] * ab, axis=2), axis=1)


def _random_path(rng: np.random.Generator, m: int) -> np.ndarray:
    """A smooth-ish taught TCP path [m]: a random walk with pauses (repeated vertices) like a hand-guided one."""
    steps = rng.normal(scale=rng.uniform(1e-4, 2e-3), size=(m, 3)).cumsum(axis=0) * 0.05
    steps[rng.random(m) < 0.2] = 0.0  # the arm rests: the same vertex again
    return 0.5 + np.cumsum(steps, axis=0)


@pytest.mark.parametrize("seed", range(12))
def test_distance_to_path_is_the_exact_nearest_segment(seed):
    rng = np.random.default_rng(seed)
    path = _random_path(rng, int(rng.integers(2, 1500)))
    # replayed samples near the path (within a few mm), and a few far away from it
    pick = rng.integers(0, path.shape[0], size=400)
    points = path[pick] + rng.normal(scale=rng.uniform(1e-5, 3e-3), size=(400, 3))
    points[:5] += rng.normal(scale=0.3, size=(5, 3))
    distance, segment = distance_to_path(points, path)
    exact = _brute_force(points, path)
    near = np.linalg.norm(points - path[pick], axis=1) < 0.05  # the window search is exact near the path
    assert np.max(np.abs(distance[near] - exact[near])) < 1e-12
    assert np.all(distance >= exact - 1e-12)  # never below the true distance
    # the segment found holds the distance
    assert np.allclose(_brute_force_segment(points, path, segment), distance, atol=1e-12, rtol=0)


def _brute_force_segment(points, path, segment):
    a, ab = path[segment], path[segment + 1] - path[segment]
    s = np.clip(np.sum((points - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-30), 0.0, 1.0)
    return np.linalg.norm(points - a - s[:, None] * ab, axis=1)


def test_single_vertex_and_no_points():
    path = np.array([[0.1, 0.2, 0.3]])
    points = np.array([[0.1, 0.2, 0.7], [0.4, 0.2, 0.3]])
    distance, segment = distance_to_path(points, path)
    assert np.allclose(distance, [0.4, 0.3]) and np.all(segment == 0)
    two = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    distance, segment = distance_to_path(np.zeros((0, 3)), two)
    assert distance.shape == (0,) and segment.shape == (0,)
    quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    closest, arc, distance, angle, cumulative = closest_on_path(np.zeros((0, 3)), two, quaternions, np.zeros((0, 4)))
    assert closest.shape == (0, 3) and arc.shape == distance.shape == angle.shape == (0,)


@pytest.mark.parametrize("seed", range(6))
def test_trajectory_check_curve_is_scipys_cubic_hermite(seed):
    """The curve load_inputs checks the poses of trajectory.json on (no scipy.interpolate import) is scipy's
    CubicHermiteSpline through the samples, at any time in the span, the ends and the knots included."""
    from scipy.interpolate import CubicHermiteSpline

    from wtp.report.inputs import _hermite

    rng = np.random.default_rng(300 + seed)
    n, dt = int(rng.integers(2, 400)), float(rng.uniform(0.001, 0.02))
    q, qd = rng.normal(size=(n, 7)), rng.normal(size=(n, 7))
    t = np.concatenate([rng.uniform(0.0, (n - 1) * dt, size=50), [0.0, (n - 1) * dt], np.arange(n) * dt])
    t = np.clip(t, 0.0, (n - 1) * dt)
    assert np.max(np.abs(_hermite(q, qd, dt, t) - CubicHermiteSpline(np.arange(n) * dt, q, qd)(t))) < 1e-9


@pytest.mark.parametrize("seed", range(8))
def test_a_turn_in_place_is_compared_with_the_turn_not_with_any_of_its_ticks(seed):
    """The probe's t_big_turn: a 170 deg turn in place, replayed within 0.1 deg, was reported 34.6 deg off (the
    nearest tick in position had any orientation of the turn). Over random turns, tremor and a replay that turns
    the same way (its own tremor, 0.05 deg of error): the error is that 0.05 deg, not the turn's."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    degrees, axis = rng.uniform(30, 179), rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    start = Rotation.random(random_state=seed)

    def turn(n: int) -> np.ndarray:
        return (Rotation.from_rotvec(np.radians(np.linspace(0.0, degrees, n))[:, None] * axis) * start).as_quat()

    n_taught, n_replay = int(rng.integers(200, 1500)), int(rng.integers(100, 800))
    path = 0.5 + rng.normal(scale=rng.uniform(1e-6, 3e-5), size=(n_taught, 3))
    points = 0.5 + rng.normal(scale=2e-5, size=(n_replay, 3))
    wobble = Rotation.from_rotvec(rng.normal(size=(n_replay, 3)) * np.radians(0.05) / np.sqrt(3))
    replayed = (wobble * Rotation.from_quat(turn(n_replay))).as_quat()
    _, _, _, angle, _ = closest_on_path(points, path, turn(n_taught), replayed)
    # the taught ticks are degrees / n_taught apart, and 1 deg weighs as 0.1 mm of the tremor in the search
    bound = 0.05 * 4 + degrees / n_taught + 1e4 * 3e-5 * 2  # [deg]: the wobble, a tick, the tremor weighed
    assert np.max(angle) < bound and np.sqrt(np.mean(angle ** 2)) < 0.5, (degrees, np.max(angle), bound)


@pytest.mark.parametrize("seed", range(8))
def test_an_orientation_lag_along_a_moving_path_is_not_hidden(seed):
    """Along a path that moves (1 mm a tick) while it turns, a replay that lags the taught orientation by a few
    degrees at each position shows that lag: only ticks within 0.1 mm of the nearest point may count instead."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(40 + seed)
    n = 400
    path = np.column_stack([np.linspace(0.3, 0.7, n), np.zeros(n), np.full(n, 0.4)])
    turn = Rotation.from_rotvec(np.radians(np.linspace(0, 120, n))[:, None] * np.array([0.0, 0.0, 1.0]))
    lag = rng.uniform(2.0, 6.0)
    replayed = Rotation.from_rotvec(np.radians(np.linspace(0, 120, n) - lag)[:, None] * np.array([0.0, 0.0, 1.0]))
    points = path + rng.normal(scale=2e-4, size=path.shape)
    _, _, _, angle, _ = closest_on_path(points, path, turn.as_quat(), replayed.as_quat())
    inner = slice(20, n - 20)
    assert np.all(np.abs(angle[inner] - lag) < 0.3 + 120 / n), (lag, angle[inner].min(), angle[inner].max())
