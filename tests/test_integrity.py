"""Run integrity through the command line: bad input and unwritable outputs are one line and exit 2, never a
traceback; a folder holds one session at a time (locks, the re-teach rule, run ids); paths stay where the user
chose; the small contracts (plain names, format 1, bounded durations and speeds, [expect] keys)."""

import errno
import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wtp.cli.app import app

runner = CliRunner()

TINY = """format = 1
name = "{name}"
tool = "hollow_cylinder"
{extra}
[[steps]]
action = "release"
duration_s = {duration}
"""


def program(tmp_path, name="tiny", extra="", duration=0.4, file=None):
    path = tmp_path / (file or f"{name}.toml")
    path.write_text(TINY.format(name=name, extra=extra, duration=duration))
    return path


def one_line_refusal(result, *words):
    """Exit 2, one line on stderr naming `words`, no traceback anywhere."""
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr, result.exception)
    assert "Traceback" not in result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    """A tiny program, taught and replayed once; tests copy the folder."""
    root = tmp_path_factory.mktemp("taught")
    source = program(root)
    out = root / "session"
    assert runner.invoke(app, ["teach", str(source), "--out", str(out)]).exit_code == 0
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    return out


@pytest.fixture
def session(taught, tmp_path):
    copy = tmp_path / "session"
    shutil.copytree(taught, copy)
    (copy / ".wtp.lock").unlink(missing_ok=True)
    return copy


# --------------------------------------------------------------------------------------------
# Errors, not tracebacks


def _edit_program(session, edit):
    data = json.loads((session / "program.json").read_text())
    edit(data)
    (session / "program.json").write_text(json.dumps(data))


ERROR_CASES = {
    "teach --out a file": (lambda tmp, s: ["teach", str(program(tmp)), "--out", str(_file(tmp))], ("--out", "not a folder")),
    "teach --out under a file": (lambda tmp, s: ["teach", str(program(tmp)), "--out", str(_file(tmp) / "sub")],
                                 ("--out",)),
    "demo --out a file": (lambda tmp, s: ["demo", "--out", str(_file(tmp))], ("--out",)),
    "batch --out a file": (lambda tmp, s: ["batch", str(program(tmp)), "--out", str(_file(tmp))], ("--out",)),
    "teach --seed -1": (lambda tmp, s: ["teach", str(program(tmp)), "--seed", "-1", "--out", str(tmp / "o")], ("--seed",)),
    "replay --seed -1": (lambda tmp, s: ["replay", str(s), "--seed", "-1"], ("--seed",)),
    "demo --seed -1": (lambda tmp, s: ["demo", "--seed", "-1", "--out", str(tmp / "o")], ("--seed",)),
    "calibrate --seed -1": (lambda tmp, s: ["calibrate", "gripper", "--out", str(tmp / "t.toml"), "--seed", "-1"],
                            ("--seed",)),
    "batch --junit where no folder can be made": (
        lambda tmp, s: ["batch", str(program(tmp)), "--out", str(tmp / "runs"), "--junit", str(_file(tmp) / "j.xml")],
        ("--junit",)),
    "batch --jobs 0": (lambda tmp, s: ["batch", str(program(tmp)), "--jobs", "0", "--out", str(tmp / "runs")],
                       ("--jobs",)),
    "batch --jobs -3": (lambda tmp, s: ["batch", str(program(tmp)), "--jobs", "-3", "--out", str(tmp / "runs")],
                        ("--jobs",)),
    "program.json without tool.file": (
        lambda tmp, s: (_edit_program(s, lambda d: d["tool"].pop("file")), ["replay", str(s)])[1], ("tool.file",)),
    "program.json with a string true_mass_kg": (
        lambda tmp, s: (_edit_program(s, lambda d: d["tool"].update(true_mass_kg="heavy")), ["replay", str(s)])[1],
        ("tool.true_mass_kg",)),
    "a hold of 1e9 s": (lambda tmp, s: ["teach", str(program(tmp, duration="1e9")), "--out", str(tmp / "o")],
                        ("steps[0].duration_s",)),
    "replay --speed 1e-6 recorded": (lambda tmp, s: ["replay", str(s), "--timing", "recorded", "--speed", "1e-6"],
                                     ("--speed",)),
    "replay --speed 1e-6 ruckig": (lambda tmp, s: ["replay", str(s), "--timing", "ruckig", "--speed", "1e-6"],
                                   ("--speed",)),
    "replay --speed 1e-6 toppra": (lambda tmp, s: ["replay", str(s), "--timing", "toppra", "--speed", "1e-6"],
                                   ("--speed",)),
    "replay --speed nan": (lambda tmp, s: ["replay", str(s), "--speed", "nan"], ("--speed",)),
    "a name with markup": (lambda tmp, s: ["teach", str(program(tmp, name="[/x]", file="m.toml")), "--out",
                                           str(tmp / "o")], ("name",)),
    "format = 1.0": (lambda tmp, s: ["teach", str(_format_float(tmp)), "--out", str(tmp / "o")], ("format",)),
    "an unknown [expect] key": (
        lambda tmp, s: ["teach", str(program(tmp, extra='[expect]\n"tracking.rms_mm" = { max = 1.0 }')),
                        "--out", str(tmp / "o")], ("expect.tracking.rms_mm", "tracking.position_rms_mm")),
    "a fault kind misspelt": (
        lambda tmp, s: ["teach", str(program(tmp, extra='[sensor]\nfaults = [{kind = "spike", start_s = 0.1, '
                                                        'duration_s = 0.1}]')), "--out", str(tmp / "o")],
        ("sensor.faults[0].kind:",)),
    "calibrate --out an existing file": (lambda tmp, s: ["calibrate", "gripper", "--out", str(_file(tmp))],
                                         ("exists", "--force")),
    "teach into a folder that holds a session": (lambda tmp, s: ["teach", str(program(tmp)), "--out", str(s)],
                                                 ("already holds", "--force")),
}


