"""wtp sweep: study files, cases shipped as text, local vs dask engine, resume after a kill, bad input.

The studies here run a tiny program (~1 s taught) so that the whole file stays well under a minute.
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.errors import ConfigError
from wtp.model.tool import load_tool, tool_from_dict
from wtp.sweep.results import read_table
from wtp.sweep.study import load_study, shipped_studies
from wtp.teach.scenario import scenario_from_dict

runner = CliRunner()

TINY = """format = 1
name = "tiny"
description = "a short push and a hands-off rest"
tool = "hollow_cylinder"
seed = 3

[teach]
settle_s = 0.3

[[steps]]
action = "move"
offset_m = [0.0, 0.06, 0.0]
duration_s = 0.4

[[steps]]
action = "release"
duration_s = 0.4
"""

FIGURES = ["compensation.force_error_rms_N", "teach.peak_tcp_speed_m_s", "compensation.force_error_axis_rms_N",
           "teach.ended_by", "tracking.position_rms_mm"]
DETERMINISTIC = ["case", "index", "teach.compensation", "seed", *FIGURES, "status", "error", "ended_by"]


def write_study(folder: Path, axes: str, extra: str = "", name: str = "small", program: str = "tiny.toml") -> Path:
    (folder / "tiny.toml").write_text(TINY)
    study = folder / f"{name}.toml"
    study.write_text(f'format = 1\nname = "{name}"\nprogram = "{program}"\nfigures = {json.dumps(FIGURES)}\n'
                     f'{extra}\n[axes]\n{axes}\n')
    return study


SIX = '"teach.compensation" = ["tare", "static", "full"]\nseed = [1, 2]'


# --------------------------------------------------------------------------------------------
# The study file
# --------------------------------------------------------------------------------------------

def test_a_grid_is_every_combination_and_each_case_is_a_program_with_its_values(tmp_path):
    """A 3 x 2 grid: six cases, each a valid program with its values written in and no path of this machine."""
    study = load_study(write_study(tmp_path, SIX))
    assert len(study.cases) == 6 and len({c.id for c in study.cases}) == 6
    for case in study.cases:
        program = tomllib.loads(case.spec["program_text"])
        assert program["teach"]["compensation"] == case.values["teach.compensation"]
        assert program["seed"] == case.values["seed"] == case.seed
        assert program["tool"] == "tool.toml"  # no path of this machine: the tool travels as text
        assert str(tmp_path) not in case.spec["program_text"] and str(tmp_path) not in case.spec["tool_text"]
        scenario_from_dict(program, Path("program.toml"))
    assert load_study(write_study(tmp_path, SIX)).cases == study.cases  # the same file, the same ids


def test_tool_axes_edit_the_shipped_tool_text(tmp_path):
    """Random mass scales and COM offsets: the case's tool is the base tool so scaled and moved."""
    rng = np.random.default_rng(7)
    base = load_tool("gripper")
    scales = [float(f"{s:.6g}") for s in rng.uniform(0.2, 3.5, 3)]
    offsets = [[float(f"{x:.4g}") for x in rng.uniform(-0.05, 0.05, 3)] for _ in range(2)]
    study = load_study(write_study(tmp_path, f'tool = ["gripper"]\n"tool.mass_scale" = {scales}\n'
                                             f'"tool.com_offset_m" = {offsets}'))
    assert len(study.cases) == 6
    for case in study.cases:
        tool = tool_from_dict(tomllib.loads(case.spec["tool_text"]), "tool.toml")
        scale, offset = case.values["tool.mass_scale"], np.array(case.values["tool.com_offset_m"])
        assert tool.mass_kg == pytest.approx(base.mass_kg * scale, rel=1e-12)
        np.testing.assert_allclose(tool.inertia_com_kgm2, base.inertia_com_kgm2 * scale, rtol=1e-12)
        np.testing.assert_allclose(tool.com_sensor_m, base.com_sensor_m + base.mount_rotation @ offset, atol=1e-12)
        assert tool.uncertainty.mass_kg == pytest.approx(base.uncertainty.mass_kg * scale, rel=1e-12)


