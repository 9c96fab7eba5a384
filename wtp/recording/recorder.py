"""MCAP recording of every control tick: the teach session writes OUT/teach.mcap, the replay OUT/replay.mcap.

A `Recorder` copies each tick's numbers into preallocated numpy buffers (a few microseconds) and,
every `flush_every_s` of simulated time (default 1 s), encodes the whole buffer at once into the
JSON messages of one MCAP chunk, vectorised, in the calling thread; a writer thread then
compresses it with zstd and writes it (`background_writes`, default; zstd releases the GIL, and
the file's bytes are the same as when everything runs in the calling thread). `read_recording`
decodes a file back into numpy arrays; `summarize` counts the messages per channel.

Channels (topic, schema, rate, content). Teach uses `TEACH_CHANNELS`, replay `replay_channels()`:

==============================  ========================  ==========  =====================================================
topic                           schema                    rate        content
==============================  ========================  ==========  =====================================================
/tf                             foxglove.FrameTransforms  tf_rate_hz  world -> link1..link7, ft_sensor, tcp (for viewing; 50 Hz)
/tcp                            foxglove.PoseInFrame      every tick  TCP pose in `world` [m], quaternion x, y, z, w
/joint_states                   wtp.JointState            every tick  position = measured q [rad], velocity = estimated qd
                                                                      [rad/s], effort = servo torque [N m]
/wrench/raw                     wtp.Wrench                every tick  sensor reading: wrench the tool exerts on the sensor
/wrench/noncontact              wtp.Wrench                every tick  estimated non-contact wrench V phi (same convention)
/wrench/contact                 wtp.Wrench                every tick  operator's wrench on the tool, after the threshold
/wrench/contact_unthresholded   wtp.Wrench                every tick  operator's wrench on the tool, before the threshold
/wrench/operator_truth          wtp.Wrench                every tick  the simulator's true operator wrench on the tool
/keyframes                      wtp.Keyframe              event       significant pose: index, kind stop|via|mark, label, q, tcp
/events                         wtp.Event                 event       kind (stop, tare, fault, limit, info, ...), message, data
/tcp_reference (replay)         foxglove.PoseInFrame      every tick  TCP reference pose in `world`
/joint_reference (replay)       wtp.JointState            every tick  position q_ref [rad], velocity qd_ref [rad/s],
                                                                      effort qdd_ref [rad/s^2] (or empty)
==============================  ========================  ==========  =====================================================

Every wrench is [fx, fy, fz, tx, ty, tz] in [N, N m] at the ft_sensor origin in ft_sensor axes
(`frame_id` "ft_sensor"). Sign conventions (see wtp.cell.sensor): raw and noncontact are the wrench the
tool exerts on the sensor; contact, contact_unthresholded and operator_truth are the operator's
wrench on the tool, so that contact - operator_truth is the estimation error.

Conventions of the file:
- MCAP, zstd chunk compression (one chunk per flush), JSON messages (`message_encoding` "json") with
  JSON Schemas (schema encoding "jsonschema"); Foxglove's schemas where one exists, so the file
  opens in Foxglove. Log time = publish time = message timestamp = simulation time [ns] (a session
  starts at t = 0).
- Numbers: every float is written in fixed point with 9 decimal places, right-aligned in a field
  of 16 characters (wider in a chunk that holds |x| >= 1e5; JSON allows the spaces), so a value
  read back differs from the recorded one by at most 5e-10 + 2e-16 |x| (SI units: 0.5 nm,
  0.5 nrad, 0.5 nN). |x| < 1000 is formatted vectorised, larger values by Python's "%.9f".
  JSON has no NaN or infinity: non-finite numbers are written as `null` and read back as NaN.
- File safety: the recorder writes `NAME.part` beside the final name and renames it atomically on
  `close()`; used as a context manager it also closes (flushes, writes the MCAP summary, renames)
  when the block raises, KeyboardInterrupt included. A crash that kills the process leaves
  `NAME.part` without summary, missing at most the last one or two flush intervals;
  `recover_recording(NAME.part)` keeps its complete chunks and finishes it as NAME.

Use (teach; replay adds q_reference=, qd_reference=, qdd_reference=, tcp_reference= to record)::

    with Recorder(out / "teach.mcap", TEACH_CHANNELS, RecordingParams(tick_rate_hz=500)) as recorder:
        recorder.event("tare", "initial tare, tool on, at rest")
        while teaching:
            links = kinematics_rows() if recorder.tf_due else None  # (9, 7) x y z qx qy qz qw
            recorder.record(t, q, qd, tau, (tcp_p, tcp_q_xyzw), wrenches, links)
    recording = read_recording(out / "teach.mcap")
"""

from __future__ import annotations

import io
import json
import math
import os
import queue
import re
import struct
import threading
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _package_version
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)

from wtp.errors import WtpError

try:
    __version__ = _package_version("wtp")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"

__all__ = [
    "ChannelSpec", "EVENT_KINDS", "JOINT_NAMES", "KEYFRAME_KINDS", "Layout", "Recorder", "Recording", "RecordingError",
    "RecordingParams", "SCHEMAS", "TEACH_CHANNELS", "TF_FRAMES", "WRENCH_NAMES", "read_recording",
    "measure_record_cost", "recover_recording", "replay_channels", "summarize",
]

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
"""Joint names written in wtp.JointState (those of wtp.model.robot and the MJCF model)."""

TF_FRAMES = tuple(f"link{i}" for i in range(1, 8)) + ("ft_sensor", "tcp")
"""Child frames of `world` on /tf, in the order of the rows of `link_poses`."""

WRENCH_NAMES = ("raw", "noncontact", "contact", "contact_unthresholded", "operator_truth")
"""Wrenches recorded on /wrench/<name>, in the order of a (5, 6) `wrenches` array."""

KEYFRAME_KINDS = ("stop", "via", "mark")
EVENT_KINDS = ("stop", "tare", "fault", "limit", "info", "mark")
"""Usual event kinds (any non-empty string is accepted)."""

PART_SUFFIX = ".part"
REQUIRED_TOPICS = ("/joint_states", "/tcp")
METADATA_NAME = "wtp.recording"
NUMBER_FORMAT = "fixed point, 9 decimal places (|error| <= 5e-10 + 2e-16 |x|); non-finite as null"


class RecordingError(WtpError):
    """A recording cannot be written or read; the message names the file."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


# --------------------------------------------------------------------------------------------
# JSON Schemas (Foxglove's definitions for foxglove.*; wtp's own for wtp.*)
# --------------------------------------------------------------------------------------------

def _time_schema(description: str) -> dict:
    return {"type": "object", "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "description": description}


def _vector3_schema(description: str) -> dict:
    return {"title": "foxglove.Vector3", "description": description, "type": "object",
            "properties": {axis: {"type": "number", "description": f"{axis} coordinate length"} for axis in "xyz"}}


def _quaternion_schema(description: str) -> dict:
    return {"title": "foxglove.Quaternion", "description": description, "type": "object",
            "properties": {axis: {"type": "number", "description": f"{axis} value"} for axis in "xyzw"}}


def _pose_schema() -> dict:
    return {"title": "foxglove.Pose", "description": "Pose in 3D space", "type": "object",
            "properties": {"position": _vector3_schema("Point denoting position in 3D space"),
                           "orientation": _quaternion_schema("Quaternion denoting orientation in 3D space")}}


# Numbers are typed "number" although a non-finite one is written as null: Foxglove's JSON Schema
# reader accepts only single types (and objects with "properties").
def _number_array_schema(description: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "description": description + " (null: not finite)"}


def _xyz_schema(description: str) -> dict:
    return {"type": "object", "description": description + " (null: not finite)",
            "properties": {axis: {"type": "number"} for axis in "xyz"}}


POSE_IN_FRAME_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "$comment": "Foxglove's schema; written by wtp.recording (non-finite numbers as null)",
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Timestamp of pose"),
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": _pose_schema(),
    },
}

FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "$comment": "Foxglove's schema; written by wtp.recording (non-finite numbers as null)",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": _time_schema("Timestamp of transform"),
                    "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": _vector3_schema("Translation component of the transform"),
                    "rotation": _quaternion_schema("Rotation component of the transform"),
                },
            },
            "description": "Array of transforms",
        }
    },
}

JOINT_STATE_SCHEMA = {
    "title": "wtp.JointState",
    "description": ("Joint states of the arm, shaped like sensor_msgs/JointState (arrays in the order of "
                    "`name`; an unused array is empty; non-finite numbers are null). /joint_states: position = "
                    "measured joint positions [rad], velocity = estimated joint velocities [rad/s], effort = "
                    "servo joint torques [N m]. /joint_reference: position = q_ref [rad], velocity = qd_ref "
                    "[rad/s], effort = qdd_ref [rad/s^2] (or empty)."),
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Simulation time of the tick"),
        "name": {"type": "array", "items": {"type": "string"}, "description": "Joint names"},
        "position": _number_array_schema("Joint positions [rad]"),
        "velocity": _number_array_schema("Joint velocities [rad/s]"),
        "effort": _number_array_schema("Joint torques [N m] (/joint_reference: accelerations [rad/s^2])"),
    },
    "required": ["timestamp", "name", "position", "velocity", "effort"],
}

WRENCH_SCHEMA = {
    "title": "wtp.Wrench",
    "description": ("A wrench, force [N] and torque [N m], at the origin of frame_id (ft_sensor) in its axes; "
                    "non-finite numbers are null. /wrench/raw, /wrench/noncontact: wrench the tool exerts on "
                    "the sensor, at and in ft_sensor. /wrench/contact, /wrench/contact_unthresholded, "
                    "/wrench/operator_truth: operator's wrench on the tool at ft_sensor (in ft_sensor axes)."),
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Simulation time of the tick"),
        "frame_id": {"type": "string", "description": "Frame of the wrench: ft_sensor"},
        "force": _xyz_schema("Force [N]"),
        "torque": _xyz_schema("Torque about the frame origin [N m]"),
    },
    "required": ["timestamp", "frame_id", "force", "torque"],
}

KEYFRAME_SCHEMA = {
    "title": "wtp.Keyframe",
    "description": ("A significant pose of the taught program: a stop, a via point or a pose the operator "
                    "marked, with the joint positions and the TCP pose in frame_id (world)."),
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Simulation time of the pose"),
        "index": {"type": "integer", "minimum": 0, "description": "Index of the pose in the program"},
        "kind": {"type": "string", "enum": list(KEYFRAME_KINDS), "description": "stop, via or mark"},
        "label": {"type": "string", "description": "Label given by the operator or the extraction"},
        "q": _number_array_schema("Joint positions [rad]"),
        "frame_id": {"type": "string", "description": "Frame of the TCP pose: world"},
        "tcp": _pose_schema(),
    },
    "required": ["timestamp", "index", "kind", "label", "q", "frame_id", "tcp"],
}

EVENT_SCHEMA = {
    "title": "wtp.Event",
    "description": "Something that happened during the session; non-finite numbers in data are null.",
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Simulation time of the event"),
        "kind": {"type": "string", "description": "e.g. " + ", ".join(EVENT_KINDS)},
        "message": {"type": "string", "description": "One line for humans"},
        "data": {"type": "object", "properties": {}, "description": "Optional details (any keys)"},
    },
    "required": ["timestamp", "kind", "message"],
}

SCHEMAS: dict[str, dict] = {s["title"]: s for s in (
    POSE_IN_FRAME_SCHEMA, FRAME_TRANSFORMS_SCHEMA, JOINT_STATE_SCHEMA, WRENCH_SCHEMA, KEYFRAME_SCHEMA, EVENT_SCHEMA)}
"""Schema name -> JSON Schema, as written into the file (schema encoding "jsonschema")."""


# --------------------------------------------------------------------------------------------
# Declarative channel set
# --------------------------------------------------------------------------------------------

class Layout(str, Enum):
    """The kind of a channel's per-tick numeric row, which fixes its JSON template."""

    JOINT_STATE = "joint_state"  # fields: position (7), velocity (7), effort (7); None -> empty array
    POSE = "pose"                # fields: position (3), orientation x, y, z, w (4)
    WRENCH = "wrench"            # field: force and torque (6)
    TRANSFORMS = "transforms"    # the `link_poses` rows (one per TF frame: x, y, z, qx, qy, qz, qw), decimated
    KEYFRAME = "keyframe"        # event-like: Recorder.keyframe
    EVENT = "event"              # event-like: Recorder.event


