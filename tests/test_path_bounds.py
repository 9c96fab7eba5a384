"""The replay's path keeps the teach's joint margins and workspace box wherever the taught path did (keyframes, step 4).

Random sessions (seeded) press a joint along its margin line, as the teach's inversion holds it there, and touch a
workspace wall at the taught path's lowest point. The path the replay builds from the extracted poses
(`wtp.replay.path.joint_path`, the curve every timing shares) is sampled densely and must stay inside both,
within the rule's slack, where the rule without bounds (the earlier wtp) does not.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wtp.control.safety import SafetyParams
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.replay.path import joint_path
from wtp.teach.keyframes import BOUND_SLACK_M, BOUND_SLACK_RAD, PathBounds, extract_significant_poses

DT = 0.002
CASES = 16
ENCODER_RAD = 1e-6
BETWEEN_SAMPLES_RAD = 1e-4
"""What the curve may add between two consecutive taught samples where no via can go (keyframes.BOUND_SLACK_RAD;
measured <= 5e-5 rad on these sessions; the report notes 0.01 deg = 1.7e-4 rad)."""
BETWEEN_SAMPLES_M = 1e-5


@pytest.fixture(scope="module")
def kin():
    return Kinematics(load_tool("hollow_cylinder"))


def _fk(kin):
    return lambda q: kin.frame_pose(q, "tcp")[1]


def _session(kin, seed):
    """(t, q, p, quat, bounds): home, three curved moves with pauses; one joint held at its margin line on the way,
    the box's floor at the taught TCP's lowest point."""
    rng = np.random.default_rng(seed)
    lower, upper = kin.limits.position_lower, kin.limits.position_upper
    margin_deg = float(rng.uniform(2.0, 15.0))
    safety = SafetyParams(joint_margin_deg=margin_deg)
    low, high = safety.joint_bounds(lower, upper)
    q0 = kin.home
    parts = [np.repeat(q0[None], 150, axis=0)]
    held = int(rng.integers(0, 7))
    for _ in range(3):
        target = np.clip(q0 + rng.uniform(-0.7, 0.7, 7), low + 0.05, high - 0.05)
        n = int(rng.uniform(1.2, 2.0) / DT)
        s = np.arange(1, n + 1) / n
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        bulge = rng.uniform(-0.3, 0.3, 7)
        # the held joint swings past its margin line on the way; the teach's inversion holds it there
        bulge[held] = np.sign(rng.uniform(-1, 1)) * rng.uniform(0.4, 1.0) * (high[held] - low[held]) / 2
        path = q0 + s[:, None] * (target - q0) + np.sin(np.pi * s)[:, None] * bulge
        parts += [_held_at(path, low, high), np.repeat(target[None], 200, axis=0)]
        q0 = target
    q = np.concatenate(parts)
    q = np.round((q + rng.normal(0.0, ENCODER_RAD, q.shape)) / ENCODER_RAD) * ENCODER_RAD
    p = np.empty((len(q), 3))
    quat = np.empty((len(q), 4))
    for k, x in enumerate(q):
        R, p[k] = kin.frame_pose(x, "tcp")
        quat[k] = Rotation.from_matrix(R).as_quat()
    box_min = np.array([-1.5, -1.5, float(np.min(p[:, 2]))])  # the floor touches the taught path's lowest point
    bounds = PathBounds(low, high, box_min, np.array([1.5, 1.5, 2.0]))
    return np.arange(len(q)) * DT, q, p, quat, bounds


def _held_at(q, low, high, width=0.02):
    """q clamped into [low, high] as the teach's inversion holds a joint at its margin line: braking over `width`
    [rad] before it (C1, the curvature bounded), not a kink."""
    def lower_side(x, b):
        y = np.where(x <= b + width, b + (x - b + width) ** 2 / (4 * width), x)
        return np.where(x <= b - width, b, y)
    return -lower_side(-lower_side(q, low), -high)


def _excess_on_replay_path(kin, poses, bounds):
    """The replay's path, sampled every ~0.02 mrad of its length: the largest joint excess past the bounds [rad]
    and TCP excess outside the box [m]."""
    Q = np.array([pose.q for pose in poses])
    path = joint_path(Q, [pose.kind for pose in poses])
    s = np.linspace(0.0, path.length, max(2, int(path.length / 2e-5)))
    q = path(s)
    p = np.array([kin.frame_pose(x, "tcp")[1] for x in q[::4]])
    return float(np.max(bounds.joint_excess(q))), float(np.max(bounds.box_excess(p)))


def test_the_replay_path_keeps_the_margin_and_the_box_where_the_taught_path_did(kin):
    fk = _fk(kin)
    unbounded_past = 0
    for seed in range(CASES):
        t, q, p, quat, bounds = _session(kin, seed)
        taught_joint = float(np.max(bounds.joint_excess(q)))  # the encoders' quantisation at the margin line
        poses, extraction = extract_significant_poses(t, q, p, quat, [], fk=fk, bounds=bounds)
        joint, box = _excess_on_replay_path(kin, poses, bounds)
        assert joint <= taught_joint + BOUND_SLACK_RAD + BETWEEN_SAMPLES_RAD, (seed, joint)
        assert box <= BOUND_SLACK_M + BETWEEN_SAMPLES_M, (seed, box)
        assert extraction["max_deviation_mm"] <= 1.0
        # the rule's own figure is the curve's closest approach (within the dense sampling's resolution)
        figures = extraction["bounds"]
        assert figures["joint_margin_min_rad"] == pytest.approx(-joint, abs=5e-6) if joint > 0 else (
            figures["joint_margin_min_rad"] >= 0), seed
        plain, _ = extract_significant_poses(t, q, p, quat, [], fk=fk)
        plain_joint, plain_box = _excess_on_replay_path(kin, plain, bounds)
        if plain_joint > taught_joint + 10 * BOUND_SLACK_RAD or plain_box > 10 * BOUND_SLACK_M:
            unbounded_past += 1
        assert len(poses) >= len(plain)
    # the rule without bounds swings past them in most of these sessions (the test has teeth)
    assert unbounded_past >= CASES // 2, unbounded_past


def test_without_bounds_the_rule_and_its_figures_are_unchanged(kin):
    """No `bounds`: the rule, its poses and its figures as before (no "bounds" figures)."""
    t, q, p, quat, bounds = _session(kin, 99)
    poses, extraction = extract_significant_poses(t, q, p, quat, [], fk=_fk(kin))
    assert "bounds" not in extraction and "workspace box" not in extraction["rule"]
    far = PathBounds(bounds.joint_lower - 1.0, bounds.joint_upper + 1.0, bounds.box_min - 1.0, bounds.box_max + 1.0)
    same, bounded = extract_significant_poses(t, q, p, quat, [], fk=_fk(kin), bounds=far)
    # bounds far from the path add no pose
    assert [pose.time_s for pose in same] == [pose.time_s for pose in poses]
    assert bounded["bounds"]["joint_margin_min_rad"] > 0.9 and bounded["bounds"]["box_margin_min_mm"] > 900


def test_bounds_of_a_program_are_its_margin_and_its_box(kin):
    safety = SafetyParams(joint_margin_deg=7.0, workspace_min_m=[-0.2, -0.5, 0.1], workspace_max_m=[0.9, 0.5, 1.1])
    b = PathBounds.of(safety, kin.limits.position_lower, kin.limits.position_upper)
    assert np.allclose(b.joint_lower, kin.limits.position_lower + np.radians(7.0))
    assert np.allclose(b.joint_upper, kin.limits.position_upper - np.radians(7.0))
    assert np.allclose(b.box_min, [-0.2, -0.5, 0.1]) and np.allclose(b.box_max, [0.9, 0.5, 1.1])
    assert safety.box_margin_m(np.array([[0.0, 0.0, 0.15], [0.0, 0.0, 0.05]])) == pytest.approx([0.05, -0.05])
