"""The `wtp` command line. Heavy packages are imported inside the commands so that `--help` stays fast."""

from __future__ import annotations

import signal
import sys
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import NoReturn

import typer

from wtp.names import (CALIBRATION_METHODS, COMPENSATION_MODES, EXPORT_DEFAULT_NAMES, EXPORT_FORMATS, MAX_JOBS,
                       MAX_SEED, MOTION_SOURCES, OPERATORS, SWEEP_ENGINES, TIMING_METHODS)

class _Command(typer.Typer):
    """The `wtp` console script (and `python -m wtp.cli`). Once a command has ended, a signal while the
    process ends (its threads, the atexit hooks) ends it with one line and 128 + the signal's number, not
    silently by the default handler; then the process ends itself (`_exit`), so that the interpreter's
    own teardown, where Python gives the signals back to the default handler, never comes. Tests'
    CliRunner calls the click command, not this, so their process keeps its handlers."""

    def __call__(self, *args, **kwargs):
        try:
            ended = super().__call__(*args, standalone_mode=False, **kwargs)
            code = ended if isinstance(ended, int) else 0  # typer.Exit(code) comes back as its code
        except typer.TyperException as error:  # click's errors (typer vendors click: no public class)
            code = error.exit_code
            if code == 2 and type(error).__name__ != "NoArgsIsHelpError":  # a usage error; `wtp` alone: the help
                _usage_line(error)  # click's own is three lines; every other bad input is one
            else:
                with _unless_unwritable():
                    error.show()
        except typer.Abort:
            _stderr_line("Aborted!")
            code = 1
        except SystemExit as ended:
            code = ended.code
            if code == 1 and type(sys.stdout).__name__ == "PacifyFlushWrapper":
                # click's answer to a broken pipe while it printed (--help | head -0): exit 1, nothing said
                from wtp.console import stdout_closed

                stdout_closed()
                code = 0
        except OSError as error:  # standard output on a full device while click printed (--help > /dev/full)
            _stderr_line(f"wtp: standard output: {error.strerror or error}")
            code = 2
        _end_on_signals_while_exiting()
        _exit(code)


def _usage_line(error) -> None:
    """A wrong option or argument (`--jobs abc`, a missing PROGRAM, a mistyped command) as one line: the
    command, what is wrong, where the options are listed."""
    where = error.ctx.command_path if error.ctx is not None else "wtp"
    _stderr_line(f"{where}: {' '.join(error.format_message().split()).rstrip('.')} (see `{where} --help`)")


def _stderr_line(text: str) -> None:
    """One line on standard error (red on a terminal); nothing when that cannot be written (closed, full): the
    exit code still says what happened."""
    with _unless_unwritable():
        typer.secho(text, err=True, fg=typer.colors.RED)
        sys.stderr.flush()


@contextmanager
def _unless_unwritable():
    try:
        yield
    except (AttributeError, OSError, ValueError):  # AttributeError: sys.stderr None (closed when Python started)
        pass


def _exit(code) -> NoReturn:
    """End the process as the interpreter would (non-daemon threads joined, atexit hooks run, output flushed),
    then at once: a signal meanwhile still meets `_end_on_signals_while_exiting`'s handler."""
    import atexit
    import os
    import threading

    if code is None:
        code = 0
    elif not isinstance(code, int):  # SystemExit("message"): printed, exit 1, as Python does
        print(code, file=sys.stderr)
        code = 1
    threading._shutdown()  # what the interpreter does first at exit: wait for the non-daemon threads
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`wtp ... | head`): nothing more to say there
            pass
    os._exit(code)


def _end_on_signals_while_exiting() -> None:
    import os

    from wtp.signals import ENDING_SIGNALS, exit_code, signal_name

    def end(signum, frame):
        _stderr_line(f"wtp: {signal_name(signum)} while exiting: the command had ended, its outputs are as it "
                     f"left them")
        os._exit(exit_code(signum))

    for signum in ENDING_SIGNALS:
        signal.signal(signum, end)


app = _Command(
    name="wtp",
    help="Walk-through programming of a simulated KUKA LWR 4+ with a compensated tool: "
    "teach by hand-guiding, re-time, replay, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help text is shown as written: "[expect]" and "[s]" are not markup
)