FIELD_WIDTHS = {"q": 7, "qd": 7, "tau": 7, "tcp_position": 3, "tcp_quaternion_xyzw": 4,
                "q_reference": 7, "qd_reference": 7, "qdd_reference": 7,
                "tcp_reference_position": 3, "tcp_reference_quaternion_xyzw": 4,
                **{f"wrench.{name}": 6 for name in WRENCH_NAMES}}
"""Per-tick numeric fields a channel can be fed from, with their widths. Wrench fields are
`wrench.<name>` (any name; the five of WRENCH_NAMES are the teach set)."""

_LAYOUT_WIDTHS = {Layout.JOINT_STATE: (7, 7, 7), Layout.POSE: (3, 4), Layout.WRENCH: (6,),
                  Layout.TRANSFORMS: (), Layout.KEYFRAME: (), Layout.EVENT: ()}
_LAYOUT_SCHEMAS = {Layout.JOINT_STATE: "wtp.JointState", Layout.POSE: "foxglove.PoseInFrame",
                   Layout.WRENCH: "wtp.Wrench", Layout.TRANSFORMS: "foxglove.FrameTransforms",
                   Layout.KEYFRAME: "wtp.Keyframe", Layout.EVENT: "wtp.Event"}


_POSE_FIELDS = (("tcp_position", "tcp_quaternion_xyzw"), ("tcp_reference_position", "tcp_reference_quaternion_xyzw"))


def _field_width(name: str) -> int | None:
    if name in FIELD_WIDTHS:
        return FIELD_WIDTHS[name]
    return 6 if name.startswith("wrench.") and len(name) > len("wrench.") else None


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: its topic, schema, row layout, and the per-tick fields that feed the row.

    Attributes:
        topic: MCAP topic, e.g. "/joint_states".
        layout: kind of row (fixes the JSON template and the fields expected).
        fields: per-tick field names (see FIELD_WIDTHS) in layout order; None = empty array (JointState).
        frame_id: frame written in the message (PoseInFrame "world", Wrench "ft_sensor").
        description: what the channel holds, with units and sign convention (channel metadata).
    """

    topic: str
    layout: Layout
    fields: tuple[str | None, ...] = ()
    frame_id: str = ""
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "layout", Layout(self.layout))
        object.__setattr__(self, "fields", tuple(self.fields))
        if not self.topic.startswith("/"):
            raise RecordingError("channel spec", f"topic {self.topic!r} must start with '/'")
        widths = _LAYOUT_WIDTHS[self.layout]
        if len(self.fields) != len(widths):
            raise RecordingError("channel spec", f"{self.topic}: layout {self.layout.value} takes "
                                                 f"{len(widths)} fields, got {self.fields!r}")
        if self.layout is Layout.POSE and self.fields not in _POSE_FIELDS:
            raise RecordingError("channel spec", f"{self.topic}: pose fields must be one of {_POSE_FIELDS}")
        for name, width in zip(self.fields, widths):
            if name is None and self.layout is Layout.JOINT_STATE:
                continue
            if name is None or _field_width(name) != width:
                raise RecordingError("channel spec", f"{self.topic}: field {name!r} is not a known field of "
                                                     f"width {width} (known: {', '.join(FIELD_WIDTHS)})")

    @property
    def schema(self) -> str:
        """Name of the channel's schema."""
        return _LAYOUT_SCHEMAS[self.layout]

    @property
    def per_tick(self) -> bool:
        """True for channels with one message every tick."""
        return bool(self.fields)


def _wrench_spec(name: str) -> ChannelSpec:
    on_sensor = name in ("raw", "noncontact")
    convention = ("wrench the tool exerts on the sensor, at and in ft_sensor" if on_sensor
                  else "operator's wrench on the tool at ft_sensor (in ft_sensor axes)")
    what = {"raw": "sensor reading", "noncontact": "estimated non-contact wrench (V phi)",
            "contact": "estimated contact wrench after the threshold",
            "contact_unthresholded": "estimated contact wrench before the threshold",
            "operator_truth": "the simulator's true operator wrench"}.get(name, name)
    return ChannelSpec(f"/wrench/{name}", Layout.WRENCH, (f"wrench.{name}",), "ft_sensor",
                       f"{what}: {convention} [N, N m]")


TEACH_CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("/tf", Layout.TRANSFORMS, (), "world",
                "world -> link1..link7, ft_sensor, tcp; translation [m], rotation quaternion x, y, z, w"),
    ChannelSpec("/tcp", Layout.POSE, ("tcp_position", "tcp_quaternion_xyzw"), "world",
                "TCP pose in world: position [m], orientation quaternion x, y, z, w"),
    ChannelSpec("/joint_states", Layout.JOINT_STATE, ("q", "qd", "tau"), "",
                "position: measured q [rad]; velocity: estimated qd [rad/s]; effort: servo torque [N m]"),
    *(_wrench_spec(name) for name in WRENCH_NAMES),
    ChannelSpec("/keyframes", Layout.KEYFRAME, (), "world", "significant poses: index, kind, label, q, TCP pose"),
    ChannelSpec("/events", Layout.EVENT, (), "", "session events: kind, message, optional data"),
)
"""The channels of OUT/teach.mcap."""


def replay_channels(reference_acceleration: bool = True) -> tuple[ChannelSpec, ...]:
    """The channels of OUT/replay.mcap: those of teaching plus /tcp_reference and /joint_reference
    (effort = qdd_ref [rad/s^2], or empty when `reference_acceleration` is False)."""
    effort = "qdd_reference" if reference_acceleration else None
    return TEACH_CHANNELS + (
        ChannelSpec("/tcp_reference", Layout.POSE, ("tcp_reference_position", "tcp_reference_quaternion_xyzw"),
                    "world", "TCP reference pose in world: position [m], orientation quaternion x, y, z, w"),
        ChannelSpec("/joint_reference", Layout.JOINT_STATE, ("q_reference", "qd_reference", effort), "",
                    "position: q_ref [rad]; velocity: qd_ref [rad/s]; effort: "
                    + ("qdd_ref [rad/s^2]" if reference_acceleration else "empty")),
    )


@dataclass(frozen=True)
class RecordingParams:
    """How a Recorder samples and writes.

    Attributes:
        tick_rate_hz: control ticks per second [Hz] (sets the /tf decimation and the flush interval).
        tf_rate_hz: /tf messages per second [Hz]: every round(tick_rate_hz / tf_rate_hz)-th tick.
        flush_every_s: simulated time buffered per chunk [s] (what a hard crash can lose, twice that
            with background writes).
        compression_level: zstd level of the chunks (1: fastest of the normal levels).
        background_writes: compress and write the chunks in a writer thread (zstd releases the GIL,
            so this takes the compression off the control loop); the file is the same either way.
        joint_names: names in wtp.JointState.
        tf_frames: child frames of world on /tf, in the order of the rows of `link_poses`.
    """

    tick_rate_hz: float = 500.0
    tf_rate_hz: float = 50.0
    flush_every_s: float = 1.0
    compression_level: int = 1
    background_writes: bool = True
    joint_names: tuple[str, ...] = JOINT_NAMES
    tf_frames: tuple[str, ...] = TF_FRAMES

    def __post_init__(self):
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "tf_frames", tuple(self.tf_frames))
        if not (math.isfinite(self.tick_rate_hz) and self.tick_rate_hz > 0):
            raise RecordingError("recording params", f"tick_rate_hz must be > 0, got {self.tick_rate_hz}")
        if not (math.isfinite(self.tf_rate_hz) and self.tf_rate_hz > 0):
            raise RecordingError("recording params", f"tf_rate_hz must be > 0, got {self.tf_rate_hz}")
        if not (math.isfinite(self.flush_every_s) and self.flush_every_s > 0):
            raise RecordingError("recording params", f"flush_every_s must be > 0, got {self.flush_every_s}")
        if not -7 <= self.compression_level <= 22:
            raise RecordingError("recording params", f"compression_level must be in -7..22, got "
                                                     f"{self.compression_level}")
        if len(self.joint_names) != 7 or not self.tf_frames:
            raise RecordingError("recording params", "7 joint names and at least one TF frame are needed")

    @property
    def tf_every_ticks(self) -> int:
        """Ticks between two /tf messages (>= 1)."""
        return max(1, round(self.tick_rate_hz / self.tf_rate_hz))

    @property
    def flush_every_ticks(self) -> int:
        """Ticks per chunk (>= 1)."""
        return max(1, round(self.flush_every_s * self.tick_rate_hz))


# --------------------------------------------------------------------------------------------
# Fast fixed-width JSON numbers: a whole (n, k) block at once
# --------------------------------------------------------------------------------------------

_WORD = np.dtype("<u4")  # 4 ASCII characters in memory order, whatever the machine's byte order


def _words(strings) -> np.ndarray:
    return np.frombuffer("".join(strings).encode("ascii"), dtype=_WORD).copy()


