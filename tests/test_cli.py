"""The command line: help lists every command, unbuilt commands refuse honestly, help is fast."""

import subprocess
import sys

from typer.testing import CliRunner

from wtp.cli.app import app

runner = CliRunner()


def test_help_lists_every_command():
    """`wtp --help` lists teach, replay, report, batch and demo."""
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("teach", "replay", "report", "batch", "demo"):
        assert command in result.output


def test_help_is_fast_because_heavy_imports_are_lazy():
    """`wtp --help` in a fresh interpreter imports neither mujoco, pinocchio nor toppra."""
    code = "import sys; from wtp.cli.app import app; print(sorted(m for m in ('mujoco', 'pinocchio', 'toppra') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_an_entry_script_of_an_earlier_install_still_runs_the_command():
    """The console script is `wtp.cli:main`; an editable install made before that keeps a script that does
    `from wtp.cli import app; app()`, which must still run the command (not fail on the submodule's name)."""
    code = "import sys; from wtp.cli import app; sys.argv = ['wtp', '--help']; sys.exit(app())"
    old = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert old.returncode == 0 and "teach" in old.stdout, old.stderr
    code = "import sys; from wtp.cli import main; sys.argv = ['wtp', '--help']; main()"
    new = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert new.returncode == 0 and new.stdout == old.stdout, new.stderr


def test_demo_runs_teach_replay_report(tmp_path):
    """`wtp demo` teaches pick_and_place, replays it, reports, and prints the path of report.html."""
    result = runner.invoke(app, ["demo", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for name in ("teach.mcap", "program.json", "replay.mcap", "trajectory.json", "report.json", "report.html"):
        assert (tmp_path / name).is_file(), name
    assert "report.html" in result.output


def _wtp(*args):
    """The console script as a user runs it (CliRunner calls the click command, not `wtp.cli.main`)."""
    return subprocess.run([sys.executable, "-m", "wtp.cli", *args], capture_output=True, text=True, timeout=60)


def test_a_wrong_option_or_argument_is_one_line_and_exit_2(tmp_path):
    """click's usage errors were three lines (Usage, Try, Error); every other bad input is one line, exit 2.
    Nothing runs: the --out folder stays unmade."""
    out = str(tmp_path / "out")
    cases = {("batch", "hold_still", "--jobs", "abc", "--out", out): ("batch:", "--jobs"),
             ("teach",): ("teach:", "PROGRAM"),
             ("tech",): ("cli:", "No such command 'tech'"),
             ("teach", "hold_still", "--out", out, "--compensation", "bogus"): ("teach:", "'bogus'"),
             ("replay", out, "--speed", "x"): ("replay:", "--speed"),
             ("report", out, "--check", "--program"): ("--program",)}
    for args, words in cases.items():
        result = _wtp(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert result.stdout == "" and len(result.stderr.strip().splitlines()) == 1, (args, result.stderr)
        assert all(word in result.stderr for word in words), (args, result.stderr)
        assert "--help" in result.stderr
    assert not (tmp_path / "out").exists()


def test_version_help_and_no_arguments():
    from wtp import __version__

    version = _wtp("--version")
    assert version.returncode == 0 and version.stdout == f"wtp {__version__}\n"
    bare = _wtp()  # the help, as click gives it, exit 2
    assert bare.returncode == 2 and "Usage: " in bare.stdout + bare.stderr and "teach" in bare.stdout + bare.stderr
    assert _wtp("teach", "--help").returncode == 0


def _wtp_to(args, **streams):
    """`wtp ARGS` with its standard streams as given (bytes)."""
    return subprocess.run([sys.executable, "-m", "wtp.cli", *args], timeout=120, **streams)


def test_a_closed_or_full_standard_output_is_said_in_one_line(tmp_path):
    """stdout a pipe whose reader is gone: --version, --help and urdf exited 1, silently (a script reads
    "fell short"); stdout /dev/full: an OSError traceback. As `wtp report` does: a closed pipe is said once and
    the command ends as it would (0, the file written); a full device is one line, exit 2."""
    import os

    for args in (["--version"], ["--help"], ["urdf", "--out", str(tmp_path / "cell.urdf")]):
        read, write = os.pipe()
        os.close(read)
        try:
            result = _wtp_to(args, stdout=write, stderr=subprocess.PIPE, text=True)
        finally:
            os.close(write)
        assert (result.returncode, result.stderr) == (
            0, "wtp: standard output was closed (broken pipe); carrying on without printing\n"), args
        with open("/dev/full", "w") as full:
            result = _wtp_to(args, stdout=full, stderr=subprocess.PIPE, text=True)
        assert result.returncode == 2 and result.stderr.count("\n") == 1, (args, result.stderr)
        assert "No space left on device" in result.stderr and "Traceback" not in result.stderr, args
    assert (tmp_path / "cell.urdf").is_file()


def test_bad_input_exits_2_when_standard_error_is_closed_or_full(tmp_path):
    """`wtp teach nonexist.toml 2>&-` (or 2>/dev/full) exited 1: the message failed, and the exit code with it."""
    import os

    result = _wtp_to(["teach", str(tmp_path / "nonexist.toml")], stdout=subprocess.PIPE, preexec_fn=lambda: os.close(2))
    assert (result.returncode, result.stdout) == (2, b"")
    with open("/dev/full", "w") as full:
        result = _wtp_to(["teach", str(tmp_path / "nonexist.toml")], stdout=subprocess.PIPE, stderr=full)
    assert (result.returncode, result.stdout) == (2, b"")