def _print_version(asked: bool) -> None:
    if asked:
        from wtp import __version__

        from wtp.console import echo

        echo(f"wtp {__version__}")
        raise typer.Exit(0)


@app.callback()
def _options(version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                          help="Print wtp's version and exit.")) -> None:
    pass


def _fail(message: str, code: int = 2) -> NoReturn:
    _stderr_line(f"wtp: {' '.join(str(message).split())}")
    raise typer.Exit(code)


@contextmanager
def _one_line_errors():
    """A command's failures as one line on stderr: exit 2 for bad input or an unwritable output, 128 + the
    signal's number when a signal ended the run (130 for Ctrl-C). Every command's body starts with it."""
    from wtp.cli.startup import command_started
    from wtp.errors import Interrupted, WtpError

    command_started()
    try:
        yield
    except Interrupted as interrupted:
        _fail(str(interrupted), code=interrupted.exit_code)
    except WtpError as error:
        _fail(str(error))
    except OSError as error:  # a file wtp did not expect to fail (a full disk, a read-only folder)
        where = f"{error.filename}: " if error.filename else ""
        _fail(f"{where}{error.strerror or error}")
    except MemoryError:
        _fail("out of memory")


@contextmanager
def _ends_on_signals(command: str, outputs: tuple[Path, ...] = (), kept: str = "nothing was written"):
    """Ctrl-C, SIGTERM and SIGHUP end the command at once with one line saying what was interrupted and what
    was written (`kept` if none of `outputs` changed, else the ones that did), exit 128 + the signal's
    number. A run's own handling (a teach or replay session defers them to a tick's end) takes over inside
    it. Before, a signal while loading or compiling, or during a report, ended the process with nothing
    said (SIGTERM) or click's "Aborted!" and exit 1 (Ctrl-C).

    The process ends from the handler (os._exit) rather than by an exception: raised at an arbitrary
    point, one became an ImportError inside numba's import (a traceback) or was swallowed by a ctypes
    callback of llvmlite (the report went on). Nothing is half written: every output is written under a
    temporary name with the signals held until its rename (wtp.files.signals_held), the folder lock goes
    with the process, and the report's plot helpers end when its pipes close.

    Yields `watch(*paths)`, which adds outputs known only later (teach's default folder comes from the
    program's name)."""
    import os

    from wtp.signals import ENDING_SIGNALS, exit_code, signal_name

    def stamp(path: Path):
        try:
            status = os.stat(path)
        except OSError:
            return None
        return status.st_ino, status.st_mtime_ns, status.st_size

    before = {path: stamp(path) for path in outputs}

    def watch(*paths: Path) -> None:
        before.update((path, stamp(path)) for path in paths if path not in before)

    def end(signum, frame):
        written = [str(path) for path, stamped in list(before.items()) if stamp(path) not in (None, stamped)]
        what = f"{', '.join(written)} had been written whole" if written else kept
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        _stderr_line(f"wtp: {command} interrupted ({signal_name(signum)}): {what}")
        os._exit(exit_code(signum))

    try:
        previous = {signum: signal.signal(signum, end) for signum in ENDING_SIGNALS}
    except ValueError:  # not the main thread: the signals keep their handlers
        previous = {}
    try:
        yield watch
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def _seed(value: int | None) -> int | None:
    if value is not None and not 0 <= value <= MAX_SEED:
        _fail(f"--seed must be between 0 and {MAX_SEED}, got {value}")
    return value


def _choices(name: str, values: tuple[str, ...]) -> type[Enum]:
    """An option's choices for typer, from wtp.names (member name = value)."""
    return Enum(name, {value: value for value in values}, type=str)


Compensation = _choices("Compensation", COMPENSATION_MODES)
Motion = _choices("Motion", MOTION_SOURCES)
Operator = _choices("Operator", OPERATORS)
Timing = _choices("Timing", TIMING_METHODS)