# A number |x| < 1000 is four 4-byte words: sign and integer digits right-aligned, "." and 3
# decimals, 4 decimals, 2 decimals and 2 spaces, e.g. "  -1" ".234" "5678" "90  ".
_INTEGER_WORDS = _words([f"{i:4d}" for i in range(1000)] + [f"{'-' + str(i):>4s}" for i in range(1000)])
_DOT3_WORDS = _words([f".{i:03d}" for i in range(1000)])
_DIGIT4_WORDS = _words([f"{i:04d}" for i in range(10_000)])
_DIGIT2_WORDS = _words([f"{i:02d}  " for i in range(100)])
_WORD_SPACES = _words(["    "])[0]
_WORD_NULL = _words(["null"])[0]
_FAST_LIMIT = 999.999999999  # below: the vectorised path; at or above: Python's "%.9f"
_ROUND = 6755399441055744.0  # 1.5 * 2**52: (y + _ROUND) - _ROUND rounds y to an integer, half to even
NUMBER_WORDS = 4
"""Width of a number in 4-byte words (16 bytes) unless a block holds a value of 1e5 or more."""


class _NumberFormatter:
    """Writes (n, k) float blocks as fixed-width JSON numbers with 9 decimal places, non-finite as
    null; scratch arrays are allocated once (fresh large temporaries cost page faults)."""

    def __init__(self, rows: int, columns: int):
        shape = (rows, columns)
        self.magnitude, self.whole, self.fraction, self.scratch = (np.empty(shape) for _ in range(4))
        self.index = np.empty(shape, dtype=np.intp)
        self.flag, self.negative = np.empty(shape, dtype=bool), np.empty(shape, dtype=bool)
        self.word = np.empty(shape, dtype=_WORD)
        self.words = np.empty((rows, columns, NUMBER_WORDS), dtype=_WORD)

    def format(self, values: np.ndarray) -> np.ndarray:
        """(n, k) floats -> (n, k, W) uint32 words of ASCII text (W = 4 unless a value needs more);
        the result is a view of scratch memory, valid until the next call."""
        n, k = values.shape
        magnitude, whole, fraction, scratch = (a[:n, :k] for a in (self.magnitude, self.whole, self.fraction,
                                                                     self.scratch))
        index, flag, negative, word = (a[:n, :k] for a in (self.index, self.flag, self.negative, self.word))
        words = self.words[:n, :k]
        np.abs(values, out=magnitude)
        with np.errstate(invalid="ignore"):
            np.less(magnitude, _FAST_LIMIT, out=flag)  # False for NaN and inf too
        slow = None if flag.all() else np.argwhere(~flag)
        if slow is not None:
            np.copyto(magnitude, 0.0, where=~flag)
        np.floor(magnitude, out=whole)
        np.subtract(magnitude, whole, out=fraction)  # exact
        fraction *= 1e9
        fraction += _ROUND
        fraction -= _ROUND
        np.greater_equal(fraction, 1e9, out=flag)  # the rounded fraction carries into the integer
        np.subtract(fraction, 1e9, out=fraction, where=flag)
        np.add(whole, 1.0, out=whole, where=flag)
        np.less(values, 0.0, out=negative)
        np.add(whole, fraction, out=scratch)
        np.greater(scratch, 0.0, out=flag)
        negative &= flag  # no "-0.000000000"
        np.multiply(negative, 1000.0, out=scratch)
        scratch += whole
        np.copyto(index, scratch, casting="unsafe")
        np.take(_INTEGER_WORDS, index, out=word)
        words[..., 0] = word
        for table, scale in ((_DOT3_WORDS, 1e6), (_DIGIT4_WORDS, 1e2), (_DIGIT2_WORDS, 1.0)):
            if scale == 1.0:
                np.copyto(index, fraction, casting="unsafe")
            else:
                np.add(fraction, 0.5, out=scratch)
                scratch *= 1.0 / scale
                np.floor(scratch, out=scratch)
                np.copyto(index, scratch, casting="unsafe")
                scratch *= scale
                fraction -= scratch
            np.take(table, index, out=word)
            words[..., 1 + (scale < 1e6) + (scale < 1e2)] = word
        if slow is None:
            return words
        return self._slow_numbers(values, words, slow)

    @staticmethod
    def _slow_numbers(values: np.ndarray, words: np.ndarray, slow: np.ndarray) -> np.ndarray:
        """Overwrites NaN/inf with null and |x| >= 1000 with "%.9f" (repr from 1e15), widening the
        block if needed."""
        texts = []
        for i, j in slow:
            x = float(values[i, j])
            if not math.isfinite(x):
                texts.append((i, j, None))
            else:  # repr (exact, short) where "%.9f" would print more digits than a double holds
                texts.append((i, j, ("%.9f" % x if abs(x) < 1e15 else repr(x)).encode("ascii")))
        longest = max((len(t) for _, _, t in texts if t is not None), default=0)
        width = max(NUMBER_WORDS, -(-longest // 4))
        if width > NUMBER_WORDS:
            wide = np.full(words.shape[:2] + (width,), _WORD_SPACES, dtype=_WORD)
            wide[..., width - NUMBER_WORDS:] = words
            words = wide
        text = words.view(np.uint8)
        for i, j, literal in texts:
            text[i, j] = 32
            if literal is None:
                text[i, j, :4] = np.frombuffer(b"null", dtype=np.uint8)
            else:
                text[i, j, 4 * width - len(literal):] = np.frombuffer(literal, dtype=np.uint8)
        return words


def _format_timestamps(time_ns: np.ndarray) -> np.ndarray:
    """(n,) int64 [ns] -> (n, L) uint8 text of foxglove times {"sec": s, "nsec": ns}, fixed width."""
    sec, nsec = np.divmod(time_ns, 1_000_000_000)
    sec_width = len(str(int(sec.max()))) if sec.size else 1
    template = '{"sec":%' + str(sec_width) + 'd,"nsec":%9d}'
    flat = np.column_stack([sec, nsec]).ravel().tolist()
    text = ((template * len(time_ns)) % tuple(flat)).encode("ascii")
    return np.frombuffer(text, dtype=np.uint8).reshape(len(time_ns), -1)


# JSON templates: _TS stands for a timestamp object, _NUM for the next number of the row.
_TS, _NUM = "\x01", "\x02"


def _xyz(keys: str) -> str:
    return ",".join(f'"{key}":{_NUM}' for key in keys)


def _json_template(spec: ChannelSpec, params: RecordingParams) -> str:
    """The JSON text of one message of `spec`, with _TS and _NUM placeholders (numbers in row order)."""
    if spec.layout is Layout.JOINT_STATE:
        arrays = ",".join(f'"{key}":[' + (",".join([_NUM] * 7) if name is not None else "") + "]"
                          for key, name in zip(("position", "velocity", "effort"), spec.fields))
        return f'{{"timestamp":{_TS},"name":{json.dumps(list(params.joint_names), separators=(",", ":"))},{arrays}}}'
    if spec.layout is Layout.POSE:
        return (f'{{"timestamp":{_TS},"frame_id":{json.dumps(spec.frame_id)},"pose":{{"position":{{{_xyz("xyz")}}},'
                f'"orientation":{{{_xyz("xyzw")}}}}}}}')
    if spec.layout is Layout.WRENCH:
        return (f'{{"timestamp":{_TS},"frame_id":{json.dumps(spec.frame_id)},"force":{{{_xyz("xyz")}}},'
                f'"torque":{{{_xyz("xyz")}}}}}')
    if spec.layout is Layout.TRANSFORMS:
        parent = json.dumps(spec.frame_id or "world")
        transforms = ",".join(
            f'{{"timestamp":{_TS},"parent_frame_id":{parent},"child_frame_id":{json.dumps(child)},'
            f'"translation":{{{_xyz("xyz")}}},"rotation":{{{_xyz("xyzw")}}}}}' for child in params.tf_frames)
        return f'{{"transforms":[{transforms}]}}'
    raise ValueError(spec.layout)


class _RowLayout:
    """Byte layout of one row of message records (one per channel of `parts`, same tick).

    `template` holds every constant byte (record headers and JSON literals); number slots start on
    4-byte boundaries (JSON whitespace pads before them) so that numbers are copied as words.
    `render` fills the time, timestamp and number slots of a row buffer kept between chunks.
    """

    def __init__(self, parts: Sequence[tuple[int, str]], ts_width: int, number_words: int, capacity: int):
        buffer = bytearray()
        self.ts_starts: list[int] = []
        self.time_starts: list[int] = []
        self.record_starts: list[int] = []
        slots: list[int] = []
        for part, (channel_id, template) in enumerate(parts):
            start = len(buffer)
            self.record_starts.append(start)
            buffer += struct.pack("<BQHI", Opcode.MESSAGE, 0, channel_id, 0)  # length set below
            self.time_starts += [len(buffer), len(buffer) + 8]  # log time, publish time
            buffer += bytes(16)
            data_start = len(buffer)
            for piece in re.split(f"({_TS}|{_NUM})", template):
                if piece == _TS:
                    self.ts_starts.append(len(buffer))
                    buffer += b" " * ts_width
                elif piece == _NUM:
                    buffer += b" " * (-len(buffer) % 4)
                    slots.append(len(buffer) // 4)
                    buffer += b" " * (4 * number_words)
                else:
                    buffer += piece.encode("ascii")
            if part == len(parts) - 1:
                buffer += b" " * (-len(buffer) % 4)  # rows of whole words
            struct.pack_into("<Q", buffer, start + 1, 22 + len(buffer) - data_start)
        self.size = len(buffer)
        self.template = np.frombuffer(bytes(buffer), dtype=np.uint8)
        self.number_words = number_words
        self.word_columns = (np.array(slots, dtype=np.intp)[:, None] + np.arange(number_words)).ravel()
        self.rows = np.empty((capacity, self.size), dtype=np.uint8)
        self.rows[:] = self.template

    def render(self, time_ns: np.ndarray, timestamps: np.ndarray, words: np.ndarray) -> np.ndarray:
        """(n, size) uint8 rows: the template with times [ns], timestamp texts (n, ts_width) and
        number words (n, k, number_words) in slot order. A view of the kept buffer."""
        n = len(time_ns)
        rows = self.rows[:n]
        time_bytes = time_ns.astype("<u8").view(np.uint8).reshape(n, 8)
        for start in self.time_starts:
            rows[:, start:start + 8] = time_bytes
        ts_width = timestamps.shape[1]
        for start in self.ts_starts:
            rows[:, start:start + ts_width] = timestamps
        if len(self.word_columns):
            rows.view(_WORD)[:, self.word_columns] = words.reshape(n, -1)
        return rows


def _jsonable(value: Any) -> Any:
    """A JSON-ready copy of event data: numpy to Python, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(item) for item in value]
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)


def _timestamp_dict(time_ns: int) -> dict:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


# --------------------------------------------------------------------------------------------
# The recorder
# --------------------------------------------------------------------------------------------

@dataclass
class _Pending:
    """A message written between ticks (tf, keyframe, event): placed before tick row `position`."""

    position: int
    time_ns: int
    channel_id: int
    record: bytes | memoryview


@dataclass
class _ChunkJob:
    """An encoded chunk: its uncompressed records, the time range [ns] and, per channel id, the
    message index record (log times, offsets in the chunk) and the number of messages."""

    payload: bytes
    start_time: int
    end_time: int
    index_records: dict[int, tuple[bytes, int]]


class Recorder:
    """Records control ticks to an MCAP file; a context manager (closes, and renames, on exit).

    Per tick: `record(t, q, qd, tau, tcp, wrenches, link_poses)` copies the numbers into
    preallocated buffers; every `params.flush_every_ticks` ticks the buffers become one chunk.
    Events and keyframes go in with `event(...)` and `keyframe(...)`. Use it from one thread (the
    control loop's). Cost on the project machine (`python -m wtp.bench recording`): record 1.5-5 us
    (row < array < dict form), with the flush amortised 6-13 us per tick with background writes,
    13-20 us when compressing in the loop's thread; the flushing tick itself takes 2-3 ms (5-8 ms).

    Args:
        path: final file name (e.g. OUT/teach.mcap); written as PATH.part until `close()`.
        channels: the channel set (TEACH_CHANNELS, replay_channels()).
        params: rates, flush interval, compression, joint and frame names.
        metadata: extra key -> value strings stored in the file's "wtp.recording" metadata record.
    """

    def __init__(self, path: str | os.PathLike, channels: Sequence[ChannelSpec] = TEACH_CHANNELS,
                 params: RecordingParams | None = None, metadata: Mapping[str, object] | None = None):
        self.params = params or RecordingParams()
        self.channels = tuple(channels)
        self.path = Path(path)
        self.part_path = self.path.with_name(self.path.name + PART_SUFFIX)
        topics = [spec.topic for spec in self.channels]
        if len(set(topics)) != len(topics):
            raise RecordingError(self.path, f"duplicate topics in the channel set: {topics}")
        for topic in REQUIRED_TOPICS:
            if topic not in topics:
                raise RecordingError(self.path, f"the channel set lacks {topic}")
        self._channel_ids = {spec.topic: i + 1 for i, spec in enumerate(self.channels)}
        self._layout_channel = {spec.layout: self._channel_ids[spec.topic] for spec in reversed(self.channels)
                                if not spec.per_tick}
        self._dense = [(self._channel_ids[spec.topic], spec) for spec in self.channels if spec.per_tick]
        self._tf_spec = next((spec for spec in self.channels if spec.layout is Layout.TRANSFORMS), None)

        # Row buffer: one column block per per-tick field, in a canonical order so that the pairs
        # (tcp position, quaternion) and the wrench fields are contiguous.
        used = {name for spec in self.channels for name in spec.fields if name is not None}
        canonical = [name for name in FIELD_WIDTHS if not name.startswith("wrench.")]
        wrench_fields = list(dict.fromkeys(name for spec in self.channels for name in spec.fields
                                           if name is not None and name.startswith("wrench.")))
        order = [name for name in canonical if name in used] + wrench_fields
        self.row_layout: dict[str, slice] = {}
        column = 0
        for name in order:
            width = _field_width(name)
            self.row_layout[name] = slice(column, column + width)
            column += width
        self.row_width = column
        capacity = self.params.flush_every_ticks
        self._capacity = capacity
        self._rows = np.zeros((capacity, self.row_width))
        self._time_s = np.zeros(capacity)
        # Numbers of the per-tick channels in message order (usually the row itself).
        self._dense_columns = np.concatenate(
            [np.arange(self.row_layout[name].start, self.row_layout[name].stop)
             for _, spec in self._dense for name in spec.fields if name is not None])
        self._dense_is_row = np.array_equal(self._dense_columns, np.arange(self.row_width))
        self._formatter = _NumberFormatter(capacity, len(self._dense_columns))
        view = self._field_view
        self._q, self._qd, self._tau = view("q"), view("qd"), view("tau")
        self._tcp_position, self._tcp_quaternion = view("tcp_position"), view("tcp_quaternion_xyzw")
        self._tcp_pose = view("tcp_position", "tcp_quaternion_xyzw")
        self._joint_reference_views = tuple(
            (view(name), which, name) for which, name in enumerate(("q_reference", "qd_reference", "qdd_reference"))
            if view(name) is not None)
        self._tcp_reference_position = view("tcp_reference_position")
        self._tcp_reference_quaternion = view("tcp_reference_quaternion_xyzw")
        self._tcp_reference_pose = view("tcp_reference_position", "tcp_reference_quaternion_xyzw")
        self.wrench_names = tuple(name.removeprefix("wrench.") for name in wrench_fields)
        self._wrench_views = tuple((name.removeprefix("wrench."), view(name)) for name in wrench_fields)
        self._wrench_block = (self._rows[:, self.row_layout[wrench_fields[0]].start:column]
                              .reshape(capacity, len(wrench_fields), 6) if wrench_fields else None)

        self._tf_every = self.params.tf_every_ticks
        n_frames = len(self.params.tf_frames)
        self._tf_poses = np.zeros((capacity // self._tf_every + 2, n_frames, 7))
        self._tf_rows = np.zeros(len(self._tf_poses), dtype=np.int64)
        self._n_tf = 0
        self._tf_phase = 0
        self._tf_formatter = _NumberFormatter(len(self._tf_poses), n_frames * 7)

        self._n = 0
        self._ticks = 0
        self._last_time_s = 0.0
        self._pending: list[_Pending] = []
        self._dense_parts = [(channel_id, _json_template(spec, self.params)) for channel_id, spec in self._dense]
        self._tf_part = ((self._channel_ids[self._tf_spec.topic], _json_template(self._tf_spec, self.params))
                         if self._tf_spec else None)
        self._layouts: dict[tuple, _RowLayout] = {}
        self._compressor = zstandard.ZstdCompressor(level=self.params.compression_level, write_checksum=True)
        self._jobs: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        self._writer_error: BaseException | None = None

        self._chunk_indexes: list[ChunkIndex] = []
        self._message_counts = {channel_id: 0 for channel_id in self._channel_ids.values()}
        self._time_range: list[int] | None = None
        self._closed = False
        self._failed = False
        self._file = None
        self._metadata = {"kind": self.path.stem, "tick_rate_hz": repr(float(self.params.tick_rate_hz)),
                          "tf_rate_hz": repr(self.params.tick_rate_hz / self._tf_every),
                          "joint_names": ",".join(self.params.joint_names),
                          "tf_frames": ",".join(self.params.tf_frames), "number_format": NUMBER_FORMAT,
                          "wtp_version": __version__,
                          **{str(key): str(value) for key, value in (metadata or {}).items()}}
        self._open()

    # -- per tick ---------------------------------------------------------------------------

    def _field_view(self, first: str, last: str | None = None) -> np.ndarray | None:
        if first not in self.row_layout or (last is not None and last not in self.row_layout):
            return None
        stop = self.row_layout[last or first].stop
        return self._rows[:, self.row_layout[first].start:stop]

    @property
    def tf_due(self) -> bool:
        """True when the next `record` writes a /tf message (pass link_poses then, or it is skipped)."""
        return self._tf_spec is not None and self._tf_phase == 0

    @property
    def ticks_recorded(self) -> int:
        """Ticks recorded so far (flushed or buffered)."""
        return self._ticks

    def record(self, t: float, q, qd, tau, tcp, wrenches=None, link_poses=None, *,
               q_reference=None, qd_reference=None, qdd_reference=None, tcp_reference=None) -> None:
        """Records one tick at simulation time t [s] (>= 0).

        Args:
            q: measured joint positions (7,) [rad]; qd: estimated velocities (7,) [rad/s];
                tau: servo torques (7,) [N m].
            tcp: TCP pose in world: (position (3,) [m], quaternion x, y, z, w (4,)), or a (7,) array.
            wrenches: name -> (6,) [N, N m] for every name of `wrench_names`, or an array
                (len(wrench_names), 6) in that order (the faster form).
            link_poses: (len(tf_frames), 7) rows x, y, z, qx, qy, qz, qw in world; read only when
                `tf_due` (None then skips that /tf message).
            q_reference, qd_reference, qdd_reference: (7,) joint reference [rad, rad/s, rad/s^2] (replay).
            tcp_reference: TCP reference pose like `tcp` (replay).
        Values that no channel of this recorder uses are ignored.
        """
        k = self._n
        try:
            if not t >= 0.0:
                raise RecordingError(self.part_path, f"record(): time must be >= 0 s, got {t!r}")
            if self._closed:
                raise RecordingError(self.path, "record() after close()")
            self._time_s[k] = t
            if self._q is not None:
                self._q[k] = q
            if self._qd is not None:
                self._qd[k] = qd
            if self._tau is not None:
                self._tau[k] = tau
            if self._tcp_pose is not None:
                if len(tcp) == 2:
                    self._tcp_position[k] = tcp[0]
                    self._tcp_quaternion[k] = tcp[1]
                else:
                    self._tcp_pose[k] = tcp
            if self._wrench_block is not None:
                if type(wrenches) is np.ndarray:
                    self._wrench_block[k] = wrenches
                elif wrenches is None:
                    raise RecordingError(self.part_path, f"record(): wrenches needed: {', '.join(self.wrench_names)}")
                else:
                    for name, column in self._wrench_views:
                        column[k] = wrenches[name]
            if self._joint_reference_views:
                given = (q_reference, qd_reference, qdd_reference)
                for column, which, name in self._joint_reference_views:
                    column[k] = self._required(given[which], name)
            if self._tcp_reference_pose is not None:
                pose = self._required(tcp_reference, "tcp_reference")
                if len(pose) == 2:
                    self._tcp_reference_position[k] = pose[0]
                    self._tcp_reference_quaternion[k] = pose[1]
                else:
                    self._tcp_reference_pose[k] = pose
            self._keep_tf(k, link_poses)
        except KeyError as e:
            raise RecordingError(self.part_path, f"record(): wrench {e} missing; needed: "
                                                 f"{', '.join(self.wrench_names)}") from None
        except (ValueError, TypeError) as e:
            raise RecordingError(self.part_path, f"record(): {e} (expected q, qd, tau (7,); tcp (pos (3,), quat "
                                                 f"xyzw (4,)); wrenches {len(self.wrench_names)} x (6,); link_poses "
                                                 f"({len(self.params.tf_frames)}, 7))") from e
        self._end_tick(t, k)

    def _end_tick(self, t: float, k: int) -> None:
        """Tick k at time t [s] is buffered: advance the /tf phase and the counters, flush a full chunk."""
        self._tf_phase = (self._tf_phase + 1) % self._tf_every
        self._last_time_s = t
        self._ticks += 1
        self._n = k + 1
        if self._n == self._capacity:
            self._flush()

    def _keep_tf(self, k: int, link_poses) -> None:
        """Buffer the /tf rows of tick k when a /tf message is due and the poses were given."""
        if self._tf_phase == 0 and self._tf_spec is not None and link_poses is not None:
            self._tf_poses[self._n_tf] = link_poses
            self._tf_rows[self._n_tf] = k
            self._n_tf += 1

    def record_row(self, t: float, row: np.ndarray, link_poses=None) -> None:
        """Records one tick from a flat row (row_width,) laid out as `row_layout` (name -> slice);
        the fastest form: one copy. Same meaning of t and link_poses as `record`."""
        k = self._n
        if not t >= 0.0:
            raise RecordingError(self.part_path, f"record_row(): time must be >= 0 s, got {t!r}")
        if self._closed:
            raise RecordingError(self.path, "record_row() after close()")
        try:
            self._rows[k] = row
            self._keep_tf(k, link_poses)
        except (ValueError, TypeError) as e:
            raise RecordingError(self.part_path, f"record_row(): {e} (row ({self.row_width},), link_poses "
                                                 f"({len(self.params.tf_frames)}, 7))") from e
        self._time_s[k] = t
        self._end_tick(t, k)

    def new_row(self) -> np.ndarray:
        """A zeroed (row_width,) array for `record_row`."""
        return np.zeros(self.row_width)

    def _required(self, value, name: str):
        if value is None:
            raise RecordingError(self.part_path, f"record(): {name} is needed by this channel set")
        return value

    # -- events -----------------------------------------------------------------------------

    def _event_time_ns(self, t: float | None) -> int:
        t = self._last_time_s if t is None else float(t)
        if not t >= 0.0:
            raise RecordingError(self.part_path, f"event time must be >= 0 s, got {t!r}")
        return round(t * 1e9)

    def _queue(self, layout: Layout, time_ns: int, message: dict) -> None:
        if self._closed:
            raise RecordingError(self.path, "write after close()")
        channel_id = self._layout_channel.get(layout)
        if channel_id is None:
            raise RecordingError(self.part_path, f"the channel set has no {layout.value} channel")
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode("ascii")
        header = struct.pack("<BQHIQQ", Opcode.MESSAGE, 22 + len(data), channel_id, 0, time_ns, time_ns)
        self._pending.append(_Pending(self._n, time_ns, channel_id, header + data))

    def event(self, kind: str, message: str = "", data: Mapping[str, Any] | None = None,
              t: float | None = None) -> None:
        """Writes an event on /events at time t [s] (default: the last recorded tick's)."""
        if not isinstance(kind, str) or not kind:
            raise RecordingError(self.part_path, f"event kind must be a non-empty string (e.g. "
                                                 f"{', '.join(EVENT_KINDS)}), got {kind!r}")
        time_ns = self._event_time_ns(t)
        body = {"timestamp": _timestamp_dict(time_ns), "kind": kind, "message": str(message)}
        if data is not None:
            if not isinstance(data, Mapping):
                raise RecordingError(self.part_path, f"event data must be a mapping, got {type(data).__name__}")
            body["data"] = _jsonable(data)
        self._queue(Layout.EVENT, time_ns, body)

    def keyframe(self, index: int, kind: str, q, tcp, label: str = "", t: float | None = None) -> None:
        """Writes a significant pose on /keyframes: index in the program, kind stop|via|mark, joint
        positions q (7,) [rad], TCP pose (position (3,) [m], quaternion x, y, z, w (4,)) in world."""
        if kind not in KEYFRAME_KINDS:
            raise RecordingError(self.part_path, f"keyframe kind {kind!r} is not one of {', '.join(KEYFRAME_KINDS)}")
        position, quaternion = (np.asarray(tcp[0], float), np.asarray(tcp[1], float)) if len(tcp) == 2 else (
            np.asarray(tcp, float)[:3], np.asarray(tcp, float)[3:])
        q = np.asarray(q, float)
        if q.shape != (7,) or position.shape != (3,) or quaternion.shape != (4,):
            raise RecordingError(self.part_path, "keyframe: q must be (7,), tcp (position (3,), quaternion (4,))")
        time_ns = self._event_time_ns(t)
        p, o = _jsonable(position), _jsonable(quaternion)
        body = {"timestamp": _timestamp_dict(time_ns), "index": int(index), "kind": kind, "label": str(label),
                "q": _jsonable(q), "frame_id": "world",
                "tcp": {"position": dict(zip("xyz", p)), "orientation": dict(zip("xyzw", o))}}
        self._queue(Layout.KEYFRAME, time_ns, body)

    # -- file -------------------------------------------------------------------------------

    def _open(self) -> None:
        try:
            self.part_path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.part_path, "wb")
        except OSError as e:
            raise RecordingError(self.part_path, f"cannot write: {e.strerror or e}") from e
        builder = RecordBuilder()
        Header(profile="", library=f"wtp.recording {__version__} (mcap records)").write(builder)
        self._schema_records = []
        schema_ids: dict[str, int] = {}
        for spec in self.channels:
            if spec.schema not in schema_ids:
                schema_ids[spec.schema] = len(schema_ids) + 1
                self._schema_records.append(Schema(id=schema_ids[spec.schema], name=spec.schema, encoding="jsonschema",
                                                   data=json.dumps(SCHEMAS[spec.schema], indent=1).encode()))
        self._channel_records = [
            Channel(id=self._channel_ids[spec.topic], topic=spec.topic, message_encoding="json",
                    schema_id=schema_ids[spec.schema],
                    metadata={key: value for key, value in (("description", spec.description),
                                                            ("frame_id", spec.frame_id)) if value})
            for spec in self.channels]
        for record in self._schema_records + self._channel_records:
            record.write(builder)
        head = _MAGIC + builder.end()
        metadata = RecordBuilder()
        Metadata(name=METADATA_NAME, metadata=self._metadata).write(metadata)
        metadata_bytes = metadata.end()
        self._metadata_index = MetadataIndex(offset=len(head), length=len(metadata_bytes), name=METADATA_NAME)
        self._committed = 0
        self._data_crc = 0
        self._write(head + metadata_bytes)

    def _write(self, data: bytes) -> int:
        """Appends data at the committed end of the file (dropping the rest of a write that was
        interrupted); returns its offset."""
        f = self._file
        if f.tell() != self._committed:
            f.seek(self._committed)
            f.truncate()
        f.write(data)
        offset = self._committed
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._committed = offset + len(data)
        return offset

    def _layout(self, key: tuple, parts: list[tuple[int, str]], ts_width: int, number_words: int,
                capacity: int) -> _RowLayout:
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = _RowLayout(parts, ts_width, number_words, capacity)
        return layout

    def _encode_chunk(self) -> _ChunkJob | None:
        """Encodes the buffered ticks and pending messages into the uncompressed chunk and its message
        indexes; changes no recorder state."""
        n = self._n
        pending = list(self._pending)
        time_ns = np.rint(self._time_s[:n] * 1e9).astype(np.int64)
        row_size, flat, record_starts = 0, memoryview(b""), []
        if n:
            timestamps = _format_timestamps(time_ns)
            ts_width = timestamps.shape[1]
            values = self._rows[:n] if self._dense_is_row else self._rows[:n][:, self._dense_columns]
            words = self._formatter.format(values)
            layout = self._layout(("ticks", ts_width, words.shape[2]), self._dense_parts, ts_width, words.shape[2],
                                  self._capacity)
            rows = layout.render(time_ns, timestamps, words)
            row_size, flat, record_starts = layout.size, memoryview(rows.reshape(-1)), layout.record_starts
            n_tf = self._n_tf
            if n_tf:
                tf_ticks = self._tf_rows[:n_tf]
                tf_words = self._tf_formatter.format(self._tf_poses[:n_tf].reshape(n_tf, -1))
                tf_layout = self._layout(("tf", ts_width, tf_words.shape[2]), [self._tf_part], ts_width,
                                         tf_words.shape[2], len(self._tf_poses))
                tf_rows = tf_layout.render(time_ns[tf_ticks], timestamps[tf_ticks], tf_words)
                tf_channel = self._tf_part[0]
                pending += [_Pending(int(k) + 1, int(time_ns[k]), tf_channel, memoryview(tf_rows[i]))
                            for i, k in enumerate(tf_ticks)]
        if n == 0 and not pending:
            return None
        pending.sort(key=lambda m: m.position)  # stable: keeps the order of writing within a position
        pieces: list = []
        sporadic: dict[int, list[tuple[int, int]]] = {}
        inserted_before = np.zeros(n + 1, dtype=np.int64)  # bytes of pending records before tick row k
        size, previous = 0, 0
        for message in pending:
            if message.position > previous:
                pieces.append(flat[previous * row_size:message.position * row_size])
                size += (message.position - previous) * row_size
                previous = message.position
            sporadic.setdefault(message.channel_id, []).append((message.time_ns, size))
            pieces.append(message.record)
            size += len(message.record)
            inserted_before[message.position] += len(message.record)
        if previous < n:
            pieces.append(flat[previous * row_size:])
            size += (n - previous) * row_size
        np.cumsum(inserted_before, out=inserted_before)
        indexes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if n:
            row_offsets = np.arange(n, dtype=np.int64) * row_size + inserted_before[:n]
            order = None if np.all(time_ns[1:] >= time_ns[:-1]) else np.argsort(time_ns, kind="stable")
            for (channel_id, _), start in zip(self._dense, record_starts):
                offsets = row_offsets + start
                indexes[channel_id] = (time_ns, offsets) if order is None else (time_ns[order], offsets[order])
        for channel_id, entries in sporadic.items():
            entries.sort()
            indexes[channel_id] = (np.array([e[0] for e in entries], dtype=np.int64),
                                   np.array([e[1] for e in entries], dtype=np.int64))
        times = ([int(time_ns.min()), int(time_ns.max())] if n else []) + [m.time_ns for m in pending]
        index_records = {}
        for channel_id in sorted(indexes):
            log_times, offsets = indexes[channel_id]
            entries = np.column_stack([log_times, offsets]).astype("<u8").tobytes()
            index_records[channel_id] = (struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(entries), channel_id,
                                                     len(entries)) + entries, len(log_times))
        return _ChunkJob(b"".join(pieces), min(times), max(times), index_records)

    def _write_chunk(self, job: _ChunkJob) -> None:
        """Compresses a chunk, writes it and its message indexes, and books it for the summary.

        The chunk's uncompressed_crc is 0 (not computed): the zstd frame carries a checksum of the
        content instead, checked on decompression, and computed inside the compression call."""
        compressed = self._compressor.compress(job.payload)  # one shot: it releases the GIL, streaming does not
        chunk_body = (struct.pack("<QQQI", job.start_time, job.end_time, len(job.payload), 0)
                      + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", len(compressed)))
        chunk_head = struct.pack("<BQ", Opcode.CHUNK, len(chunk_body) + len(compressed)) + chunk_body
        chunk_length = len(chunk_head) + len(compressed)
        relative_offsets, position = {}, chunk_length
        for channel_id, (record, _) in job.index_records.items():
            relative_offsets[channel_id] = position
            position += len(record)
        message_index = b"".join(record for record, _ in job.index_records.values())
        try:
            offset = self._write(chunk_head + compressed + message_index)
            self._file.flush()
        except OSError as e:
            self._failed = True
            raise RecordingError(self.part_path, f"cannot write: {e.strerror or e}") from e
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=job.start_time, message_end_time=job.end_time, chunk_start_offset=offset,
            chunk_length=chunk_length, message_index_offsets={c: offset + r for c, r in relative_offsets.items()},
            message_index_length=len(message_index), compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(job.payload)))
        for channel_id, (_, count) in job.index_records.items():
            self._message_counts[channel_id] += count
        self._time_range = ([job.start_time, job.end_time] if self._time_range is None else
                            [min(self._time_range[0], job.start_time), max(self._time_range[1], job.end_time)])

    # Background writes: compression (which releases the GIL) and the file write run in one
    # writer thread, one chunk at a time; the bytes of the file are the same either way.

    def _writer_loop(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._writer_error is None:
                    self._write_chunk(job)
            except BaseException as e:  # reported by the next flush or close
                self._writer_error = e
            finally:
                self._jobs.task_done()

    def _wait_for_writer(self) -> None:
        if self._jobs is not None:
            self._jobs.join()
        if self._writer_error is not None:
            error, self._writer_error = self._writer_error, None
            self._failed = True
            raise error

    def flush(self) -> None:
        """Writes the buffered ticks and pending events as one chunk (done every flush_every_ticks
        by `record`); returns when the chunk is in the file."""
        if self._closed:
            return
        self._flush(wait=True)

    def _flush(self, wait: bool = False) -> None:
        if self._failed:
            raise RecordingError(self.part_path, "an earlier write failed: the recording stopped there")
        self._wait_for_writer()  # the row buffers of the layouts are reused: the last chunk must be out
        job = self._encode_chunk()
        if job is None:
            return
        if self.params.background_writes:
            if self._writer is None:
                self._jobs = queue.Queue(maxsize=1)
                self._writer = threading.Thread(target=self._writer_loop, name=f"wtp-recorder {self.path.name}",
                                                daemon=True)
                self._writer.start()
            self._jobs.put(job)
            self._reset_buffers()
            if wait:
                self._wait_for_writer()
        else:
            self._write_chunk(job)
            self._reset_buffers()  # only now: an interrupted write is redone by close()

    def _reset_buffers(self) -> None:
        self._n = 0
        self._n_tf = 0
        self._pending.clear()

    def _summary(self, summary_start: int) -> bytes:
        return _summary_section(summary_start, self._data_crc, self._schema_records, self._channel_records,
                                self._chunk_indexes, self._message_counts, self._time_range, [self._metadata_index])

    def close(self) -> None:
        """Flushes, writes the MCAP summary, closes and renames PATH.part to PATH (atomically).

        If the last flush fails (or is interrupted), the file still gets a summary of the chunks
        written before it and is renamed; the error is raised afterwards. If writing fails, the
        file stays PATH.part."""
        if self._closed:
            return
        self._closed = True
        flush_error: BaseException | None = None
        complete = False
        try:
            if not self._failed:
                try:
                    self._flush(wait=True)
                except BaseException as e:  # KeyboardInterrupt too: keep what was committed
                    flush_error = e
            if self._jobs is not None:
                try:
                    self._wait_for_writer()
                except BaseException as e:
                    flush_error = flush_error or e
                self._jobs.put(None)
                self._writer.join()
            if not self._failed:
                try:
                    self._write(self._summary(self._committed))
                    self._file.flush()
                    os.fsync(self._file.fileno())
                    complete = True
                except OSError as e:
                    self._failed = True
                    raise RecordingError(self.part_path, f"cannot write the summary: {e.strerror or e}") from e
        finally:
            self._file.close()
        if complete:
            try:
                os.replace(self.part_path, self.path)
            except OSError as e:
                raise RecordingError(self.path, f"cannot rename {self.part_path.name} to it: {e.strerror or e}") from e
        if flush_error is not None:
            raise flush_error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"{self._ticks} ticks"
        return f"Recorder({str(self.path)!r}, {len(self.channels)} channels, {state})"


_MAGIC = b"\x89MCAP0\r\n"


def _summary_section(summary_start: int, data_crc: int, schemas: Sequence[Schema], channels: Sequence[Channel],
                     chunk_indexes: Sequence[ChunkIndex], message_counts: Mapping[int, int],
                     time_range: Sequence[int] | None, metadata_indexes: Sequence[MetadataIndex]) -> bytes:
    """DataEnd, the summary section (schemas, channels, statistics, chunk and metadata indexes,
    summary offsets), the footer and the closing magic, laid out as the mcap Writer does;
    `summary_start` is the file offset where DataEnd goes."""
    data_end = RecordBuilder()
    DataEnd(data_section_crc=data_crc).write(data_end)  # crc of every byte before DataEnd
    data_end_bytes = data_end.end()
    summary_start += len(data_end_bytes)
    builder = RecordBuilder()
    offsets = []

    def group(opcode: Opcode, records: Sequence) -> None:
        start = builder.count
        for record in records:
            record.write(builder)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                     group_length=builder.count - start))

    start_time, end_time = time_range or (0, 0)
    statistics = Statistics(message_count=sum(message_counts.values()), schema_count=len(schemas),
                            channel_count=len(channels), attachment_count=0, metadata_count=len(metadata_indexes),
                            chunk_count=len(chunk_indexes), message_start_time=start_time,
                            message_end_time=end_time, channel_message_counts=dict(message_counts))
    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    group(Opcode.STATISTICS, [statistics])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + builder.count
    for offset in offsets:
        offset.write(builder)
    summary = builder.end()
    footer_prefix = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_prefix, zlib.crc32(summary))
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=summary_crc).write(footer)
    return data_end_bytes + summary + footer.end() + _MAGIC