def test_a_random_sample_is_drawn_from_its_seed(tmp_path):
    """The same seed draws the same cases, another seed others, all within the ranges and written in."""
    axes = '"admittance.mass_scale" = { min = 0.5, max = 8.0, log = true }\nseed = { min = 0, max = 1000 }'
    first = load_study(write_study(tmp_path, axes, '[sample]\nkind = "random"\nn = 12\nseed = 4\n'))
    again = load_study(write_study(tmp_path, axes, '[sample]\nkind = "random"\nn = 12\nseed = 4\n'))
    other = load_study(write_study(tmp_path, axes, '[sample]\nkind = "random"\nn = 12\nseed = 5\n'))
    assert [c.values for c in first.cases] == [c.values for c in again.cases]
    assert [c.values for c in first.cases] != [c.values for c in other.cases]
    for case in first.cases:
        assert 0.5 <= case.values["admittance.mass_scale"] <= 8.0 and 0 <= case.seed <= 1000
        mass = tomllib.loads(case.spec["program_text"])["admittance"]["mass"]
        np.testing.assert_allclose(mass, np.array([0.3, 0.3, 0.3, 0.005, 0.005, 0.005])
                                   * case.values["admittance.mass_scale"])


@pytest.mark.parametrize("axes, key, words", [
    ('"teach.flavour" = ["x"]', "axes.teach.flavour", "unknown key"),          # not a key of the program format
    ('bogus = [1]', "axes.bogus", "unknown axis"),
    ('"steps.x" = [1]', "axes.steps.x", "unknown axis"),
    ('seed = [1.5]', "axes.seed[0]", "non-negative integer"),
    ('"teach.compensation" = ["full", 3]', "axes.teach.compensation", "expected a string"),
    ('"admittance.mass" = [[0.3, 0.3]]', "axes.admittance.mass", "6 finite numbers"),
    ('"hand.force_max_N" = [500.0]', "axes.hand.force_max_N", "(0, 200]"),   # the program refuses the value
    ('"tool.mass_scale" = [-1.0]', "axes.tool.mass_scale[0]", "positive"),
    ('tool = ["no_such_tool"]', "axes.tool", "no_such_tool"),
    ('"replay.timing" = ["fast"]', "axes.replay.timing", "toppra"),
    ('seed = []', "axes.seed", "non-empty"),
    ('"teach.compensation" = [1979-05-27]', "axes.teach.compensation[0]", "finite numbers"),
    ('"sensor.noise_scale" = [nan]', "axes.sensor.noise_scale[0]", "finite numbers"),
    ('seed = { min = 0, max = 99999, n = 99999 }', "axes.seed.n", "from 1 to 20000"),
    # a billion values were made before the grid was counted: the process grew until the kernel killed it
    ('seed = { min = 0, max = 1000000000, n = 1000000000 }', "axes.seed.n", "from 1 to 20000"),
    ('seed = { min = 0, max = 999, n = 200 }\n"sensor.noise_scale" = { min = 0.1, max = 1, n = 200 }', "axes",
     "the grid has 40000 cases; at most 20000"),
])
def test_bad_axes_name_the_file_and_key(tmp_path, axes, key, words):
    """Each bad axis is a ConfigError naming the study file, the axis (and value) and what is wrong."""
    path = write_study(tmp_path, axes)
    with pytest.raises(ConfigError) as error:
        load_study(path)
    assert error.value.path == str(path) and error.value.key == key and words in error.value.problem, str(error.value)


def test_a_study_expectation_must_name_a_numeric_figure_it_collects(tmp_path):
    """[expect] on teach.ended_by (a string) or on a figure not collected: ConfigError naming expect.KEY."""
    for expect, words in (('"teach.ended_by" = { max = 1 }', "not a figure of the report"),
                          ('"teach.hold_drift_mm" = { max = 1 }', "not one of the study's figures")):
        path = write_study(tmp_path, SIX, f"[expect]\n{expect}\n")
        with pytest.raises(ConfigError) as error:
            load_study(path)
        assert error.value.key.startswith("expect.") and words in error.value.problem, str(error.value)


def test_the_cli_refuses_bad_input_in_one_line_before_any_case_runs(tmp_path):
    """Bad input on the command line: exit 2, one line with the file and the key, no output folder made."""
    cases = {
        "unknown axis": write_study(tmp_path, 'flavour = ["a"]', name="a1"),
        "wrong type": write_study(tmp_path, '"sensor.noise_scale" = ["loud"]', name="a2"),
        "program cannot take": write_study(tmp_path, '"teach.start_q" = [[0.0, 1.0]]', name="a3"),
        "unknown expect": write_study(tmp_path, SIX, '[expect]\n"teach.nope" = { max = 1 }', name="a4"),
        "bad base program": write_study(tmp_path, SIX, name="a5", program="missing.toml"),
    }
    for what, study in cases.items():
        out = tmp_path / f"out-{study.stem}"
        result = runner.invoke(app, ["sweep", str(study), "--out", str(out)])
        assert result.exit_code == 2, (what, result.output)
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and str(study) in lines[0], lines
        assert any(key in lines[0] for key in ("axes.", "expect.", "program:")), lines
        assert not out.exists(), what  # nothing ran, nothing written


