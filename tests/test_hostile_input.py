"""Hostile and careless input through the CLI: one line naming the file and the key, exit 2, no
traceback, no warning, nothing written outside the chosen folder (programs, tools, trajectory.json,
program.json). Each case was found by fuzzing the loaders with wrong types, NaN, inf, 1e308."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.export.source import arm_limits
from wtp.names import JOINT_NAMES
from wtp.paths import TOOLS_DIR
from wtp.replay.timing import time_toppra
from wtp.teach.program import SignificantPose, TaughtProgram, write_program

runner = CliRunner()
PROGRAM = 'format = 1\nname = "hostile"\ntool = "hollow_cylinder"\n{extra}\n[[steps]]\naction = "release"\nduration_s = 0.2\n'


def _one_line_refusal(result, *words):
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert len(lines) == 1, result.output  # no traceback, no RuntimeWarning
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _listing(folder):
    """Every file under folder but the folder lock (wtp.files.FolderLock's, which stays by design)."""
    return sorted(os.path.relpath(os.path.join(d, f), folder) for d, _, fs in os.walk(folder) for f in fs
                  if f != ".wtp.lock")


@pytest.mark.parametrize("table, key, value", [
    ("encoder", "resolution_rad", "1e308"),   # overflowed in the estimator's variance: a traceback
    ("encoder", "resolution_rad", "inf"),
    ("encoder", "noise_std_rad", "1e308"),
    ("encoder", "noise_std_rad", "inf"),
    ("encoder", "noise_std_rad", '"x"'),      # was "encoder: '>=' not supported between ..."
    ("safety", "tcp_speed_max_m_s", "inf"),   # a speed cap of inf was accepted: no cap
    ("safety", "tcp_speed_max_m_s", '"fast"'),
    ("safety", "contact_force_max_N", "[]"),
    ("safety", "sensor_stale_s", "true"),     # a bool is no number of seconds
    ("safety", "joint_margin_deg", '"x"'),
    ("safety", "joint_margin_deg", "29"),     # passed the program's check, then the inversion's: no file named
    ("hand", "stiffness_N_m", "inf"),
    ("hand", "damping_Nm_s_rad", "true"),
    # finite but implausible: accepted before, then the arm never moved or rang (a typo, refused now)
    ("hand", "stiffness_N_m", "1e9"),
    ("hand", "torque_max_Nm", "1e4"),
    ("admittance", "mass", "[1e300, 0.3, 0.3, 0.005, 0.005, 0.005]"),
    ("admittance", "damping", "[60.0, 60.0, 60.0, 0.2, 0.2, 1e9]"),
    ("teach", "f_min", "[1e300, 0.75, 0.75, 0.015, 0.015, 0.015]"),
    ("teach", "script_tolerance_deg", "1e6"),
    ("admittance", "input_filter_hz", "[1e-300, 0.0, 0.0, 0.0, 0.0, 0.0]"),
    # nested: flattened and taken as the vector it was not
    ("safety", "workspace_min_m", "[[-0.3, -0.8, 0.02]]"),
    ("safety", "workspace_max_m", "[[1.0], [0.8], [1.3]]"),
    ("admittance", "mass", "[[6.0, 6.0, 6.0], [0.3, 0.3, 0.3]]"),
])
def test_program_scalar_parameters(tmp_path, table, key, value):
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(extra=f"[{table}]\n{key} = {value}\n"))
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    _one_line_refusal(result, str(program), f"{table}.{key}")
    assert _listing(tmp_path) == ["p.toml"]


@pytest.mark.parametrize("vector, value", [("rpy_deg", "[1e308, 0.0, 0.0]"), ("turn_deg", "[0.0, 0.0, 3600.0]"),
                                           ("position_m", "[0.5, 1e9, 0.3]"), ("offset_m", "[-40.0, 0.0, 0.0]")])
