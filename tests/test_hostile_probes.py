"""What a careless or hostile user found (wtp used as a user would, in scratch folders): each test is one defect,
fixed by a mechanism. A quaternion whose norm overflows, a label with a line break, a seed beyond 64 bits, a disk
that fills up under teach, replay, report and recover, a calibrated tool at the rated payload, a batch scenario that
crashes, a sensor fault before the initial tare, a session that fails, a true tool scaled below 0.01 kg, an empty
teach.mcap."""

import errno
import hashlib
import json
import os
import tempfile

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from typer.testing import CliRunner

import wtp.files
from test_hostile_input import _one_line_refusal
from wtp.cli.app import app
from wtp.config import read_frame
from wtp.errors import ConfigError, RecordingError
from wtp.files import OutputError, write_all_atomic, write_bytes_atomic
from wtp.paths import TOOLS_DIR

runner = CliRunner()
PROGRAM = 'format = 1\nname = "probe"\ntool = "{tool}"\n{extra}\n[[steps]]\naction = "release"\nduration_s = 0.3\n'


def _files(folder):
    """name -> sha256 of every file under folder but the lock (nothing half written, nothing of another run)."""
    return {os.path.relpath(os.path.join(d, f), folder): hashlib.sha256(open(os.path.join(d, f), "rb").read()).hexdigest()
            for d, _, fs in os.walk(folder) for f in fs if f != ".wtp.lock"}


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=4, max_size=4))
def test_any_finite_quaternion_is_a_rotation_or_one_refusal(q):
    """[1e300, 1e300, 0, 0]'s norm overflowed to inf: scipy's 'zero norm' ValueError came out as a traceback."""
    try:
        _, R = read_frame({"position_m": [0.0, 0.0, 0.0], "quaternion_wxyz": q}, "t.toml", "mount")
    except ConfigError as error:
        assert str(error) == "t.toml: mount.quaternion_wxyz: quaternion has zero norm"
        assert max(abs(v) for v in q) < 1e-9
        return
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_a_huge_quaternion_in_a_tool_file_is_a_rotation(tmp_path):
    text = (TOOLS_DIR / "hollow_cylinder.toml").read_text()
    tool = tmp_path / "t.toml"
    tool.write_text(text.replace("quaternion_wxyz = [1.0, 0.0, 0.0, 0.0]", "quaternion_wxyz = [1e300, 1e300, 0, 0]", 1))
    result = runner.invoke(app, ["urdf", "--tool", str(tool), "--out", str(tmp_path / "c.urdf")])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("label, char", [("a\nb", "U+000A"), ("nul\x00", "U+0000"), ("tab\tx", "U+0009"),
                                         ("line\u2028sep", "U+2028")])
def test_a_label_with_a_control_character_is_refused(tmp_path, label, char):
    """A NUL in a label reached matplotlib ("Glyph 0 missing" on stderr) and a line break split the KRL comment."""
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="") +
                       f'[[steps]]\naction = "mark"\nlabel = {json.dumps(label)}\n')
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    _one_line_refusal(result, str(program), "steps[1].label", char)
    assert not (tmp_path / "out").exists()


def test_a_label_of_markup_and_unicode_is_kept(tmp_path):
    program = tmp_path / "p.toml"
    label = "[red]pïck[/red] [/x] [expect] ✓"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="") +
                       f'[[steps]]\naction = "mark"\nlabel = {json.dumps(label)}\n')
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    program = json.loads((tmp_path / "out" / "program.json").read_text())
    assert label in [pose.get("label") for pose in program["poses"]]


@pytest.mark.parametrize("seed", [2**63, 99999999999999999999])
def test_a_seed_beyond_64_bits_is_refused_as_on_the_command_line(tmp_path, seed):
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra=f"seed = {seed}"))
    result = runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")])
    _one_line_refusal(result, str(program), "seed", str(2**63 - 1))


def _no_space(monkeypatch, module, name_start):
    """tempfile.mkstemp in `module` fails with ENOSPC for the temporary file of the target named name_start..."""
    real = tempfile.mkstemp

    def mkstemp(*args, prefix="", **kwargs):
        if prefix.startswith(f".{name_start}"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*args, prefix=prefix, **kwargs)

    monkeypatch.setattr(module.tempfile, "mkstemp", mkstemp)


