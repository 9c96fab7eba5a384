"""`wtp export`: CSV, ROS 2 MCAP and YAML, KUKA KRL, each read back by an independent reader into the
replayed trajectory and the taught poses; bad input gets one line and exit 2, nothing written elsewhere."""

import csv
import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.export.krl import AXES
from wtp.export.source import arm_limits
from wtp.names import JOINT_NAMES, MAX_LABEL_CHARS
from wtp.replay.timing import time_ruckig, time_toppra
from wtp.teach.program import SignificantPose, TaughtProgram, write_program

runner = CliRunner()
HOSTILE_LABELS = ["pick", "place; DEF x()\r\nEND", "[red]ünï[/red]", "a" * MAX_LABEL_CHARS, None]
"""The longest label a program may hold (a longer one is refused when program.json is read)."""


def _random_program(rng, n_poses: int) -> TaughtProgram:
    """Poses around home within the joint limits, first and last stops, labels careless and hostile."""
    limits = arm_limits()
    home = np.array([0, -0.531, 0, 1.512, 0, -1.099, 0])
    span = 0.9 * (limits.position_upper - limits.position_lower) / 2
    Q = np.clip(home + rng.uniform(-0.6, 0.6, (n_poses, 7)), -span, span)
    kinds = ["stop"] + [str(k) for k in rng.choice(["stop", "via"], n_poses - 2)] + ["stop"]
    poses = [SignificantPose(index=i, kind=kinds[i], time_s=float(i), q=Q[i], tcp_position_m=np.zeros(3),
                             tcp_quaternion_xyzw=np.array([0, 0, 0, 1.0]),
                             label=HOSTILE_LABELS[rng.integers(len(HOSTILE_LABELS))])
             for i in range(n_poses)]
    return TaughtProgram(poses=tuple(poses), joint_names=JOINT_NAMES, teach_duration_s=float(n_poses),
                         tool={"name": "hollow_cylinder", "file": "hollow_cylinder"}, settings={}, extraction={})


def _replayed_folder(folder, rng, n_poses: int, timing: str = "toppra", speed: float = 1.0):
    """A folder as `wtp teach` + `wtp replay` leave it, as far as export reads it: program.json, trajectory.json."""
    folder.mkdir(parents=True)
    program = _random_program(rng, n_poses)
    write_program(folder / "program.json", program)
    Q = np.array([p.q for p in program.poses])
    kinds = [p.kind for p in program.poses]
    trajectory = (time_toppra if timing == "toppra" else time_ruckig)(Q, kinds, arm_limits(), speed=speed)
    data = trajectory.to_dict()
    data["speed"] = speed
    (folder / "trajectory.json").write_text(json.dumps(data))
    return folder, program, data


@pytest.fixture(scope="module", params=[(0, 2, "toppra", 1.0), (1, 6, "toppra", 0.5), (2, 5, "ruckig", 1.0)],
                ids=["two_stops", "six_poses_half_speed", "ruckig"])
def replayed(request, tmp_path_factory):
    seed, n_poses, timing, speed = request.param
    return _replayed_folder(tmp_path_factory.mktemp("export") / "run", np.random.default_rng(seed), n_poses,
                            timing, speed)