def test_implausible_move_targets(tmp_path, vector, value):
    """A target 1e9 m away or 1e308 degrees round was taught as whatever the arithmetic made of it."""
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(extra="") + f'[[steps]]\naction = "move"\n{vector} = {value}\nduration_s = 1.0\n')
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    _one_line_refusal(result, str(program), f"steps[1].{vector}")
    assert _listing(tmp_path) == ["p.toml"]


@pytest.mark.parametrize("key, value", [("mass_kg", "50.0"), ("com_m", "[0.002, 0.5, 0.003]"),
                                        ("inertia_kgm2", "[1e3, 0, 0, 0, 0, 0]")])
def test_tool_uncertainty_beyond_the_tool_is_refused(tmp_path, key, value):
    """An uncertainty larger than the tool itself makes the adaptive threshold swallow every push."""
    head, tail = (TOOLS_DIR / "gripper.toml").read_text().split("[uncertainty]")
    tail = "\n".join(f"{key} = {value}" if line.startswith(f"{key} = ") else line for line in tail.splitlines())
    tool = tmp_path / "t.toml"
    tool.write_text(head + "[uncertainty]" + tail + "\n")
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(extra="").replace('"hollow_cylinder"', f'"{tool}"'))
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    _one_line_refusal(result, str(tool), f"uncertainty.{key}")
    assert _listing(tmp_path) == ["p.toml", "t.toml"]


def _tool_with(tmp_path, key: str, value: str):
    lines = (TOOLS_DIR / "gripper.toml").read_text().splitlines()
    path = tmp_path / "t.toml"
    path.write_text("\n".join(f"{key} = {value}" if line.startswith(f"{key} = ") else line for line in lines) + "\n")
    return path


@pytest.mark.parametrize("value", ["[1e308, 1e308, 1e308]", "[-1e200, 1e200, 0.0]"])
def test_tool_far_centre_of_mass_is_refused_without_warnings(tmp_path, value):
    """com_m = 1e308 overflowed in the default inertia uncertainty: RuntimeWarnings before the one line
    (a real process: pytest would capture the warnings)."""
    tool = _tool_with(tmp_path, "com_m", value)
    result = subprocess.run([sys.executable, "-m", "wtp.cli", "urdf", "--tool", str(tool), "--out",
                             str(tmp_path / "c.urdf")], capture_output=True, text=True, timeout=120)
    lines = (result.stdout + result.stderr).strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, lines
    assert str(tool) in lines[0] and "com_m" in lines[0], lines[0]
    assert not (tmp_path / "c.urdf").exists()


def _replayed(folder, q_second=None):
    """program.json + trajectory.json as teach + replay leave them (what export reads)."""
    folder.mkdir()
    home = np.array([0, -0.531, 0, 1.512, 0, -1.099, 0])
    Q = np.array([home, home + 0.3])
    poses = [SignificantPose(index=i, kind="stop", time_s=float(i), q=Q[i], tcp_position_m=np.zeros(3),
                             tcp_quaternion_xyzw=np.array([0, 0, 0, 1.0])) for i in range(2)]
    program = TaughtProgram(poses=tuple(poses), joint_names=JOINT_NAMES, teach_duration_s=2.0,
                            tool={"name": "hollow_cylinder", "file": "hollow_cylinder"}, settings={}, extraction={})
    write_program(folder / "program.json", program)
    data = time_toppra(Q, ["stop", "stop"], arm_limits()).to_dict()
    (folder / "trajectory.json").write_text(json.dumps(data))
    return data


def _edit(data: dict, path: tuple, value):
    target = data
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value


