"""wtp teach on the command line: outputs, the recording's channels, Ctrl-C, the keyboard operator."""

import os
import pty
import select
import signal
import subprocess
import sys
import time

import numpy as np
from typer.testing import CliRunner

from conftest import LONG_SESSION
from wtp.cli.app import app
from wtp.teach.program import load_program
from wtp.recording.reader import read_recording, summarize

runner = CliRunner()
WTP = [sys.executable, "-m", "wtp.cli"]
TEACH_TOPICS = ("/tf", "/tcp", "/joint_states", "/wrench/raw", "/wrench/noncontact", "/wrench/contact",
                "/wrench/contact_unthresholded", "/wrench/operator_truth", "/keyframes", "/events")


def test_teach_records_every_channel_every_tick(tmp_path):
    """hold_still: teach.mcap has every channel, one message per tick on the per-tick ones, /tf at 50 Hz."""
    result = runner.invoke(app, ["teach", "hold_still", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    counts = summarize(tmp_path / "teach.mcap")
    assert set(TEACH_TOPICS) <= set(counts)
    ticks = counts["/joint_states"]
    assert ticks >= int(5.3 / 0.002)
    for topic in ("/tcp", "/wrench/raw", "/wrench/contact", "/wrench/operator_truth"):
        assert counts[topic] == ticks
    assert abs(counts["/tf"] - ticks / 10) <= 1
    recording = read_recording(tmp_path / "teach.mcap")
    assert any(e["kind"] == "tare" for e in recording.events)
    assert [k["kind"] for k in recording.keyframes if k["kind"] != "mark"][0] == "stop"
    # log times are simulation time, 2 ms apart
    np.testing.assert_allclose(np.diff(recording.time_s), 0.002, atol=1e-9)
    load_program(tmp_path / "program.json")


def test_bad_program_file_gives_a_one_line_error(tmp_path):
    """An unknown key in a program: exit code 2 and one line naming the file and the key."""
    bad = tmp_path / "bad.toml"
    bad.write_text('format = 1\nname = "x"\ntool = "gripper"\nspeed = 3\n[[steps]]\naction = "hold"\nduration_s = 1\n')
    result = runner.invoke(app, ["teach", str(bad), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "bad.toml" in result.output and "speed" in result.output
    assert not (tmp_path / "out").exists()




def test_sigint_keeps_a_readable_recording_and_a_valid_program(tmp_path):
    """Ctrl-C in the middle of `wtp teach`: exit code 130, teach.mcap readable, program.json valid."""
    program_file = tmp_path / "long_session.toml"
    program_file.write_text(LONG_SESSION)
    out = tmp_path / "out"
    process = subprocess.Popen(WTP + ["teach", str(program_file), "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # Ctrl-C once the session is under way: a chunk (1 s simulated) is on disk. The deadline leaves
    # room for a first run after an install, which compiles the loop's kernels (~10 s) first.
    part, deadline = out / "teach.mcap.part", time.time() + 180
    while time.time() < deadline and not (part.exists() and part.stat().st_size > 100_000):
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "interrupted" in err
    recording = read_recording(out / "teach.mcap")
    assert recording.time_s.shape[0] > 100
    program = load_program(out / "program.json")
    assert program.settings["ended_by"] == "interrupt"
    assert program.poses[-1].time_s <= recording.time_s[-1] + 1e-9
    assert not list(out.glob("*.part"))


def _read_until(master: int, seconds: float, until: bytes | None = None) -> bytes:
    """What the terminal shows within `seconds` (or until `until` appears)."""
    out, end = b"", time.time() + seconds
    while time.time() < end and (until is None or until not in out):
        if select.select([master], [], [], 0.05)[0]:
            try:
                out += os.read(master, 4096)
            except OSError:
                break
    return out


def test_keyboard_operator_through_a_pty_moves_the_arm_and_marks_a_pose(tmp_path):
    """Keys sent through a pseudo-terminal push the tool along +x, mark a pose, and end the session.

    The keys go in once the status line says the arm is guided (pushes while it settles are ignored)."""
    master, slave = pty.openpty()
    process = subprocess.Popen(WTP + ["teach", "hold_still", "--operator", "keyboard", "--out", str(tmp_path)],
                               stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    try:
        screen = _read_until(master, 180.0, until=b"guiding")  # a first run compiles for ~10 s, longer under load
        assert b"guiding" in screen, screen.decode(errors="replace")[-2000:]
        for _ in range(30):
            os.write(master, b"w")
            screen += _read_until(master, 0.05)
        screen += _read_until(master, 0.4)
        os.write(master, b"m")
        screen += _read_until(master, 0.6)
        os.write(master, b"q")
        screen += _read_until(master, 5.0)
        assert process.wait(timeout=30) == 0, screen.decode(errors="replace")[-2000:]
    finally:
        if process.poll() is None:
            process.kill()
        os.close(master)
    assert b"TCP" in screen and b"contact" in screen  # the status line
    program = load_program(tmp_path / "program.json")
    assert program.settings["ended_by"] == "operator"
    start, end = program.poses[0].tcp_position_m, program.poses[-1].tcp_position_m
    assert end[0] - start[0] > 0.05  # pushed along +x
    recording = read_recording(tmp_path / "teach.mcap")
    assert any(k["kind"] == "mark" for k in recording.keyframes)


def test_viewer_operator_without_a_display_says_so(tmp_path, monkeypatch):
    """--operator viewer with no display: a clear error, exit code 2."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = runner.invoke(app, ["teach", "hold_still", "--operator", "viewer", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "display" in result.output


class _DraggingViewer:
    """Stands in for MuJoCo's passive viewer: after `start` syncs the mouse drags the tool's origin
    towards a point 5 cm ahead of it along +x (Ctrl + right-drag), space is pressed once, and after
    `end` syncs the window is closed."""

    def __init__(self, model, data, key_callback, start=200, end=900):
        import mujoco

        self.model, self.data, self.key_callback = model, data, key_callback
        self.perturb = mujoco.MjvPerturb()
        self.tool = model.body("tool").id
        self.syncs, self.start, self.end = 0, start, end

    def sync(self):
        import mujoco

        self.syncs += 1
        if self.syncs == self.start:  # double-click on the tool at its origin, Ctrl + right button down
            self.perturb.select = self.tool
            self.perturb.localpos[:] = 0.0
            scene, camera = mujoco.MjvScene(self.model, maxgeom=1000), mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(self.model, camera)
            mujoco.mjv_updateScene(self.model, self.data, mujoco.MjvOption(), None, camera,
                                   mujoco.mjtCatBit.mjCAT_ALL, scene)
            mujoco.mjv_initPerturb(self.model, self.data, scene, self.perturb)
            self.perturb.active = mujoco.mjtPertBit.mjPERT_TRANSLATE
        if self.syncs >= self.start:  # the mouse keeps 5 cm ahead of the selected point along +x
            self.perturb.refselpos[:] = self.data.xpos[self.tool] + np.array([0.05, 0.0, 0.0])
            self.perturb.refpos[:] = self.perturb.refselpos
        if self.syncs == self.start + 300:
            self.key_callback(32)

    def is_running(self):
        return self.syncs < self.end

    def close(self):
        pass


def test_viewer_drag_is_the_operators_hand(tmp_path, monkeypatch):
    """--operator viewer's drag, with a stand-in for the window: the perturbation's pull acts at the tool,
    the simulator's operator truth at the sensor carries it, the arm follows along +x, space marks a pose."""
    import mujoco.viewer

    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession
    from wtp.operators.viewer import viewer_operator_factory

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(mujoco.viewer, "launch_passive",
                        lambda model, data, key_callback: _DraggingViewer(model, data, key_callback))
    session = TeachSession(load_scenario("hold_still"), operator_factory=viewer_operator_factory())
    result = session.run(tmp_path)
    assert result.ended_by == "operator"
    recording = read_recording(tmp_path / "teach.mcap")
    force = np.linalg.norm(recording.wrenches["operator_truth"][:, :3], axis=1)
    start_s = 200 * session.dt  # the drag starts at the 200th sync, one per tick
    assert np.all(force[recording.time_s < start_s - 1e-9] == 0.0)
    assert np.median(force[recording.time_s > start_s + 0.1]) > 2.0
    moved = recording.tcp_position[-1] - recording.tcp_position[0]
    assert moved[0] > 0.05 and moved[0] > 2 * max(abs(moved[1]), abs(moved[2]))  # mostly along the drag
    assert any(k["kind"] == "mark" for k in recording.keyframes)
