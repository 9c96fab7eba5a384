"""Tests of wtp.replay.timing: TOPP-RA, Ruckig, recorded timing and soft start on the real LWR 4+ limits.

Every property is checked on the SAMPLED trajectory (2 ms), the one a replay streams to the servo.
Programs are joint poses around `home` (deltas of 0.2-0.8 rad per joint), mixed stops and vias.
"""

import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from wtp.errors import WtpError
from wtp.model.robot import Kinematics
from wtp.names import JOINT_NAMES
from wtp.replay.timing import (
    GRID_STEP_RAD,
    JointTrajectory,
    TorqueModel,
    check_limits,
    joint_path,
    rests_from_extraction,
    scale_limits,
    soft_start,
    time_recorded,
    time_ruckig,
    time_toppra,
)

DT = 0.002


@pytest.fixture(scope="module")
def kin(cylinder):
    return Kinematics(cylinder)


@pytest.fixture(scope="module")
def limits(kin):
    return kin.limits


def program(kin, seed: int, n: int, via_fraction: float = 0.6):
    """n poses: home, then home + per-joint deltas of +-(0.2..0.8) rad, inside 75 % of the range."""
    rng = np.random.default_rng(seed)
    lim = kin.limits
    deltas = rng.uniform(0.2, 0.8, size=(n - 1, 7)) * rng.choice([-1.0, 1.0], size=(n - 1, 7))
    Q = np.vstack([kin.home, np.clip(kin.home + deltas, 0.75 * lim.position_lower, 0.75 * lim.position_upper)])
    kinds = ["stop"] + ["via" if rng.random() < via_fraction else "stop" for _ in range(n - 2)] + ["stop"]
    return Q, kinds


def walk_program(kin, seed: int, n: int, step: float):
    """n poses of a random walk from home, each joint moving up to +-step rad per pose, 70 % vias:
    closely spaced poses as a fine keyframe extraction gives."""
    rng = np.random.default_rng(seed)
    lim = kin.limits
    Q = [kin.home]
    for _ in range(n - 1):
        Q.append(np.clip(Q[-1] + rng.uniform(-step, step, 7), 0.7 * lim.position_lower, 0.7 * lim.position_upper))
    kinds = ["stop"] + ["via" if rng.random() < 0.7 else "stop" for _ in range(n - 2)] + ["stop"]
    return np.array(Q), kinds


PROGRAMS = [(0, 5, 0.6), (1, 12, 0.7), (2, 30, 0.5), (3, 8, 0.0), (4, 10, 1.0)]
"""(seed, number of poses, share of vias): includes all stops and all vias between the ends."""


@pytest.fixture(scope="module", params=PROGRAMS, ids=lambda p: f"seed{p[0]}-{p[1]}poses")
def timed(request, kin, limits):
    seed, n, via_fraction = request.param
    Q, kinds = program(kin, seed, n, via_fraction)
    return Q, kinds, time_toppra(Q, kinds, limits), time_ruckig(Q, kinds, limits, tcp=tcp_of(kin))


def tcp_of(kin):
    return lambda q: np.array([kin.frame_pose(row, "tcp")[1] for row in q])


def stops_of(kinds):
    return [k for k, kind in enumerate(kinds) if kind == "stop"]


def passed_at(traj, t):
    """The trajectory at times t between its samples: the samples' cubic Hermite curve (q, qd)."""
    return CubicHermiteSpline(traj.times_s, traj.q, traj.qd)(t)


def assert_passes_poses(traj, Q, poses, kinds=None):
    """Each pose in `poses` is passed at its pose time: a stop (all poses if `kinds` is None) is a
    sample (a multiple of dt), a via is on the samples' Hermite curve within 1e-5 rad."""
    poses = np.asarray(poses)
    t = traj.pose_times_s[poses]
    assert np.all(np.isfinite(t))
    stop = np.array([kinds is None or kinds[k] == "stop" for k in poses], dtype=bool)
    np.testing.assert_allclose(t[stop] / traj.dt, np.rint(t[stop] / traj.dt), atol=1e-9)
    np.testing.assert_allclose(traj.q[traj.pose_indices[poses[stop]]], Q[poses[stop]], atol=1e-6, rtol=0)
    if np.any(~stop):
        np.testing.assert_allclose(passed_at(traj, t[~stop]), Q[poses[~stop]], atol=1e-5, rtol=0)


# --- TOPP-RA -------------------------------------------------------------------------------


def test_toppra_samples_hold_velocity_acceleration_and_position_limits(timed, limits):
    """Every 2 ms sample of the toppra trajectory is within 100.5 % of each velocity and
    acceleration limit and inside the position limits."""
    _, _, traj, _ = timed
    assert check_limits(traj, limits) == []
    assert np.all(np.abs(traj.qd) <= 1.005 * limits.velocity)
    assert np.all(np.abs(traj.qdd) <= 1.005 * limits.acceleration)
    assert np.all(traj.q >= limits.position_lower) and np.all(traj.q <= limits.position_upper)


