"""A signal outside a session (while teach loads and compiles, during a report, while a file is written)
ends the command with one line saying what was interrupted and what was written, exit 128 + the signal's
number, and leaves nothing half written.

Before, SIGTERM ended the process with nothing said and Ctrl-C gave click's "Aborted!" with exit 1.
The signal is sent by the child itself at a chosen point (a patched step), so the test does not race
the interpreter's start-up.
"""

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wtp.cli.app import app

runner = CliRunner()
QUICK = 'format = 1\nname = "quick"\ntool = "hollow_cylinder"\n[[steps]]\naction = "release"\nduration_s = 0.2\n'


def _listing(folder):
    """relative path -> sha256 of every file under folder but the lock."""
    out = {}
    for d, _, files in os.walk(folder):
        for f in files:
            if f != ".wtp.lock":
                path = os.path.join(d, f)
                out[os.path.relpath(path, folder)] = hashlib.sha256(open(path, "rb").read()).hexdigest()
    return out


def _run_signalled(args, patch: str, signum: int, cwd):
    """`wtp ARGS` in a child whose `patch` ("module:attribute" or "module:Class.attribute") sends itself
    `signum` when called, then does what it did."""
    module_name, attribute = patch.split(":")
    owner_path, name = attribute.rpartition(".")[0], attribute.rpartition(".")[2]
    code = textwrap.dedent(f"""
        import importlib, os, sys
        module = importlib.import_module({module_name!r})
        if {owner_path!r}:
            module = getattr(module, {owner_path!r})
        real = getattr(module, {name!r})
        def signalled(*args, **kwargs):
            os.kill(os.getpid(), {int(signum)})
            return real(*args, **kwargs)
        setattr(module, {name!r}, signalled)
        from wtp.cli.app import app
        sys.argv = ["wtp"] + {list(map(str, args))!r}
        app()
    """)
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300)


def _one_line(result, signum, *words):
    lines = [line for line in result.stderr.splitlines() if not line.startswith("wtp: compiling")]
    assert result.returncode == 128 + signum, result.stderr
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    root = tmp_path_factory.mktemp("signals")
    (root / "quick.toml").write_text(QUICK)
    folder = root / "run"
    for args in (["teach", str(root / "quick.toml"), "--out", str(folder)], ["replay", str(folder)],
                 ["report", str(folder)]):
        assert runner.invoke(app, args).exit_code == 0
    return folder


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_while_teach_loads_says_nothing_was_taught(tmp_path, signum):
    (tmp_path / "quick.toml").write_text(QUICK)
    result = _run_signalled(["teach", "quick.toml", "--out", "out"], "wtp.teach.session:TeachSession.__init__",
                            signum, tmp_path)
    _one_line(result, signum, "teach interrupted", "nothing was taught")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("out", [["--out", "mine"], []])