def _chunk_message_counts(record: Chunk) -> dict[int, int]:
    """Channel id -> number of messages in a chunk record (decompressed and CRC-checked)."""
    if record.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(record.data, max_output_size=record.uncompressed_size)
    elif record.compression == "":
        data = record.data
    else:
        raise ValueError(f"unsupported compression {record.compression!r}")
    if record.uncompressed_crc and zlib.crc32(data) != record.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    counts: dict[int, int] = {}
    position = 0
    while position < len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        if opcode == Opcode.MESSAGE:
            (channel_id,) = struct.unpack_from("<H", data, position + 9)
            counts[channel_id] = counts.get(channel_id, 0) + 1
        position += 9 + length
    return counts


def recover_recording(part_path: str | os.PathLike) -> Path:
    """Turns an unfinished recording NAME.part (its process died before `close()`) into NAME.

    Keeps the header, schemas, channels, metadata and every complete chunk with all its message
    indexes; drops a torn tail; writes the summary; renames atomically. Returns the final path,
    or raises a RecordingError when the file is not an unfinished MCAP recording.
    """
    part_path = Path(part_path)
    if not part_path.name.endswith(PART_SUFFIX) or not part_path.is_file():
        raise RecordingError(part_path, f"not an unfinished recording (expected an existing NAME{PART_SUFFIX})")
    final = part_path.with_name(part_path.name[: -len(PART_SUFFIX)])
    data = part_path.read_bytes()
    if not data.startswith(_MAGIC):
        raise RecordingError(part_path, "not an MCAP file (bad magic)")
    schemas: list[Schema] = []
    channels: list[Channel] = []
    metadata_indexes: list[MetadataIndex] = []
    chunk_indexes: list[ChunkIndex] = []
    counts: dict[int, int] = {}
    time_range: list[int] | None = None
    good_end = position = len(_MAGIC)
    pending: tuple[int, int, Chunk, dict[int, int]] | None = None  # chunk offset, length, record, its counts
    indexes: dict[int, tuple[int, int]] = {}  # channel id -> (offset, entries) of the pending chunk

    def settle() -> bool:
        """Books the pending chunk if all its message indexes are there; False if it is torn."""
        nonlocal pending, good_end, time_range
        if pending is None:
            return True
        offset, length, record, chunk_counts = pending
        if {c: n for c, (_, n) in indexes.items()} != chunk_counts:
            return False
        index_length = position - offset - length
        chunk_indexes.append(ChunkIndex(
            message_start_time=record.message_start_time, message_end_time=record.message_end_time,
            chunk_start_offset=offset, chunk_length=length,
            message_index_offsets={c: o for c, (o, _) in indexes.items()}, message_index_length=index_length,
            compression=record.compression, compressed_size=len(record.data),
            uncompressed_size=record.uncompressed_size))
        for channel_id, n in chunk_counts.items():
            counts[channel_id] = counts.get(channel_id, 0) + n
        span = [record.message_start_time, record.message_end_time]
        time_range = span if time_range is None else [min(time_range[0], span[0]), max(time_range[1], span[1])]
        good_end = position
        pending = None
        indexes.clear()
        return True

    while position + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        end = position + 9 + length
        if end > len(data):
            break  # torn record
        body = ReadDataStream(io.BytesIO(data[position + 9:end]))
        try:
            if opcode == Opcode.MESSAGE_INDEX and pending is not None:
                channel_id, records_length = struct.unpack_from("<HI", data, position + 9)
                indexes[channel_id] = (position, records_length // 16)
                position = end
                continue
            if not settle():
                break
            if opcode == Opcode.CHUNK:
                record = Chunk.read(body)
                pending = (position, end - position, record, _chunk_message_counts(record))
            elif opcode == Opcode.SCHEMA:
                schemas.append(Schema.read(body))
            elif opcode == Opcode.CHANNEL:
                channels.append(Channel.read(body))
            elif opcode == Opcode.METADATA:
                metadata_indexes.append(MetadataIndex(offset=position, length=end - position,
                                                      name=Metadata.read(body).name))
            elif opcode != Opcode.HEADER:
                break  # DataEnd, a footer or something a wtp recorder does not write: stop there
        except (struct.error, ValueError, zstandard.ZstdError, McapError, UnicodeDecodeError):
            break
        position = end
        if pending is None:
            good_end = position
    settle()
    if not channels:
        raise RecordingError(part_path, "no channels: nothing to recover")
    with open(part_path, "r+b") as f:
        f.truncate(good_end)
        f.seek(good_end)
        f.write(_summary_section(good_end, zlib.crc32(data[:good_end]), schemas, channels, chunk_indexes,
                                 {ch.id: counts.get(ch.id, 0) for ch in channels}, time_range, metadata_indexes))
        f.flush()
        os.fsync(f.fileno())
    os.replace(part_path, final)
    return final


# --------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------

@dataclass
class Recording:
    """A recording decoded into arrays (per-tick arrays share `time_s`; NaN where null was written).

    Attributes:
        path: the file.
        time_s: (N,) tick times [s].
        q, qd, tau: (N, 7) measured joint positions [rad], estimated velocities [rad/s], servo torques [N m].
        tcp_position, tcp_quaternion_xyzw: (N, 3) [m], (N, 4) TCP pose in world.
        wrenches: name -> (N, 6) [N, N m] for the /wrench/<name> channels present.
        tf_time_s, tf_frames, tf_poses: (M,), child frame names, (M, F, 7) x, y, z, qx, qy, qz, qw in world.
        q_reference, qd_reference, qdd_reference: (N, 7) or None (replay; qdd None when empty).
        tcp_reference_position, tcp_reference_quaternion_xyzw: (N, 3), (N, 4) or None (replay).
        keyframes: dicts time_s, index, kind, label, q (7,), tcp_position (3,), tcp_quaternion_xyzw (4,).
        events: dicts time_s, kind, message, data (dict or None).
        joint_names: names in /joint_states; metadata: the "wtp.recording" metadata record.
        message_counts: topic -> number of messages.
    """

    path: Path
    time_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tcp_position: np.ndarray
    tcp_quaternion_xyzw: np.ndarray
    wrenches: dict[str, np.ndarray] = field(default_factory=dict)
    tf_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tf_frames: tuple[str, ...] = ()
    tf_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 7)))
    q_reference: np.ndarray | None = None
    qd_reference: np.ndarray | None = None
    qdd_reference: np.ndarray | None = None
    tcp_reference_position: np.ndarray | None = None
    tcp_reference_quaternion_xyzw: np.ndarray | None = None
    keyframes: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    joint_names: tuple[str, ...] = JOINT_NAMES
    metadata: dict[str, str] = field(default_factory=dict)
    message_counts: dict[str, int] = field(default_factory=dict)

    @property
    def n_ticks(self) -> int:
        return len(self.time_s)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last tick [s]."""
        return float(self.time_s[-1] - self.time_s[0]) if len(self.time_s) else 0.0


def _open_summary(path: Path, f):
    """(reader, summary) of an MCAP file, or a RecordingError that says what is wrong."""
    try:
        reader = SeekingReader(f)
        summary = reader.get_summary()
    except Exception as e:  # the mcap reader raises assorted errors (McapError, struct.error, ...) on garbage
        if path.name.endswith(PART_SUFFIX):
            hint = " (an unfinished recording, the recorder was not closed: recover_recording() finishes it)"
        elif isinstance(e, McapError) and not isinstance(e, InvalidMagic):
            hint = " (incomplete or damaged: no valid footer and summary)"
        else:
            hint = ""
        raise RecordingError(path, f"not a readable MCAP file{hint}: {type(e).__name__}: {e}") from None
    if summary is None or summary.statistics is None:
        raise RecordingError(path, "MCAP file without summary")
    return reader, summary


def _read_messages(path: Path, f, summary, topics: set[str]) -> dict[str, tuple[list[int], list[bytes]]]:
    """topic -> (log times [ns], JSON payloads) for the wanted topics, in log-time order per topic."""
    wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
    out: dict[str, tuple[list[int], list[bytes]]] = {topic: ([], []) for topic in wanted.values()}
    decompressor = zstandard.ZstdDecompressor()
    unpack_header = struct.Struct("<BQ").unpack_from
    unpack_message = struct.Struct("<HIQ").unpack_from
    for index in sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
        if not any(cid in wanted for cid in index.message_index_offsets) and index.message_index_offsets:
            continue
        f.seek(index.chunk_start_offset)
        raw = f.read(index.chunk_length)
        try:
            opcode, _ = unpack_header(raw, 0)
            if opcode != Opcode.CHUNK:
                raise ValueError(f"record at {index.chunk_start_offset} is not a chunk")
            _, _, uncompressed_size, crc, compression_length = struct.unpack_from("<QQQII", raw, 9)
            compression = raw[41:41 + compression_length].decode()
            (records_length,) = struct.unpack_from("<Q", raw, 41 + compression_length)
            body = 41 + compression_length + 8
            records = raw[body:body + records_length]
            if compression == "zstd":
                data = decompressor.decompress(records, max_output_size=uncompressed_size)
            elif compression == "":
                data = records
            else:
                raise ValueError(f"unsupported chunk compression {compression!r}")
            if crc and zlib.crc32(data) != crc:
                raise ValueError(f"chunk at {index.chunk_start_offset}: CRC mismatch")
        except (ValueError, struct.error, zstandard.ZstdError) as e:
            raise RecordingError(path, f"corrupt chunk ({e})") from None
        position, size = 0, len(data)
        while position < size:
            opcode, length = unpack_header(data, position)
            if opcode == Opcode.MESSAGE:
                channel_id, _, log_time = unpack_message(data, position + 9)
                topic = wanted.get(channel_id)
                if topic is not None:
                    times, payloads = out[topic]
                    times.append(log_time)
                    payloads.append(data[position + 31:position + 9 + length])
            position += 9 + length
    for topic, (times, payloads) in out.items():
        if any(b < a for a, b in zip(times, times[1:])):
            order = sorted(range(len(times)), key=times.__getitem__)
            out[topic] = ([times[i] for i in order], [payloads[i] for i in order])
    return out


def _decode(path: Path, topic: str, payloads: list[bytes]) -> list[dict]:
    """Parses a channel's JSON messages (one json.loads over all of them)."""
    if not payloads:
        return []
    try:
        return json.loads(b"[" + b",".join(payloads) + b"]")
    except ValueError as e:
        raise RecordingError(path, f"{topic}: invalid JSON message ({e})") from None