def test_toppra_passes_every_pose_and_rests_at_stops(timed):
    """The toppra trajectory passes every pose within 1e-6 rad at its pose time, with zero
    velocity at stops, and starts and ends at rest at the first and last pose."""
    Q, kinds, traj, _ = timed
    assert traj.method == "toppra" and traj.dt == DT
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    assert np.all(np.diff(traj.pose_times_s) > 0)
    assert traj.pose_times_s[0] == 0.0 and traj.pose_times_s[-1] == pytest.approx(traj.duration_s)
    np.testing.assert_allclose(traj.qd[traj.pose_indices[stops_of(kinds)]], 0.0, atol=1e-9)
    vias = [k for k, kind in enumerate(kinds) if kind == "via"]
    if vias:  # vias are passed through, not stopped at
        assert np.all(np.linalg.norm(traj.qd[traj.pose_indices[vias]], axis=1) > 1e-3)


def test_toppra_velocity_is_continuous(timed, limits):
    """No velocity jumps between samples: |dqd| per sample is bounded by the acceleration limit."""
    _, _, traj, _ = timed
    assert np.all(np.abs(np.diff(traj.qd, axis=0)) <= 1.005 * limits.acceleration * traj.dt + 1e-9)


def toppra_reference_duration(path, limits, grid_step):
    """toppra's own time-optimal duration along the same path: ParametrizeConstAccel on a uniform
    grid (plus the poses), unscaled limits, no re-timing, no sample alignment."""
    import toppra.algorithm as talgo
    import toppra.constraint as tcon

    total = 0.0
    for seg in path.segments:
        a, b = seg.path_interval
        grid = np.unique(np.concatenate([np.linspace(a, b, int(math.ceil((b - a) / grid_step)) + 1), seg.s_knots]))
        constraints = [tcon.JointVelocityConstraint(np.column_stack([-limits.velocity, limits.velocity])),
                       tcon.JointAccelerationConstraint(np.column_stack([-limits.acceleration, limits.acceleration]))]
        algorithm = talgo.TOPPRA(constraints, seg, gridpoints=grid, solver_wrapper="seidel",
                                 parametrizer="ParametrizeConstAccel")
        total += algorithm.compute_trajectory(0.0, 0.0).duration
    return total


@pytest.mark.parametrize("seed,n,walk_step", [(0, 5, None), (2, 30, None), (13, 25, 0.05), (9, 24, 0.2)])
def test_toppra_duration_is_not_over_conservative(kin, limits, seed, n, walk_step):
    """The re-timed, sample-aligned duration is within 5 % of toppra's own result at four times
    the grid density with the unscaled limits, also for dense vias (random walks of small steps)."""
    Q, kinds = program(kin, seed, n) if walk_step is None else walk_program(kin, seed, n, walk_step)
    traj = time_toppra(Q, kinds, limits)
    assert check_limits(traj, limits) == []
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    reference = toppra_reference_duration(joint_path(Q, kinds), limits, GRID_STEP_RAD / 4)
    assert reference * 0.99 <= traj.duration_s <= reference * 1.02


def test_toppra_speed_override_slows_down_uniformly(kin, limits):
    """speed = 0.5 holds half the velocity and a quarter of the acceleration limits and takes
    twice as long (up to the sample alignment of each pose)."""
    Q, kinds = program(kin, 1, 12)
    full = time_toppra(Q, kinds, limits)
    half = time_toppra(Q, kinds, limits, speed=0.5)
    assert check_limits(half, scale_limits(limits, 0.5)) == []
    assert half.duration_s == pytest.approx(2 * full.duration_s, abs=len(Q) * DT * 2)
    assert half.limits["speed"] == 0.5
    np.testing.assert_allclose(half.limits["velocity"], 0.5 * limits.velocity)
    np.testing.assert_allclose(half.limits["acceleration"], 0.25 * limits.acceleration)


def test_toppra_holds_binding_torque_limits(kin, limits):
    """With torque limits just above gravity, the trajectory's RNEA torques stay within 100.5 %
    of them at every sample, and it is slower than without them."""
    Q, kinds = program(kin, 0, 8)
    plain = time_toppra(Q, kinds, limits)
    gravity = TorqueModel(kin).torques(plain.q, np.zeros_like(plain.q), np.zeros_like(plain.q))
    model = TorqueModel(kin, np.max(np.abs(gravity), axis=0) * 1.1 + np.array([3, 3, 2, 2, 1, 0.5, 0.2]))
    traj = time_toppra(Q, kinds, limits, torque=model)
    assert check_limits(traj, limits, torque=model) == []
    assert check_limits(plain, limits, torque=model) != []  # the limits do bind
    assert traj.duration_s > 1.1 * plain.duration_s
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    assert traj.limits["torque"] == pytest.approx(list(model.torque_limits))


# --- Ruckig and soft start -----------------------------------------------------------------