@pytest.mark.parametrize("path, value, key", [
    (("joint_names",), None, "joint_names"),           # TypeError traceback
    (("joint_names",), 3.5, "joint_names"),
    (("dt_s",), 1e308, "dt_s"),                        # RuntimeWarning, then exported
    (("samples", "q", 5, 0), 10.0, "samples.q"),       # outside joint1's limits: was exported to the cell
    (("samples", "q", 5, 3), 1e308, "samples.q"),
    (("samples", "qd", 5, 1), 1e3, "samples.qd"),      # far above the velocity limit
    (("samples", "q", 5, 2), True, "samples.q"),       # a bool is no joint position
    (("dt_s",), 0, "dt_s"),
])
@pytest.mark.parametrize("fmt", ["csv", "krl"])
def test_export_corrupted_trajectory(tmp_path, path, value, key, fmt):
    folder = tmp_path / "run"
    data = _replayed(folder)
    _edit(data, path, value)
    (folder / "trajectory.json").write_text(json.dumps(data))
    before = _listing(tmp_path)
    result = runner.invoke(app, ["export", str(folder), "--format", fmt])
    _one_line_refusal(result, "trajectory.json", key)
    assert _listing(tmp_path) == before


@pytest.fixture(scope="module")
def taught_and_replayed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("session") / "run"
    program = folder.parent / "p.toml"
    program.write_text(PROGRAM.format(extra="") + '[[steps]]\naction = "move"\noffset_m = [0.05, 0.0, 0.0]\n'
                                                  'duration_s = 0.5\n')
    for args in (["teach", str(program), "--out", str(folder)], ["replay", str(folder)]):
        assert runner.invoke(app, args).exit_code == 0, args
    return folder


@pytest.mark.parametrize("path, value, key", [
    (("dt_s",), 0, "dt_s"),                            # a numpy RuntimeWarning, then a report
    (("samples", "qd", 3, 0), float("nan"), "samples.qd"),
    (("samples", "q", 5, 0), 10.0, "samples.q"),
    (("joint_names",), None, "joint_names"),
    # the fields only the report's replay section reads: an AttributeError or TypeError traceback, or the bad
    # value reported (probe 7)
    (("limits",), -1, "trajectory.json: limits: expected an object, got -1"),
    (("limits",), "[red]x[/red]", "trajectory.json: limits: expected an object, got '[red]x[/red]'"),
    (("limits", "velocity"), [1.0] * 6, "limits.velocity: expected 7 positive numbers"),
    (("time_optimal_duration_s",), {"a": 1}, "time_optimal_duration_s: expected a number of seconds"),
    (("speed",), -1, "speed: expected a fraction of the limits in (0, 1], got -1"),
    (("n_samples",), None, "n_samples: expected the number of samples"),
    (("soft_start",), [], "soft_start: expected an object"),
])
def test_report_refuses_a_corrupted_trajectory_as_export_does(taught_and_replayed, tmp_path, path, value, key):
    """One check of trajectory.json (wtp.replay.trajectory_file) for the exports and the report: the report read it
    with its own, looser one and drew a report of dt_s = 0 and NaN samples."""
    import shutil

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    data = json.loads((folder / "trajectory.json").read_text())
    _edit(data, path, value)
    (folder / "trajectory.json").write_text(json.dumps(data))
    before = _listing(tmp_path)
    _one_line_refusal(runner.invoke(app, ["report", str(folder)]), "trajectory.json", key)
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("name", ["trajectory.json", "program.json", "teach.json", "replay.mcap"])
@pytest.mark.parametrize("instead", ["a pipe", "a folder"])
def test_a_pipe_or_a_folder_in_a_session_folder_is_named_for_what_it_is(taught_and_replayed, tmp_path, name, instead):
    """report and export called a named pipe or a folder where their input belongs "missing" (and said to teach or
    replay again, which would not help): now one line naming it for what it is, and nothing written."""
    import shutil

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    (folder / name).unlink()
    os.mkfifo(folder / name) if instead == "a pipe" else (folder / name).mkdir()
    words = "a device, pipe or socket, not a file" if instead == "a pipe" else "a folder, not a file"
    _alarm(60)
    try:
        before = _listing(tmp_path)
        commands = [["report", str(folder)]] + ([["export", str(folder), "--format", "csv"]]
                                                 if name in ("trajectory.json", "program.json") else [])
        for args in commands:
            line = _one_line_refusal(runner.invoke(app, args), str(folder / name), words)
            assert "missing" not in line, line
        assert _listing(tmp_path) == before
    finally:
        import signal
        signal.alarm(0)


