"""`wtp teach --live`: the session's channels served to the Foxglove app while it runs (Foxglove's WebSocket protocol).

A `LiveView` starts foxglove-sdk's WebSocket server, bound to 127.0.0.1 only (never another
interface), on its own `foxglove.Context` (nothing else of the process is published). It
advertises the channels of teach.mcap that a live view needs, with the same JSON Schemas and
message layouts as the recording: /tf, /tcp, /joint_states, /wrench/<name> (the five wrenches; not
/joint_reference, which is for the report's offline re-run),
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
import math
import time

import numpy as np

from wtp.errors import WtpError

DEFAULT_PORT = 8765
HOST = "127.0.0.1"


_SLOT = "\u0000number"
"""Placeholder of a number in a message's JSON skeleton (json.dumps writes it escaped; no name contains it)."""


class _Null:
    """A non-finite number in a message: `%r` writes JSON's null, as the recordings do."""

    def __repr__(self) -> str:
        return "null"


_NULL = _Null()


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
        # One buffer for every number of a tick; a channel's numbers are a slice of it, in its template's order.
        n_tf, n_wrenches = 7 * len(self._tf_frames), 6 * len(self._wrench_names)
        self._flat = np.zeros(n_tf + 7 + 21 + n_wrenches)
        flat = self._flat
        self._views = {"/tf": flat[:n_tf].reshape(-1, 7), "tcp_position": flat[n_tf:n_tf + 3],
                       "tcp_quaternion": flat[n_tf + 3:n_tf + 7], "/joint_states": flat[n_tf + 7:n_tf + 28].reshape(3, 7),
                       "wrenches": flat[n_tf + 28:].reshape(-1, 6)}
        spans = {"/tf": (0, n_tf), "/tcp": (n_tf, n_tf + 7), "/joint_states": (n_tf + 7, n_tf + 28),
                 **{f"/wrench/{name}": (n_tf + 28 + 6 * i, n_tf + 34 + 6 * i) for i, name in enumerate(wrench_names)}}
        self._templates = {}
        for topic, schema, frame in channels:
            channel = foxglove.Channel(topic, schema=schemas[schema], context=self._context)
            skeleton, rows = self._skeleton(topic, frame)
            template = json.dumps(skeleton).replace("%", "%%").replace(json.dumps(_SLOT), "%r")
            self._templates[topic] = (channel, template, rows, *spans[topic])
        self._scene_channel = foxglove.Channel(SCENE_TOPIC, schema=SCENE_UPDATE_SCHEMA, context=self._context)
        self._scene_entities = list(scene)
        self._scene_bytes = b""
        self._time_ns = 0
        self.published = 0

    def _skeleton(self, topic: str, frame_id: str) -> tuple[dict, int]:
        """The JSON layout of a channel's message (the recordings' layout) with a slot for every number, in the
        order publish() fills them, and how many rows (timestamp + numbers) it holds."""
        n = _SLOT
        stamp = {"sec": n, "nsec": n}
        xyz = {"x": n, "y": n, "z": n}
        xyzw = {"x": n, "y": n, "z": n, "w": n}
        if topic == "/tf":
            return {"transforms": [{"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": child,
                                    "translation": xyz, "rotation": xyzw} for child in self._tf_frames]}, \
                len(self._tf_frames)
        if topic == "/tcp":
            return {"timestamp": stamp, "frame_id": frame_id, "pose": {"position": xyz, "orientation": xyzw}}, 1
        if topic == "/joint_states":
            joints = [n] * len(self._joint_names)
            return {"timestamp": stamp, "name": self._joint_names, "position": joints, "velocity": joints,
                    "effort": joints}, 1
        if topic.startswith("/wrench/"):
            return {"timestamp": stamp, "frame_id": frame_id, "force": xyz, "torque": xyz}, 1
        raise ValueError(f"{topic}: the live view has no layout for this channel")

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
        if now >= self._next_scene_s:
            self._next_scene_s = now + self._scene_every_s
            self._send_scene()
        sec, nsec = divmod(time_ns, 1_000_000_000)
        v = self._views
        v["/tf"][:] = link_poses
        v["tcp_position"][:] = tcp_position
        v["tcp_quaternion"][:] = tcp_quaternion_xyzw
        v["/joint_states"][:] = (q, qd, tau)
        v["wrenches"][:] = wrenches
        flat = self._flat
        values = flat.tolist()
        if not np.isfinite(flat).all():
            values = [x if math.isfinite(x) else _NULL for x in values]
        for channel, template, rows, start, stop in self._templates.values():
            if not channel.has_sinks():
                continue  # nothing is encoded for a channel nobody watches
            per_row = (stop - start) // rows
            args = []
            for row in range(rows):  # each row (a /tf transform, or the whole message) starts with its timestamp
                args += (sec, nsec, *values[start + row * per_row:start + (row + 1) * per_row])
            channel.log((template % tuple(args)).encode(), log_time=time_ns)
        self.published += 1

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
                if (spec.per_tick or spec.layout is Layout.TRANSFORMS) and spec.topic != "/joint_reference"]
    return LiveView(port, robot_entities(model, TF_FRAMES), SCHEMAS, channels, TF_FRAMES, JOINT_NAMES, WRENCH_NAMES)