@app.command()
def teach(
    program: Path = typer.Argument(..., metavar="PROGRAM", help="Teach program: programs/NAME.toml, or a bare NAME."),
    out: Path = typer.Option(None, "--out", help="Output folder (default: runs/NAME)."),
    operator: Operator = typer.Option(Operator.scripted, "--operator",
                                      help="Who guides the arm: the program's script, you at the keyboard, "
                                           "or the mouse in the MuJoCo viewer (needs a display)."),
    compensation: Compensation = typer.Option(None, "--compensation",
                                              help="Tool compensation (default: the program's)."),
    motion: Motion = typer.Option(None, "--motion", help="Motion source for the compensation (default: the program's)."),
    seed: int = typer.Option(None, "--seed", help="Seed of the sensor and encoder noise (default: the program's)."),
    live: bool = typer.Option(False, "--live", help="Serve the session to the Foxglove app while it runs (Foxglove "
                                                   "WebSocket on 127.0.0.1, ~50 Hz, with the 3D scene)."),
    port: int = typer.Option(8765, "--port", help="--live: TCP port on 127.0.0.1 (0: any free port)."),
    force: bool = typer.Option(False, "--force", help="OUT holds an earlier session: remove it (its teach, replay "
                                                      "and report) and teach anew. Without it wtp refuses."),
) -> None:
    """Hand-guide the arm through a program; record OUT/teach.mcap and OUT/program.json."""
    with _one_line_errors(), _ends_on_signals("teach", (), "before the session started: nothing was taught "
                                                           "or written") as watch:
        from wtp.cli.teach import run_teach

        run_teach(program, out, operator.value, compensation.value if compensation else None,
                  motion.value if motion else None, _seed(seed), live_port=port if live else None, replace=force,
                  on_out=lambda folder: watch(*(folder / name for name in ("teach.mcap", "program.json",
                                                                           "teach.json"))))


@app.command()
def replay(
    directory: Path = typer.Argument(..., metavar="DIR", help="A teach output folder (with program.json)."),
    timing: Timing = typer.Option(Timing.toppra, "--timing",
                                  help="toppra: time-optimal along the taught path; ruckig: jerk-limited "
                                       "through every pose, within 0.3 mm of that path; recorded: the taught pace."),
    speed: float = typer.Option(1.0, "--speed", help="Fraction of the joint limits to use, 0.01 to 1."),
    torque: bool = typer.Option(False, "--torque-limits", help="toppra: also respect the joint torque limits."),
    jerk_limited: bool = typer.Option(False, "--jerk-limited",
                                      help="toppra: also hold the joint jerk limits (ruckig always does)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor and encoder noise."),
) -> None:
    """Re-time the taught poses and replay them on the arm; write DIR/replay.mcap and DIR/trajectory.json."""
    with _one_line_errors(), _ends_on_signals("replay", (directory / "replay.mcap", directory / "trajectory.json"),
                                              f"nothing was written ({directory}'s earlier replay is as it was)"):
        from wtp.cli.replay import run_replay_cli

        run_replay_cli(directory, timing.value, speed, torque, _seed(seed), jerk_limited=jerk_limited)


@app.command()
def report(
    directory: Path = typer.Argument(..., metavar="DIR", help="A teach output folder (program.json, teach.json, teach.mcap; "
                                               "replay.mcap and trajectory.json once replayed)."),
    check: bool = typer.Option(False, "--check", help="Compare the figures with the program's [expect] thresholds: "
                                                      "exit 1 listing each that falls short."),
    program: Path = typer.Option(None, "--program", help="--check against this program's [expect] instead of the "
                                                         "one named in program.json."),
    video: bool = typer.Option(False, "--video", help="Also render the replay headless (MuJoCo, MUJOCO_GL=egl) as a "
                                                      "short animation embedded in report.html."),
) -> None:
    """Write DIR/report.json, DIR/report.html and DIR/plots/*.png: tracking, compensation, replay timing, performance."""
    with _one_line_errors(), _ends_on_signals("report", (directory / "report.json", directory / "report.html"),
                                              f"nothing was written ({directory}'s earlier report is as it was)"):
        from wtp.cli.report import run_report_cli

        code = run_report_cli(directory, check=check, program=program, video=video)
    if code:
        raise typer.Exit(code)