def test_batch_names_a_program_that_is_a_pipe_for_what_it_is(tmp_path):
    os.mkfifo(tmp_path / "pipe.toml")
    out = tmp_path / "batch"
    _alarm(60)
    try:
        result = runner.invoke(app, ["batch", str(tmp_path / "pipe.toml"), "--out", str(out)])
    finally:
        import signal
        signal.alarm(0)
    _one_line_refusal(result, "pipe.toml", "a device, pipe or socket, not a file")
    assert not out.exists()


@pytest.mark.parametrize("value", [10.0, -4.0, 1e308])
@pytest.mark.parametrize("command", ["replay", "export"])
def test_program_json_pose_outside_limits(tmp_path, value, command):
    """A hand-edited pose outside the limits: the line names program.json and the pose (it named neither);
    export refused nothing and wrote it into the KRL .dat."""
    folder = tmp_path / "run"
    _replayed(folder)
    program = json.loads((folder / "program.json").read_text())
    program["poses"][1]["q"][0] = value
    (folder / "program.json").write_text(json.dumps(program))
    before = _listing(tmp_path)
    args = ["export", str(folder), "--format", "krl"] if command == "export" else ["replay", str(folder)]
    line = _one_line_refusal(runner.invoke(app, args), str(folder / "program.json"), "poses[1].q", "joint1")
    assert len(line) < 200
    assert _listing(tmp_path) == before


def test_a_file_of_another_kind_is_named_for_what_it_is(tmp_path):
    """A tool file given as a program was "mass_kg: unknown key; valid keys: ...", a program as a tool "tool: unknown
    key", a tool file on a study's program axis "tool: expected a tool name or path": now what it is instead."""
    from wtp.paths import PROGRAMS_DIR

    tool_file, program_file = TOOLS_DIR / "gripper.toml", PROGRAMS_DIR / "hold_still.toml"
    study_file = PROGRAMS_DIR / "studies" / "sensor_noise.toml"
    out = str(tmp_path / "out")
    _one_line_refusal(runner.invoke(app, ["teach", str(tool_file), "--out", out]), "not a program but a tool file")
    for other, kind in ((program_file, "a teach program"), (study_file, "a study")):
        program = tmp_path / "p.toml"
        program.write_text(PROGRAM.replace('"hollow_cylinder"', json.dumps(str(other))).format(extra=""))
        _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", out]), "tool:", f"not a tool but {kind}")
    head = 'format = 1\nname = "s"\nprogram = "hold_still"\nfigures = ["teach.ended_by"]\n[axes]\n'
    for axis, value, words in (("program", tool_file, "not a program but a tool file"),
                               ("tool", program_file, "not a tool but a teach program")):
        study = tmp_path / f"study_{axis}.toml"
        study.write_text(head + f"{axis} = [{json.dumps(str(value))}]\n")
        _one_line_refusal(runner.invoke(app, ["sweep", str(study), "--out", out]), f"axes.{axis}", words)
    assert not (tmp_path / "out").exists()
    for given, words in ((program_file, "not a study but a teach program"), (tool_file, "not a study but a tool file")):
        _one_line_refusal(runner.invoke(app, ["sweep", str(given), "--out", out]), str(given), words)
    assert not (tmp_path / "out").exists()


def test_a_file_given_for_a_session_folder_or_a_program_says_so(taught_and_replayed, tmp_path):
    """`wtp replay DIR/program.json` said "no such folder (run wtp teach PROGRAM --out DIR/program.json first)";
    `wtp teach DIR/program.json` a TOML syntax error (probe 6)."""
    program_json = taught_and_replayed / "program.json"
    for args in (["replay", str(program_json)], ["report", str(program_json)], ["recover", str(program_json)],
                 ["export", str(program_json), "--format", "csv"]):
        _one_line_refusal(runner.invoke(app, args), str(program_json), "is a file, not a session folder")
    out = tmp_path / "out"
    _one_line_refusal(runner.invoke(app, ["teach", str(program_json), "--out", str(out)]), "is JSON, not a TOML file")
    assert not out.exists()


