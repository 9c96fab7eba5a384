"""`wtp report --video`: a tiny headless render of the replay, embedded in report.html; without a working GL the
report says so and is otherwise the same."""

import base64
import io
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.replay.session import run_replay
from wtp.report.build import write_report
from wtp.report.video import VideoSettings, render_video
from wtp.teach.scenario import load_scenario
from wtp.teach.session import TeachSession

PROGRAM = """format = 1
name = "video_fixture"
tool = "hollow_cylinder"
seed = 5

[[steps]]
action = "move"
offset_m = [0.06, 0.0, -0.04]
duration_s = 1.0

[[steps]]
action = "release"
duration_s = 0.5
"""
TINY = VideoSettings(frames=3, width=96, height=72, fps=4)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    root = tmp_path_factory.mktemp("video")
    (root / "video_fixture.toml").write_text(PROGRAM)
    TeachSession(load_scenario(root / "video_fixture.toml")).run(root / "run")
    run_replay(root / "run")
    return root / "run"


def _egl_works() -> bool:
    """Whether this machine gives MuJoCo a headless EGL context at all (else the render test has nothing to test)."""
    probe = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    return subprocess.run([sys.executable, "-c", probe], env={**os.environ, "MUJOCO_GL": "egl"},
                          capture_output=True, timeout=120).returncode == 0


def _embedded_gif(page: str) -> bytes | None:
    match = re.search(r'src="data:image/gif;base64,([A-Za-z0-9+/=]+)"', page)
    return base64.b64decode(match.group(1)) if match else None


def test_video_is_rendered_and_embedded(replayed):
    """With EGL, report.html embeds an animated GIF of the requested frames and size; plots/replay.gif is the same;
    the frames differ (the arm moves) and are not blank."""
    if not _egl_works():
        pytest.skip("no headless EGL context on this machine")
    report = write_report(replayed, video=TINY)
    video = report["video"]
    assert video["rendered"], video["note"]
    gif = _embedded_gif((replayed / "report.html").read_text())
    assert gif is not None and gif == (replayed / video["file"]).read_bytes()
    image = Image.open(io.BytesIO(gif))
    assert image.size == (96, 72) and image.n_frames == 3
    frames = []
    for k in range(3):
        image.seek(k)
        frames.append(np.asarray(image.convert("RGB"), dtype=float))
    assert all(frame.std() > 5 for frame in frames)  # a picture, not a blank
    assert np.abs(frames[0] - frames[-1]).mean() > 0.1  # the arm moved
    assert json.loads((replayed / "report.json").read_text())["video"] == video


def test_without_gl_the_report_says_so_and_is_otherwise_complete(replayed, monkeypatch):
    """A renderer that cannot start: one line in the output, a note in report.html, exit 0, every other output."""
    monkeypatch.setenv("WTP_VIDEO_GL", "no_such_backend")
    result = CliRunner().invoke(app, ["report", str(replayed), "--video"])
    assert result.exit_code == 0, result.output
    assert "video: not rendered" in result.output
    page = (replayed / "report.html").read_text()
    assert _embedded_gif(page) is None and "not rendered" in page
    report = json.loads((replayed / "report.json").read_text())
    assert report["video"]["rendered"] is False and report["video"]["note"]
    assert report["tracking"] is not None and (replayed / "plots" / "tracking_position.png").is_file()
    assert not (replayed / "plots" / "replay.gif").exists()  # no animation of an earlier run left beside this report


def test_video_without_a_replay_is_a_note(tmp_path, replayed):
    """--video on a folder not replayed: no renderer is started, the note says to run wtp replay."""
    for name in ("program.json", "teach.json", "teach.mcap"):
        (tmp_path / name).write_bytes((replayed / name).read_bytes())
    gif, note = render_video(tmp_path, TINY)
    assert gif is None and "wtp replay" in note
