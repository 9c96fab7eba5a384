"""Interrupted runs, with real processes and signals: SIGTERM/SIGHUP end teach like Ctrl-C, a busy folder is
refused, a killed session is recovered, Ctrl-C in a replay keeps no truncated replay.mcap, a signal stops a batch
and its workers and still writes the table and the JUnit file, a closed stdout does not stop a batch.

Each signal is sent only once the run is under way: a file of the run is on disk (a first run after an install
compiles the loop's kernels for ~10 s before)."""

import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest
from typer.testing import CliRunner

from conftest import LONG_SESSION
from wtp.cli.app import app
from wtp.recording.reader import read_recording
from wtp.teach.outputs import run_id_of
from wtp.teach.program import load_program

runner = CliRunner()
WTP = [sys.executable, "-m", "wtp.cli"]

QUICK = """format = 1
name = "quick"
tool = "hollow_cylinder"
[[steps]]
action = "release"
duration_s = 0.2
"""


def wait_for(path, min_bytes=1, seconds=180.0):
    deadline = time.time() + seconds
    while time.time() < deadline:
        if path.exists() and path.stat().st_size >= min_bytes:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not appear")


def start(args, **kwargs):
    return subprocess.Popen(WTP + args, stdout=kwargs.pop("stdout", subprocess.PIPE), stderr=subprocess.PIPE,
                            text=True, **kwargs)


@pytest.fixture
def long_program(tmp_path):
    path = tmp_path / "long_session.toml"
    path.write_text(LONG_SESSION)
    return path


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_teach_like_ctrl_c_and_a_busy_folder_is_refused(tmp_path, long_program, signum):
    """While `wtp teach` runs, a second teach (even --force), a replay and a report into its folder refuse in one
    line (exit 2); SIGTERM or SIGHUP then ends the session cleanly: exit 128 + signum, one line, teach.mcap,
    program.json and teach.json complete and of one run id, no .part left."""
    out = tmp_path / "out"
    process = start(["teach", str(long_program), "--out", str(out)])
    try:
        wait_for(out / "teach.mcap.part", 100_000)
        for args in (["teach", str(long_program), "--out", str(out), "--force"], ["replay", str(out)],
                     ["report", str(out)]):
            result = runner.invoke(app, args)
            assert result.exit_code == 2, (args, result.stdout, result.stderr)
            assert "in use by another wtp run" in result.stderr and len(result.stderr.strip().splitlines()) == 1
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signum, err
    assert "interrupted" in err and signal.Signals(signum).name in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    recording = read_recording(out / "teach.mcap")
    assert recording.time_s.shape[0] > 500
    program = load_program(out / "program.json")
    assert program.settings["ended_by"] == "interrupt"
    ids = {run_id_of(out / name) for name in ("teach.mcap", "program.json", "teach.json")}
    assert len(ids) == 1 and None not in ids
    assert not list(out.glob("*.part"))