@app.command()
def batch(
    programs: list[Path] = typer.Argument(None, metavar="PROGRAMS", help="Teach programs (default: every programs/*.toml)."),
    jobs: int = typer.Option(None, "--jobs", help="Scenarios run in parallel (default: the cores available)."),
    junit: Path = typer.Option(None, "--junit", help="Also write JUnit XML here (for CI)."),
    out: Path = typer.Option(Path("runs/batch"), "--out", help="Output folder: one sub-folder per scenario."),
) -> None:
    """Run teach -> replay -> report --check for each scenario; exit 1 if any falls short."""
    from wtp.cli.batch import run_batch_cli

    with _one_line_errors():
        ok = run_batch_cli(programs or None, out, jobs, junit)
    if not ok:
        raise typer.Exit(1)


Engine = _choices("Engine", SWEEP_ENGINES)


@app.command()
def sweep(
    study: Path = typer.Argument(..., metavar="STUDY", help="Study file: programs/studies/NAME.toml, or a bare NAME."),
    out: Path = typer.Option(..., "--out", help="Output folder: the results table, summary.html, a folder per case. "
                                                "Run again with the same folder to complete an interrupted study."),
    jobs: int = typer.Option(None, "--jobs", help="Cases run at a time (default: the cores available; with "
                                                  "--address the cluster decides)."),
    engine: Engine = typer.Option(Engine.local, "--engine",
                                  help="local: processes on this machine; dask: a dask.distributed cluster "
                                       "(pip install 'wtp[cluster]'); ray: not supported yet."),
    address: str = typer.Option(None, "--address", help="Scheduler of a running cluster to join (e.g. "
                                                        "tcp://host:8786); none: start a local one."),
    figures_only: bool = typer.Option(False, "--figures-only", help="Keep only each case's figures (the table), "
                                                                    "not its recordings and report."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Run the cases that failed before again."),
) -> None:
    """Run teach -> replay -> report for every case of a study; write results.parquet/.csv and summary.html."""
    from wtp.batch.runner import default_jobs
    from wtp.cli.sweep import run_sweep_cli
    from wtp.errors import WtpError

    if jobs is not None and not 1 <= jobs <= MAX_JOBS:
        _fail(f"--jobs must be between 1 and {MAX_JOBS}, got {jobs}")
    try:
        result = run_sweep_cli(study, out, jobs or default_jobs(), engine.value, address, figures_only, retry_failed)
    except KeyboardInterrupt as stop:
        from wtp.signals import exit_code, signal_name

        signum = getattr(stop, "signum", signal.SIGINT)
        _fail(f"interrupted ({signal_name(signum)}); the finished cases are kept in {out}: run the same command again "
              f"to complete the study", code=exit_code(signum))
    except WtpError as error:
        _fail(str(error))
    except OSError as error:  # the output folder's disk is full, or it went away
        _fail(f"{out}: cannot write ({error.strerror or error}); the finished cases are kept, run again to complete")
    if result.shortfalls:
        raise typer.Exit(1)


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), "--out", help="Output folder."),
    seed: int = typer.Option(None, "--seed", help="Seed of the sensor and encoder noise (default: the program's)."),
) -> None:
    """The paper's pick-and-place: teach -> replay -> report, then the summary and the path of report.html.
    OUT is the demo's own: an earlier demo there is replaced."""
    from wtp.cli.demo import run_demo

    demo_files = ("teach.mcap", "program.json", "teach.json", "replay.mcap", "trajectory.json", "report.json",
                  "report.html")
    with _one_line_errors(), _ends_on_signals("demo", tuple(out / name for name in demo_files)):
        run_demo(out, _seed(seed))


