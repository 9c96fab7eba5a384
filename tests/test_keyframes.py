"""Significant poses: stops, vias within tolerance of the taught path, and program.json round trips and errors."""

import dataclasses
import json
import math
import os
import time

import numpy as np
import pytest

from wtp.files import OutputError
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from wtp.errors import ConfigError
from wtp.teach.keyframes import ExtractionParams, extract_significant_poses
from wtp.teach.program import (FORMAT, VERSION, SignificantPose, TaughtProgram, load_program, pose_kinds_array,
                               program_from_dict, program_to_dict, write_program)
from wtp.model.robot import Kinematics
from wtp.names import JOINT_NAMES
from wtp.model.tool import load_tool

DT = 0.002
TOL = 1e-3
BULGE = np.array([0.0, 0.15, 0.0, 0.2, 0.0, -0.1, 0.0])
A_OFFSET = np.array([0.5, 0.3, 0.2, -0.3, 0.4, 0.3, 0.5])
B_OFFSET = np.array([-0.6, 0.2, -0.3, 0.2, -0.2, 0.4, -0.4])


@pytest.fixture(scope="module")
def kin():
    return Kinematics(load_tool("hollow_cylinder"))


@pytest.fixture(scope="module")
def fk(kin):
    return lambda q: kin.frame_pose(q, "tcp")[1]


def minimum_jerk(x):
    return 10 * x**3 - 15 * x**4 + 6 * x**5


def move(q0, q1, duration_s, bulge):
    """Samples after q0 up to q1: minimum-jerk timing, a sin-shaped joint-space bulge (curves the path)."""
    n = int(round(duration_s / DT))
    s = minimum_jerk(np.arange(1, n + 1) / n)
    return q0 + s[:, None] * (q1 - q0) + np.sin(np.pi * s)[:, None] * bulge


def hold(q, duration_s):
    return np.repeat(q[None], int(round(duration_s / DT)), axis=0)


def measured_session(kin, parts, seed=0):
    """(t, q, p, quat_xyzw) as recorded: encoder noise 1e-6 rad and 1e-6 rad quantisation on q, TCP = fk(q)."""
    q = np.concatenate(parts)
    rng = np.random.default_rng(seed)
    q = np.round((q + rng.normal(0.0, 1e-6, q.shape)) / 1e-6) * 1e-6
    t = np.arange(len(q)) * DT
    p = np.empty((len(q), 3))
    quat = np.empty((len(q), 4))
    for k, x in enumerate(q):
        R, p[k] = kin.frame_pose(x, "tcp")
        quat[k] = Rotation.from_matrix(R).as_quat()  # scipy: x-y-z-w
    return t, q, p, quat


@pytest.fixture(scope="module")
def teach(kin):
    """home, hold 0.5 s, curve to A, hold 1 s, curve to B, hold 1 s, curve home, hold 0.5 s (9.5 s)."""
    home = kin.home
    A, B = home + A_OFFSET, home + B_OFFSET
    parts = [hold(home, 0.5), move(home, A, 2.0, BULGE), hold(A, 1.0), move(A, B, 2.5, -BULGE),
             hold(B, 1.0), move(B, home, 2.0, 0.5 * BULGE), hold(home, 0.5)]
    # The hold at A is the samples [2.5 s, 3.5 s), after the move's last sample at 2.498 s: A is still on
    # [2.498, 3.498] s, middle 2.998 s; B on [5.998, 6.998] s.
    return {"session": measured_session(kin, parts), "A": A, "B": B, "home": home,
            "pause_middles": (2.998, 6.498), "moves": ((0.5, 2.5), (3.5, 6.0), (7.0, 9.0))}


@pytest.fixture(scope="module")
def extracted(teach, fk):
    return extract_significant_poses(*teach["session"], [], fk=fk, params=ExtractionParams())


def stops_of(poses):
    return [p for p in poses if p.kind == "stop"]


def make_program(poses, extraction):
    return TaughtProgram(poses=tuple(poses), joint_names=JOINT_NAMES, teach_duration_s=9.5,
                         tool={"name": "hollow_cylinder", "file": "tools/hollow_cylinder.toml", "mass_kg": 1.075},
                         settings={"compensation": "full", "seed": 0, "admittance": {"mass_kg": 5.0}},
                         extraction=extraction)