_BLANK_NUMBER_CHARACTERS = bytes.maketrans(b"0123456789.-nul", b" " * 15)
_JSON_NUMBER_TOKEN = re.compile(rb'"(?:[^"\\]|\\.)*"|(-?[0-9][0-9.eE+-]*|null)')


def _leaf_paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths of the numeric (or null) leaves of a decoded JSON value, in document order."""
    if isinstance(value, dict):
        return [p for key, item in value.items() for p in _leaf_paths(item, prefix + (key,))]
    if isinstance(value, list):
        return [p for i, item in enumerate(value) for p in _leaf_paths(item, prefix + (i,))]
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return [prefix]
    return []


def _parse_number_slots(chars: np.ndarray) -> np.ndarray | None:
    """(n, k, w) ASCII slots, each a plain decimal JSON number or null padded with spaces ->
    (n, k) floats, exactly as float() parses them; None if a slot holds anything else (an exponent,
    more than 15 digits)."""
    digit = (chars >= 48) & (chars <= 57)
    dot, minus, space = chars == 46, chars == 45, chars == 32
    null = (chars == 110).any(axis=-1)
    plain = digit | dot | minus | space
    if null.any():
        nullish = space | (chars == 110) | (chars == 117) | (chars == 108)
        if not nullish[null].all():
            return None
        plain[null] = True
    if not plain.all() or (dot.sum(axis=-1) > 1).any() or (minus.sum(axis=-1) > 1).any():
        return None
    n_digits = digit.sum(axis=-1)
    if n_digits.max(initial=0) > 15 or (n_digits[~null] == 0).any():
        return None  # 15 digits: the mantissa is exact in a double, so one division rounds correctly
    mantissa = np.zeros(chars.shape[:2], dtype=np.int64)
    decimals = np.zeros(chars.shape[:2], dtype=np.int64)
    seen_dot = np.zeros(chars.shape[:2], dtype=bool)
    for p in range(chars.shape[2]):
        d = digit[..., p]
        mantissa = np.where(d, mantissa * 10 + chars[..., p].astype(np.int64) - 48, mantissa)
        decimals += d & seen_dot
        seen_dot |= dot[..., p]
    values = mantissa / np.power(10.0, decimals)
    np.negative(values, out=values, where=minus.any(axis=-1))
    values[null] = np.nan
    return values


def _fixed_width_numbers(payloads: list[bytes]) -> tuple[list[tuple], np.ndarray] | None:
    """(leaf paths, (N, K) numbers) of messages that are fixed-width renderings of one JSON template
    (as the Recorder writes them: same bytes but for space-padded numbers), parsed vectorised;
    None when they are not (then json.loads decodes them)."""
    groups: dict[bytes, list[int]] = {}  # messages by template: the bytes with number characters blanked
    for i, payload in enumerate(payloads):
        groups.setdefault(payload.translate(_BLANK_NUMBER_CHARACTERS), []).append(i)
    if not payloads or len(groups) > 64:
        return None
    paths, out = None, None
    for indices in groups.values():
        first = payloads[indices[0]]
        length = len(first)
        try:
            leaves = _leaf_paths(json.loads(first))
        except ValueError:
            return None
        if paths is None:
            paths, out = leaves, np.empty((len(payloads), len(leaves)))
        elif leaves != paths:
            return None
        spans = [m.span(1) for m in _JSON_NUMBER_TOKEN.finditer(first) if m.group(1) is not None]
        if len(spans) != len(paths):
            return None
        slots = []
        for start, stop in spans:  # a slot: the number and the spaces around it
            while start > 0 and first[start - 1] == 32:
                start -= 1
            while stop < length and first[stop] == 32:
                stop += 1
            slots.append((start, stop))
        rows = np.frombuffer(b"".join(payloads[i] for i in indices), dtype=np.uint8).reshape(len(indices), length)
        literal = np.ones(length, dtype=bool)
        for start, stop in slots:
            literal[start:stop] = False
        if not (rows[:, literal] == rows[0, literal]).all():
            return None
        values = np.empty((len(indices), len(slots)))
        by_width: dict[int, list[int]] = {}
        for j, (start, stop) in enumerate(slots):
            by_width.setdefault(stop - start, []).append(j)
        for width, columns in by_width.items():
            starts = np.array([slots[j][0] for j in columns], dtype=np.intp)
            parsed = _parse_number_slots(rows[:, starts[:, None] + np.arange(width)])
            if parsed is None:
                return None
            values[:, columns] = parsed
        out[indices] = values
    return paths, out


class _Numbers:
    """The numeric leaves of a channel's messages as columns: path -> (N,) floats (NaN for null)."""

    def __init__(self, path: Path, topic: str, payloads: list[bytes]):
        self.topic, self.n = topic, len(payloads)
        self.first = json.loads(payloads[0]) if payloads else None
        fast = _fixed_width_numbers(payloads)
        if fast is not None:
            paths, values = fast
            self.columns = {leaf: values[:, j] for j, leaf in enumerate(paths)}
            return
        decoded = _decode(path, topic, payloads)
        paths = _leaf_paths(decoded[0]) if decoded else []

        def get(message, leaf):
            for key in leaf:
                message = message[key]
            return message

        self.columns = {leaf: np.array([get(m, leaf) for m in decoded], dtype=float) for leaf in paths}

    def block(self, prefix: tuple, keys: Sequence) -> np.ndarray:
        """(N, len(keys)) of the leaves prefix + (key,)."""
        if not keys:
            return np.zeros((self.n, 0))
        return np.column_stack([self.columns[prefix + (key,)] for key in keys])

    def count(self, prefix: tuple) -> int:
        """Number of array items at prefix in the first message."""
        value = self.first
        for key in prefix:
            value = value[key]
        return len(value)