def _file(tmp):
    path = tmp / "a_file"
    path.write_text("precious\n")
    return path


def _format_float(tmp):
    path = program(tmp)
    path.write_text(path.read_text().replace("format = 1", "format = 1.0"))
    return path


@pytest.mark.parametrize("case", ERROR_CASES)
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, session):
    """Each careless or hostile input of the issue: exit 2, one line on stderr naming what is wrong, no traceback,
    and nothing outside the folders given (a file named as --out is left as it was)."""
    make_args, words = ERROR_CASES[case]
    args = make_args(tmp_path, session)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    line = one_line_refusal(runner.invoke(app, args), *words)
    assert "faults.faults" not in line
    if (tmp_path / "a_file").exists():
        assert (tmp_path / "a_file").read_text() == "precious\n"
    for path, content in before.items():
        if path.name not in ("program.json",):
            assert path.read_bytes() == content, path
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_tool_of_1e_300_kg_is_refused(tmp_path):
    """A tool whose mass is 1e-300 kg: one line naming mass_kg, exit 2."""
    tool = tmp_path / "feather.toml"
    text = (shutil.os.path.dirname(__file__) + "/../tools/hollow_cylinder.toml")
    content = open(text).read()
    import re
    tool.write_text(re.sub(r"(?m)^mass_kg\s*=.*$", "mass_kg = 1e-300", content))
    source = program(tmp_path, extra="")
    source.write_text(source.read_text().replace('tool = "hollow_cylinder"', f'tool = "{tool}"'))
    one_line_refusal(runner.invoke(app, ["teach", str(source), "--out", str(tmp_path / "o")]), "mass")


def _fail_to_write(monkeypatch, errno_code, strerror):
    def refuse(*args, **kwargs):
        raise OSError(errno_code, strerror)
    monkeypatch.setattr(tempfile, "mkstemp", refuse)


@pytest.mark.parametrize("code, words", [(errno.ENOSPC, "No space left on device"),
                                         (errno.EROFS, "Read-only file system")])