@pytest.mark.parametrize("command", ["teach", "batch"])
def test_a_study_is_not_taken_for_a_program(tmp_path, command):
    """programs/studies/ holds studies: named as a program they were read as one ("program: unknown key")."""
    out = tmp_path / "out"
    result = runner.invoke(app, [command, "studies/admittance_map", "--out", str(out)])
    line = _one_line_refusal(result, "admittance_map", "wtp sweep")
    assert "not a program but a study" in line
    assert not out.exists()
    listing = runner.invoke(app, ["teach", "no_such_program", "--out", str(out)])
    line = _one_line_refusal(listing, "no program named", "pick_and_place")
    assert "studies/" not in line


@pytest.fixture
def not_files(tmp_path):
    """Paths a careless hand gives where a file belongs: a device that never ends, a named pipe nobody writes,
    a folder, and a file longer than any program or tool."""
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    big = tmp_path / "huge.toml"
    with open(big, "wb") as f:
        f.truncate(65 * 2**20)  # sparse: 65 MB on the page, nothing on the disk
    (tmp_path / "folder.toml").mkdir()
    return {"/dev/zero": "a device, pipe or socket", str(fifo): "a device, pipe or socket",
            str(tmp_path / "folder.toml"): "a folder", str(big): "65 MB long"}


def _alarm(seconds):
    """A test that would otherwise wait forever on a pipe fails after `seconds` instead."""
    import signal

    def fail(*_):
        raise TimeoutError("waited on an input that never ends")

    signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)


def test_a_device_a_pipe_a_folder_or_a_huge_file_as_input_is_one_line(tmp_path, not_files):
    """`wtp teach /dev/zero` read until the kernel killed it (24 GB); a named pipe waited forever for a writer.
    As a program, a tool (in a program), a study and a program.json: one line naming the path, exit 2, no output."""
    _alarm(60)
    try:
        for path, problem in not_files.items():
            out = tmp_path / "out"
            _one_line_refusal(runner.invoke(app, ["teach", path, "--out", str(out)]), path, problem)
            program = tmp_path / "with_tool.toml"
            program.write_text(PROGRAM.replace('"hollow_cylinder"', json.dumps(path)).format(extra=""))
            _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", str(out)]), path, problem)
            _one_line_refusal(runner.invoke(app, ["sweep", path, "--out", str(out)]), path, problem)
            assert not out.exists()
            folder = tmp_path / "taught"
            folder.mkdir(exist_ok=True)
            link = folder / "program.json"
            link.unlink(missing_ok=True)
            link.symlink_to(path)
            (folder / "teach.json").write_text("{}")
            (folder / "teach.mcap").write_bytes(b"")
            result = runner.invoke(app, ["replay", str(folder)])
            assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output
            assert "program.json" in result.output and "Traceback" not in result.output
    finally:
        import signal
        signal.alarm(0)


@pytest.mark.parametrize("entry, key, words", [
    # TOML reads an unquoted dotted name as tables: it was "unknown key; valid keys: max, min" for a valid figure
    ("teach.hold_drift_mm = { max = 1.0 }", "expect.teach.hold_drift_mm", '"teach.hold_drift_mm" = { max'),
    ('"teach.hold_drift_mm" = { max = 1.0, min = 2.0 }', "expect.teach.hold_drift_mm", "can never hold"),  # accepted
])
def test_an_expect_entry_that_cannot_mean_what_it_says_is_refused(tmp_path, entry, key, words):
    path = tmp_path / "expect.toml"
    path.write_text(PROGRAM.format(extra="") + f"[expect]\n{entry}\n")
    _one_line_refusal(runner.invoke(app, ["teach", str(path), "--out", str(tmp_path / "out")]), str(path), key, words)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key, value, words", [
    ("events", '"x"', "events: expected a list of events"),                      # AttributeError in the page
    ("events", '[{"kind": 3}]', "events[0]: expected {time_s"),
    ("workspace_margin_min_mm", '"far"', "workspace_margin_min_mm: expected a number or null"),  # --check passed it
    ("stability", "[]", "stability: expected an object or null"),
    ("stability", '{"damping_ratio": "low"}', "stability.damping_ratio: expected a number"),
    ("ended_by", "7", "ended_by: expected a string"),
])
def test_a_teach_json_of_the_wrong_types_is_one_line_for_report(tmp_path, key, value, words):
    """teach.json was read unchecked: an AttributeError traceback, or a --check that passed a string."""
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(extra=""))
    out = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(program), "--out", str(out)]).exit_code == 0
    summary = json.loads((out / "teach.json").read_text())
    summary[key] = json.loads(value)
    (out / "teach.json").write_text(json.dumps(summary))
    before = _listing(out)
    _one_line_refusal(runner.invoke(app, ["report", str(out), "--check"]), "teach.json", words)
    assert _listing(out) == before