def read_recording(path: str | os.PathLike) -> Recording:
    """Decodes a wtp recording (teach.mcap or replay.mcap) into arrays; a RecordingError (a WtpError)
    naming the file when it is missing, not MCAP, incomplete, or lacks /joint_states or /tcp.

    Messages as the Recorder writes them (fixed-width numbers) are parsed vectorised; any other
    JSON rendering of the same schemas is decoded with json.loads."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(path, "no such recording" if not path.exists() else "not a file")
    with open(path, "rb") as f:
        reader, summary = _open_summary(path, f)
        topics = {ch.topic: ch for ch in summary.channels.values()}
        for topic in REQUIRED_TOPICS:
            if topic not in topics:
                raise RecordingError(path, f"lacks channel {topic} (has: {', '.join(sorted(topics)) or 'none'})")
        wanted = {t for t in topics if t in ("/joint_states", "/tcp", "/tf", "/keyframes", "/events",
                                             "/tcp_reference", "/joint_reference") or t.startswith("/wrench/")}
        messages = _read_messages(path, f, summary, wanted)
        metadata: dict[str, str] = {}
        try:
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    metadata = dict(record.metadata)
        except Exception:  # metadata is optional
            metadata = {}
    counts = summary.statistics.channel_message_counts
    message_counts = {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}
    tick_times = messages["/joint_states"][0]

    def numbers(topic: str, per_tick: bool = True) -> _Numbers:
        times, payloads = messages[topic]
        if per_tick and times != tick_times:
            raise RecordingError(path, f"{topic} has {len(times)} messages at other times than the "
                                       f"{len(tick_times)} of /joint_states")
        return _Numbers(path, topic, payloads)

    def joint_arrays(topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
        table = numbers(topic)
        names = tuple(table.first["name"]) if table.first else JOINT_NAMES
        return (*(table.block((key,), range(table.count((key,)) if table.first else len(names)))
                  for key in ("position", "velocity", "effort")), names)

    def pose_arrays(topic: str) -> tuple[np.ndarray, np.ndarray]:
        table = numbers(topic)
        return table.block(("pose", "position"), "xyz"), table.block(("pose", "orientation"), "xyzw")

    try:
        time_s = np.array(tick_times, dtype=np.int64) / 1e9
        q, qd, tau, joint_names = joint_arrays("/joint_states")
        tcp_position, tcp_quaternion = pose_arrays("/tcp")
        wrenches = {}
        for topic in sorted(t for t in messages if t.startswith("/wrench/")):
            table = numbers(topic)
            wrenches[topic.removeprefix("/wrench/")] = np.hstack([table.block(("force",), "xyz"),
                                                                  table.block(("torque",), "xyz")])
        recording = Recording(path=path, time_s=time_s, q=q, qd=qd, tau=tau, tcp_position=tcp_position,
                              tcp_quaternion_xyzw=tcp_quaternion, wrenches=wrenches, joint_names=joint_names,
                              metadata=metadata, message_counts=message_counts)
        if "/tf" in messages:
            table = numbers("/tf", per_tick=False)
            frames = tuple(tr["child_frame_id"] for tr in table.first["transforms"]) if table.first else ()
            recording.tf_time_s = np.array(messages["/tf"][0], dtype=np.int64) / 1e9
            recording.tf_frames = frames
            recording.tf_poses = np.stack(
                [np.hstack([table.block(("transforms", i, "translation"), "xyz"),
                            table.block(("transforms", i, "rotation"), "xyzw")]) for i in range(len(frames))],
                axis=1) if frames else np.zeros((table.n, 0, 7))
        if "/tcp_reference" in messages:
            recording.tcp_reference_position, recording.tcp_reference_quaternion_xyzw = pose_arrays("/tcp_reference")
        if "/joint_reference" in messages:
            q_ref, qd_ref, qdd_ref, _ = joint_arrays("/joint_reference")
            recording.q_reference, recording.qd_reference = q_ref, qd_ref
            recording.qdd_reference = qdd_ref if qdd_ref.shape[1] else None
        for m, t in zip(_decode(path, "/keyframes", messages.get("/keyframes", ([], []))[1]),
                        messages.get("/keyframes", ([], []))[0]):
            tcp = m["tcp"]
            recording.keyframes.append({
                "time_s": t / 1e9, "index": m["index"], "kind": m["kind"], "label": m.get("label", ""),
                "q": np.array(m["q"], dtype=float),
                "tcp_position": np.array([tcp["position"][a] for a in "xyz"], dtype=float),
                "tcp_quaternion_xyzw": np.array([tcp["orientation"][a] for a in "xyzw"], dtype=float)})
        for m, t in zip(_decode(path, "/events", messages.get("/events", ([], []))[1]),
                        messages.get("/events", ([], []))[0]):
            recording.events.append({"time_s": t / 1e9, "kind": m["kind"], "message": m.get("message", ""),
                                     "data": m.get("data")})
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise RecordingError(path, f"unexpected message content ({type(e).__name__}: {e})") from None
    return recording


def summarize(path: str | os.PathLike) -> dict[str, int]:
    """Topic -> number of messages, from the file's summary (every channel, also empty ones)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(path, "no such recording" if not path.exists() else "not a file")
    with open(path, "rb") as f:
        _, summary = _open_summary(path, f)
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in sorted(summary.channels.items())}