@app.command()
def calibrate(
    tool: Path = typer.Argument(..., metavar="TOOL", help="Tool file (tools/NAME.toml or a bare NAME): geometry, mount, TCP, grasp "
                                          "and the starting guess."),
    out: Path = typer.Option(..., "--out", help="Identified tool file to write (format 1)."),
    static: bool = typer.Option(False, "--static", help="Mass, centre of mass and offset from static poses only; "
                                                        "the inertia is kept from TOOL."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor and encoder noise."),
    duration: float = typer.Option(10.0, "--duration", help="Length of the dynamic excitation [s], whole periods "
                                                            "of ~0.1 Hz."),
    method: str = typer.Option("ls", "--method", help="Estimate written: ls (least squares) or tls (total least "
                                                      "squares); both are printed."),
    true_mass_scale: float = typer.Option(1.0, "--true-mass-scale",
                                          help="Simulate a true tool whose mass and inertia are this many times "
                                               "TOOL's."),
    force: bool = typer.Option(False, "--force", help="OUT exists: replace it. Without it wtp refuses (OUT may be "
                                                      "the input tool file)."),
) -> None:
    """Identify the tool's mass, centre of mass, inertia and the sensor offset in the simulated cell; write OUT."""
    if method not in CALIBRATION_METHODS:  # before the other checks: the option itself is wrong
        _fail(f"--method must be one of {', '.join(CALIBRATION_METHODS)}, got {method!r}")
    with _one_line_errors(), _ends_on_signals("calibrate", (out,), f"nothing was written ({out} is as it was)"):
        from wtp.cli.calibrate import run_calibration_cli

        from wtp.console import echo

        run_calibration_cli(tool, out, static, _seed(seed), duration, method, true_mass_scale, echo=echo,
                            replace=force)


@app.command()
def urdf(
    out: Path = typer.Option(..., "--out", help="URDF file to write (its folder is created if missing)."),
    tool: Path = typer.Option(None, "--tool", help="Tool file (tools/NAME.toml or a bare NAME); without it the "
                                                  "sensor face is bare."),
) -> None:
    """Write the cell as a URDF: links named like the recordings' /tf frames, joints with limits, inertials,
    visual and collision primitives, the sensor and the tool as fixed links (flange, ft_sensor, tcp)."""
    from wtp.cli.urdf import run_urdf

    with _one_line_errors(), _ends_on_signals("urdf", (out,)):
        from wtp.console import echo

        echo(f"wrote {run_urdf(out, tool)}")


@app.command()
def recover(
    directory: Path = typer.Argument(..., metavar="DIR", help="A teach output folder holding teach.mcap.part (a session that was "
                                               "killed before it could finish)."),
) -> None:
    """Turn an interrupted session's DIR/teach.mcap.part into DIR/teach.mcap, DIR/program.json and DIR/teach.json
    (the poses taught until then), ready for replay and report."""
    with _one_line_errors(), _ends_on_signals("recover", tuple(directory / name for name in (
            "teach.mcap", "program.json", "teach.json")), "nothing was written: run it again"):
        from wtp.cli.recover import recover_session

        from wtp.console import echo

        result = recover_session(directory)
        echo(f"recovered {result.duration_s:.2f} s of teaching: {result.recording}, {result.program} "
             f"({result.poses} significant poses)")


ExportFormat = _choices("ExportFormat", EXPORT_FORMATS)


@app.command()
def export(
    directory: Path = typer.Argument(..., metavar="DIR", help="A replayed teach folder (program.json and trajectory.json)."),
    fmt: ExportFormat = typer.Option(..., "--format",
                                     help="csv: time, joint positions, velocities, accelerations per sample; "
                                          "ros2: MCAP with one trajectory_msgs/msg/JointTrajectory (cdr); "
                                          "ros2-yaml: the same message as YAML; krl: KUKA KRL NAME.src + NAME.dat "
                                          "for the LWR 4+ (check it in T1 on the real cell)."),
    out: Path = typer.Option(None, "--out", help="File to write (default: in DIR: trajectory.csv, "
                                                 "trajectory_ros2.mcap, trajectory_ros2.yaml, wtp_program.src)."),
) -> None:
    """Export the replayed program: the re-timed trajectory (and the significant poses with their labels)."""
    from wtp.cli.export import run_export

    target = out if out is not None else directory / EXPORT_DEFAULT_NAMES[fmt.value]
    outputs = (target.with_suffix(".src"), target.with_suffix(".dat")) if fmt.value == "krl" else (target,)
    with _one_line_errors(), _ends_on_signals("export", outputs):
        from wtp.console import echo

        paths = run_export(directory, fmt.value, out,
                           warn=lambda line: print(f"wtp: warning: {line}", file=sys.stderr, flush=True))
        for path in paths:
            echo(f"wrote {path}")