def test_write_all_atomic_leaves_every_target_as_it_was_on_a_failure(tmp_path, monkeypatch):
    for name in ("a.png", "b.png", "report.json"):
        (tmp_path / name).write_bytes(b"old " + name.encode())
    recording = tmp_path / ".r.mcap.x.part"
    recording.write_bytes(b"new recording")
    before = _files(tmp_path)
    _no_space(monkeypatch, wtp.files, "report.json")
    with pytest.raises(OutputError, match="report.json: No space left"):
        write_all_atomic([(tmp_path / "a.png", b"new a"), (tmp_path / "b.png", b"new b"),
                          (tmp_path / "report.json", b"{}")], staged=[(recording, tmp_path / "r.mcap")])
    del before[recording.name]
    assert _files(tmp_path) == before  # no new file, no temporary file, the staged recording removed
    monkeypatch.undo()
    recording.write_bytes(b"new recording")
    write_all_atomic([(tmp_path / "a.png", b"new a")], staged=[(recording, tmp_path / "r.mcap")])
    assert sorted(_files(tmp_path)) == ["a.png", "b.png", "r.mcap", "report.json"]
    assert (tmp_path / "r.mcap").read_bytes() == b"new recording"


def test_a_checked_write_names_the_target_not_its_temporary_file(tmp_path):
    """`wtp calibrate` said '/tmp/x/.cal.toml.fgr1zmti.part: mass_kg: ...' about the file it did not write."""
    def check(path):
        raise ConfigError(path, "mass_kg", "too heavy")

    with pytest.raises(ConfigError) as caught:
        write_bytes_atomic(tmp_path / "cal.toml", b"x", check=check)
    assert str(caught.value) == f"{tmp_path / 'cal.toml'}: mass_kg: too heavy (not written)"
    assert os.listdir(tmp_path) == []


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A session taught, replayed and reported (a short one), copied fresh into each test's folder."""
    folder = tmp_path_factory.mktemp("session") / "run"
    program = folder.parent / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="") +
                       '[[steps]]\naction = "move"\noffset_m = [0.05, 0.0, 0.0]\nduration_s = 0.6\n'
                       '[[steps]]\naction = "hold"\nduration_s = 0.4\n')
    for args in (["teach", str(program), "--out", str(folder)], ["replay", str(folder)], ["report", str(folder)]):
        assert runner.invoke(app, args).exit_code == 0, args
    return folder


def _copy(folder, tmp_path):
    import shutil

    return shutil.copytree(folder, tmp_path / "run", ignore=shutil.ignore_patterns(".wtp.lock"))


def test_a_report_on_a_full_disk_leaves_the_earlier_report_whole(replayed, tmp_path, monkeypatch):
    """The plots were written one by one: a full disk left new plots beside the earlier report.json and page."""
    folder = _copy(replayed, tmp_path)
    assert runner.invoke(app, ["replay", str(folder), "--speed", "0.5"]).exit_code == 0  # other plots to draw
    before = _files(folder)
    _no_space(monkeypatch, wtp.files, "report.html")
    _one_line_refusal(runner.invoke(app, ["report", str(folder)]), "report.html", "No space left")
    assert _files(folder) == before


@pytest.mark.parametrize("target", ["trajectory.json", "replay.mcap.part"])
def test_a_replay_on_a_full_disk_leaves_the_earlier_replay_whole(replayed, tmp_path, monkeypatch, target):
    """A full disk after the recording was renamed left the new replay.mcap beside the old trajectory.json (two
    runs); one while recording left replay.mcap.part behind; one in the writer thread named no file."""
    folder = _copy(replayed, tmp_path)
    before = _files(folder)
    if target == "trajectory.json":
        _no_space(monkeypatch, wtp.files, target)
    else:
        from wtp.recording.writer import Recorder

        real = Recorder._write_chunk

        def full(self, job):
            if self.path.name != "teach.mcap":
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(self, job)

        monkeypatch.setattr(Recorder, "_write_chunk", full)
    _one_line_refusal(runner.invoke(app, ["replay", str(folder), "--speed", "0.5"]), target, "No space left")
    assert _files(folder) == before


