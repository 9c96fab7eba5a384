"""Every timing is refused past MAX_DURATION_S before it samples (or solves) anything.

A long teach replayed at `--speed 0.01` would sample tens of millions of points with toppra,
ruckig or toppra --jerk-limited and exhaust the machine's memory; the recorded timing already
had the bound. The bound is one constant, `wtp.replay.trajectory.MAX_DURATION_S`.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wtp.replay.recorded_timing as recorded_timing
import wtp.replay.toppra_timing as toppra_timing
from wtp.errors import WtpError
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.paths import TOOLS_DIR
from wtp.replay.path import joint_path
from wtp.replay.time_law import ConstantAccelerationLaw, TimedSegment
from wtp.replay.timing import scale_limits, time_recorded, time_ruckig, time_toppra
from wtp.replay.trajectory import MAX_DURATION_S, assemble, duration_lower_bound


@pytest.fixture(scope="module")
def kin():
    return Kinematics(load_tool(TOOLS_DIR / "hollow_cylinder.toml"))


def walk(kin, rng, n: int, step: float, via_share: float = 0.6):
    lim = kin.limits
    Q = [kin.home]
    for _ in range(n - 1):
        Q.append(np.clip(Q[-1] + rng.uniform(-step, step, 7), 0.7 * lim.position_lower, 0.7 * lim.position_upper))
    kinds = ["stop"] + ["via" if rng.random() < via_share else "stop" for _ in range(n - 2)] + ["stop"]
    return np.array(Q), kinds


def test_one_bound_shared_by_every_timing():
    """The recorded timing's bound is the shared one (one definition)."""
    assert recorded_timing.MAX_DURATION_S is MAX_DURATION_S


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), speed=st.sampled_from([1.0, 0.5, 0.2]),
       jerk=st.booleans())
def test_lower_bound_is_below_every_timed_duration(kin, seed, n, speed, jerk):
    """The O(K) bound checked before any solve never exceeds the duration a timing then takes
    (toppra, toppra --jerk-limited, ruckig): it refuses only what would be over the bound anyway."""
    Q, kinds = walk(kin, np.random.default_rng(seed), n, 0.4)
    path = joint_path(Q, kinds, kin.limits)
    bound = duration_lower_bound(path.poses, path.kinds, scale_limits(kin.limits, speed))
    traj = time_toppra(Q, kinds, kin.limits, speed=speed, jerk_limited=jerk)
    assert bound <= traj.duration_s + 1e-9
    if n <= 5 and not jerk:
        assert bound <= time_ruckig(Q, kinds, kin.limits, speed=speed).duration_s + 1e-9


@pytest.mark.parametrize("method", ["toppra", "jerk", "ruckig"])
def test_long_program_at_low_speed_is_refused_before_any_solve(kin, method, monkeypatch):
    """A long program at speed 0.01: one WtpError saying the duration, the bound and --speed,
    before TOPP-RA solves anything (so before any sample)."""
    Q, kinds = walk(kin, np.random.default_rng(7), 400, 0.3)

    def no_solve(*args, **kwargs):
        raise AssertionError("solved a timing that had to be refused")

    monkeypatch.setattr(toppra_timing, "_toppra_solve", no_solve)
    with pytest.raises(WtpError) as e:
        if method == "ruckig":
            time_ruckig(Q, kinds, kin.limits, speed=0.01)
        else:
            time_toppra(Q, kinds, kin.limits, speed=0.01, jerk_limited=method == "jerk")
    message = str(e.value)
    assert "would last at least" in message and f"{MAX_DURATION_S:.0f} s" in message
    assert "--speed (now 0.01)" in message and "\n" not in message


def test_a_segment_law_over_the_bound_is_refused_before_its_samples(kin):
    """The backstop: a segment whose solved law lasts over the bound is refused in TimedSegment,
    before a table or a sample of it is made (a bound too loose cannot exhaust memory)."""
    Q, kinds = walk(kin, np.random.default_rng(3), 3, 0.3, via_share=0.0)
    seg = joint_path(Q, kinds, kin.limits).segments[0]
    grid = np.linspace(seg.s_knots[0], seg.s_knots[-1], 5)
    slow = np.full(5, (grid[-1] - grid[0]) / (10 * MAX_DURATION_S))
    slow[0] = slow[-1] = 0.0
    law = ConstantAccelerationLaw(grid, slow)
    assert law.duration > MAX_DURATION_S
    with pytest.raises(WtpError, match="would last at least"):
        TimedSegment(seg, law, np.array([0, 4]), 0.002)


def test_assembling_over_the_bound_is_refused():
    """The last check, exact, on every method's samples before they are joined."""
    n = int(MAX_DURATION_S / 0.002) + 2
    piece = (np.zeros((n, 7)),) * 3
    with pytest.raises(WtpError, match="would last"):
        assemble("toppra", 0.002, np.zeros(7), [piece], np.array([0.0, 0.0]), {"speed": 0.5})


def test_recorded_timing_keeps_its_bound(kin):
    """The recorded timing refuses past the same bound (as before)."""
    Q = np.array([kin.home, kin.home + 0.1])
    with pytest.raises(WtpError, match="would last"):
        time_recorded([0.0, MAX_DURATION_S + 10], Q, ["stop", "stop"], kin.limits)


def test_replay_of_a_program_json_edited_long_is_refused_in_one_line(tmp_path):
    """`wtp replay DIR --speed 0.01` of a program.json edited to 300 stops far apart (hours at that speed):
    exit 2, one line with the duration, the bound and --speed, for every timing; nothing written."""
    import json

    from typer.testing import CliRunner

    from test_hostile_input import _one_line_refusal
    from wtp.cli.app import app

    runner = CliRunner()
    program = tmp_path / "quick.toml"
    program.write_text('format = 1\nname = "quick"\ntool = "hollow_cylinder"\n[[steps]]\naction = "release"\n'
                       'duration_s = 0.2\n')
    out = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(program), "--out", str(out)]).exit_code == 0
    data = json.loads((out / "program.json").read_text())
    first = data["poses"][0]
    poses = []
    for i in range(300):
        pose = dict(first, index=i, kind="stop", time_s=float(i), label=None)
        pose["q"] = [q + (0.8 if i % 2 else 0.0) * (j == 0) for j, q in enumerate(first["q"])]
        poses.append(pose)
    data["poses"] = poses
    (out / "program.json").write_text(json.dumps(data))
    before = sorted(p.name for p in out.iterdir())
    for timing in (["--timing", "toppra"], ["--timing", "toppra", "--jerk-limited"], ["--timing", "ruckig"],
                   ["--timing", "recorded"]):
        result = runner.invoke(app, ["replay", str(out), "--speed", "0.01", *timing])
        line = _one_line_refusal(result, "would last", f"{MAX_DURATION_S:.0f} s")
        assert "--speed" in line
    assert sorted(p.name for p in out.iterdir()) == before