def distance_to_polyline(points, polyline):
    """Distance of each point to a polyline (nearest vertex, then its two adjacent segments)."""
    _, nearest = cKDTree(polyline).query(points)
    best = np.linalg.norm(points - polyline[nearest], axis=1)
    for shift in (-1, 0):
        a = np.clip(nearest + shift, 0, len(polyline) - 2)
        p0, p1 = polyline[a], polyline[a + 1]
        d = p1 - p0
        s = np.clip(np.einsum("ij,ij->i", points - p0, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(points - (p0 + s[:, None] * d), axis=1))
    return best


def interpolation_deviation(poses, t, p, fk, spline):
    """Two-way distance [m] between the taught TCP path and the TCP along the poses' interpolation.

    The interpolation is per stop-to-stop segment, linear in joint space or the reference spline (scipy
    CubicSpline, not-a-knot, joint-space chord-length parameter), sampled 0.02 mm apart or finer.
    """
    worst = 0.0
    stop_rows = [n for n, pose in enumerate(poses) if pose.kind == "stop"]
    for n0, n1 in zip(stop_rows[:-1], stop_rows[1:]):
        Q = np.array([pose.q for pose in poses[n0:n1 + 1]])
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
        curve = CubicSpline(u, Q, axis=0) if spline and len(Q) > 2 else None
        qs = []
        for m in range(len(Q) - 1):
            length = np.linalg.norm(fk(Q[m + 1]) - fk(Q[m]))
            s = np.linspace(0.0, 1.0, max(3, int(length / 2e-5)))
            qs.append(curve(u[m] + s * (u[m + 1] - u[m])) if curve is not None else Q[m] + s[:, None] * (Q[m + 1] - Q[m]))
        path = np.array([fk(x) for x in np.concatenate(qs)])
        taught = p[(t >= poses[n0].time_s) & (t <= poses[n1].time_s)]
        worst = max(worst, distance_to_polyline(taught, path).max(), distance_to_polyline(path, taught).max())
    return worst


def test_joint_names_match_the_robot():
    """The program's joint names (wtp.names.JOINT_NAMES) are the MJCF model's, in order."""
    model = Kinematics(None).mj_model
    assert tuple(model.joint(i).name for i in range(len(JOINT_NAMES))) == JOINT_NAMES


def test_stops_at_start_pauses_and_end(teach, extracted):
    """Exactly four stops: start, the middle of the pauses at A and B (within 4 ms, 0.5 mm), and end."""
    poses, extraction = extracted
    t, q, p, _ = teach["session"]
    stops = stops_of(poses)
    assert [s.time_s for s in (stops[0], stops[-1])] == [t[0], t[-1]]
    assert len(stops) == 4 and extraction["n_stops"] == 4 and extraction["n_pauses"] == 4
    for stop, middle, target in zip(stops[1:3], teach["pause_middles"], (teach["A"], teach["B"])):
        assert abs(stop.time_s - middle) <= 0.004
        np.testing.assert_allclose(stop.q, target, atol=1e-5)
    assert [s.label for s in stops] == [None] * 4
    assert [s["sources"] for s in extraction["stops"]] == [["start", "pause"], ["pause"], ["pause"], ["end", "pause"]]


def test_stop_poses_are_the_taught_poses(teach, extracted, fk):
    """Each stop's TCP is within 0.5 mm of the commanded pose's TCP, and the pose's fields are its sample's."""
    poses, _ = extracted
    t, q, p, quat = teach["session"]
    for stop, target in zip(stops_of(poses), (teach["home"], teach["A"], teach["B"], teach["home"])):
        assert np.linalg.norm(stop.tcp_position_m - fk(target)) < 0.5e-3
        k = int(np.searchsorted(t, stop.time_s))
        np.testing.assert_array_equal(stop.q, q[k])
        np.testing.assert_array_equal(stop.tcp_position_m, p[k])
        np.testing.assert_array_equal(stop.tcp_quaternion_xyzw, quat[k])
    assert [pose.index for pose in poses] == list(range(len(poses)))
    assert all(a.time_s < b.time_s for a, b in zip(poses[:-1], poses[1:]))


def test_vias_where_the_path_curves(teach, extracted):
    """Every curved move gets vias, all strictly inside the moves, none in the pauses."""
    poses, extraction = extracted
    vias = [pose for pose in poses if pose.kind == "via"]
    assert extraction["n_vias"] == len(vias)
    for start, end in teach["moves"]:
        assert sum(start < v.time_s < end for v in vias) >= 2
    assert all(any(start < v.time_s < end for start, end in teach["moves"]) for v in vias)


def test_interpolation_stays_within_tolerance(teach, extracted, fk):
    """The TCP along the joint-space polyline and along the reference spline stays within 1 mm of the taught path."""
    poses, extraction = extracted
    t, _, p, _ = teach["session"]
    slack = 2e-5  # the curves are sampled 0.02 mm apart
    linear = interpolation_deviation(poses, t, p, fk, spline=False)
    spline = interpolation_deviation(poses, t, p, fk, spline=True)
    assert linear <= TOL + slack and spline <= TOL + slack
    assert extraction["max_deviation_linear_mm"] <= 1.0 and extraction["max_deviation_spline_mm"] <= 1.0
    assert extraction["max_deviation_mm"] == max(extraction["max_deviation_linear_mm"],
                                                 extraction["max_deviation_spline_mm"])
    # The tolerance is used, not wasted: the polyline comes near it.
    assert extraction["max_deviation_linear_mm"] > 0.5


def test_looser_linear_tolerance_still_holds_the_spline(teach, fk):
    """With a 5 mm linear tolerance there are fewer vias and the reference spline still stays within 1 mm."""
    t, q, p, quat = teach["session"]
    poses, extraction = extract_significant_poses(t, q, p, quat, [], fk=fk,
                                                  params=ExtractionParams(linear_tolerance_m=5e-3))
    n_default = extract_significant_poses(t, q, p, quat, [], fk=fk)[1]["n_vias"]
    assert 0 < extraction["n_vias"] < n_default
    assert interpolation_deviation(poses, t, p, fk, spline=True) <= TOL + 2e-5
    assert extraction["max_deviation_spline_mm"] <= 1.0 < extraction["max_deviation_linear_mm"] <= 5.0


def test_straight_joint_motion_has_no_vias(kin, fk):
    """A straight line in joint space (minimum-jerk timing, noisy encoders) gives start and end only."""
    home = kin.home
    session = measured_session(kin, [hold(home, 0.4), move(home, home + A_OFFSET, 2.0, 0 * BULGE),
                                     hold(home + A_OFFSET, 0.4)], seed=3)
    poses, extraction = extract_significant_poses(*session, [], fk=fk)
    assert [pose.kind for pose in poses] == ["stop", "stop"]
    assert extraction["n_vias"] == 0 and extraction["max_deviation_mm"] < 0.01


def test_mark_during_motion_is_a_labelled_stop(teach, fk):
    """A mark while moving adds a stop at its time (nearest sample) with its label."""
    t, q, p, quat = teach["session"]
    poses, extraction = extract_significant_poses(t, q, p, quat, [(8.0011, "pick")], fk=fk)
    stops = stops_of(poses)
    assert len(stops) == 5 and extraction["n_marks"] == 1
    marked = [s for s in stops if s.label is not None]
    assert len(marked) == 1 and marked[0].label == "pick" and marked[0].time_s == pytest.approx(8.002)
    assert extraction["stops"][3]["sources"] == ["mark"]
    assert interpolation_deviation(poses, t, p, fk, spline=True) <= TOL + 2e-5


def test_mark_inside_a_pause_merges_with_its_stop(teach, fk):
    """A mark inside the pause at A labels that pause's stop, which stays at the pause's middle."""
    t, q, p, quat = teach["session"]
    poses, extraction = extract_significant_poses(t, q, p, quat, [(3.3, "place"), (3.4, None)], fk=fk)
    stops = stops_of(poses)
    assert len(stops) == 4
    assert [s.label for s in stops] == [None, "place", None, None]
    assert abs(stops[1].time_s - teach["pause_middles"][0]) <= 0.004
    assert extraction["stops"][1]["sources"] == ["pause", "mark"]


def test_mark_near_start_and_two_labels_on_one_pause(teach, fk):
    """A mark 20 ms after the start labels the start stop; two labels in one pause are joined with '+'."""
    t, q, p, quat = teach["session"]
    poses, _ = extract_significant_poses(t, q, p, quat, [(0.02, "home"), (6.3, "b1"), (6.6, "b2")], fk=fk)
    assert [s.label for s in stops_of(poses)] == ["home", None, "b1+b2", None]


def test_mark_outside_the_session_is_rejected(teach, fk):
    """A mark after the session's end is a ValueError naming the mark."""
    with pytest.raises(ValueError, match="mark at 20.0 s"):
        extract_significant_poses(*teach["session"], [(20.0, "late")], fk=fk)


def test_wrong_kinematics_is_rejected(teach):
    """An fk that does not reproduce the taught TCP positions is rejected instead of splitting forever."""
    with pytest.raises(ValueError, match="fk"):
        extract_significant_poses(*teach["session"], [], fk=lambda q: np.zeros(3))


def test_extraction_params_are_validated():
    """Non-positive or non-finite tolerances are ConfigErrors naming the field."""
    with pytest.raises(ConfigError, match="path_tolerance_m"):
        ExtractionParams(path_tolerance_m=0.0)
    with pytest.raises(ConfigError, match="pause_speed_m_s"):
        ExtractionParams(pause_speed_m_s=math.nan)


def test_sixty_second_session_extracts_within_tolerance(kin, fk):
    """A 60 s session (30,000 samples, 20 curved moves and pauses) extracts every pause, within 1 mm of the path.

    Its cost is printed (a figure, not a timed test: this machine is shared)."""
    rng = np.random.default_rng(11)
    home = kin.home
    parts, current, n = [hold(home, 0.5)], home, 250
    while n * DT < 60.0:
        target = np.clip(home + rng.uniform(-0.8, 0.8, 7), kin.limits.position_lower + 0.2,
                         kin.limits.position_upper - 0.2)
        parts += [move(current, target, rng.uniform(1.5, 3.0), rng.uniform(-0.25, 0.25, 7)),
                  hold(target, rng.uniform(0.4, 1.2))]
        current = target
        n += len(parts[-1]) + len(parts[-2])
    t, q, p, quat = (a[:30000] for a in measured_session(kin, parts, seed=5))
    start = time.perf_counter()
    poses, extraction = extract_significant_poses(t, q, p, quat, [(30.0, "mid")], fk=fk)
    elapsed = time.perf_counter() - start
    print(f"\nextraction of a 60 s session: {elapsed:.2f} s")
    assert extraction["n_stops"] >= 20 and extraction["max_deviation_mm"] <= 1.0


def test_significant_pose_is_frozen_and_read_only(extracted):
    """Poses are frozen, their arrays read-only; pose_kinds_array lists the kinds."""
    poses, extraction = extracted
    with pytest.raises(AttributeError):
        poses[0].kind = "via"
    with pytest.raises(ValueError):
        poses[0].q[0] = 1.0
    kinds = pose_kinds_array(make_program(poses, extraction))
    assert kinds.shape == (len(poses),) and set(kinds) == {"stop", "via"}
    assert list(np.flatnonzero(kinds == "stop")) == [n for n, pose in enumerate(poses) if pose.kind == "stop"]


def test_round_trip(tmp_path, extracted):
    """write_program then load_program gives back an equal program; the file is indented JSON of wtp.program v1."""
    program = make_program(*extracted)
    path = tmp_path / "OUT" / "program.json"
    write_program(path, program)
    loaded = load_program(path)
    assert loaded == program
    assert program_to_dict(loaded) == program_to_dict(program)
    text = path.read_text()
    data = json.loads(text)
    assert data["format"] == FORMAT and data["version"] == VERSION and "\n  " in text
    assert not path.with_suffix(".json.part").exists()


def _mutations():
    def drop(key):
        return lambda d: d["poses"][1].pop(key)

    def setter(*where, value):
        def apply(d):
            target = d
            for w in where[:-1]:
                target = target[w]
            target[where[-1]] = value
        return apply

    return [
        ("missing pose key", drop("q"), "poses[1].q"),
        ("missing top key", lambda d: d.pop("tool"), "tool"),
        ("unknown key", setter("poses", 2, "speed", value=1.0), "poses[2].speed"),
        ("wrong shape", setter("poses", 2, "q", value=[0.0] * 6), "poses[2].q"),
        ("wrong quaternion shape", setter("poses", 0, "tcp_quaternion_xyzw", value=[0, 0, 1]), "poses[0].tcp_quaternion_xyzw"),
        ("unknown kind", setter("poses", 1, "kind", value="wait"), "poses[1].kind"),
        ("non-finite", lambda d: d["poses"][1]["tcp_position_m"].__setitem__(0, math.nan), "poses[1].tcp_position_m[0]"),
        ("non-finite time", setter("poses", 1, "time_s", value=math.inf), "poses[1].time_s"),
        ("bad version", setter("version", value=2), "version"),
        ("bad format", setter("format", value="wtp.tool"), "format"),
        ("empty poses", setter("poses", value=[]), "poses"),
        ("wrong joint names", setter("joint_names", value=["a"] * 7), "joint_names"),
        ("not unit quaternion", setter("poses", 1, "tcp_quaternion_xyzw", value=[0, 0, 0, 2.0]), "poses[1].tcp_quaternion_xyzw"),
        ("index out of order", setter("poses", 1, "index", value=5), "poses[1].index"),
        ("via at the end", lambda d: d["poses"][-1].__setitem__("kind", "via"), "kind"),
    ]


@pytest.mark.parametrize("name,mutate,key", _mutations(), ids=[m[0] for m in _mutations()])
def test_load_errors_name_the_file_and_the_key(tmp_path, extracted, name, mutate, key):
    """Each malformed program.json is a ConfigError whose message names the file and the key."""
    data = program_to_dict(make_program(*extracted))
    data = json.loads(json.dumps(data))
    mutate(data)
    path = tmp_path / "program.json"
    path.write_text(json.dumps(data))  # NaN and Infinity are written as JSON extensions
    with pytest.raises(ConfigError) as info:
        load_program(path)
    assert str(path) in str(info.value) and key in info.value.key
    assert key in str(info.value)


def test_corrupt_json_names_the_file(tmp_path, extracted):
    """A truncated program.json is a ConfigError naming the file and saying it is not valid JSON."""
    path = tmp_path / "program.json"
    write_program(path, make_program(*extracted))
    path.write_text(path.read_text()[:200])
    with pytest.raises(ConfigError, match="not valid JSON") as info:
        load_program(path)
    assert info.value.path == str(path) and str(path) in str(info.value)
    with pytest.raises(ConfigError, match="no such file"):
        load_program(tmp_path / "missing.json")


def test_program_from_dict_names_the_source(extracted):
    """program_from_dict reports problems against the source it is given."""
    data = program_to_dict(make_program(*extracted))
    data["poses"] = "none"
    with pytest.raises(ConfigError, match="^somewhere: poses: "):
        program_from_dict(data, "somewhere")


@pytest.mark.parametrize("bad", [object(), math.nan], ids=["not JSON", "NaN"])
def test_failed_serialisation_keeps_the_old_file(tmp_path, extracted, bad):
    """A program that cannot be serialised raises and leaves the existing file untouched and no .part file."""
    path = tmp_path / "program.json"
    write_program(path, make_program(*extracted))
    before = path.read_bytes()
    broken = make_program(*extracted)
    broken.settings["bad"] = bad
    with pytest.raises((TypeError, ValueError)):
        write_program(path, broken)
    assert path.read_bytes() == before
    assert not path.with_suffix(".json.part").exists()


def test_failed_replace_keeps_the_old_file(tmp_path, extracted, monkeypatch):
    """If the final rename fails, the old file is intact and the .part file is removed."""
    path = tmp_path / "program.json"
    program = make_program(*extracted)
    write_program(path, program)
    before = path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OutputError, match="program.json: disk full"):
        write_program(path, dataclasses.replace(program, teach_duration_s=1.0))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["program.json"]  # no temporary file left


def test_single_sample_session_is_one_stop(teach, fk):
    """A one-sample session is a single stop, which is a valid program."""
    t, q, p, quat = (a[:1] for a in teach["session"])
    poses, extraction = extract_significant_poses(t, q, p, quat, [(0.0, "only")], fk=fk)
    assert [(pose.kind, pose.label) for pose in poses] == [("stop", "only")]
    program = program_from_dict(json.loads(json.dumps(program_to_dict(make_program(poses, extraction)))), "x")
    assert program.poses == tuple(poses)


def test_significant_pose_validates_its_fields():
    """A pose with 6 joints, an unknown kind or a NaN is a ValueError naming the field."""
    good = dict(index=0, kind="stop", time_s=0.0, q=np.zeros(7), tcp_position_m=np.zeros(3),
                tcp_quaternion_xyzw=[0, 0, 0, 1])
    assert SignificantPose(**good).label is None
    for change, field in ((dict(q=np.zeros(6)), "q"), (dict(kind="wait"), "kind"),
                          (dict(tcp_position_m=[0, math.nan, 0]), "tcp_position_m")):
        with pytest.raises(ValueError, match=field):
            SignificantPose(**{**good, **change})
