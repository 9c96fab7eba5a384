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