# --------------------------------------------------------------------------------------------
# Cost measurement (python -m wtp.bench recording)
# --------------------------------------------------------------------------------------------

def measure_record_cost(directory: str | os.PathLike, ticks: int = 20_000, seed: int = 0,
                        params: RecordingParams | None = None, form: str = "dict",
                        loop_work_us: float = 50.0) -> dict[str, float]:
    """Times `Recorder.record` per tick with all teach channels into DIRECTORY/bench.mcap.

    Between ticks the loop busy-waits `loop_work_us` [us] (the rest of a control tick, not
    counted), so that a background writer works as it would in the teach loop. Returns [us]
    per tick: median and p99 of the record calls, `amortised_us` (median over chunks of the
    chunk's record time, its flush included, per tick) and `mean_us` (everything, close
    included, per tick); `flush_ms` (median cost of the flushing tick), `close_ms`, and the file
    size per simulated second `file_kib_per_s`.

    form: "dict" (wrenches as a name -> (6,) dict, tcp as (pos, quat)), "array" (wrenches (5, 6),
    tcp (7,)) or "row" (`record_row`).
    """
    import time

    params = params or RecordingParams()
    if form not in ("dict", "array", "row"):
        raise ValueError(f"form must be dict, array or row, got {form!r}")
    rng = np.random.default_rng(seed)
    # Inputs as the loop hands them over: separate arrays per tick, prepared beforehand.
    q, qd = rng.uniform(-2.5, 2.5, (ticks, 7)), rng.normal(scale=0.5, size=(ticks, 7))
    tau = rng.normal(scale=30.0, size=(ticks, 7))
    position, quaternion = rng.uniform(-0.8, 0.8, (ticks, 3)), rng.normal(size=(ticks, 4))
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    wrench = rng.normal(scale=[20, 20, 20, 1, 1, 1], size=(ticks, len(WRENCH_NAMES), 6))
    links = rng.uniform(-1, 1, (ticks, len(params.tf_frames), 7))
    inputs = [(q[k].copy(), qd[k].copy(), tau[k].copy(), (position[k].copy(), quaternion[k].copy()),
               {name: wrench[k, i].copy() for i, name in enumerate(WRENCH_NAMES)}, links[k].copy())
              for k in range(ticks)]
    if form == "array":
        inputs = [(a, b, c, np.concatenate(p), np.stack([w[n] for n in WRENCH_NAMES]), lp)
                  for a, b, c, p, w, lp in inputs]
    path = Path(directory) / "bench.mcap"
    clock = time.perf_counter_ns
    work_ns = int(loop_work_us * 1e3)
    elapsed = np.empty(ticks)
    dt = 1.0 / params.tick_rate_hz
    with Recorder(path, TEACH_CHANNELS, params) as recorder:
        rows = None
        if form == "row":
            rows = np.zeros((ticks, recorder.row_width))
            sources = {"q": q, "qd": qd, "tau": tau, "tcp_position": position, "tcp_quaternion_xyzw": quaternion}
            for name, where in recorder.row_layout.items():
                rows[:, where] = sources[name] if name in sources else wrench[:, WRENCH_NAMES.index(name[7:])]
        record, record_row = recorder.record, recorder.record_row
        for k in range(ticks):
            a, b, c, pose, w, lp = inputs[k]
            due = recorder.tf_due
            t0 = clock()
            if rows is not None:
                record_row(k * dt, rows[k], lp if due else None)
            else:
                record(k * dt, a, b, c, pose, w, lp if due else None)
            t1 = clock()
            elapsed[k] = t1 - t0
            while clock() - t1 < work_ns:
                pass
        t0 = clock()
    close_ns = clock() - t0
    per_chunk = params.flush_every_ticks
    whole = ticks // per_chunk * per_chunk
    chunk_us = elapsed[:whole].reshape(-1, per_chunk).sum(axis=1) / per_chunk / 1e3 if whole else elapsed / 1e3
    flush_ticks = elapsed[per_chunk - 1:whole:per_chunk]
    us = elapsed / 1e3
    size = path.stat().st_size
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "amortised_us": float(np.median(chunk_us)), "mean_us": float((elapsed.sum() + close_ns) / ticks / 1e3),
            "flush_ms": float(np.median(flush_ticks) / 1e6) if len(flush_ticks) else float("nan"),
            "close_ms": close_ns / 1e6, "file_kib_per_s": size / 1024 / (ticks * dt)}