def test_ruckig_samples_hold_velocity_acceleration_jerk_and_position_limits(timed, limits):
    """Every sample of the Ruckig trajectory is within 100.5 % of the velocity, acceleration and
    (finite-difference) jerk limits, inside the position limits."""
    _, _, _, traj = timed
    assert check_limits(traj, limits) == []
    jerk = np.diff(traj.qdd, axis=0) / traj.dt
    assert np.all(np.abs(jerk) <= 1.005 * limits.jerk)
    assert np.all(np.abs(traj.qdd) <= 1.005 * limits.acceleration)


def test_ruckig_passes_every_pose_rests_at_stops_and_moves_through_vias(timed):
    """Ruckig passes every pose at its pose time: each stop a sample at rest (zero velocity and
    acceleration), each via passed at speed."""
    Q, kinds, _, traj = timed
    assert traj.method == "ruckig"
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    assert np.all(np.diff(traj.pose_times_s) > 0)
    idx = traj.pose_indices[stops_of(kinds)]
    np.testing.assert_allclose(traj.qd[idx], 0.0, atol=1e-9)
    np.testing.assert_allclose(traj.qdd[idx], 0.0, atol=1e-9)
    vias = [k for k, kind in enumerate(kinds) if kind == "via"]
    if vias:
        speed_at_vias = np.linalg.norm(CubicHermiteSpline(traj.times_s, traj.qd, traj.qdd)(traj.pose_times_s[vias]), axis=1)
        assert np.all(speed_at_vias > 1e-2)


def distance_to_path(path, q, samples_per_rad=2000):
    """(N,) largest-joint distance [rad] of each row of q to the nearest point of the path (densely sampled)."""
    from scipy.spatial import cKDTree

    curve = path(np.linspace(0.0, path.length, max(2, int(path.length * samples_per_rad))))
    return cKDTree(curve).query(q, p=np.inf)[0]


def test_ruckig_stays_near_the_path_and_costs_little_time(timed, kin, limits):
    """Every sample of the Ruckig trajectory is within its joint tolerance of the keyframes' path
    (plus the path's sampling), and it lasts at most 1.25x TOPP-RA's time-optimal duration."""
    from wtp.replay.ruckig_timing import JOINT_TOLERANCE_RAD

    Q, kinds, optimal, traj = timed
    deviation = distance_to_path(joint_path(Q, kinds), traj.q[::5])
    assert deviation.max() <= JOINT_TOLERANCE_RAD + 1e-3
    assert traj.limits["path_deviation"]["joint_max_rad"] <= JOINT_TOLERANCE_RAD
    print(f"ruckig / toppra duration {traj.duration_s / optimal.duration_s:.3f}, "
          f"largest distance to the path {deviation.max():.2e} rad")
    assert traj.duration_s <= 1.25 * optimal.duration_s


def random_program(rng, limits, n):
    """n random joint poses anywhere inside 60 % of the joint ranges (the spline between them stays inside), random kinds (first and last stops)."""
    Q = rng.uniform(0.6 * limits.position_lower, 0.6 * limits.position_upper, size=(n, 7))
    kinds = ["stop"] + list(rng.choice(["stop", "via"], size=n - 2)) + ["stop"]
    return Q, kinds


def close_program(rng, limits, n, step):
    """A random walk of n poses, each joint up to +-step rad per pose, random kinds: a taught path's spacing."""
    Q = [rng.uniform(0.5 * limits.position_lower, 0.5 * limits.position_upper)]
    for _ in range(n - 1):
        Q.append(np.clip(Q[-1] + rng.uniform(-step, step, 7), 0.9 * limits.position_lower, 0.9 * limits.position_upper))
    kinds = ["stop"] + list(rng.choice(["stop", "via", "via"], size=n - 2)) + ["stop"]
    return np.array(Q), kinds


