"""The recording's vocabulary: channel names, JSON Schemas, channel specs and the recorder's parameters.

Teach records `TEACH_CHANNELS` (OUT/teach.mcap), replay `replay_channels()` (OUT/replay.mcap);
the table of channels is in the package docstring (wtp.recording).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import Enum
from importlib.resources import files

from wtp.errors import RecordingError
from wtp.names import EVENT_KINDS, JOINT_NAMES, KEYFRAME_KINDS, TF_FRAMES, WRENCH_NAMES

__all__ = [
    "ChannelSpec", "EVENT_KINDS", "FIELD_WIDTHS", "JOINT_NAMES", "KEYFRAME_KINDS", "Layout", "METADATA_NAME",
    "NUMBER_FORMAT", "PART_SUFFIX", "REQUIRED_TOPICS", "RecordingError", "RecordingParams", "SCHEMAS",
    "TEACH_CHANNELS", "TF_FRAMES", "WRENCH_NAMES", "field_width", "replay_channels",
]

PART_SUFFIX = ".part"
REQUIRED_TOPICS = ("/joint_states", "/tcp")
METADATA_NAME = "wtp.recording"
HASH_LOG_RANGE = (6, 26)  # zstd's hash_log bounds (ZSTD_HASHLOG_MIN .. its 32-bit maximum)
NUMBER_FORMAT = "fixed point, 9 decimal places (|error| <= 5e-10 + 2e-16 |x|); non-finite as null"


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

SCENE_UPDATE_SCHEMA: dict = json.loads(files("wtp.recording").joinpath("foxglove_scene_update.json").read_text())
"""foxglove.SceneUpdate's JSON Schema as Foxglove publishes it (@foxglove/schemas 2.1.0, MIT), unchanged."""

SCHEMAS: dict[str, dict] = {s["title"]: s for s in (
    POSE_IN_FRAME_SCHEMA, FRAME_TRANSFORMS_SCHEMA, JOINT_STATE_SCHEMA, WRENCH_SCHEMA, KEYFRAME_SCHEMA, EVENT_SCHEMA,
    SCENE_UPDATE_SCHEMA)}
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
    SCENE = "scene"              # event-like: Recorder.scene (a foxglove.SceneUpdate)


FIELD_WIDTHS = {"q": 7, "qd": 7, "tau": 7, "tcp_position": 3, "tcp_quaternion_xyzw": 4,
                "q_reference": 7, "qd_reference": 7, "qdd_reference": 7,
                "tcp_reference_position": 3, "tcp_reference_quaternion_xyzw": 4,
                **{f"wrench.{name}": 6 for name in WRENCH_NAMES}}
"""Per-tick numeric fields a channel can be fed from, with their widths. Wrench fields are
`wrench.<name>` (any name; the five of WRENCH_NAMES are the teach set)."""

_LAYOUT_WIDTHS = {Layout.JOINT_STATE: (7, 7, 7), Layout.POSE: (3, 4), Layout.WRENCH: (6,),
                  Layout.TRANSFORMS: (), Layout.KEYFRAME: (), Layout.EVENT: (), Layout.SCENE: ()}
_LAYOUT_SCHEMAS = {Layout.JOINT_STATE: "wtp.JointState", Layout.POSE: "foxglove.PoseInFrame",
                   Layout.WRENCH: "wtp.Wrench", Layout.TRANSFORMS: "foxglove.FrameTransforms",
                   Layout.KEYFRAME: "wtp.Keyframe", Layout.EVENT: "wtp.Event", Layout.SCENE: "foxglove.SceneUpdate"}


_POSE_FIELDS = (("tcp_position", "tcp_quaternion_xyzw"), ("tcp_reference_position", "tcp_reference_quaternion_xyzw"))


def field_width(name: str) -> int | None:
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
            if name is None or field_width(name) != width:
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


def _joint_reference_spec(reference_acceleration: bool) -> ChannelSpec:
    """/joint_reference: at a tick's time, the reference the servo was tracking for that instant (sent by the
    previous tick; the first tick's is where the arm started, at rest)."""
    effort = "qdd_reference" if reference_acceleration else None
    return ChannelSpec("/joint_reference", Layout.JOINT_STATE, ("q_reference", "qd_reference", effort), "",
                       "the reference for the tick's instant: position q_ref [rad]; velocity qd_ref [rad/s]; "
                       "effort: " + ("qdd_ref [rad/s^2]" if reference_acceleration else "empty"))


TEACH_CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("/tf", Layout.TRANSFORMS, (), "world",
                "world -> link1..link7, ft_sensor, tcp; translation [m], rotation quaternion x, y, z, w"),
    ChannelSpec("/tcp", Layout.POSE, ("tcp_position", "tcp_quaternion_xyzw"), "world",
                "TCP pose in world: position [m], orientation quaternion x, y, z, w"),
    ChannelSpec("/joint_states", Layout.JOINT_STATE, ("q", "qd", "tau"), "",
                "position: measured q [rad]; velocity: estimated qd [rad/s]; effort: servo torque [N m]"),
    _joint_reference_spec(reference_acceleration=False),
    *(_wrench_spec(name) for name in WRENCH_NAMES),
    ChannelSpec("/keyframes", Layout.KEYFRAME, (), "world", "significant poses: index, kind, label, q, TCP pose"),
    ChannelSpec("/events", Layout.EVENT, (), "", "session events: kind, message, optional data"),
    ChannelSpec("/scene", Layout.SCENE, (), "world",
                "the cell in 3D (wtp.recording.scene): the model's geoms frame-locked to the /tf frames, written at "
                "the start; the program's path and poses once known (teach: at the end; replay: at the start)"),
)
"""The channels of OUT/teach.mcap."""


def replay_channels(reference_acceleration: bool = True) -> tuple[ChannelSpec, ...]:
    """The channels of OUT/replay.mcap: those of teaching plus /tcp_reference, and /joint_reference with
    effort = qdd_ref [rad/s^2] (or empty, as in teaching, when `reference_acceleration` is False)."""
    return tuple(spec for spec in TEACH_CHANNELS if spec.topic != "/joint_reference") + (
        ChannelSpec("/tcp_reference", Layout.POSE, ("tcp_reference_position", "tcp_reference_quaternion_xyzw"),
                    "world", "TCP reference pose in world: position [m], orientation quaternion x, y, z, w"),
        _joint_reference_spec(reference_acceleration),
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
        compression_hash_log: log2 of the size of zstd's match table (None: the level's own, 2^14 at
            level 1). The messages' rows repeat within a few hundred bytes, so a table of 2^11
            entries (8 kB, which stays in the core's first cache level) finds the same matches:
            on teach recordings level 1 with it compresses ~20 % faster and ~8 % smaller.
        background_writes: compress and write the chunks in a writer thread (zstd releases the GIL,
            so this takes the compression off the control loop); the file is the same either way.
        joint_names: names in wtp.JointState.
        tf_frames: child frames of world on /tf, in the order of the rows of `link_poses`.
    """

    tick_rate_hz: float = 500.0
    tf_rate_hz: float = 50.0
    flush_every_s: float = 1.0
    compression_level: int = 1
    compression_hash_log: int | None = 11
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
        if self.compression_hash_log is not None and not (
                type(self.compression_hash_log) is int and HASH_LOG_RANGE[0] <= self.compression_hash_log <= HASH_LOG_RANGE[1]):
            raise RecordingError("recording params", f"compression_hash_log must be None or an integer in "
                                                     f"{HASH_LOG_RANGE[0]}..{HASH_LOG_RANGE[1]}, got "
                                                     f"{self.compression_hash_log!r}")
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
