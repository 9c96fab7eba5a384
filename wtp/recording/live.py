"""`wtp teach --live`: the session's channels served to the Foxglove app while it runs (Foxglove's WebSocket protocol).

A `LiveView` starts foxglove-sdk's WebSocket server, bound to 127.0.0.1 only (never another
interface), on its own `foxglove.Context` (nothing else of the process is published). It
advertises the channels of teach.mcap that a live view needs, with the same JSON Schemas and
message layouts as the recording: /tf, /tcp, /joint_states, /wrench/<name> (the five wrenches),
/scene (the cell from the model's geoms; sent again every `scene_every_s`, since a client that
connects later would otherwise never see it, and with the taught path and poses at the end).

Cost and blocking: the loop asks `due()` each tick (a clock read) and publishes only then, at
most `rate_hz` (50 Hz) of WALL time, whatever the simulation's pace, so a scripted session at 15x
real time publishes one tick in ~150. Nothing is encoded while no client is subscribed to a
channel. `Channel.log` hands the bytes to the SDK's own threads and returns; a client that
reads slowly has its oldest queued messages dropped by the SDK (`message_backlog_size`), so
neither no client nor a slow client can hold the loop.
"""

from __future__ import annotations

import json
import time

import numpy as np

from wtp.errors import WtpError

DEFAULT_PORT = 8765
HOST = "127.0.0.1"


def _ts(time_ns: int) -> dict:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


def _xyz(v) -> dict:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _finite(values: np.ndarray) -> list:
    """Numbers as JSON-able floats, non-finite as None (null), like the recordings."""
    out = values.tolist()
    if not np.all(np.isfinite(values)):
        out = [v if np.isfinite(v) else None for v in np.ravel(values).tolist()]
    return out