def test_a_krl_export_on_a_full_disk_leaves_the_earlier_pair_whole(replayed, tmp_path, monkeypatch):
    """The .dat and the .src were two writes: a full disk at the .src left the new program's points beside the old
    program's motions (probe 5), which would move through the wrong points. Both or neither now."""
    folder = _copy(replayed, tmp_path)
    assert runner.invoke(app, ["export", str(folder), "--format", "krl"]).exit_code == 0
    assert runner.invoke(app, ["replay", str(folder), "--speed", "0.5"]).exit_code == 0  # another trajectory
    assert runner.invoke(app, ["export", str(folder), "--format", "krl", "--out", str(tmp_path / "p.src")]).exit_code == 0
    before = _files(tmp_path)
    _no_space(monkeypatch, wtp.files, "p.src")
    _one_line_refusal(runner.invoke(app, ["export", str(folder), "--format", "krl", "--out", str(tmp_path / "p.src")]),
                      "p.src", "No space left")
    assert _files(tmp_path) == before


def test_an_export_is_refused_while_a_replay_runs(replayed, tmp_path):
    """export took no lock: while a replay ran it read the earlier trajectory.json and wrote its file after the
    replay had removed the earlier exports (a stale export beside the new trajectory, nothing said so)."""
    from wtp.files import FolderLock

    folder = _copy(replayed, tmp_path)
    with FolderLock(folder, "replay"):
        result = runner.invoke(app, ["export", str(folder), "--format", "csv"])
    _one_line_refusal(result, "in use by another wtp run (wtp replay")
    assert not (folder / "trajectory.csv").exists()
    assert runner.invoke(app, ["export", str(folder), "--format", "csv"]).exit_code == 0


def test_a_complete_replay_removes_an_earlier_interrupted_ones_recording(replayed, tmp_path):
    folder = _copy(replayed, tmp_path)
    (folder / "replay.interrupted.mcap").write_bytes(b"an earlier, interrupted replay's")
    assert runner.invoke(app, ["replay", str(folder)]).exit_code == 0
    assert not (folder / "replay.interrupted.mcap").exists()


def test_a_recover_that_fails_can_be_run_again(replayed, tmp_path, monkeypatch):
    """A full disk while writing program.json left teach.mcap without program.json, and no .part: `wtp recover` said
    'no interrupted teach session to recover', replay 'program.json: no such file', teach 'holds a session'."""
    import wtp.teach.program

    folder = tmp_path / "killed"
    folder.mkdir()
    os.link(replayed / "teach.mcap", folder / "teach.mcap.part")  # what a killed session leaves (here: whole)
    real = wtp.teach.program.write_program

    def full(path, program):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(wtp.teach.program, "write_program", full)
    _one_line_refusal(runner.invoke(app, ["recover", str(folder)]), "program.json", "No space left")
    assert sorted(_files(folder)) == ["teach.mcap.part"]
    monkeypatch.setattr(wtp.teach.program, "write_program", real)
    result = runner.invoke(app, ["recover", str(folder)])
    assert result.exit_code == 0, result.output
    assert sorted(_files(folder)) == ["program.json", "teach.json", "teach.mcap"]
    assert runner.invoke(app, ["replay", str(folder)]).exit_code == 0


def test_the_writer_threads_error_is_the_one_raised(tmp_path, monkeypatch):
    """A full disk in the background writer was reported as 'an earlier write failed', without the reason."""
    from test_recording import _record, _ticks
    from wtp.recording.channels import RecordingParams
    from wtp.recording.writer import Recorder

    recorder = Recorder(tmp_path / "teach.mcap", params=RecordingParams(background_writes=True))

    def full(data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recorder, "_write", full)
    data = _ticks(1600)
    for k in range(600):  # the first chunk goes to the writer thread at 500 ticks
        _record(recorder, data, k)
    recorder._jobs.join()  # the thread has failed by the next flush (a replay's ticks are slow: it always has)
    with pytest.raises(RecordingError, match="No space left on device"):
        for k in range(600, 1600):
            _record(recorder, data, k)
    recorder.close()  # the file stays teach.mcap.part, as after any failed write


