"""The replay's box check of its planned motion (wtp.replay.planned_motion): forward kinematics on few samples, the
same answer as on every sample."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wtp.control.safety import SafetyParams
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.replay.planned_motion import PLANNED_WALL_SLACK_M, first_box_overshoot, tcp_positions


@pytest.fixture(scope="module")
def kinematics():
    return Kinematics(load_tool("gripper"))


def test_the_reach_bounds_bound_every_joints_tcp_velocity(kinematics):
    """|dp_tcp/dq_j| <= reach_j in 2000 random configurations (what makes skipping samples sound); tight to 1 %."""
    reach, limits, rng = kinematics.reach_bounds_m("tcp"), kinematics.limits, np.random.default_rng(0)
    ratios = [np.linalg.norm(kinematics.jacobian(q, "tcp")[:3], axis=0) / reach
              for q in rng.uniform(limits.position_lower, limits.position_upper, (2000, 7))]
    assert np.max(ratios) <= 1 + 1e-12 and np.max(ratios) > 0.99


def _trajectory(rng, kinematics, n=1500):
    """Joint moves from home of random speeds (0 to 1.5 rad/s at 2 ms), with rests, within 75 % of the limits."""
    limits = kinematics.limits
    speed = rng.uniform(0, 1.5, (n, 7)) * rng.choice([-1.0, 1.0], (1, 7)) * (rng.random((n, 1)) < 0.8)
    return np.clip(kinematics.home + np.cumsum(0.002 * speed, axis=0), 0.75 * limits.position_lower,
                   0.75 * limits.position_upper)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cut_mm=st.lists(st.floats(-1.5, 10.0), min_size=6, max_size=6))
def test_it_refuses_exactly_what_the_check_of_every_sample_refuses(kinematics, seed, cut_mm):
    """Random trajectories in boxes around their own TCP path, each wall from 1.5 mm into it (refused: more than the
    0.5 mm slack) to 10 mm away: a sample is named when and only when every sample's TCP says one is outside, and it
    is one that is."""
    q = _trajectory(np.random.default_rng(seed), kinematics)
    p = tcp_positions(kinematics)(q)
    cut = np.array(cut_mm) / 1e3
    box = SafetyParams(workspace_min_m=p.min(axis=0) - cut[:3], workspace_max_m=p.max(axis=0) + cut[3:])
    calls = []

    def tcp(row):
        calls.append(1)
        return kinematics.frame_pose(row, "tcp")[1]

    found = first_box_overshoot(q, tcp, box.box_margin_m, kinematics.reach_bounds_m("tcp"), PLANNED_WALL_SLACK_M)
    margins = box.box_margin_m(p)
    assert (found is None) == bool(np.all(margins >= -PLANNED_WALL_SLACK_M))
    assert found is None or margins[found] < -PLANNED_WALL_SLACK_M
    assert len(calls) <= len(q)


def test_a_wall_just_past_the_slack_is_refused_and_just_within_it_is_not(kinematics):
    """The old check's boundary, kept: a ceiling 0.51 mm under the highest sample's TCP is refused, 0.49 mm is not."""
    q = _trajectory(np.random.default_rng(7), kinematics)
    p = tcp_positions(kinematics)(q)
    for under_mm, refused in ((0.51, True), (0.49, False)):
        box = SafetyParams(workspace_min_m=p.min(axis=0) - 0.1, workspace_max_m=p.max(axis=0) - [0, 0, under_mm / 1e3])
        found = first_box_overshoot(q, lambda row: kinematics.frame_pose(row, "tcp")[1], box.box_margin_m,
                                    kinematics.reach_bounds_m("tcp"), PLANNED_WALL_SLACK_M)
        assert (found is not None) == refused, under_mm


def test_the_replays_check_runs_forward_kinematics_on_few_samples(kinematics, tmp_path, monkeypatch):
    """check_planned_motion ran forward kinematics on every 2 ms sample (~10 us each: 36 s before a 2 h replay);
    a motion well inside the program's box now needs it on a few of them, and is accepted as before."""
    from types import SimpleNamespace

    from wtp.replay.planned_motion import check_planned_motion

    program = tmp_path / "p.toml"
    program.write_text('format = 1\nname = "p"\ntool = "gripper"\n[safety]\nworkspace_min_m = [-2, -2, -2]\n'
                       'workspace_max_m = [2, 2, 2]\n[[steps]]\naction = "release"\nduration_s = 0.2\n')
    q = _trajectory(np.random.default_rng(3), kinematics, n=5000)
    calls = []
    for name in ("frame_pose", "frame_position"):
        monkeypatch.setattr(kinematics, name, lambda row, frame, f=getattr(Kinematics, name): calls.append(frame) or f(
            kinematics, row, frame))
    limits = kinematics.limits
    check_planned_motion(SimpleNamespace(settings={"program": str(program)}), tmp_path / "program.json", kinematics,
                         q, limits.position_lower, limits.position_upper, 0.002)
    assert 0 < len(calls) < len(q) / 20