class LiveView:
    """The live Foxglove view of a teach session.

    Args:
        port: TCP port on 127.0.0.1 (0: any free port; `port` tells which).
        scene: the /scene entities of the cell (wtp.recording.scene.robot_entities).
        schemas: schema name -> JSON Schema of the recordings' channels.
        channels: (topic, schema name, frame_id) of the per-tick channels to serve.
        tf_frames: the /tf child frames, the rows of `link_poses`.
        joint_names, wrench_names: names in /joint_states and the order of the wrenches' rows.
        rate_hz: most publications per second of wall time.
        scene_every_s: the scene is sent again this often [s, wall].
    """

    def __init__(self, port: int, scene: list[dict], schemas: dict, channels, tf_frames, joint_names, wrench_names,
                 rate_hz: float = 50.0, scene_every_s: float = 1.0):
        import foxglove

        from wtp.recording.scene import SCENE_TOPIC, SCENE_UPDATE_SCHEMA, scene_update

        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise WtpError(f"--port: expected a TCP port 0..65535, got {port!r}")
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="wtp teach", host=HOST, port=port, context=self._context)
        except Exception as error:  # the SDK raises RuntimeError for a port in use, among others
            raise WtpError(f"--live: cannot serve on {HOST}:{port}: {error}") from None
        self.port = int(self.server.port)
        self._period_s = 1.0 / rate_hz
        self._scene_every_s = scene_every_s
        self._next_s = 0.0
        self._next_scene_s = 0.0
        self._scene_update = scene_update
        self._tf_frames, self._joint_names, self._wrench_names = tuple(tf_frames), list(joint_names), tuple(wrench_names)
        self._channels = {topic: foxglove.Channel(topic, schema=schemas[schema], context=self._context)
                          for topic, schema, _ in channels}
        self._frame_ids = {topic: frame for topic, _, frame in channels}
        self._scene_channel = foxglove.Channel(SCENE_TOPIC, schema=SCENE_UPDATE_SCHEMA, context=self._context)
        self._scene_entities = list(scene)
        self._scene_bytes = b""
        self._time_ns = 0
        self.published = 0

    @property
    def url(self) -> str:
        """The address to open in Foxglove (Open connection > Foxglove WebSocket)."""
        return f"ws://{HOST}:{self.port}"

    def due(self) -> bool:
        """True when the next tick should be published (at most rate_hz per second of wall time)."""
        return time.perf_counter() >= self._next_s

    def publish(self, t: float, q, qd, tau, tcp_position, tcp_quaternion_xyzw, wrenches, link_poses) -> None:
        """One tick's state: t [s]; q, qd, tau (7,); TCP in world; wrenches (len(wrench_names), 6) at ft_sensor;
        link_poses (len(tf_frames), 7) rows x, y, z, qx, qy, qz, qw in world."""
        now = time.perf_counter()
        self._next_s = now + self._period_s
        time_ns = int(round(t * 1e9))
        self._time_ns = time_ns
        stamp = _ts(time_ns)
        if now >= self._next_scene_s:
            self._next_scene_s = now + self._scene_every_s
            self._send_scene()
        channels = self._channels
        log = self._log
        if "/tf" in channels and channels["/tf"].has_sinks():
            rows = np.asarray(link_poses, dtype=float)
            log("/tf", {"transforms": [
                {"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": frame,
                 "translation": _xyz(_finite(row[:3])),
                 "rotation": dict(zip("xyzw", _finite(row[3:])))} for frame, row in zip(self._tf_frames, rows)]},
                time_ns)
        if "/tcp" in channels and channels["/tcp"].has_sinks():
            log("/tcp", {"timestamp": stamp, "frame_id": self._frame_ids["/tcp"],
                         "pose": {"position": _xyz(_finite(np.asarray(tcp_position, float))),
                                  "orientation": dict(zip("xyzw", _finite(np.asarray(tcp_quaternion_xyzw, float))))}},
                time_ns)
        if "/joint_states" in channels and channels["/joint_states"].has_sinks():
            log("/joint_states", {"timestamp": stamp, "name": self._joint_names,
                                  "position": _finite(np.asarray(q, float)), "velocity": _finite(np.asarray(qd, float)),
                                  "effort": _finite(np.asarray(tau, float))}, time_ns)
        for name, wrench in zip(self._wrench_names, wrenches):
            topic = f"/wrench/{name}"
            if topic in channels and channels[topic].has_sinks():
                values = _finite(np.asarray(wrench, float))
                log(topic, {"timestamp": stamp, "frame_id": "ft_sensor", "force": dict(zip("xyz", values[:3])),
                            "torque": dict(zip("xyz", values[3:]))}, time_ns)
        self.published += 1

    def _log(self, topic: str, message: dict, time_ns: int) -> None:
        self._channels[topic].log(json.dumps(message, allow_nan=False).encode(), log_time=time_ns)

    def _send_scene(self) -> None:
        if not self._scene_channel.has_sinks():
            return
        if not self._scene_bytes:
            self._scene_bytes = json.dumps(self._scene_update(self._scene_entities, 0), allow_nan=False).encode()
        self._scene_channel.log(self._scene_bytes, log_time=self._time_ns)

    def add_scene_entities(self, entities: list[dict]) -> None:
        """Add (or replace, by id) entities of the scene, e.g. the taught path at the session's end; sent now."""
        ids = {e["id"] for e in entities}
        self._scene_entities = [e for e in self._scene_entities if e["id"] not in ids] + list(entities)
        self._scene_bytes = b""
        self._send_scene()

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.server.stop()


def live_view(model, port: int = DEFAULT_PORT) -> LiveView:
    """The live view of a teach session in the cell `model` (compiled MuJoCo): the teach channels that change
    per tick and /tf, with the cell's scene."""
    from wtp.names import JOINT_NAMES, TF_FRAMES, WRENCH_NAMES
    from wtp.recording.channels import SCHEMAS, TEACH_CHANNELS, Layout
    from wtp.recording.scene import robot_entities

    channels = [(spec.topic, spec.schema, spec.frame_id) for spec in TEACH_CHANNELS
                if spec.per_tick or spec.layout is Layout.TRANSFORMS]
    return LiveView(port, robot_entities(model, TF_FRAMES), SCHEMAS, channels, TF_FRAMES, JOINT_NAMES, WRENCH_NAMES)