def test_a_teach_on_a_full_disk_says_how_to_recover(tmp_path, monkeypatch):
    from wtp.recording.writer import Recorder

    def full(self, job):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Recorder, "_write_chunk", full)
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="").replace("0.3\n", "2.5\n"))
    line = _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")]),
                             "teach.mcap.part", "No space left")
    assert f"wtp recover {tmp_path / 'out'}" in line


def test_a_calibration_at_the_rated_payload_is_written(monkeypatch, tmp_path):
    """The 7 kg heavy gripper was estimated 7.00004 kg on about half the seeds: the file was refused, naming a
    temporary file; within the estimate's uncertainty it is the payload. Beyond it, one line naming OUT."""
    from types import SimpleNamespace

    import wtp.calibration.toolfile as toolfile
    from wtp.errors import CalibrationError
    from wtp.model.tool import load_tool

    result = SimpleNamespace(uncertainty=SimpleNamespace(mass_kg=0.002, com_m=[1e-4] * 3, inertia_kgm2=[1e-5] * 6))
    tool = load_tool("zoo/heavy_gripper")
    raw = {"name": "g", "mount": {"position_m": [0.0, 0.0, 0.0]}, "tcp": {"position_m": [0.0, 0.0, 0.1]},
           "grasp": {"position_m": [0.0, 0.0, 0.05]}}
    for mass, written in ((6.999, 6.999), (7.0015, 7.0), (7.1, None)):
        monkeypatch.setattr(toolfile, "_identified_parameters",
                            lambda _, m=mass: (m, np.array([0.0, 0.0, 0.05]), np.asarray(tool.inertia_com_kgm2)))
        monkeypatch.setattr(toolfile, "summary_lines", lambda _: [])
        result.raw_file, result.source, result.static, result.method = raw, "g.toml", True, "static"
        result.conditioning = SimpleNamespace(condition_number=1.0)
        out = tmp_path / f"{mass}.toml"
        if written is None:
            with pytest.raises(CalibrationError, match=f"^{out}: the identified mass, 7.1 kg"):
                toolfile.write_tool_file(result, out)
            assert not out.exists()
        else:
            toolfile.write_tool_file(result, out)
            assert load_tool(out).mass_kg == written


def test_a_crash_in_a_batch_scenario_is_one_line_in_the_table(tmp_path, monkeypatch):
    """An unexpected error showed 'ValueError: Traceback (most recent call last):' in the table and as JUnit's message."""
    import wtp.batch.runner as batch_runner
    import wtp.teach.session

    class Crash:
        def __init__(self, *args, **kwargs):
            raise ValueError("Found zero norm\nquaternions")

    monkeypatch.setattr(wtp.teach.session, "TeachSession", Crash)
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra=""))
    result = batch_runner.run_scenario(program, tmp_path / "out")
    first, *rest = result.error.splitlines()
    assert first == "ValueError: Found zero norm quaternions"
    assert rest[0].startswith("Traceback") and "test_hostile_probes.py" in "\n".join(rest)  # where, for JUnit


@pytest.mark.parametrize("start_s", [0.1, 0.2, 0.29])  # the tare window: the last 0.2 s of 0.3 s
def test_a_sensor_fault_before_the_initial_tare_is_stop_and_hold(tmp_path, start_s):
    """A NaN sample in the settling time's tare window: 'reading_at_rest must be finite' (no file, no key), and a
    teach.mcap left without program.json. It is a sensor fault like any other: the arm holds, the session ends."""
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="").replace("0.3\n", "2.0\n") +
                       f'[sensor]\nfaults = [{{kind = "nan", start_s = {start_s}, duration_s = 0.05}}]\n')
    out = tmp_path / "out"
    result = runner.invoke(app, ["teach", str(program), "--out", str(out)])
    assert result.exit_code == 2 and result.stderr.strip().splitlines() == [
        f"wtp: the session ended on a fault (a sensor fault: stop and hold on the brakes); what was taught before it "
        f"is in {out}"], result.output
    summary = json.loads((out / "teach.json").read_text())
    assert summary["ended_by"] == "fault"
    assert [e["kind"] for e in summary["events"]] == ["fault", "info"]
    assert "initial tare not done" in summary["events"][1]["message"]
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0