def test_a_signal_while_teach_prints_its_summary_names_the_session_it_wrote(tmp_path, out):
    """After the session, while its summary prints: the line names the session's files as written whole, in the
    folder given or in the default runs/NAME (it said "nothing was taught" for the default)."""
    (tmp_path / "quick.toml").write_text(QUICK)
    result = _run_signalled(["teach", "quick.toml", *out], "wtp.cli.teach:print_summary", signal.SIGTERM, tmp_path)
    folder = tmp_path / (out[1] if out else "runs/quick")
    line = _one_line(result, signal.SIGTERM, "teach interrupted", "written whole")
    for name in ("teach.mcap", "program.json", "teach.json"):
        assert str(Path(out[1] if out else "runs/quick") / name) in line and (folder / name).is_file()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_command_starts_gives_one_line(tmp_path, signum):
    """While `wtp` imports typer and its commands (0.1-0.3 s after it starts): one line and 128 + the signal's
    number. Ctrl-C there was a KeyboardInterrupt traceback and SIGTERM a silent end. The signal is sent when
    typer is imported, by an import hook of the child."""
    (tmp_path / "quick.toml").write_text(QUICK)
    code = textwrap.dedent(f"""
        import importlib.abc, os, sys
        class SignalAtTyper(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == "typer":
                    os.kill(os.getpid(), {int(signum)})
                return None
        sys.meta_path.insert(0, SignalAtTyper())
        sys.argv = ["wtp", "teach", "quick.toml", "--out", "out"]
        from wtp.cli import main
        main()
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    _one_line(result, signum, "interrupted", "while starting", "nothing was done")
    assert not (tmp_path / "out").exists()


def test_a_command_gets_a_handler_of_its_own_when_it_starts(tmp_path):
    """The start-up handlers last until a command's body begins (`command_started`, in every command's
    `_one_line_errors`): there the signals get the handler that says the command stopped where it was (it had
    Python's own, so a signal between a command's handling and its end was the default's silent exit)."""
    code = textwrap.dedent(f"""
        import atexit, signal, sys
        import wtp.cli as cli
        import wtp.cli.startup as startup
        seen = []
        real = startup.command_started
        def watched():
            seen.append(signal.getsignal(signal.SIGINT).__name__)
            real()
            seen.append(signal.getsignal(signal.SIGINT).__name__)
        startup.command_started = watched
        sys.argv = ["wtp", "urdf", "--out", {str(tmp_path / "cell.urdf")!r}]
        atexit.register(lambda: print(*seen))  # the process ends itself after the atexit hooks (wtp.cli.app._exit)
        cli.main()
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-2:] == ["_end", "_end_running"], result.stdout
    assert (tmp_path / "cell.urdf").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_report_keeps_the_earlier_report_whole(reported, signum):
    """Before the report's files are written: the earlier ones stay, byte for byte; no temporary file."""
    before = _listing(reported)
    result = _run_signalled(["report", str(reported)], "wtp.report.build:write_all_atomic", signum, reported.parent)
    _one_line(result, signum, "report interrupted", "nothing was written")
    assert _listing(reported) == before


def test_a_signal_while_the_report_is_renamed_into_place_waits_for_the_whole_set(reported):
    """A signal inside the write of the set (between temporary files and renames) is delivered once all are
    renamed: the line says they were written whole, and no temporary file is left."""
    before = _listing(reported)
    result = _run_signalled(["report", str(reported)], "wtp.files:_write_all_atomic", signal.SIGTERM,
                            reported.parent)
    line = _one_line(result, signal.SIGTERM, "report interrupted", "written whole")
    assert "report.json" in line
    after = _listing(reported)
    assert set(after) == set(before) and not [f for f in after if f.endswith(".part")]
    assert after["report.json"] != before["report.json"]  # the new report, whole (its run id, its time)


def test_a_signal_while_recover_writes_waits_for_the_whole_session(tmp_path):
    """recover writes program.json and teach.json and renames teach.mcap.part with the signals held: a SIGTERM
    at the first write ends the command once all three are in place (the line names them), with no .part left,
    and the session replays."""
    (tmp_path / "quick.toml").write_text(QUICK)
    folder = tmp_path / "run"
    assert runner.invoke(app, ["teach", str(tmp_path / "quick.toml"), "--out", str(folder)]).exit_code == 0
    (folder / "program.json").unlink()
    (folder / "teach.json").unlink()
    (folder / "teach.mcap").rename(folder / "teach.mcap.part")  # what a killed session leaves (its chunks whole)
    result = _run_signalled(["recover", str(folder)], "wtp.teach.program:write_program", signal.SIGTERM, tmp_path)
    line = _one_line(result, signal.SIGTERM, "recover interrupted", "written whole")
    for name in ("teach.mcap", "program.json", "teach.json"):
        assert name in line and (folder / name).is_file()
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".part")]
    assert runner.invoke(app, ["replay", str(folder)]).exit_code == 0