@pytest.mark.parametrize("extra, steps, key, words", [
    ("", '[[steps]]\naction = "mark"\nduration_s = 5.0\n', "steps[1].duration_s", "a mark takes no time"),  # ignored
    ('[sensor]\nfaults = {kind = "nan"}\n', "", "sensor.faults", "[[sensor.faults]]"),  # the hint said [[steps]]
    ("[sensor]\nnoise_std = [0.1, 0.1, -0.1, 0.01, 0.01, 0.01]\n", "", "sensor.noise_std", ">= 0"),  # named 3 keys
])
def test_careless_program_entries_name_their_key(tmp_path, extra, steps, key, words):
    path = tmp_path / "p.toml"
    path.write_text(PROGRAM.format(extra=extra) + steps)
    _one_line_refusal(runner.invoke(app, ["teach", str(path), "--out", str(tmp_path / "out")]), key, words)


def test_a_file_an_editor_saved_with_a_byte_order_mark_reads_as_without(tmp_path):
    """Windows editors put U+FEFF first: it was "TOML syntax error ... (at line 1, column 1)"."""
    from wtp.model.tool import load_tool

    text = (TOOLS_DIR / "gripper.toml").read_text()
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    with_mark, plain = load_tool(tmp_path / "bom.toml"), load_tool(TOOLS_DIR / "gripper.toml")
    assert with_mark.name == plain.name and with_mark.mass_kg == plain.mass_kg
    np.testing.assert_array_equal(with_mark.inertia_com_sensor_kgm2, plain.inertia_com_sensor_kgm2)


@pytest.mark.parametrize("command", [["batch", "hold_still"], ["sweep", "sensor_noise"]])
def test_jobs_beyond_what_a_machine_runs_are_refused(tmp_path, command):
    result = runner.invoke(app, [*command, "--out", str(tmp_path / "out"), "--jobs", "99999999999"])
    _one_line_refusal(result, "--jobs must be between 1 and 1024")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["replay", "report"])
def test_another_tool_pasted_into_program_json_is_refused(taught_and_replayed, tmp_path, command):
    """program.json's copy of the tool file (tool.toml) replaced by another valid tool: used as if taught with it
    (129 mm of tracking error in the report, and the note blamed the tool file)."""
    import shutil

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    data = json.loads((folder / "program.json").read_text())
    data["tool"]["toml"] = (TOOLS_DIR / "gripper.toml").read_text()
    (folder / "program.json").write_text(json.dumps(data))
    _one_line_refusal(runner.invoke(app, [command, str(folder)]), "program.json: tool.toml", "program.json was edited")