def test_report_into_a_full_or_read_only_folder(session, monkeypatch, code, words):
    """`wtp report` where no file can be created (simulated: root ignores permissions here): one line, exit 2,
    no temporary file left, report.json absent."""
    _fail_to_write(monkeypatch, code, words)
    one_line_refusal(runner.invoke(app, ["report", str(session)]), "report", words)
    assert not list(session.rglob("*.part"))
    assert not (session / "report.json").exists()


def test_a_disk_that_fills_as_files_are_written_leaves_no_part_file(session, monkeypatch):
    """The disk fills while report.json's bytes go out (fsync fails): exit 2, one line, no .part left."""
    real_fsync = os.fsync

    def full(fd):
        real_fsync(fd)
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    one_line_refusal(runner.invoke(app, ["report", str(session)]), "No space left on device")
    assert not [p for p in session.rglob("*") if p.name.endswith(".part")]


def test_the_disk_filling_when_the_recording_closes(tmp_path, monkeypatch):
    """Teach with a disk that fills exactly when teach.mcap's summary is written: one line, exit 2, no traceback."""
    from wtp.recording import writer as recorder

    real = recorder.Recorder._summary

    def full(self, start):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(recorder.Recorder, "_summary", full)
    one_line_refusal(runner.invoke(app, ["teach", str(program(tmp_path)), "--out", str(tmp_path / "o")]),
                     "No space left on device")
    monkeypatch.setattr(recorder.Recorder, "_summary", real)


def test_calibrate_into_a_read_only_folder(tmp_path, monkeypatch):
    """`wtp calibrate --static` whose tool file cannot be created: the write's own message, one line, exit 2."""
    _fail_to_write(monkeypatch, errno.EACCES, "Permission denied")
    one_line_refusal(runner.invoke(app, ["calibrate", "gripper", "--static", "--out", str(tmp_path / "id.toml")]),
                     "id.toml", "Permission denied")