def test_an_unreachable_address_is_one_line_and_exit_2(tmp_path):
    """A scheduler nobody listens at: exit 2 in one line naming the address, within seconds, no case run."""
    study = write_study(tmp_path, SIX)
    out = tmp_path / "out"
    start = time.perf_counter()
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out), "--engine", "dask",
                                 "--address", "tcp://127.0.0.1:9"])
    assert result.exit_code == 2, result.output
    assert result.output.strip().count("\n") == 0 and "--address tcp://127.0.0.1:9" in result.output
    assert time.perf_counter() - start < 30
    assert not list((out / "rows").glob("*.json"))
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out), "--address", "tcp://127.0.0.1:9"])
    assert result.exit_code == 2 and "--address" in result.output  # the local engine joins no cluster


def test_shipped_studies_load_and_stay_out_of_the_batch():
    """The shipped studies load (every case a valid program) and `wtp batch` does not take them for programs."""
    from wtp.batch.runner import default_programs

    studies = shipped_studies()
    assert {p.stem for p in studies} >= {"zoo_compensation", "sensor_noise", "admittance_map"}
    for path in studies:
        study = load_study(path)
        assert study.cases and study.figures
    assert not any("studies" in p.parts for p in default_programs())


def test_an_output_folder_holds_one_study_written_by_one_sweep_at_a_time(tmp_path):
    """A second sweep into a folder being written is refused; so is another study's folder (nothing mixed)."""
    from wtp.errors import WtpError
    from wtp.sweep.results import ResultStore

    study = load_study(write_study(tmp_path, SIX))
    other = load_study(write_study(tmp_path, SIX, name="other"))
    out = tmp_path / "out"
    first = ResultStore(out, study)
    with pytest.raises(WtpError, match=rf"another wtp sweep is writing this folder \(wtp sweep, pid {os.getpid()}\)"):
        ResultStore(out, study)
    first.close()
    ResultStore(out, study).close()  # free again
    with pytest.raises(WtpError, match="holds the results of study 'small'"):
        ResultStore(out, other)


# --------------------------------------------------------------------------------------------
# Running studies
# --------------------------------------------------------------------------------------------

def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: r[k] for k in DETERMINISTIC} for r in rows]


def test_local_and_dask_engines_give_the_same_table(tmp_path):
    """3 x 2 cases: the local engine and a real local dask cluster of two workers give the same rows."""
    pytest.importorskip("distributed", reason="the test extra installs dask.distributed: pip install -e '.[test]'")
    study = write_study(tmp_path, SIX, '[expect]\n"compensation.force_error_rms_N" = { max = 5.0 }\n'
                                       'failed_cases = { max = 0 }\n')
    local, cluster = tmp_path / "local", tmp_path / "dask"
    result = runner.invoke(app, ["sweep", str(study), "--out", str(local), "--jobs", "2", "--figures-only"])
    assert result.exit_code == 0, result.output
    import socket

    # another cluster's on 8787, where this one's HTTP server listened: a three-line warning on the terminal
    with socket.socket() as taken, warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter("always")
        with contextlib.suppress(OSError):
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        result = runner.invoke(app, ["sweep", str(study), "--out", str(cluster), "--jobs", "2", "--engine", "dask",
                                     "--figures-only"])
    assert result.exit_code == 0, result.output
    assert "dask engine, a local cluster, 2 workers" in result.output
    assert not [w for w in warned if "already in use" in str(w.message)], [str(w.message) for w in warned]
    a, b = read_table(local / "results.parquet"), read_table(cluster / "results.parquet")
    assert len(a) == 6 and all(r["status"] == "ok" for r in a), a
    assert _deterministic(a) == _deterministic(b)
    assert sorted({(r["teach.compensation"], r["seed"]) for r in a}) == sorted(
        (m, s) for m in ("tare", "static", "full") for s in (1, 2))
    full = [r["compensation.force_error_rms_N"] for r in a if r["teach.compensation"] == "full"]
    tare = [r["compensation.force_error_rms_N"] for r in a if r["teach.compensation"] == "tare"]
    assert max(full) < min(tare)  # the figures are the session's: full compensation beats a tare alone
    assert (local / "results.csv").read_text().count("\n") == 7
    assert all(r["outputs"] is None for r in a + b)  # --figures-only keeps no case folder
    assert (cluster / "summary.html").is_file() and "the study's [expect] held" in result.output