def _export(folder, fmt, out):
    result = runner.invoke(app, ["export", str(folder), "--format", fmt, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return result


def test_csv_round_trips(replayed, tmp_path):
    """The CSV's header names every column with its unit; its numbers are trajectory.json's to 1e-9."""
    folder, _, data = replayed
    _export(folder, "csv", tmp_path / "t.csv")
    with open(tmp_path / "t.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    assert header[0] == "time [s]" and len(header) == 22
    assert all(re.fullmatch(r"joint[1-7] (position \[rad\]|velocity \[rad/s\]|acceleration \[rad/s\^2\])", h)
               for h in header[1:])
    assert header[1:8] == [f"{j} position [rad]" for j in JOINT_NAMES]
    samples = data["samples"]
    np.testing.assert_allclose(body[:, 0], np.arange(len(body)) * data["dt_s"], rtol=0, atol=1e-9)
    for block, key in zip((body[:, 1:8], body[:, 8:15], body[:, 15:22]), ("q", "qd", "qdd")):
        np.testing.assert_allclose(block, samples[key], rtol=0, atol=1e-9)


def test_ros2_mcap_decodes_with_mcap_ros2_support(replayed, tmp_path):
    """mcap-ros2-support decodes one JointTrajectory (cdr, ros2msg schema) whose points are trajectory.json's."""
    folder, program, data = replayed
    out = tmp_path / "t.mcap"
    _export(folder, "ros2", out)
    with open(out, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {(s.name, s.encoding) for s in summary.schemas.values()} == {("trajectory_msgs/msg/JointTrajectory",
                                                                          "ros2msg")}
    with open(out, "rb") as f:
        messages = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(messages) == 1 and messages[0].channel.topic == "/joint_trajectory"
    message = messages[0].decoded_message
    assert list(message.joint_names) == list(JOINT_NAMES)
    assert len(message.points) == data["n_samples"]
    samples = data["samples"]
    for i, point in enumerate(message.points):
        assert point.positions == samples["q"][i]
        assert point.velocities == samples["qd"][i]
        assert point.accelerations == samples["qdd"][i]
        t = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        assert abs(t - i * data["dt_s"]) < 1e-9
    poses = json.loads(metadata["wtp.export"]["poses"])
    assert [(p["kind"], p["label"]) for p in poses] == [(p.kind, p.label) for p in program.poses]


def _parse_yaml_points(text: str) -> tuple[list[str], list[dict]]:
    """A reader of the YAML layout (no YAML library in wtp's dependencies): flow lists are JSON."""
    names, points = None, []
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        if line.startswith("joint_names:"):
            names = json.loads(line.split(":", 1)[1])
        match = re.fullmatch(r"(- |  )(positions|velocities|accelerations|effort): (\[.*\])", line)
        if match:
            if match.group(1) == "- ":
                points.append({})
            points[-1][match.group(2)] = json.loads(match.group(3))
        match = re.fullmatch(r"  time_from_start: \{sec: (\d+), nanosec: (\d+)\}", line)
        if match:
            points[-1]["t"] = int(match.group(1)) + int(match.group(2)) * 1e-9
    return names, points


def test_ros2_yaml_holds_the_same_message(replayed, tmp_path):
    """The YAML's points are trajectory.json's; hostile labels stay inside their comment lines."""
    folder, program, data = replayed
    out = tmp_path / "t.yaml"
    _export(folder, "ros2-yaml", out)
    text = out.read_text()
    names, points = _parse_yaml_points(text)
    assert names == list(JOINT_NAMES)
    assert len(points) == data["n_samples"]
    for i, point in enumerate(points):
        assert point["positions"] == data["samples"]["q"][i]
        assert point["velocities"] == data["samples"]["qd"][i]
        assert point["accelerations"] == data["samples"]["qdd"][i]
        assert point["effort"] == []
        assert abs(point["t"] - i * data["dt_s"]) < 1e-9
    structure = [line for line in text.splitlines() if not line.startswith("#")]
    assert structure[:5] == ["header:", "  stamp:", "    sec: 0", "    nanosec: 0", "  frame_id: world"]


def test_ros2_yaml_numbers_are_floats_to_a_yaml_1_1_reader(replayed, tmp_path):
    """`ros2 topic pub` parses with PyYAML (YAML 1.1), which read "8e-06" (repr's form) as a string: the message
    was refused. Every number of the export reads back as the float of trajectory.json."""
    yaml = pytest.importorskip("yaml", reason="PyYAML comes with the test extra's dask")
    folder, _, data = replayed
    out = tmp_path / "t.yaml"
    _export(folder, "ros2-yaml", out)
    message = yaml.safe_load(out.read_text())
    for i, point in enumerate(message["points"]):
        for key, name in (("positions", "q"), ("velocities", "qd"), ("accelerations", "qdd")):
            assert all(type(v) is float for v in point[key]), (i, key, point[key])
            assert point[key] == data["samples"][name][i]


@settings(max_examples=500, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_yaml_float_is_exact_and_a_float_to_yaml_1_1(value):
    yaml = pytest.importorskip("yaml", reason="PyYAML comes with the test extra's dask")
    from wtp.export.ros2 import yaml_float

    back = yaml.safe_load(yaml_float(value))
    assert type(back) is float and back == value and math.copysign(1.0, back) == math.copysign(1.0, value)


def test_an_out_that_is_a_session_file_a_link_or_a_device_is_refused(tmp_path):
    """--out program.json (or trajectory.json, a recording) replaced the session's own file with the export, exit 0:
    the folder no longer replayed. --out a link (/dev/stdout is one) replaced the link with a file, and as root
    --out /dev/null would replace the device. Each is one line, exit 2, nothing changed."""
    import os

    folder = _replayed_folder(tmp_path / "run", np.random.default_rng(0), 2, "toppra", 1.0)[0]
    (folder / "report.json").write_text("{}")
    (tmp_path / "link.csv").symlink_to(tmp_path / "elsewhere.csv")
    before = {p: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    cases = [("csv", folder / "program.json", "is a file of the session"),
             ("ros2", folder / "trajectory.json", "is a file of the session"),
             ("csv", folder / ".." / "run" / "report.json", "is a file of the session"),
             ("csv", folder / ".wtp.lock", "is the lock file of"),  # the lock the export itself holds
             ("krl", folder / "teach.src", None),  # teach.src / teach.dat are no session files: written
             ("krl", folder / "program.src", None),
             ("csv", tmp_path / "link.csv", "is a link (to"),
             ("csv", os.devnull, "is a device, pipe or socket")]
    for fmt, out, words in cases:
        result = runner.invoke(app, ["export", str(folder), "--format", fmt, "--out", str(out)])
        if words is None:
            assert result.exit_code == 0, result.output
            continue
        assert result.exit_code == 2 and words in result.output, (out, result.output)
        assert len(result.output.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in before} == before
    assert (tmp_path / "link.csv").is_symlink() and not (tmp_path / "elsewhere.csv").exists()


def _parse_krl(src: str, dat: str) -> list[tuple[str, str | None, dict[str, float]]]:
    """The motions of NAME.src in order: (PTP target, C_PTP or None, axis values [deg] from NAME.dat)."""
    declared = {}
    for name, body in re.findall(r"^DECL E6AXIS (\w+)=\{([^}]*)\}", dat, flags=re.M):
        declared[name] = {axis: float(value) for axis, value in (field.split() for field in body.split(","))}
    motions = []
    for line in src.splitlines():
        if line.startswith(";"):
            continue
        match = re.fullmatch(r"PTP (\w+)( C_PTP)?", line)
        if match:
            motions.append((match.group(1), match.group(2), declared[match.group(1)]))
    return motions


def test_krl_reads_back_as_the_significant_poses(replayed, tmp_path):
    """The KRL program moves through every pose in order (stops exact, vias C_PTP), E6AXIS in degrees equal to
    the poses to 1e-4 deg and inside the joint limits; overrides are integer percent; the header warns (T1)."""
    folder, program, _ = replayed
    _export(folder, "krl", tmp_path / "prog.src")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prog.dat", "prog.src"]
    src = (tmp_path / "prog.src").read_bytes().decode("cp1252")
    dat = (tmp_path / "prog.dat").read_bytes().decode("cp1252")
    for text in (src, dat):
        assert "SIMULATION" in text and "T1" in text and "reduced" in text
        assert all(line.startswith(";") or ";" not in line.split(";")[0] for line in text.split("\r\n"))
    assert "DEF prog( )" in src and src.rstrip().endswith("END") and "DEFDAT prog PUBLIC" in dat
    # every line is a statement wtp writes, a comment or a fold: a label cannot inject a statement
    allowed = re.compile(r"(;.*|&ACCESS RVP|&REL 1|DEF prog\( \)|  BAS \(#INITMOV,0 \)|\$APO\.CPTP=\d+|"
                         r"\$(VEL|ACC)_(AXIS|EXTAX)\[\d\]=\d+|PTP XP\d+( C_PTP)?|END|)")
    assert all(allowed.fullmatch(line) for line in src.split("\r\n")), src
    motions = _parse_krl(src, dat)
    assert len(motions) == len(program.poses)
    limits = arm_limits()
    for pose, (target, approximate, axes) in zip(program.poses, motions):
        assert target == f"XP{pose.index + 1}"
        assert (approximate is not None) == (pose.kind == "via")
        q_deg = np.array([axes[axis] for axis in AXES])
        np.testing.assert_allclose(q_deg, np.degrees(pose.q), rtol=0, atol=1e-4)
        assert np.all(np.radians(q_deg) >= limits.position_lower) and np.all(np.radians(q_deg) <= limits.position_upper)
        assert all(axes[f"E{i}"] == 0.0 for i in range(2, 7))
    overrides = [int(v) for v in re.findall(r"^\$(?:VEL|ACC)_(?:AXIS|EXTAX)\[\d\]=(\d+)$", src.replace("\r", ""),
                                            flags=re.M)]
    assert len(overrides) == 14 * len(program.poses) and all(1 <= v <= 100 for v in overrides)


def test_krl_keeps_what_windows_1252_holds_and_says_which_label_it_changed(tmp_path):
    """A KR C reads Windows-1252: é, ß, ° were written ? (ASCII only), silently. Now they are Windows-1252 bytes; a
    character that code page has not is ?, and one warning line on stderr names the pose and its label."""
    folder, program, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(3), 3)
    data = json.loads((folder / "program.json").read_text())
    for pose, label in zip(data["poses"], ["Schweißnaht 90° é", "ok ✓ \u2192", None]):
        pose["label"] = label
    (folder / "program.json").write_text(json.dumps(data))
    result = _export(folder, "krl", tmp_path / "prog.src")
    src, dat = ((tmp_path / name).read_bytes() for name in ("prog.src", "prog.dat"))
    assert "; pose 0: stop Schweißnaht 90° é\r\n".encode("cp1252") in src and b"; pose 1: stop ok ? ?\r\n" in src
    assert "; stop Schweißnaht 90° é\r\n".encode("cp1252") in dat and b"; stop ok ? ?\r\n" in dat
    [warning] = result.stderr.strip().splitlines()
    assert warning.startswith("wtp: warning: ") and "1 label" in warning and "pose 1: 'ok ✓ →' as 'ok ? ?'" in warning


def test_krl_overrides_follow_the_trajectory(tmp_path):
    """Half speed gives at most about half the velocity overrides of full speed, and the first motion's are 25 %."""
    def velocity_overrides(speed, name):
        folder, _, _ = _replayed_folder(tmp_path / name, np.random.default_rng(5), 4, speed=speed)
        _export(folder, "krl", tmp_path / f"{name}.src")
        src = (tmp_path / f"{name}.src").read_text(encoding="cp1252")
        values = [int(v) for v in re.findall(r"^\$VEL_(?:AXIS|EXTAX)\[\d\]=(\d+)", src, flags=re.M)]
        return np.array(values).reshape(-1, 7)
    full, half = velocity_overrides(1.0, "full"), velocity_overrides(0.5, "half")
    assert np.all(full[0] == 25) and np.all(half[0] == 25)
    assert full[1:].max() >= 90  # time-optimal: some axis near its limit on every stretch
    assert np.all(half[1:] <= np.ceil(full[1:] / 2) + 1)


def _written(folder):
    """Every path under folder but the folder lock (the lock file export takes stays, by design, as replay's)."""
    return sorted(p for p in folder.rglob("*") if p.name != ".wtp.lock")


def test_export_without_a_replay_says_what_to_run(tmp_path):
    """No trajectory.json: `wtp replay DIR` first; no program.json: `wtp teach`; one line, exit 2, nothing written."""
    folder, _, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(1), 3)
    (folder / "trajectory.json").unlink()
    cases = [(folder, "wtp replay"), (tmp_path / "empty", "wtp teach"), (tmp_path / "missing", "wtp teach")]
    (tmp_path / "empty").mkdir()
    before = _written(tmp_path)
    for directory, hint in cases:
        for fmt in ("csv", "ros2", "ros2-yaml", "krl"):
            result = runner.invoke(app, ["export", str(directory), "--format", fmt])
            assert result.exit_code == 2, result.output
            assert len(result.output.strip().splitlines()) == 1 and hint in result.output, result.output
    assert _written(tmp_path) == before


def test_bad_output_and_broken_trajectory_rejected(tmp_path):
    """--out a folder, a KRL name KRL refuses, a broken trajectory.json: one line, exit 2, nothing written."""
    folder, _, data = _replayed_folder(tmp_path / "run", np.random.default_rng(2), 3)
    runs = [["--format", "csv", "--out", str(tmp_path)], ["--format", "krl", "--out", str(tmp_path / "1bad name.src")],
            ["--format", "krl", "--out", str(tmp_path / "prog.txt")], ["--format", "pdf"]]
    before = _written(tmp_path)
    for args in runs:
        result = runner.invoke(app, ["export", str(folder), *args])
        assert result.exit_code == 2, result.output
        assert len(result.output.strip().splitlines()) == 1 or "pdf" in result.output
    for broken in ({**data, "samples": {**data["samples"], "q": [[0.0] * 6] * 3}}, {**data, "dt_s": -1},
                   {**data, "pose_times_s": []}, [1, 2]):
        (folder / "trajectory.json").write_text(json.dumps(broken))
        result = runner.invoke(app, ["export", str(folder), "--format", "csv"])
        assert result.exit_code == 2 and "trajectory.json" in result.output, result.output
    (folder / "trajectory.json").write_text("{ not json")
    result = runner.invoke(app, ["export", str(folder), "--format", "csv"])
    assert result.exit_code == 2 and "trajectory.json" in result.output
    assert _written(tmp_path) == before


def test_default_outputs_land_in_the_folder(tmp_path):
    """Without --out each format writes its default file in DIR, and only there."""
    folder, _, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(3), 3)
    for fmt in ("csv", "ros2", "ros2-yaml", "krl"):
        runner.invoke(app, ["export", str(folder), "--format", fmt])
    assert sorted(p.name for p in _written(tmp_path)) == sorted(
        ["run", "program.json", "trajectory.json", "trajectory.csv", "trajectory_ros2.mcap", "trajectory_ros2.yaml",
         "wtp_program.src", "wtp_program.dat"])


def test_a_krl_out_that_is_a_device_a_pipe_or_a_link_is_refused_as_given(tmp_path):
    """`--format krl --out /dev/null` wrote /dev/null.src and /dev/null.dat (regular files in /dev), exit 0, where
    csv refuses the device; a FIFO or a link as --out got NAME.src beside it the same way."""
    import os

    folder, _, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(0), 2)
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "lnk").symlink_to(tmp_path / "elsewhere")
    device = "is a device, pipe or socket"
    for out, problem in (("/dev/null", device), (str(tmp_path / "fifo"), device), (str(tmp_path / "lnk"), "is a link")):
        before = sorted(os.listdir(os.path.dirname(out)))
        result = runner.invoke(app, ["export", str(folder), "--format", "krl", "--out", out])
        assert result.exit_code == 2, result.output
        assert result.output.startswith(f"wtp: --out {out}: {problem}"), result.output
        assert result.output.count("\n") == 1, result.output
        assert sorted(os.listdir(os.path.dirname(out))) == before
    _export(folder, "krl", tmp_path / "prog")  # a plain name is NAME.src and NAME.dat
    assert (tmp_path / "prog.src").is_file() and (tmp_path / "prog.dat").is_file()


@pytest.mark.parametrize("name, refused", [("END", "reserved word"), ("def", "reserved word"), ("Ptp", "reserved word"),
                                           ("E6AXIS", "reserved word"), ("bas", "reserved word"), ("XP1", "poses"), ("xp12", "poses"),
                                           ("pick_1", None), ("XP", None), ("XPA1", None), ("ending", None)])
def test_a_krl_program_name_the_kr_c_cannot_compile_is_refused(name, refused):
    """END.src was written as "DEF END( )" and XP1.src declared XP1 twice: KRL's reserved words (case-insensitive,
    as KRL) and the module's own point names are refused."""
    from wtp.errors import WtpError
    from wtp.export.krl import check_program_name

    if refused is None:
        assert check_program_name(name) == name
    else:
        with pytest.raises(WtpError, match=refused):
            check_program_name(name)


@pytest.mark.parametrize("seed", range(3))
def test_the_krl_program_waits_where_the_trajectory_rests_at_a_stop(seed, tmp_path):
    """The recorded timing rests at a stop as long as the hand held still there (the gripper acts then); the KRL
    program moved on at once. A rest of R s inserted at each inner stop of a trajectory: a WAIT SEC R after that
    stop's PTP, and none elsewhere (a toppra trajectory passes each stop in one sample: no WAIT)."""
    import re as regex

    rng = np.random.default_rng(90 + seed)
    folder, program, data = _replayed_folder(tmp_path / "run", rng, 5)
    _export(folder, "krl", tmp_path / "plain.src")
    assert "WAIT" not in (tmp_path / "plain.src").read_text(encoding="cp1252")
    dt, samples, times = data["dt_s"], data["samples"], list(data["pose_times_s"])
    waits = {}
    for k in reversed(range(1, len(program.poses) - 1)):  # from the end: earlier indices stay valid
        if program.poses[k].kind != "stop":
            continue
        rest = round(float(rng.uniform(0.05, 1.5)), 2)
        i, n = int(round(times[k] / dt)), int(round(rest / dt))
        for key in ("q", "qd", "qdd"):
            row = samples[key][i] if key == "q" else [0.0] * 7
            samples[key][i + 1:i + 1] = [row] * n
        times[k + 1:] = [t + n * dt for t in times[k + 1:]]
        times[k] += (n // 2) * dt  # as the recorded timing has it: the pose amid the hand's stillness (probe 6)
        waits[k] = (n + 1) * dt  # the arrival sample and the n inserted
    assert waits, "no inner stop: another seed"
    data.update(pose_times_s=times, n_samples=len(samples["q"]), duration_s=(len(samples["q"]) - 1) * dt)
    (folder / "trajectory.json").write_text(json.dumps(data))
    _export(folder, "krl", tmp_path / "rests.src")
    lines = (tmp_path / "rests.src").read_text(encoding="cp1252").splitlines()
    found = {int(regex.fullmatch(r"PTP XP(\d+).*", lines[j - 1]).group(1)) - 1: float(line.split()[-1])
             for j, line in enumerate(lines) if line.startswith("WAIT SEC")}
    assert found == pytest.approx(waits, abs=0.005), (found, waits)


def test_a_program_of_one_pose_says_why_it_does_not_export(tmp_path):
    """A teach that only held still has one pose: export said "trajectory.json: samples.q: a trajectory needs at
    least 2 samples here, got 1", about a file the user did not write."""
    folder, _, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(4), 2)
    data = json.loads((folder / "program.json").read_text())
    data["poses"] = data["poses"][:1]
    (folder / "program.json").write_text(json.dumps(data))
    result = runner.invoke(app, ["export", str(folder), "--format", "krl"])
    assert result.exit_code == 2 and "1 significant pose taught" in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.parametrize("speed, first", [(1.0, 25), (0.5, 25), (0.1, 10), (0.013, 2)])
def test_the_krl_first_move_is_not_faster_than_the_programs_speed(speed, first, tmp_path):
    """The first motion ran at 25 % whatever the trajectory's --speed: at --speed 0.1 (a first run on the cell at
    reduced speed) it was the fastest motion of the program."""
    folder, _, _ = _replayed_folder(tmp_path / "run", np.random.default_rng(5), 3, speed=speed)
    _export(folder, "krl", tmp_path / "p.src")
    src = (tmp_path / "p.src").read_text(encoding="cp1252").splitlines()
    first_ptp = next(i for i, line in enumerate(src) if line.startswith("PTP "))
    overrides = [int(line.split("=")[1]) for line in src[:first_ptp] if line.startswith(("$VEL_", "$ACC_"))]
    assert overrides and set(overrides) == {first}, overrides