def test_a_session_that_fails_keeps_its_recording_for_recover(tmp_path, monkeypatch):
    """Any error inside the session (here the controller's, at t = 1 s) closed the recording as teach.mcap without a
    program.json: a folder that replay, report, teach and recover all refused. It stays teach.mcap.part."""
    from wtp.control.controller import Controller
    from wtp.errors import CompensationError

    real = Controller.step

    def failing(self, measurement):
        if measurement.time_s >= 1.0:
            raise CompensationError("the compensator broke")
        return real(self, measurement)

    monkeypatch.setattr(Controller, "step", failing)
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra="").replace("0.3\n", "2.5\n"))
    out = tmp_path / "out"
    line = _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", str(out)]), "the compensator broke")
    assert f"wtp recover {out}" in line
    assert sorted(_files(out)) == ["teach.mcap.part"]
    monkeypatch.undo()
    assert runner.invoke(app, ["recover", str(out)]).exit_code == 0
    assert sorted(_files(out)) == ["program.json", "teach.json", "teach.mcap"]


@pytest.mark.parametrize("scale, problem", [(1e-9, "makes a true tool of 1.075e-09 kg; it must weigh 0.01-7 kg"),
                                            (7.0, "rated payload")])
def test_a_true_tool_scale_out_of_bounds_names_the_program_key(tmp_path, scale, problem):
    """mass_scale = 1e-9 said 'tools/hollow_cylinder.toml: mass_kg: must be at least 0.01 kg', blaming the tool file
    (and then 'got 1.075e-09', a mass, for a key that is a scale)."""
    program = tmp_path / "p.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra=f"[true_tool]\nmass_scale = {scale}"))
    _one_line_refusal(runner.invoke(app, ["teach", str(program), "--out", str(tmp_path / "out")]),
                      f"{program}: true_tool.mass_scale", problem)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name, content, says", [
    ("teach.mcap", b"", "teach.mcap: not a readable recording: cannot read its metadata (the file is empty)"),
    ("teach.json", b"[1, 2]", "teach.json: expected a JSON object, got list"),  # was: 'from different runs'
])
@pytest.mark.parametrize("command", ["replay", "report"])
def test_a_damaged_session_file_is_named_with_what_is_wrong(replayed, tmp_path, name, content, says, command):
    folder = _copy(replayed, tmp_path)
    (folder / name).write_bytes(content)
    before = _files(folder)
    _one_line_refusal(runner.invoke(app, [command, str(folder)]), says)
    assert _files(folder) == before


def test_a_plots_link_is_refused_and_teach_force_removes_the_link_not_what_it_points_to(replayed, tmp_path):
    """DIR/plots as a link to a shared folder: the report wrote its plots through it (outside DIR), and
    `teach --force` then deleted every PNG in that folder, the user's own too."""
    folder = _copy(replayed, tmp_path)
    elsewhere = tmp_path / "shared_plots"
    elsewhere.mkdir()
    (elsewhere / "keep.png").write_bytes(b"the user's")
    import shutil

    shutil.rmtree(folder / "plots")
    (folder / "plots").symlink_to(elsewhere)
    before = _files(folder)
    _one_line_refusal(runner.invoke(app, ["report", str(folder)]), "plots", "is a link")
    assert _files(folder) == before and os.listdir(elsewhere) == ["keep.png"]
    program = tmp_path / "again.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra=""))
    assert runner.invoke(app, ["teach", str(program), "--out", str(folder), "--force"]).exit_code == 0
    assert not (folder / "plots").exists() and os.listdir(elsewhere) == ["keep.png"]