def test_a_case_run_elsewhere_comes_back_as_its_folder(tmp_path):
    """outputs="pack" (a cluster worker): the case's files zipped, unpacked here with their paths rewritten."""
    from wtp.sweep.case import run_case, unzip_folder

    case = load_study(write_study(tmp_path, '"teach.compensation" = ["full"]')).cases[0]
    row = run_case(case.spec, tuple(FIGURES), outputs="pack")
    assert row["status"] == "ok", row["traceback"]
    assert not Path(row["_outputs_root"]).exists()  # the worker's temporary folder is gone
    folder = tmp_path / "out" / "cases" / case.id
    folder.parent.mkdir(parents=True)
    unzip_folder(row["_outputs_zip"], folder, row["_outputs_root"])
    program = json.loads((folder / "program.json").read_text())
    assert Path(program["tool"]["file"]) == (folder / "inputs" / "tool.toml").resolve()
    assert Path(program["settings"]["program"]) == (folder / "inputs" / "program.toml").resolve()
    report = json.loads((folder / "report.json").read_text())
    assert report["compensation"]["force_error_rms_N"] == row["compensation.force_error_rms_N"]
    assert (folder / "teach.mcap").is_file() and (folder / "report.html").is_file()
    result = runner.invoke(app, ["report", str(folder)])  # the unpacked case is a case like any other
    assert result.exit_code == 0, result.output


def test_a_study_that_falls_short_exits_1(tmp_path):
    """A threshold no case meets: exit 1 naming it."""
    study = write_study(tmp_path, '"teach.compensation" = ["full"]\n"replay.speed" = [1.0]',
                        '[expect]\n"compensation.force_error_rms_N" = { max = 0.001 }\n')
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out), "--figures-only"])
    assert result.exit_code == 1, result.output
    assert "compensation.force_error_rms_N" in result.output and "max 0.001" in result.output


def test_a_mistyped_figure_is_refused_before_any_case_runs(tmp_path):
    """`figures` naming no figure of the report: every case ran (hours, on a real study), then failed, the
    valid figures of each thrown away, exit 0 (probe 7). Refused up front now, as [expect] keys are."""
    study = write_study(tmp_path, SIX)
    study.write_text(study.read_text().replace('"teach.ended_by"', '"compensation.force_eror_rms_N"'))
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.output == (f"wtp: {study}: figures[3]: not a figure of the report; did you mean "
                             f"'compensation.force_error_rms_N'? (the figures are wtp.report.checks.FIGURE_KEYS)\n")
    assert not out.exists()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _default_sigint() -> None:  # as from an interactive shell, whatever the test runner inherited
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("engine, signum, started_ignoring_sigint", [
    ("local", signal.SIGINT, False), ("dask", signal.SIGINT, False), ("local", signal.SIGTERM, False),
    # a background job of a script starts with SIGINT ignored, and Python then raises no KeyboardInterrupt:
    # the sweep ran every case to the end and exited 0 (wtp teach and batch stopped)
    ("local", signal.SIGINT, True)])
def test_a_killed_study_resumes_with_only_the_missing_cases(tmp_path, engine, signum, started_ignoring_sigint):
    """Ctrl-C (SIGINT to the process group) or SIGTERM midway, then the same command: the finished cases are not
    run again."""
    if engine == "dask":
        pytest.importorskip("distributed", reason="the test extra installs dask.distributed: pip install -e '.[test]'")
    study = write_study(tmp_path, '"teach.compensation" = ["static", "full"]\nseed = [1, 2]')
    out = tmp_path / "out"
    command = [sys.executable, "-m", "wtp.cli", "sweep", str(study), "--out", str(out), "--jobs", "1",
               "--figures-only", "--engine", engine]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True,
                               preexec_fn=_ignore_sigint if started_ignoring_sigint else _default_sigint)
    deadline = time.monotonic() + 120
    while len(list((out / "rows").glob("*.json"))) < 1 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    os.killpg(process.pid, signum)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + signum, (stdout, stderr)
    assert "Traceback" not in stdout + stderr and stderr.strip().count("\n") == 0, stderr
    done = {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")}
    assert 1 <= len(done) < 4, (len(done), stdout)
    assert not list(out.rglob("*.part"))
    assert len(read_table(out / "results.parquet")) == len(done)  # the table of what finished
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"{len(done)} done before, {4 - len(done)} to run" in result.stdout
    assert f"{4 - len(done)} cases run" in result.stdout
    for name, content in done.items():
        assert (out / "rows" / name).read_bytes() == content  # not run again
    rows = read_table(out / "results.parquet")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert [r["index"] for r in rows] == list(range(4))
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)  # it said "0 to run on the nothing"
    assert again.returncode == 0 and "4 done before, none to run;" in again.stdout, again.stdout