@pytest.mark.parametrize("seed", range(6))
def test_jerk_limited_methods_hold_every_limit_on_random_paths(kin, limits, seed):
    """Random joint-space poses within the limits, random stop/via kinds, a random speed: ruckig and
    toppra --jerk-limited hold 100.5 % of the (scaled) velocity, acceleration and jerk limits at
    every 2 ms sample, pass every pose, stop exactly at rest at the stops."""
    rng = np.random.default_rng(1000 + seed)
    maker = random_program if seed % 2 == 0 else lambda r, lim, n: close_program(r, lim, n, 0.08)
    Q, kinds = maker(rng, limits, int(rng.integers(3, 9)) if seed % 2 == 0 else 14)
    speed = float(rng.choice([1.0, 0.5, 0.2]))
    scaled = scale_limits(limits, speed)
    for traj in (time_ruckig(Q, kinds, limits, speed=speed), time_toppra(Q, kinds, limits, speed=speed, jerk_limited=True)):
        assert check_limits(traj, scaled) == [], traj.method
        assert np.all(np.abs(np.diff(traj.qdd, axis=0)) / traj.dt <= 1.005 * scaled.jerk)
        assert_passes_poses(traj, Q, np.arange(len(Q)), joint_path(Q, kinds).kinds)
        idx = traj.pose_indices[stops_of(joint_path(Q, kinds).kinds)]
        np.testing.assert_allclose(traj.qd[idx], 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.qdd[idx], 0.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_toppra_jerk_bound_costs_at_most_15_percent_on_random_paths(kin, limits, seed):
    """Random programs (seeded): poses anywhere in the joint ranges or a random walk of closely
    spaced poses (a taught path's spacing), random stops and vias, full or half speed. toppra
    --jerk-limited holds 100.5 % of every limit including the jerk at every 2 ms sample, stops at
    rest at the stops, and lasts at most 1.15x the unbounded toppra (measured on 45 such programs:
    1.00-1.11x)."""
    rng = np.random.default_rng(5000 + seed)
    if seed % 3 == 0:
        Q, kinds = random_program(rng, limits, int(rng.integers(3, 8)))
    else:
        Q, kinds = close_program(rng, limits, int(rng.integers(8, 30)), 0.05 if seed % 3 == 1 else 0.2)
    assert "via" in kinds or seed % 3 == 0
    speed = float(rng.choice([1.0, 0.5]))
    scaled = scale_limits(limits, speed)
    optimal = time_toppra(Q, kinds, limits, speed=speed)
    traj = time_toppra(Q, kinds, limits, speed=speed, jerk_limited=True)
    assert check_limits(traj, scaled) == []
    assert np.all(np.abs(np.diff(traj.qdd, axis=0)) / traj.dt <= 1.005 * scaled.jerk)
    idx = traj.pose_indices[stops_of(joint_path(Q, kinds).kinds)]
    np.testing.assert_allclose(traj.qd[idx], 0.0, atol=1e-9)
    np.testing.assert_allclose(traj.q[idx], Q[stops_of(joint_path(Q, kinds).kinds)], atol=1e-6)
    print(f"toppra --jerk-limited / toppra {traj.duration_s / optimal.duration_s:.3f}")
    assert traj.duration_s <= 1.15 * optimal.duration_s


def test_toppra_jerk_limited_stays_on_the_path_and_costs_little_time(timed, limits):
    """toppra --jerk-limited moves on the path itself (its samples are spline points) and lasts at most
    1.15x the unbounded toppra on these programs (poses 0.2-0.8 rad apart)."""
    Q, kinds, optimal, _ = timed
    traj = time_toppra(Q, kinds, limits, jerk_limited=True)
    assert traj.limits["jerk_limited"] and "jerk" in traj.limits
    assert distance_to_path(joint_path(Q, kinds), traj.q[::7]).max() <= 2e-3  # the path's sampling only
    assert traj.duration_s <= 1.15 * optimal.duration_s


@pytest.mark.parametrize("method", ["toppra", "toppra_jerk", "ruckig", "recorded"])
def test_speed_scales_every_limit_of_every_method(kin, limits, method):
    """--speed s holds velocity * s, acceleration * s^2 and (for the jerk-limited methods) jerk * s^3,
    and the trajectory is slower, for each method."""
    Q, kinds = program(kin, 1, 8)
    taught = np.linspace(0.0, 6.0, len(Q))
    make = {"toppra": lambda sp: time_toppra(Q, kinds, limits, speed=sp),
            "toppra_jerk": lambda sp: time_toppra(Q, kinds, limits, speed=sp, jerk_limited=True),
            "ruckig": lambda sp: time_ruckig(Q, kinds, limits, speed=sp),
            "recorded": lambda sp: time_recorded(taught, Q, kinds, limits, speed=sp)}[method]
    full, slow = make(1.0), make(0.4)
    scaled = scale_limits(limits, 0.4)
    assert check_limits(slow, scaled) == []
    np.testing.assert_allclose(scaled.jerk, 0.4 ** 3 * limits.jerk)
    if "jerk" in slow.limits:
        np.testing.assert_allclose(slow.limits["jerk"], 0.4 ** 3 * limits.jerk)
        assert np.max(np.abs(np.diff(slow.qdd, axis=0))) / slow.dt <= 1.005 * np.max(scaled.jerk)
    if method != "recorded":
        np.testing.assert_allclose(slow.limits["velocity"], 0.4 * limits.velocity)
        np.testing.assert_allclose(slow.limits["acceleration"], 0.16 * limits.acceleration)
    assert slow.duration_s >= 2.0 * full.duration_s


def test_soft_start_stays_within_reduced_limits_and_ends_at_rest(kin, limits):
    """The soft start holds the limits scaled by its speed fraction and ends at the first pose at
    rest."""
    q_now = kin.home + np.array([0.6, -0.4, 0.5, -0.7, 0.3, 0.6, -0.5])
    q_first = kin.home
    for fraction in (0.25, 0.1):
        traj = soft_start(q_now, q_first, limits, speed_fraction=fraction)
        assert traj.method == "soft_start"
        assert check_limits(traj, scale_limits(limits, fraction)) == []
        assert np.all(np.abs(traj.qd) <= 1.005 * fraction * limits.velocity)
        np.testing.assert_allclose(traj.q[0], q_now, atol=1e-12)
        np.testing.assert_allclose(traj.q[-1], q_first, atol=1e-6)
        np.testing.assert_allclose(traj.qd[-1], 0.0, atol=1e-12)
        np.testing.assert_allclose(traj.qdd[-1], 0.0, atol=1e-12)
        assert traj.pose_times_s.tolist() == [pytest.approx(traj.duration_s)]
    fast = time_ruckig(np.array([q_now, q_first]), ["stop", "stop"], limits)
    assert traj.duration_s > 3 * fast.duration_s


def test_soft_start_already_there_is_a_hold(kin, limits):
    """A soft start from the first pose itself is a one-sample hold."""
    traj = soft_start(kin.home, kin.home, limits)
    assert traj.n_samples == 1 and traj.duration_s == 0.0


# --- recorded timing -----------------------------------------------------------------------


def test_recorded_timing_keeps_the_taught_pace(kin, limits):
    """The recorded timing passes each pose at its taught time (rounded to the sample), rests at
    stops and holds the limits of a leisurely teaching without any stretch."""
    Q, kinds = program(kin, 2, 30)
    rng = np.random.default_rng(7)
    times = 3.0 + np.cumsum(rng.uniform(1.5, 2.5, size=len(Q)))  # ~60 s, not starting at 0
    traj = time_recorded(times, Q, kinds, limits)
    assert traj.method == "recorded" and traj.limits["time_scale"] == 1.0
    np.testing.assert_allclose(traj.pose_times_s, times - times[0], atol=DT / 2 + 1e-12)
    assert_passes_poses(traj, Q, np.arange(len(Q)))
    np.testing.assert_allclose(traj.qd[traj.pose_indices[stops_of(kinds)]], 0.0, atol=1e-9)
    assert check_limits(traj, limits) == []
    assert traj.duration_s == pytest.approx(times[-1] - times[0], abs=DT)


def test_recorded_timing_is_stretched_when_too_brisk(kin, limits):
    """A taught pace beyond the limits is slowed down uniformly until the samples hold them."""
    Q, kinds = program(kin, 1, 12)
    times = np.linspace(0.0, 2.0, len(Q))  # 12 large moves in two seconds
    traj = time_recorded(times, Q, kinds, limits)
    assert traj.limits["time_scale"] > 1.0
    assert check_limits(traj, limits) == []
    np.testing.assert_allclose(traj.pose_times_s / traj.limits["time_scale"], times, atol=5 * DT)
    unlimited = time_recorded(times, Q, kinds)
    assert unlimited.limits["time_scale"] == 1.0 and check_limits(unlimited, limits) != []


def rest_then_move(kin, rng):
    """A stop, a rest of 0.5-5 s there, then a brisk move through 6-20 closely timed vias to a stop
    (as a hand holds the tool still, then turns it): poses, kinds, taught times, rests (K, 2)."""
    n = int(rng.integers(6, 21))
    Q, kinds = walk_program(kin, int(rng.integers(1 << 30)), n + 2, step=0.06)
    kinds = ["stop"] + ["via"] * n + ["stop"]
    rest = float(rng.uniform(0.5, 5.0))
    # the first stop is the session's start (the rest follows it) or a pause's middle (half follows)
    after = rest if rng.random() < 0.5 else rest / 2
    before = float(rng.uniform(0.0, 1.0))  # the last stop: the arm arrives, then rests this long
    taught = np.concatenate([[0.0], after + np.cumsum(rng.uniform(0.06, 0.2, size=n + 1))])
    taught[-1] += before
    rests = np.zeros((n + 2, 2))
    rests[0, 1], rests[-1, 0] = after, before
    return Q, kinds, taught, rests


def off_path(traj, Q, kinds):
    """The largest joint-space distance [rad] of the samples from the path every timing shares (sampled 4e-6 rad of
    its parameter apart: a sample on it is within a few 1e-6 of a path point)."""
    from scipy.spatial import cKDTree

    path = joint_path(Q, kinds)
    points = path(np.linspace(0.0, path.length, int(path.length / 4e-6) + 2))
    return float(np.max(cKDTree(points).query(traj.q)[0]))


def box_excursion(traj, Q, k):
    """How far [rad] the samples between poses k and k + 1 leave the joint box of those two poses."""
    a, b = traj.pose_indices[k], traj.pose_indices[k + 1]
    seg = traj.q[a:b + 1]
    return float(np.max(np.maximum(seg - np.maximum(Q[k], Q[k + 1]), np.minimum(Q[k], Q[k + 1]) - seg)))


@pytest.mark.parametrize("seed", range(12))
def test_recorded_timing_rests_where_the_hand_rested(kin, limits, seed):
    """Random rests of 0.5-5 s at a stop before a brisk move, and up to 1 s at the last stop: the arm
    holds the stop exactly for the rest (scaled by the stretch), passes every pose at its taught time
    (stretched), keeps the limits, and between a stop and its neighbouring via stays within 0.01 rad of
    their joint box. Without the rests one spline in time spanned the rest and the move, and swung 0.05-0.47
    rad out of that box (seen in a replay as 15 degrees on a joint that nobody taught); the timing now follows
    the path every timing shares (the curve the significant poses were checked against), which does not
    depend on the times: on it with or without them."""
    rng = np.random.default_rng(seed)
    Q, kinds, taught, rests = rest_then_move(kin, rng)
    traj = time_recorded(taught, Q, kinds, limits, rests_s=rests)
    scale = traj.limits["time_scale"]
    assert check_limits(traj, limits) == []
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    np.testing.assert_allclose(traj.pose_times_s, np.rint(taught * scale / DT) * DT, atol=2 * DT)
    held = traj.q[: int(np.rint(rests[0, 1] * scale / DT)) + 1]
    np.testing.assert_array_equal(held, np.broadcast_to(Q[0], held.shape))
    # on the path every timing shares, with or without the rests (a spline in time through the poses left it)
    assert off_path(traj, Q, kinds) < 1e-5
    assert off_path(time_recorded(taught, Q, kinds, limits), Q, kinds) < 1e-5


@pytest.mark.parametrize("seed", range(10))
def test_recorded_timing_follows_the_shared_path_whatever_the_pace(kin, limits, seed):
    """Random programs taught at an uneven pace (gaps between poses log-uniform over 0.02-1.5 s: a hand that arrives
    briskly, then crawls along a wall): the samples lie on the path every timing shares, never go back along it,
    pass every pose at its taught time and keep the limits. A spline in time through the poses left that path by
    15 mm where the hand slowed after a brisk arrival, 14 mm through a floor the teach had kept (probe 8)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(400 + seed)
    Q, kinds = walk_program(kin, int(rng.integers(1 << 30)), int(rng.integers(6, 25)), step=0.08)
    taught = np.concatenate([[0.0], np.cumsum(np.exp(rng.uniform(np.log(0.02), np.log(1.5), size=len(Q) - 1)))])
    traj = time_recorded(taught, Q, kinds, limits)
    assert check_limits(traj, limits) == []
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    assert off_path(traj, Q, kinds) < 1e-5
    path = joint_path(Q, kinds)
    s_grid = np.linspace(0.0, path.length, int(path.length / 4e-6) + 2)
    s_samples = s_grid[cKDTree(path(s_grid)).query(traj.q)[1]]
    assert np.all(np.diff(s_samples) >= -1e-5), float(np.min(np.diff(s_samples)))
    assert traj.limits["on_path"] is True


@pytest.mark.parametrize("seed", range(6))
def test_recorded_timing_with_rests_longer_than_their_moves_still_holds(kin, limits, seed):
    """Rests longer than the taught time to the next pose (an edited program): each move keeps part of
    its time, the stretch converges, the limits hold and every pose is passed."""
    rng = np.random.default_rng(100 + seed)
    Q, kinds, taught, _ = rest_then_move(kin, rng)
    rests = rng.uniform(0.0, 2.0 * np.diff(taught).max(), size=(len(Q), 2))
    traj = time_recorded(taught, Q, kinds, limits, rests_s=rests)
    assert check_limits(traj, limits) == []
    assert_passes_poses(traj, Q, np.arange(len(Q)), kinds)
    assert traj.limits["time_scale"] < 20


def test_rests_from_extraction_reads_the_stops_rule():
    """A pause's stop is taught at its middle (half the stillness each side), the start's and the end's
    at one end; vias, marks without a pause and malformed entries rest 0."""
    extraction = {"stops": [{"pose": 0, "sources": ["start", "pause"], "still_s": 3.0},
                            {"pose": 2, "sources": ["pause", "mark"], "still_s": 1.0},
                            {"pose": 3, "sources": ["mark"], "still_s": 0.0},
                            {"pose": 4, "sources": ["end", "pause"], "still_s": 0.8},
                            {"pose": 9, "sources": ["pause"], "still_s": 1.0},
                            {"pose": "x", "still_s": 1.0}, {"still_s": 2.0},
                            {"pose": 1, "sources": ["pause"], "still_s": float("nan")}]}
    np.testing.assert_array_equal(rests_from_extraction(extraction, 5),
                                  [[0, 3], [0, 0], [0.5, 0.5], [0, 0], [0.8, 0]])
    np.testing.assert_array_equal(rests_from_extraction({}, 3), np.zeros((3, 2)))
    np.testing.assert_array_equal(rests_from_extraction(None, 2), np.zeros((2, 2)))


def test_recorded_timing_refuses_what_no_stretch_can_fix_before_making_samples(kin, limits):
    """Poses taught 1 us apart (a hand-edited program) needed a stretch without end and took the
    machine's memory (a 24 GB process); now one WtpError. So does a timing longer than two hours."""
    Q = np.array([kin.home, kin.home + 0.1, kin.home + 0.2])
    with pytest.raises(WtpError, match="slowed more than"):
        time_recorded([0.0, 1.0, 1.0 + 1e-6], Q, ["stop", "via", "stop"], limits)
    with pytest.raises(WtpError, match="would last 8000 s"):
        time_recorded([0.0, 4000.0, 8000.0], Q, ["stop", "via", "stop"], limits)
    with pytest.raises(WtpError, match="would last"):
        time_recorded([0.0, 30.0, 60.0], Q, ["stop", "via", "stop"], limits, speed=0.001)


def test_recorded_timing_refuses_bad_rests(kin, limits):
    Q, kinds = program(kin, 1, 4)
    times = np.arange(4.0)
    for bad in ([[0, 0]] * 3, [[0, -1]] * 4, [[0, np.inf]] * 4, "x"):
        with pytest.raises(WtpError, match="rests_s"):
            time_recorded(times, Q, kinds, limits, rests_s=bad)


# --- the path ------------------------------------------------------------------------------


def test_joint_path_is_the_keyframes_reference_spline(kin):
    """The path is, per stop-to-stop segment, CubicSpline(not-a-knot) on the cumulative chord
    length: C2 at vias, through every pose, and a straight line between two stops."""
    Q, kinds = program(kin, 5, 9)
    kinds = ["stop", "via", "via", "stop", "stop", "via", "stop", "via", "stop"]
    path = joint_path(Q, kinds)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    np.testing.assert_allclose(path.s_poses, s, rtol=1e-12)
    np.testing.assert_allclose(path(s), Q, atol=1e-12)
    assert [(seg.first, seg.last) for seg in path.segments] == [(0, 3), (3, 4), (4, 6), (6, 8)]
    reference = CubicSpline(s[:4], Q[:4], axis=0, bc_type="not-a-knot")
    u = np.linspace(s[0], s[3], 50)
    np.testing.assert_allclose(path(u), reference(u), atol=1e-12)
    for k in (1, 2, 5, 7):  # continuous second derivative at vias
        np.testing.assert_allclose(path(s[k] - 1e-7, 2), path(s[k] + 1e-7, 2), atol=1e-4)
    line = path(np.linspace(s[3], s[4], 20))  # stop to stop: the straight line
    direction = (Q[4] - Q[3]) / np.linalg.norm(Q[4] - Q[3])
    offsets = line - Q[3]
    np.testing.assert_allclose(offsets - np.outer(offsets @ direction, direction), 0.0, atol=1e-12)


def test_duplicate_poses_share_a_time(kin, limits):
    """Consecutive identical poses are one pose of the path and share a pose time; the kind of a
    duplicate of a stop is stop."""
    Q, _ = program(kin, 0, 4)
    Q = np.vstack([Q[:2], Q[1:2], Q[2:]])  # pose 2 repeats pose 1
    kinds = ["stop", "via", "stop", "via", "stop"]
    traj = time_toppra(Q, kinds, limits)
    assert traj.pose_times_s[1] == traj.pose_times_s[2]
    assert_passes_poses(traj, Q, np.arange(len(Q)), ["stop", "stop", "stop", "via", "stop"])
    np.testing.assert_allclose(traj.qd[traj.pose_indices[1]], 0.0, atol=1e-9)  # a stop now


@pytest.mark.parametrize("method", ["toppra", "ruckig", "recorded"])
def test_single_pose_is_a_hold(kin, limits, method):
    """One pose (or poses that all coincide) gives a one-sample, zero-duration hold there."""
    for Q in (kin.home[None, :], np.array([kin.home] * 3)):
        kinds = ["stop"] * len(Q)
        if method == "toppra":
            traj = time_toppra(Q, kinds, limits)
        elif method == "ruckig":
            traj = time_ruckig(Q, kinds, limits)
        else:
            traj = time_recorded(np.arange(len(Q), dtype=float), Q, kinds, limits)
        if method == "recorded" and len(Q) == 3:  # taught times: the arm holds still for 2 s
            assert traj.duration_s == pytest.approx(2.0) and np.all(traj.q == kin.home)
            continue
        assert traj.n_samples == 1 and traj.duration_s == 0.0
        np.testing.assert_array_equal(traj.q[0], kin.home)
        assert traj.pose_times_s.tolist() == [0.0] * len(Q)


# --- results and checks --------------------------------------------------------------------


def test_to_dict_is_json_and_round_trips(timed):
    """to_dict is JSON-able (a skipped via's time is null) and from_dict reads it back."""
    _, _, toppra_traj, ruckig_traj = timed
    for traj in (toppra_traj, ruckig_traj):
        data = json.loads(json.dumps(traj.to_dict(), allow_nan=False))
        assert data["method"] == traj.method and data["dt_s"] == DT
        assert data["duration_s"] == pytest.approx(traj.duration_s)
        assert data["joint_names"] == list(JOINT_NAMES) and len(data["samples"]["q"]) == traj.n_samples
        back = JointTrajectory.from_dict(data)
        np.testing.assert_array_equal(back.q, traj.q)
        np.testing.assert_array_equal(back.qdd, traj.qdd)
        np.testing.assert_array_equal(back.pose_times_s, traj.pose_times_s)  # NaN == NaN here
        assert back.limits == data["limits"]


def test_check_limits_names_the_violations(kin, limits):
    """check_limits reports each exceeded quantity with the joint, the value and its limit."""
    Q, kinds = program(kin, 1, 12)
    traj = time_ruckig(Q, kinds, limits)
    problems = check_limits(traj, scale_limits(limits, 0.5))
    assert problems and all(p.split(":")[0] in JOINT_NAMES for p in problems)
    assert any("velocity" in p for p in problems) and any("acceleration" in p for p in problems)
    assert any("jerk" in p for p in problems)
    narrow = type(limits)(limits.position_lower * 0 - 0.1, limits.position_upper * 0 + 0.1, limits.velocity,
                          limits.acceleration, limits.jerk, limits.torque)
    assert any("position" in p and "outside its limits" in p for p in check_limits(traj, narrow))


# --- bad input -----------------------------------------------------------------------------


def test_pose_outside_the_limits_is_named(kin, limits):
    """A pose outside a joint's range is a WtpError naming the pose, the joint, value and range."""
    Q, kinds = program(kin, 0, 5)
    Q[3, 3] = 2.2
    for timer in (lambda: time_toppra(Q, kinds, limits), lambda: time_ruckig(Q, kinds, limits),
                  lambda: time_recorded(np.arange(5.0), Q, kinds, limits)):
        # six decimals: "-2.09 rad is outside [-2.09, 2.09]" read as inside (probe 6)
        with pytest.raises(WtpError, match=r"^pose 3: joint4 = 2\.200000 rad is outside its limits "
                                           r"\[-2\.094395, 2\.094395\] \(0\.106 rad past\)$"):
            timer()


@pytest.mark.parametrize("Q,kinds,match", [
    (np.zeros((0, 7)), [], "at least 1 pose"),
    (np.zeros((3, 6)), ["stop"] * 3, r"shape \(K, 7\).*got shape \(3, 6\)"),
    (np.zeros(7), ["stop"], r"shape \(K, 7\)"),
    ([[0.0] * 7, [0.0, 0.0, math.nan, 0, 0, 0, 0]], ["stop", "stop"], "pose 1: joint3 is not finite"),
    (np.zeros((3, 7)), ["stop", "stop"], r"one entry per pose \(3\), got 2"),
    (np.zeros((3, 7)), ["stop", "pause", "stop"], "pose 1: kind 'pause' is not one of"),
    (np.zeros((3, 7)), "stop", "sequence"),
])
def test_malformed_program_is_a_clear_error(limits, Q, kinds, match):
    """Malformed poses or kinds raise a WtpError that says what is wrong."""
    for timer in (time_toppra, time_ruckig):
        with pytest.raises(WtpError, match=match):
            timer(Q, kinds, limits)


def test_bad_speed_dt_and_times_are_clear_errors(kin, limits):
    """speed outside (0, 1], a bad dt, taught times that do not increase: WtpError."""
    Q, kinds = program(kin, 0, 4)
    for speed in (0.0, -0.5, 1.5, math.nan):
        with pytest.raises(WtpError, match=r"speed must be in \(0, 1\]"):
            time_toppra(Q, kinds, limits, speed=speed)
        with pytest.raises(WtpError, match=r"speed must be in \(0, 1\]"):
            time_ruckig(Q, kinds, limits, speed=speed)
    with pytest.raises(WtpError, match=r"speed_fraction must be in \(0, 1\]"):
        soft_start(kin.home, Q[1], limits, speed_fraction=2.0)
    with pytest.raises(WtpError, match="dt must be"):
        time_toppra(Q, kinds, limits, dt=0.0)
    with pytest.raises(WtpError, match="pose 2 at 1.000 s is not after pose 1 at 1.000 s"):
        time_recorded([0.0, 1.0, 1.0, 2.0], Q, kinds, limits)
    with pytest.raises(WtpError, match=r"one time per pose \(4\)"):
        time_recorded([0.0, 1.0], Q, kinds, limits)
    outside = kin.home.copy()
    outside[1] = -2.5
    with pytest.raises(WtpError, match=r"current position: joint2 = -2\.500000 rad is outside its limits"):
        soft_start(outside, Q[0], limits)


def test_path_overshooting_a_joint_limit_is_an_error(kin, limits):
    """A via near a limit whose spline swings beyond it is a WtpError naming the two poses."""
    near = kin.home.copy()
    near[3] = 2.05
    far = kin.home.copy()
    far[0] = 2.0
    with pytest.raises(WtpError, match=r"between pose 1 and pose 2 leaves joint4's limits"):
        time_toppra(np.array([kin.home, near, far]), ["stop", "via", "stop"], limits)
    assert check_limits(time_toppra(np.array([kin.home, near, far]), ["stop"] * 3, limits), limits) == []