def test_markup_in_a_folder_name_is_printed_not_parsed(tmp_path):
    """A folder named with rich markup ("[/x]", "[bold]"): teach, replay and report print it as it is, exit 0."""
    out = tmp_path / "a[/x]b[bold]"
    for args in (["teach", str(program(tmp_path)), "--out", str(out)], ["replay", str(out)], ["report", str(out)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.stdout, result.stderr, result.exception)
    assert "a[/x]b[bold]" in result.stdout.replace("\n", "")


def test_report_help_shows_expect():
    """`wtp report --help` says "[expect]" (help text is not rich markup)."""
    result = runner.invoke(app, ["report", "--help"], terminal_width=200)
    assert "[expect]" in result.stdout


# --------------------------------------------------------------------------------------------
# One session per folder: names, the re-teach rule, run ids, paths


def test_a_tool_file_named_from_the_working_folder_is_found_from_any_other(tmp_path, monkeypatch):
    """A program naming its tool file relative to the working folder, taught there: replay and report run
    from another folder (program.json and teach.mcap keep the tool file's absolute path)."""
    teach_dir, elsewhere = tmp_path / "bench", tmp_path / "elsewhere"
    teach_dir.mkdir()
    elsewhere.mkdir()
    shutil.copy(Path(__file__).parent.parent / "tools" / "hollow_cylinder.toml", teach_dir / "my_tool.toml")
    program(teach_dir, extra="").write_text(TINY.format(name="tiny", extra="", duration=0.4).replace(
        'tool = "hollow_cylinder"', 'tool = "my_tool.toml"'))
    monkeypatch.chdir(teach_dir)
    result = runner.invoke(app, ["teach", "tiny.toml", "--out", "run"])
    assert result.exit_code == 0, result.output
    assert json.loads((teach_dir / "run" / "program.json").read_text())["tool"]["file"] == str(
        (teach_dir / "my_tool.toml").resolve())
    monkeypatch.chdir(elsewhere)
    for command in ("replay", "report"):
        result = runner.invoke(app, [command, str(teach_dir / "run")])
        assert result.exit_code == 0, (command, result.output)


@pytest.mark.parametrize("name", ["/some/absolute/path", "", "../../x", "a/b", ".hidden", "x" * 65])
def test_a_program_name_must_be_a_plain_name(tmp_path, name):
    """A name that is a path (absolute, empty, ../, with a slash) is refused at load: nothing is written anywhere."""
    source = program(tmp_path, name=name, file="p.toml")
    one_line_refusal(runner.invoke(app, ["teach", str(source)]), "name", "plain name")
    assert not (tmp_path / "x").exists() and not os.path.exists("runs/" + name) or name == ""


def test_batch_refuses_two_programs_of_one_name_before_running(tmp_path):
    """Two program files both named "twin", and a bare shipped name given twice: refused before anything runs."""
    a, b = program(tmp_path, name="twin", file="a.toml"), program(tmp_path, name="twin", file="b.toml")
    out = tmp_path / "runs"
    one_line_refusal(runner.invoke(app, ["batch", str(a), str(b), "--out", str(out)]), "a.toml", "b.toml", "twin")
    one_line_refusal(runner.invoke(app, ["batch", "hold_still", "hold_still", "--out", str(out)]), "hold_still")
    assert not out.exists()


def test_reteach_with_force_replaces_the_whole_session(session, tmp_path):
    """`teach --force` into a replayed and reported session removes its replay, trajectory and report; the new
    session has a new run id, and report reads it (tracking: no replay yet)."""
    assert runner.invoke(app, ["report", str(session)]).exit_code == 0
    old = json.loads((session / "program.json").read_text())["run_id"]
    result = runner.invoke(app, ["teach", str(program(tmp_path)), "--out", str(session), "--force"])
    assert result.exit_code == 0, result.stderr
    for name in ("replay.mcap", "trajectory.json", "report.json", "report.html"):
        assert not (session / name).exists(), name
    assert not list((session / "plots").glob("*.png"))
    assert json.loads((session / "program.json").read_text())["run_id"] != old
    assert runner.invoke(app, ["report", str(session)]).exit_code == 0


@pytest.fixture(scope="module")
def other_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("other")
    out = root / "session"
    assert runner.invoke(app, ["teach", str(program(root)), "--out", str(out)]).exit_code == 0
    assert runner.invoke(app, ["replay", str(out)]).exit_code == 0
    return out


@pytest.mark.parametrize("mixed, commands, names", [
    ("program.json", ("replay", "report"), ("teach.mcap", "program.json")),
    ("teach.json", ("replay", "report"), ("teach.mcap", "teach.json")),
    ("trajectory.json", ("report",), ("trajectory.json",)),
    ("replay.mcap", ("report",), ("replay.mcap",)),
])
def test_a_set_of_files_from_two_runs_is_refused(session, other_session, mixed, commands, names):
    """One file of another session (same program, same poses) among a session's files: replay and report refuse
    in one line naming the two files whose run ids differ."""
    shutil.copy(other_session / mixed, session / mixed)
    for command in commands:
        line = one_line_refusal(runner.invoke(app, [command, str(session)]), "different runs")
        for name in names:
            assert name in line


def test_planted_links_on_the_part_names_are_not_followed(session, tmp_path):
    """A symbolic link planted on replay.mcap.part and on teach.mcap.part: replay and teach --force write their
    own files, the links' target is untouched."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (session / "replay.mcap.part").symlink_to(victim)
    assert runner.invoke(app, ["replay", str(session)]).exit_code == 0
    (session / "teach.mcap.part").symlink_to(victim)
    one_line_refusal(runner.invoke(app, ["teach", str(program(tmp_path)), "--out", str(session)]), "interrupted")
    assert runner.invoke(app, ["teach", str(program(tmp_path)), "--out", str(session), "--force"]).exit_code == 0
    assert victim.read_text() == "precious\n"
    assert not (session / "teach.mcap").is_symlink() and not (session / "replay.mcap.part").exists()


def test_the_recorder_creates_its_part_file_exclusively(tmp_path):
    """Recorder refuses an existing NAME.part (a link or a file) instead of writing through it."""
    from wtp.errors import RecordingError
    from wtp.recording.writer import Recorder

    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (tmp_path / "x.mcap.part").symlink_to(victim)
    with pytest.raises(RecordingError, match="exists"):
        Recorder(tmp_path / "x.mcap")
    assert victim.read_text() == "precious\n"


# --------------------------------------------------------------------------------------------
# Smaller


def test_a_check_over_too_few_samples_fails(session, tmp_path):
    """program.json cut to one pose: a 0 s replay, one tracking sample; `report --check` on tracking bounds exits
    1 saying the figure was measured over too few samples (it passed every threshold before)."""
    data = json.loads((session / "program.json").read_text())
    data["poses"] = data["poses"][:1]
    (session / "program.json").write_text(json.dumps(data))
    assert runner.invoke(app, ["replay", str(session)]).exit_code == 0
    checks = program(tmp_path, name="checks", extra='[expect]\n"tracking.position_rms_mm" = { max = 2.0 }')
    result = runner.invoke(app, ["report", str(session), "--check", "--program", str(checks)])
    assert result.exit_code == 1, (result.stdout, result.stderr)
    assert "too few" in result.stdout


def test_report_check_works_from_another_folder(tmp_path, monkeypatch):
    """Teach with a relative program path in one folder, `report --check` from another: the program is found."""
    here, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    here.mkdir(), elsewhere.mkdir()
    program(here, extra='[expect]\n"teach.duration_s" = { min = 0.1 }')
    monkeypatch.chdir(here)
    assert runner.invoke(app, ["teach", "tiny.toml", "--out", "out"]).exit_code == 0
    monkeypatch.chdir(elsewhere)
    result = runner.invoke(app, ["report", "../here/out", "--check"])
    assert result.exit_code == 0, (result.stdout, result.stderr)
    assert "all 1 thresholds" in result.stdout


def test_numeric_keys_are_the_reports_numbers(session):
    """NUMERIC_KEYS (what [expect] may name) holds every number of a real report.json, and nothing else."""
    from wtp.report.checks import NUMERIC_KEYS, TEXT_KEYS

    assert runner.invoke(app, ["report", str(session)]).exit_code == 0
    report = json.loads((session / "report.json").read_text())

    def leaves(value, prefix="", texts=False):
        if isinstance(value, dict):
            for key, item in value.items():
                yield from leaves(item, f"{prefix}.{key}" if prefix else key, texts)
        elif not texts and ((isinstance(value, (int, float)) and not isinstance(value, bool)) or value is None):
            yield prefix
        elif texts and (isinstance(value, (str, bool)) or (isinstance(value, list) and value and all(
                v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value))):
            yield prefix

    found = {key for key in leaves(report) if "." in key and not key.startswith(("definitions", "video"))}
    found |= {key for key in NUMERIC_KEYS if key.startswith("teach.") and key[6:] in report["teach"]}
    assert found - NUMERIC_KEYS == set()
    assert {k for k in NUMERIC_KEYS if not k.startswith(("tracking.", "replay."))} - found == set()
    # and what a study's figures may name besides (the text, flags and lists of numbers)
    texts = {key for key in leaves(report, texts=True) if not key.startswith(("definitions", "video", "notes"))}
    assert texts - {"format", "wtp_version"} == TEXT_KEYS


def test_keyboard_operator_shows_its_key_table_in_a_terminal(tmp_path):
    """What a person at the terminal sees (a pty): the key table itself, not a code constant's name."""
    import pty
    import select
    import subprocess
    import sys
    import time

    master, slave = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "wtp.cli", "teach", "hold_still", "--operator", "keyboard",
                                "--out", str(tmp_path / "o")], stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    screen, deadline = b"", time.time() + 120
    try:
        while time.time() < deadline and b"TCP" not in screen:
            if select.select([master], [], [], 0.1)[0]:
                try:
                    screen += os.read(master, 4096)
                except OSError:
                    break
        os.write(master, b"q")
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
        os.close(master)
    text = screen.decode(errors="replace")
    for line in ("w / s   +x / -x", "i / k   about +x / -x", "r / f   +z / -z", "mark this pose", "q or Esc"):
        assert line in text, text[-1500:]
    assert "PRESS_S" not in text