def test_a_sweep_killed_outright_leaves_no_worker_holding_its_folder(tmp_path):
    """SIGKILL to the sweep process: its forked worker lived on (reparented, waiting on its pipe for cases),
    holding OUT/.lock, and every resume was refused for ever. It ends with the sweep now."""
    import fcntl

    study = write_study(tmp_path, '"teach.compensation" = ["static", "full"]')
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "wtp.cli", "sweep", str(study), "--out", str(out), "--jobs", "1"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "cases").glob("*/inputs")) and time.monotonic() < deadline:
            time.sleep(0.05)
        process.kill()
        process.wait(timeout=10)
        with open(out / ".lock") as lock:
            deadline = time.monotonic() + 30
            while True:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    assert time.monotonic() < deadline, f"OUT/.lock still held: {(out / '.lock').read_text()!r}"
                    time.sleep(0.1)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # the worker too, if it outlived the sweep


def test_the_tables_column_types_do_not_depend_on_whether_a_case_failed(tmp_path):
    """`error` (null in every row of a study that went well) was a column of floats; once a case failed, of
    strings: a reader joining two studies' tables met two types. Text columns are strings either way."""
    import pyarrow.parquet as pq

    from wtp.sweep.results import write_tables

    study = load_study(write_study(tmp_path, SIX))
    ok = [{"case": c.id, "index": i, "status": "ok", "error": None, "seed": 1, "teach.ended_by": None,
           "compensation.force_error_rms_N": None} for i, c in enumerate(study.cases)]
    schemas = []
    for rows in (ok, [{**ok[0], "status": "failed", "error": "WtpError: x", "teach.ended_by": "script"}, *ok[1:]]):
        out = tmp_path / f"out{len(schemas)}"
        out.mkdir()
        parquet, _ = write_tables(out, study, rows)
        schemas.append(pq.read_schema(parquet))
    assert schemas[0] == schemas[1], (schemas[0], schemas[1])
    assert str(schemas[0].field("error").type) == "string" and str(schemas[0].field("teach.ended_by").type) == "string"
    assert str(schemas[0].field("compensation.force_error_rms_N").type) == "double"


def test_a_hands_off_case_collects_its_null_per_axis_errors(tmp_path):
    """A case whose operator never touched the tool has no guided samples: its per-axis force errors are
    [null, null, null], and the case failed ("not a number, string or list of numbers"), its other figures lost."""
    study = write_study(tmp_path, "seed = [1]", program="hands_off.toml")
    (tmp_path / "hands_off.toml").write_text(TINY.split("[[steps]]")[0] + '[[steps]]\naction = "release"\n'
                                             'duration_s = 0.4\n')
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out), "--figures-only"])
    assert result.exit_code == 0, result.output
    [row] = read_table(out / "results.parquet")
    assert row["status"] == "ok", row
    assert list(row["compensation.force_error_axis_rms_N"]) == [None, None, None]
    assert row["teach.peak_tcp_speed_m_s"] is not None


@pytest.mark.parametrize("options, said", [
    (["--address", "tcp://127.0.0.1:9"], "only a cluster engine joins a cluster"),
    (["--engine", "ray"], "--engine ray: not supported"),
    (["--engine", "dask"], "dask.distributed is not installed"),
])
def test_engine_options_that_cannot_work_leave_no_folder(tmp_path, monkeypatch, options, said):
    """An engine the options rule out (an address for the local engine, ray, dask without its extra) was refused
    in one line, exit 2, after the study's folder had been made (.lock, cases/, rows/, study.json: probe 7)."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "distributed" else real(name, *a))
    study = write_study(tmp_path, SIX)
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(study), "--out", str(out), *options])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1 and said in result.output, result.output
    assert not out.exists()
