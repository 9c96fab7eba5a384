"""`wtp report DIR --video`: the replay rendered by MuJoCo headless, with the taught path drawn in, as an animated GIF.

`render_video(directory)` renders in a child process (`python -m wtp.report.video`) with
`MUJOCO_GL=egl` in its environment, so that the variable is set before mujoco is imported and a
renderer that fails (no EGL, no GPU driver, a crash in the GL stack) cannot take the report with it:
it returns the GIF's bytes, or None and the one-line reason. The frames: `frames` instants evenly
over the replay (replay.mcap's measured joints), each `width` x `height`, with the program's path
(the TCP along trajectory.json, green) and its significant poses (stops red, vias blue) drawn into
the scene; played at `fps`. In software (Mesa llvmpipe) a 640x480 frame takes about 0.17 s, so the
defaults (24 frames of 480x360) take a few seconds.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

GIF_NAME = "replay.gif"
PATH_SEGMENTS_MAX = 200
STOP_RGBA, VIA_RGBA, PATH_RGBA = (0.85, 0.1, 0.1, 1.0), (0.1, 0.35, 0.9, 1.0), (0.1, 0.75, 0.3, 1.0)


@dataclass(frozen=True)
class VideoSettings:
    """Frames [count], size [px] and playback rate [frames/s] of the animation."""

    frames: int = 24
    width: int = 480
    height: int = 360
    fps: float = 8.0

    def __post_init__(self):
        if not (1 <= self.frames <= 600 and 16 <= self.width <= 1920 and 16 <= self.height <= 1080 and 0 < self.fps <= 60):
            raise ValueError(f"video settings out of range: {self}")


def _add_geom(scene, kind, size, pos, rgba, from_to=None) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, kind, np.asarray(size, float), np.asarray(pos, float), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    if from_to is not None:
        mujoco.mjv_connector(geom, kind, size[0], np.asarray(from_to[0], float), np.asarray(from_to[1], float))
    scene.ngeom += 1


def _program_overlay(directory: Path, kinematics):
    """(path points (P, 3) [m], [(position, kind)]) of the program in world."""
    from wtp.teach.program import load_program

    program = load_program(directory / "program.json")
    from wtp.files import read_input_text

    trajectory = json.loads(read_input_text(directory / "trajectory.json"))
    q = np.asarray(trajectory["samples"]["q"], dtype=float)
    rows = np.unique(np.linspace(0, len(q) - 1, min(len(q), PATH_SEGMENTS_MAX + 1)).round().astype(int))
    path = np.array([kinematics.frame_pose(q[i], "tcp")[1] for i in rows])
    return path, [(pose.tcp_position_m, pose.kind) for pose in program.poses]


def render_replay(directory: Path, settings: VideoSettings) -> bytes:
    """The GIF's bytes (call with MUJOCO_GL set before mujoco is first imported)."""
    import mujoco
    from PIL import Image

    from wtp.model.robot import Kinematics
    from wtp.recording.reader import read_recording
    from wtp.replay.session import tools_of
    from wtp.teach.program import load_program

    directory = Path(directory)
    tool, true_tool = tools_of(load_program(directory / "program.json"), directory / "program.json")
    kinematics = Kinematics(tool)
    model = kinematics.mj_model
    data = mujoco.MjData(model)
    recording = read_recording(directory / "replay.mcap")
    path, poses = _program_overlay(directory, kinematics)
    times = np.linspace(recording.time_s[0], recording.time_s[-1], settings.frames)
    camera = mujoco.MjvCamera()
    # looking at the program's path from the scene's default direction, from far enough to see the arm too
    camera.lookat[:] = 0.5 * (path.min(axis=0) + path.max(axis=0))
    camera.distance = max(1.1, 2.5 * float(np.ptp(path, axis=0).max()))
    camera.azimuth, camera.elevation = 150.0, -25.0
    frames = []
    with mujoco.Renderer(model, settings.height, settings.width) as renderer:
        for t in times:
            k = min(int(np.searchsorted(recording.time_s, t)), len(recording.time_s) - 1)
            data.qpos[:7] = recording.q[k]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera)
            scene = renderer.scene
            for a, b in zip(path[:-1], path[1:]):
                _add_geom(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, [0.004, 0, 0], a, PATH_RGBA, (a, b))
            for position, kind in poses:
                radius = 0.015 if kind == "stop" else 0.008
                _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [radius] * 3, position,
                          STOP_RGBA if kind == "stop" else VIA_RGBA)
            frames.append(Image.fromarray(renderer.render()))
    buffer = io.BytesIO()
    frames[0].save(buffer, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / settings.fps),
                   loop=0)
    return buffer.getvalue()


def render_video(directory: Path, settings: VideoSettings | None = None,
                 timeout_s: float = 600.0) -> tuple[bytes | None, str]:
    """(GIF bytes, "") or (None, why not, one line): rendered in a child process with MUJOCO_GL=egl."""
    settings = settings or VideoSettings()
    directory = Path(directory)
    if not (directory / "replay.mcap").is_file() or not (directory / "trajectory.json").is_file():
        return None, f"no replay in {directory} (run `wtp replay {directory}` first)"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("WTP_VIDEO_GL", "egl")}
    args = [sys.executable, "-m", "wtp.report.video", str(directory), str(settings.frames), str(settings.width),
            str(settings.height), str(settings.fps)]
    try:
        done = subprocess.run(args, env=env, capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None, f"rendering took longer than {timeout_s:.0f} s"
    except OSError as error:
        return None, f"cannot start the renderer: {error}"
    if done.returncode != 0 or not done.stdout.startswith(b"GIF"):
        lines = [line for line in done.stderr.decode(errors="replace").splitlines() if line.strip()]
        return None, (lines[-1].strip() if lines else f"the renderer exited with code {done.returncode}")[:300]
    return done.stdout, ""


def _main(argv: list[str]) -> int:
    directory, frames, width, height, fps = argv
    try:
        gif = render_replay(Path(directory), VideoSettings(int(frames), int(width), int(height), float(fps)))
    except Exception as error:  # reported by the parent on one line; the report goes on without the video
        print(f"{type(error).__name__}: {error}".replace("\n", " "), file=sys.stderr)
        return 1
    sys.stdout.buffer.write(gif)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
