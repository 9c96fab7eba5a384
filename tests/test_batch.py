"""wtp batch: a scenario that cannot meet its thresholds fails the batch and shows in the JUnit XML."""

import xml.etree.ElementTree as ET

import pytest

from typer.testing import CliRunner

from wtp.cli.app import app

runner = CliRunner()

SHORT_HOLD = """format = 1
name = "{name}"
description = "a short hands-off hold"
tool = "hollow_cylinder"
seed = 2

[[steps]]
action = "release"
duration_s = 1.0

[expect]
"teach.hold_drift_mm" = {{ max = {bound} }}
"""


def test_an_impossible_scenario_fails_the_batch_and_the_junit_report(tmp_path):
    """Two scenarios, one asking for a drift below zero: exit code 1, a <failure> for it, a pass for the other."""
    possible, impossible = tmp_path / "possible.toml", tmp_path / "impossible.toml"
    possible.write_text(SHORT_HOLD.format(name="possible", bound=1.0))
    impossible.write_text(SHORT_HOLD.format(name="impossible", bound=-1.0))
    junit = tmp_path / "batch.xml"
    result = runner.invoke(app, ["batch", str(possible), str(impossible), "--jobs", "2",
                                 "--junit", str(junit), "--out", str(tmp_path / "runs")])
    assert result.exit_code == 1, result.output
    assert "impossible" in result.output and "teach.hold_drift_mm" in result.output
    suite = ET.parse(junit).getroot()
    cases = {case.get("name"): case for case in suite.iter("testcase")}
    assert cases["impossible"].find("failure") is not None
    assert "teach.hold_drift_mm" in cases["impossible"].find("failure").text
    assert cases["possible"].find("failure") is None and cases["possible"].find("error") is None
    assert suite.get("tests") == "2" and suite.get("failures") == "1"
    assert (tmp_path / "runs" / "possible" / "report.json").is_file()


def test_a_missing_program_is_a_clear_error(tmp_path):
    """A program path that does not exist: exit code 2 naming it."""
    result = runner.invoke(app, ["batch", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "runs")])
    assert result.exit_code == 2
    assert "nope.toml" in result.output


def test_an_out_that_is_a_file_is_refused_before_the_header(tmp_path):
    """The header ("batch: 1 scenario, ...") came first, then the refusal: two lines for one bad option."""
    (tmp_path / "a_file").write_text("")
    result = runner.invoke(app, ["batch", "hold_still", "--out", str(tmp_path / "a_file")])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [f"wtp: --out {tmp_path / 'a_file'}: exists and is not a folder"]


@pytest.mark.parametrize("bad, words", [
    ("format = 1\nname = \"typo\"\ntool = \"hollow_cylinder\"\n[[steps]]\naction = \"relase\"\nduration_s = 0.1\n",
     ["steps[0].action", "unknown action"]),
    ("format = 1\nname = \"unknown_key\"\ntool = \"hollow_cylinder\"\n[expect]\n\"teach.no_such_figure\" = "
     "{max = 1.0}\n[[steps]]\naction = \"release\"\nduration_s = 0.1\n", ["teach.no_such_figure"]),
    ("root:x:0:0:root:/root:/bin/bash\n", ["TOML syntax error"]),
    ("format = 1\nname = \"no_tool\"\ntool = \"no_such_tool\"\n[[steps]]\naction = \"release\"\nduration_s = 0.1\n",
     ["tool", "no tool named 'no_such_tool'"]),  # ran the others first, then a failed row, exit 1
])
def test_a_program_that_does_not_load_stops_the_batch_before_anything_runs(tmp_path, bad, words):
    """It was a failed row (exit 1) after the others had run, its JUnit text a Python traceback for some: now one
    line naming the file and the key, exit 2, no folder made."""
    good = tmp_path / "good.toml"
    good.write_text(SHORT_HOLD.format(name="good", bound=1.0))
    broken = tmp_path / "broken.toml"
    broken.write_text(bad)
    result = runner.invoke(app, ["batch", str(good), str(broken), "--out", str(tmp_path / "runs"),
                                 "--junit", str(tmp_path / "runs" / "junit.xml")])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert str(broken) in lines[0] and all(word in lines[0] for word in words), lines[0]
    assert not (tmp_path / "runs").exists()


def test_a_scenario_without_a_result_is_named_by_its_program_not_its_file(tmp_path):
    """Not started (the batch was stopped) or its worker died: the row and its folder were the file's stem
    ("prog"), where every other row, and the folder a run makes, is the program's `name`."""
    from wtp.batch.runner import _interrupted

    path = tmp_path / "prog.toml"
    path.write_text('format = 1\nname = "t_probe"\ntool = "hollow_cylinder"\n[[steps]]\naction = "hold"\n'
                    'duration_s = 0.1\n')
    result = _interrupted(str(path), str(tmp_path / "runs"), 0.0, "not started")
    assert result.name == "t_probe" and result.out_dir == str(tmp_path / "runs" / "t_probe")
    path.write_text("not toml")  # edited meanwhile: the stem, as before
    assert _interrupted(str(path), str(tmp_path / "runs"), 0.0, "not started").name == "prog"


@pytest.mark.parametrize("nohup", [False, True])
def test_a_batch_worker_under_nohup_keeps_sighup_ignored(nohup):
    """`nohup wtp batch`: the workers set SIGHUP to its default, and a hang-up killed every scenario (probe 6:
    "FAILED ... the worker process ended without a result (killed by SIGHUP)"). A worker under nohup ignores it;
    otherwise it ends on it, with the batch."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import signal
        if {nohup}:
            signal.signal(signal.SIGHUP, signal.SIG_IGN)
        import wtp.batch.runner as runner
        runner.die_with_parent = lambda: None
        runner.run_scenario = lambda program, out_root: signal.getsignal(signal.SIGHUP)
        class Connection:
            def send(self, value):
                print("ignored" if value is signal.SIG_IGN else "default" if value is signal.SIG_DFL else value)
            def close(self):
                pass
        runner._worker_main("p.toml", "out", Connection())
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ("ignored" if nohup else "default")