def test_a_toml_nested_thousands_deep_is_one_line(tmp_path):
    """`x = [[[...]]]` 5000 deep is valid TOML: tomllib's RecursionError was a 3000-line traceback, exit 1,
    in every command that reads TOML (a program, a tool, a study)."""
    from wtp.paths import PROGRAMS_DIR

    deep = "\nx = " + "[" * 5000 + "]" * 5000 + "\n"
    program, tool, study = tmp_path / "prog.toml", tmp_path / "tool.toml", tmp_path / "study.toml"
    program.write_text((PROGRAMS_DIR / "hold_still.toml").read_text() + deep)
    tool.write_text((TOOLS_DIR / "gripper.toml").read_text() + deep)
    study.write_text((PROGRAMS_DIR / "studies" / "sensor_noise.toml").read_text() + deep)
    for command, path in ((["teach", str(program)], program), (["urdf", "--tool", str(tool)], tool),
                          (["calibrate", str(tool)], tool), (["sweep", str(study)], study),
                          (["batch", str(program)], program)):
        result = runner.invoke(app, [*command, "--out", str(tmp_path / "out")])
        _one_line_refusal(result, str(path), "nested too deep")
    assert not (tmp_path / "out").exists()


def test_a_killed_runs_temporary_files_go_with_the_session_they_belong_to(taught_and_replayed, tmp_path):
    """A SIGKILLed replay left DIR/.replay.mcap.<hex>.part (2 MB), which no later replay nor `teach --force`
    removed (each kill left another); --force also left an empty plots/. wtp's own temporary names go now; a
    user's file of a like name stays."""
    import shutil

    from wtp.teach.outputs import claim_teach_folder

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    ours = [".replay.mcap.0a4efc5a48f3.part", ".trajectory.json.k2j_x9ab.part"]
    users = [".notes.txt.abc.part", "replay.mcap.bak", ".replay.mcap.part.keep"]
    for name in ours + users:
        (folder / name).write_bytes(b"x" * 100)
    assert runner.invoke(app, ["replay", str(folder)]).exit_code == 0
    assert sorted(p.name for p in folder.iterdir() if p.name in ours + users) == sorted(users)
    (folder / "plots").mkdir()
    (folder / "plots" / "tracking_position.png").write_bytes(b"png")
    (folder / "plots" / ".replay_timing.png.a1b2c3d4.part").write_bytes(b"png")
    (folder / ".report.html.zzzzzzzz.part").write_bytes(b"html")
    claim_teach_folder(folder, replace=True)  # what `wtp teach --out DIR --force` does first
    assert sorted(p.name for p in folder.iterdir() if p.name != ".wtp.lock") == sorted(users)


@pytest.mark.parametrize("name, commands", [("trajectory.json", (["report"], ["export", "--format", "csv"])),
                                            ("teach.json", (["report"], ["replay"]))])
def test_a_session_file_longer_than_any_input_is_refused_unread(taught_and_replayed, tmp_path, name, commands):
    """trajectory.json and teach.json were read whole whatever their length (a corrupted multi-GB file filled the
    memory, program and tool files were bounded at 64 MB): now the same bound and one line, for every reader."""
    import shutil

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    with open(folder / name, "r+b") as f:
        f.truncate(65 * 2**20)  # its JSON, then 65 MB of nothing (sparse)
    before = _listing(tmp_path)
    for command in commands:
        _one_line_refusal(runner.invoke(app, [command[0], str(folder), *command[1:]]), str(folder / name),
                          "65 MB long", "at most 64 MB")
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("gone, beside", [("replay.mcap", "trajectory.json"), ("trajectory.json", "replay.mcap")])
def test_a_replay_output_deleted_beside_the_other_is_named_not_taken_for_no_replay(taught_and_replayed, tmp_path,
                                                                                 gone, beside):
    """`wtp report` on a folder whose replay.mcap was deleted (trajectory.json there) said "no replay yet" and drew a
    report without the replay: now one line naming the missing file and to replay again, exit 2, nothing written."""
    import shutil

    folder = shutil.copytree(taught_and_replayed, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))
    (folder / gone).unlink()
    before = _listing(tmp_path)
    line = _one_line_refusal(runner.invoke(app, ["report", str(folder)]), str(folder / gone), f"missing beside {beside}",
                             f"wtp replay {folder}")
    assert "no replay yet" not in line
    assert _listing(tmp_path) == before