def test_a_killed_teach_is_recovered_and_replays(tmp_path, long_program):
    """SIGKILL leaves teach.mcap.part only; replay and report say to run `wtp recover`; after it the session has a
    readable recording and a program of what was taught (its marked pose included), which replays and reports;
    the recovered chunks hold /joint_reference, so the report's offline re-run is the session's (command) motion."""
    out = tmp_path / "out"
    process = start(["teach", str(long_program), "--out", str(out)])
    try:
        wait_for(out / "teach.mcap.part", 2_000_000)  # past the move and the mark (3.8 s simulated)
    finally:
        process.kill()
        process.wait(timeout=30)
    assert not (out / "program.json").exists()
    for args in (["replay", str(out)], ["report", str(out)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and "wtp recover" in result.stderr, (args, result.stderr)
    result = runner.invoke(app, ["recover", str(out)])
    assert result.exit_code == 0, (result.stdout, result.stderr, result.exception)
    program = load_program(out / "program.json")
    assert program.settings["ended_by"] == "recovered"
    assert any(pose.label == "pick" for pose in program.poses)
    assert run_id_of(out / "teach.mcap") == program.run_id == run_id_of(out / "teach.json") is not None
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    result = runner.invoke(app, ["report", str(out)])
    assert result.exit_code == 0, (result.stdout, result.stderr)
    report = json.loads((out / "report.json").read_text())
    assert report["tracking"]["samples"] > 100
    assert read_recording(out / "teach.mcap").q_reference is not None
    compensation = report["compensation"]
    assert compensation["motion"] == compensation["offline_motion"] == "command"
    assert compensation["offline_reproduces_recorded_max"] < 1e-3


def test_ctrl_c_during_replay_keeps_no_truncated_replay_mcap(tmp_path):
    """Ctrl-C in the middle of `wtp replay`: exit 130, the partial recording is replay.interrupted.mcap (readable),
    the earlier replay.mcap and trajectory.json are untouched, and report still reads a consistent pair."""
    source = tmp_path / "quick.toml"
    source.write_text(QUICK)
    out = tmp_path / "out"
    assert runner.invoke(app, ["teach", str(source), "--out", str(out)]).exit_code == 0
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    before = {name: (out / name).read_bytes() for name in ("replay.mcap", "trajectory.json")}
    data = json.loads((out / "program.json").read_text())
    data["poses"][-1]["time_s"] = 600.0  # the taught pace: a ten-minute replay
    (out / "program.json").write_text(json.dumps(data))
    process = start(["replay", str(out), "--timing", "recorded"])
    try:
        wait_for(out / "replay.mcap.part", 100_000)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, err
    assert "replay.interrupted.mcap" in err and "Traceback" not in err
    assert read_recording(out / "replay.interrupted.mcap").time_s.shape[0] > 100
    assert {name: (out / name).read_bytes() for name in before} == before
    assert not list(out.glob("*.part"))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_batch_and_its_workers_and_writes_what_finished(tmp_path, long_program, signum):
    """`wtp batch` with a quick and an endless scenario, signalled once the quick one has reported: exit 128 +
    signum; the table and the JUnit file are written, the quick one passed, the endless one an <error> of type
    interrupted; its teach ended cleanly (teach.mcap and program.json); no worker process is left."""
    quick = tmp_path / "quick.toml"
    quick.write_text(QUICK)
    out, junit = tmp_path / "runs", tmp_path / "batch.xml"
    process = start(["batch", str(quick), str(long_program), "--jobs", "2", "--out", str(out), "--junit", str(junit)])
    try:
        wait_for(out / "quick" / "report.json")
        wait_for(out / "long_session" / "teach.mcap.part", 1)
        children = [int(pid) for pid in open(f"/proc/{process.pid}/task/{process.pid}/children").read().split()]
        process.send_signal(signum)
        stdout, err = process.communicate(timeout=90)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signum, (stdout, err)
    assert "interrupted" in stdout and "Traceback" not in stdout + err
    cases = {case.get("name"): case for case in ET.parse(junit).getroot().iter("testcase")}
    assert cases["quick"].find("error") is None and cases["quick"].find("failure") is None
    assert cases["long_session"].find("error").get("type") == "interrupted"
    assert (out / "long_session" / "teach.mcap").is_file() and (out / "long_session" / "program.json").is_file()
    assert children, "the batch ran its scenarios in child processes"
    time.sleep(0.5)
    for pid in children:
        assert not os.path.exists(f"/proc/{pid}"), f"worker {pid} outlived the batch"


def test_a_batch_stopped_while_a_scenario_reports_marks_it_interrupted(tmp_path):
    """The signal came while the scenario drew its report (which ends at once on the batch's SIGTERM): it was a
    FAILED row, "killed by SIGTERM", an <error type="error">; it is interrupted now."""
    program = tmp_path / "quick.toml"
    program.write_text(QUICK.replace('action = "release"', 'action = "move"\noffset_m = [0.05, 0.0, 0.0]')
                       .replace("duration_s = 0.2", "duration_s = 0.5"))
    out, junit = tmp_path / "runs", tmp_path / "batch.xml"
    process = start(["batch", str(program), "--out", str(out), "--junit", str(junit)])
    try:
        wait_for(out / "quick" / "trajectory.json")  # the replay is over: the worker draws the report (seconds)
        process.send_signal(signal.SIGINT)
        stdout, err = process.communicate(timeout=90)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, (stdout, err)
    assert "FAILED" not in stdout and "Traceback" not in stdout + err, stdout
    case = next(ET.parse(junit).getroot().iter("testcase"))
    assert case.find("error").get("type") == "interrupted", ET.tostring(case)


def test_a_batch_whose_stdout_is_closed_still_runs(tmp_path):
    """`wtp batch ... | true`: standard output closes at once; the batch still runs, writes its outputs and JUnit
    (into --out, a folder that does not exist yet, as CI does), exits 0, and says once on stderr that it could not
    print."""
    quick = tmp_path / "quick.toml"
    quick.write_text(QUICK)
    out = tmp_path / "runs"
    junit = out / "junit.xml"
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the batch prints anything
    try:
        process = start(["batch", str(quick), "--out", str(out), "--junit", str(junit)], stdout=write_end)
    finally:
        os.close(write_end)
    _, err = process.communicate(timeout=180)
    assert process.returncode == 0, err
    assert (out / "quick" / "report.json").is_file() and junit.is_file()
    assert "broken pipe" in err and "Traceback" not in err


def test_a_signal_while_the_replay_is_re_timed_writes_nothing_and_says_so(tmp_path, monkeypatch):
    """A long program takes seconds to re-time: a Ctrl-C then ran one tick, wrote a partial recording and said
    "interrupted at 0.00 s". Now: before the arm moved, nothing written, the earlier replay as it was."""
    import wtp.replay.session as session
    from wtp.errors import Interrupted

    (tmp_path / "quick.toml").write_text(QUICK)
    out = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(tmp_path / "quick.toml"), "--out", str(out)]).exit_code == 0
    plan = session.plan

    def plan_then_ctrl_c(*args, **kwargs):
        planned = plan(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # deferred by the replay's handler
        return planned

    monkeypatch.setattr(session, "plan", plan_then_ctrl_c)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(Interrupted, match="while the program was re-timed, before the arm moved: nothing was written"):
        session.run_replay(out)
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_teach_killed_before_it_recorded_anything_says_so_on_recover(tmp_path):
    """Killed in its first second, a teach leaves a teach.mcap.part of no message (header, schemas, channels) or of
    0 bytes: recover said "unexpected message content (KeyError: ('position', 0))" or "not an MCAP file (bad
    magic)", every time, and the folder was stuck. One line saying nothing was recorded and what to do; the .part
    is kept as it was."""
    from wtp.recording.channels import RecordingParams
    from wtp.recording.writer import Recorder

    recorder = Recorder(tmp_path / "live" / "teach.mcap", params=RecordingParams(background_writes=False))
    no_message = recorder.part_path.read_bytes()
    recorder.close()
    for name, content, found in (("no_message", no_message, "no complete message"), ("empty", b"", "an empty file"),
                                 ("cut_in_magic", no_message[:5], "an empty file"),
                                 ("cut_in_header", no_message[:40], "no channels")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "teach.mcap.part").write_bytes(content)
        for _ in range(2):
            result = runner.invoke(app, ["recover", str(folder)])
            assert (result.exit_code, result.stderr) == (2, (
                f"wtp: {folder / 'teach.mcap.part'}: nothing was recorded before the teach was killed ({found}); "
                f"teach again: `wtp teach PROGRAM --out {folder} --force`\n")), name
        assert (folder / "teach.mcap.part").read_bytes() == content and not (folder / "teach.mcap").exists()