def test_teach_force_and_a_new_replay_leave_no_report_or_export_of_the_earlier_run(replayed, tmp_path):
    """The exports in DIR (no run id in them) and the report outlived a new replay, and the exports a teach --force:
    a KRL program of the earlier trajectory sat beside the new one's trajectory.json."""
    folder = _copy(replayed, tmp_path)
    for fmt in ("csv", "krl", "ros2", "ros2-yaml"):
        assert runner.invoke(app, ["export", str(folder), "--format", fmt]).exit_code == 0, fmt
    exports = ["trajectory.csv", "trajectory_ros2.mcap", "trajectory_ros2.yaml", "wtp_program.dat", "wtp_program.src"]
    assert all((folder / name).is_file() for name in exports)
    (folder / "plots" / "mine.txt").write_text("not a plot: stays")
    assert runner.invoke(app, ["replay", str(folder), "--speed", "0.5"]).exit_code == 0
    left = _files(folder)
    assert not [name for name in exports + ["report.json", "report.html"] if name in left], left
    assert os.listdir(folder / "plots") == ["mine.txt"]
    for fmt in ("csv", "krl"):
        assert runner.invoke(app, ["export", str(folder), "--format", fmt]).exit_code == 0, fmt
    program = tmp_path / "again.toml"
    program.write_text(PROGRAM.format(tool="hollow_cylinder", extra=""))
    result = runner.invoke(app, ["teach", str(program), "--out", str(folder)])
    assert result.exit_code == 2 and "trajectory.csv" in result.output  # an export alone counts as a session
    assert runner.invoke(app, ["teach", str(program), "--out", str(folder), "--force"]).exit_code == 0
    assert sorted(_files(folder)) == ["plots/mine.txt", "program.json", "teach.json", "teach.mcap"]


def test_a_recover_on_a_full_disk_names_the_recording_and_can_be_run_again(replayed, tmp_path, monkeypatch):
    """recover on a full disk said only "wtp: No space left on device": no file, nothing on what was kept."""
    import shutil

    import wtp.recording.recovery as recovery

    folder = tmp_path / "killed"
    folder.mkdir()
    shutil.copy(replayed / "teach.mcap", folder / "teach.mcap.part")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recovery.os, "fsync", full)
    line = _one_line_refusal(runner.invoke(app, ["recover", str(folder)]), "teach.mcap.part", "No space left",
                             "run `wtp recover` again")
    assert "chunks are kept" in line and sorted(_files(folder)) == ["teach.mcap.part"]
    monkeypatch.undo()
    assert runner.invoke(app, ["recover", str(folder)]).exit_code == 0
    assert sorted(_files(folder)) == ["program.json", "teach.json", "teach.mcap"]


def test_an_export_of_another_sessions_trajectory_is_refused(replayed, tmp_path):
    """The report refuses a trajectory.json of another run beside program.json; export wrote it out (a KRL program
    of poses from one session and overrides from another's replay)."""
    folder = _copy(replayed, tmp_path)
    data = json.loads((folder / "trajectory.json").read_text())
    data["run_id"] = "0" * 32
    (folder / "trajectory.json").write_text(json.dumps(data))
    _one_line_refusal(runner.invoke(app, ["export", str(folder), "--format", "krl"]), "from different runs",
                      "wtp replay")
    assert not (folder / "wtp_program.src").exists()


def test_no_out_file_of_wtp_replaces_a_sessions_own_file_or_its_lock(replayed, tmp_path):
    """Only export checked: `urdf --out DIR/program.json`, `batch --junit DIR/program.json` and `calibrate --force
    --out DIR/teach.json` replaced the session's files, exit 0, and every one of them wrote over DIR/.wtp.lock
    (probe 6). A KRL .dat beside the .src that is a link was replaced too. Each is one line, exit 2, nothing changed."""
    folder = _copy(replayed, tmp_path)
    (folder / ".wtp.lock").write_text("")
    (tmp_path / "elsewhere.dat").write_text("the user's")
    (tmp_path / "prog.dat").symlink_to(tmp_path / "elsewhere.dat")
    before = _files(tmp_path)
    cases = [(["urdf", "--out", str(folder / "program.json")], "is a file of the session"),
             (["urdf", "--out", str(folder / "teach.mcap")], "is a file of the session"),
             (["urdf", "--out", str(folder / ".wtp.lock")], "is the lock file of"),
             (["batch", "hold_still", "--out", str(tmp_path / "b"), "--junit", str(folder / "program.json")],
              "is a file of the session"),
             (["calibrate", "gripper", "--static", "--force", "--out", str(folder / "teach.json")],
              "is a file of the session"),
             (["export", str(folder), "--format", "krl", "--out", str(tmp_path / "prog.src")], "prog.dat: is a link")]
    for args, words in cases:
        _one_line_refusal(runner.invoke(app, args), words)
    assert _files(tmp_path) == before
    assert (tmp_path / "prog.dat").is_symlink()