@pytest.mark.parametrize("command, patch, words", [
    # at urdf's last line (it printed after its own handling, and the default handler ended it silently: 143)
    (["urdf", "--out", "cell.urdf"], "wtp.console:echo", ["urdf interrupted (SIGTERM)", "had been written whole"]),
    (["urdf", "--out", "cell.urdf"], "wtp.cli.urdf:run_urdf", ["urdf interrupted (SIGTERM)", "nothing was written"]),
    (["demo", "--out", "dm"], "wtp.cli.demo:run_demo", ["demo interrupted (SIGTERM)", "nothing was written"]),
])
def test_no_moment_of_a_command_ends_it_silently(tmp_path, command, patch, words):
    """The probe's silent exits: a signal just after replay or report had printed (130/143, nothing said), and
    while urdf or demo loaded. The child sends itself SIGTERM at the patched call, started as the console
    script starts (`wtp.cli.main`)."""
    module_name, name = patch.split(":")
    code = textwrap.dedent(f"""
        import importlib, os, signal, sys
        module = importlib.import_module({module_name!r})
        real = getattr(module, {name!r})
        def signalled(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGTERM)
            return real(*args, **kwargs)
        setattr(module, {name!r}, signalled)
        sys.argv = ["wtp"] + {command!r}
        from wtp.cli import main
        main()
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    _one_line(result, signal.SIGTERM, *words)


def test_a_signal_while_the_interpreter_exits_after_a_command_says_so(tmp_path):
    """After a command has ended, the interpreter's shutdown (threads, numba's and MuJoCo's teardown) takes a
    moment: a SIGTERM then was the default handler's silent end (the probe's teach at 4.8 s); now one line
    and 143. The signal is sent from an atexit hook, i.e. during the shutdown."""
    code = textwrap.dedent(f"""
        import atexit, os, signal, sys, time
        atexit.register(lambda: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(5)))
        from wtp.cli.app import app
        sys.argv = ["wtp", "urdf", "--out", {str(tmp_path / "cell.urdf")!r}]
        app()
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    _one_line(result, signal.SIGTERM, "SIGTERM while exiting", "the command had ended")
    assert (tmp_path / "cell.urdf").exists()


def test_a_signal_during_calibrate_says_nothing_was_written(tmp_path):
    """calibrate was ended silently by SIGTERM (the excitation takes tens of seconds): now one line."""
    result = _run_signalled(["calibrate", "gripper", "--out", "id.toml", "--duration", "4"],
                            "wtp.calibration.session:_check_true_mass", signal.SIGTERM, tmp_path)
    _one_line(result, signal.SIGTERM, "calibrate interrupted", "nothing was written")
    assert not (tmp_path / "id.toml").exists()


def test_ctrl_c_ignored_at_start_is_still_taken_and_nohup_keeps_sighup_ignored(tmp_path):
    """A background job of a script starts with SIGINT ignored: a `kill -INT` while it started was lost (the
    start-up kept SIG_IGN, the command then took SIGINT: it ran to its end, exit 0). Now one line, 130, at any
    moment, as the README says. Under nohup (SIGHUP ignored at start) a SIGHUP in the middle of a session used to
    end it as interrupted (129): every handler took SIGHUP. Now the session runs to its end."""
    (tmp_path / "quick.toml").write_text(QUICK)
    starting = textwrap.dedent("""
        import importlib.abc, os, signal, sys
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        class SignalAtTyper(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == "typer":
                    os.kill(os.getpid(), signal.SIGINT)
                return None
        sys.meta_path.insert(0, SignalAtTyper())
        sys.argv = ["wtp", "teach", "quick.toml", "--out", "out"]
        from wtp.cli import main
        main()
    """)
    result = subprocess.run([sys.executable, "-c", starting], cwd=tmp_path, capture_output=True, text=True,
                            timeout=120)
    _one_line(result, signal.SIGINT, "interrupted", "while starting", "nothing was done")
    assert not (tmp_path / "out").exists()
    nohup = textwrap.dedent("""
        import os, signal, sys
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        from wtp.recording.writer import Recorder
        record_row = Recorder.record_row
        sent = []
        def record_then_hang_up(self, *args, **kwargs):  # the terminal closes in the middle of the session
            if not sent:
                sent.append(os.kill(os.getpid(), signal.SIGHUP))
            return record_row(self, *args, **kwargs)
        Recorder.record_row = record_then_hang_up
        sys.argv = ["wtp", "teach", "quick.toml", "--out", "out"]
        from wtp.cli import main
        main()
    """)
    result = subprocess.run([sys.executable, "-c", nohup], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    import json
    assert json.loads((tmp_path / "out" / "teach.json").read_text())["ended_by"] == "script"
