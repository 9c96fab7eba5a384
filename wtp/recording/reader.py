"""Reading a wtp recording back: `read_recording` decodes it into numpy arrays, `summarize` counts its messages.

The chunks are read one at a time: a compiled pass finds a chunk's messages, and the numbers of
each numeric channel are parsed there and then (wtp.recording.numbers), so that a long session's
text is never in memory all at once. Messages as the Recorder writes them (fixed-width numbers)
take the compiled path; any other JSON rendering of the same schemas is decoded with json.loads.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader

from wtp.jit import kernel
from wtp.recording.channels import JOINT_NAMES, METADATA_NAME, PART_SUFFIX, REQUIRED_TOPICS, RecordingError
from wtp.recording.numbers import Template, blank_numbers, fixed_width_numbers, leaf_paths

__all__ = ["Recording", "fixed_width_numbers", "read_recording", "summarize"]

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


class _Channel:
    """One wanted channel's messages, gathered chunk by chunk: log times [ns] and, for a numeric
    channel, its numbers (parsed as each chunk is read, so the text is never all in memory at once);
    for a list channel (/events, /keyframes) the JSON payloads."""

    def __init__(self, topic: str, numeric: bool):
        self.topic, self.numeric = topic, numeric
        self.times: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.payloads: list[bytes] = []
        self.first: Any = None  # the first message, decoded
        self.paths: list[tuple] | None = None
        self.templates: dict[bytes, Template | None] = {}  # by layout: a message with its numbers blanked

    def add(self, path: Path, chunk: bytes, view: np.ndarray, times: np.ndarray, starts: np.ndarray,
            lengths: np.ndarray) -> None:
        """This chunk's messages of the channel (payload i at chunk[starts[i]:starts[i] + lengths[i]])."""
        self.times.append(times)
        if not self.numeric:
            self.payloads += [chunk[s:s + n] for s, n in zip(starts.tolist(), lengths.tolist())]
            return
        if self.paths is None:
            first = chunk[starts[0]:starts[0] + lengths[0]]
            try:
                self.first = json.loads(first)
            except ValueError as e:
                raise RecordingError(path, f"{self.topic}: invalid JSON message ({e})") from None
            self.paths = leaf_paths(self.first)
        first = chunk[starts[0]:starts[0] + lengths[0]]
        layout = blank_numbers(first)
        if layout not in self.templates:
            self.templates[layout] = Template.of(first, self.paths)
        template = self.templates[layout]
        values = template.parse(view, starts, lengths) if template is not None else None
        if values is None:  # several layouts in the chunk, an exponent, or another tool's JSON
            values = _slow_numbers(path, self.topic, self.paths,
                                   [chunk[s:s + n] for s, n in zip(starts.tolist(), lengths.tolist())])
        self.values.append(values)

    def finish(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(log times, numbers or None), in log-time order; the blocks are released."""
        times = np.concatenate(self.times) if self.times else np.zeros(0, dtype=np.int64)
        values = (np.concatenate(self.values) if self.values else np.zeros((0, 0))) if self.numeric else None
        self.times, self.values = [], []
        if np.any(times[1:] < times[:-1]):
            order = np.argsort(times, kind="stable")
            times = times[order]
            if values is not None:
                values = values[order]
            else:
                self.payloads = [self.payloads[i] for i in order]
        return times, values


def _slow_numbers(path: Path, topic: str, paths: list[tuple], payloads: list[bytes]) -> np.ndarray:
    """(n, leaves) numbers of messages the compiled pass did not take: vectorised if fixed-width, else json.loads."""
    fast = fixed_width_numbers(payloads)
    if fast is not None and fast[0] == paths:
        return fast[1]
    decoded = _decode(path, topic, payloads)

    def get(message, leaf):
        for key in leaf:
            message = message[key]
        return message

    try:
        return np.array([[get(m, leaf) for leaf in paths] for m in decoded], dtype=float).reshape(len(decoded),
                                                                                                  len(paths))
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise RecordingError(path, f"{topic}: unexpected message content ({type(e).__name__}: {e})") from None


def _read_channels(path: Path, f, summary, topics: set[str], list_topics: set[str]) -> dict[str, _Channel]:
    """topic -> its _Channel for the wanted topics present, read chunk by chunk in log-time order."""
    channels: dict[int, _Channel] = {cid: _Channel(ch.topic, ch.topic not in list_topics)
                                     for cid, ch in summary.channels.items() if ch.topic in topics}
    wanted = np.zeros(1 << 16, dtype=np.bool_)
    wanted[list(channels)] = True
    decompressor = zstandard.ZstdDecompressor()
    for index in sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
        if not any(cid in channels for cid in index.message_index_offsets) and index.message_index_offsets:
            continue
        data = _chunk_records(path, f, index, decompressor)
        view = np.frombuffer(data, dtype=np.uint8)
        capacity = len(data) // _MESSAGE_HEADER + 1
        ids, times = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
        starts, lengths = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
        count = _scan_messages(view, wanted, ids, times, starts, lengths)
        if count < 0:
            raise RecordingError(path, f"corrupt chunk (a record at {index.chunk_start_offset} runs past its end)")
        ids, times, starts, lengths = ids[:count], times[:count], starts[:count], lengths[:count]
        for cid in np.unique(ids).tolist():
            mine = ids == cid
            channels[cid].add(path, data, view, times[mine], starts[mine], lengths[mine])
    return {channel.topic: channel for channel in channels.values()}


def _chunk_records(path: Path, f, index, decompressor) -> bytes:
    """The decompressed records of the chunk `index` points to; a RecordingError if it is not one."""
    f.seek(index.chunk_start_offset)
    raw = f.read(index.chunk_length)
    try:
        opcode, _ = struct.unpack_from("<BQ", raw, 0)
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
    return data


_MESSAGE_HEADER = 31  # opcode, record length, channel id, sequence, log time, publish time [bytes]


@kernel
def _scan_messages(data, wanted, ids, times, starts, lengths):
    """The MESSAGE records of decompressed chunk records (uint8) whose channel id is wanted: id, log
    time [ns], payload start and length, in order; returns their number, -1 if a record runs past the end."""
    position, size, count = 0, data.shape[0], 0
    while position < size:
        if position + 9 > size:
            return -1
        length = 0
        for b in range(8):
            length |= np.int64(data[position + 1 + b]) << (8 * b)
        end = position + 9 + length
        if length < 0 or end > size:
            return -1
        if data[position] == 0x05:  # MESSAGE
            if length < _MESSAGE_HEADER - 9:
                return -1
            channel = np.int64(data[position + 9]) | (np.int64(data[position + 10]) << 8)
            if wanted[channel]:
                log_time = 0
                for b in range(8):
                    log_time |= np.int64(data[position + 15 + b]) << (8 * b)
                ids[count], times[count] = channel, log_time
                starts[count], lengths[count] = position + _MESSAGE_HEADER, end - position - _MESSAGE_HEADER
                count += 1
        position = end
    return count


def _decode(path: Path, topic: str, payloads: list[bytes]) -> list[dict]:
    """Parses a channel's JSON messages (one json.loads over all of them)."""
    if not payloads:
        return []
    try:
        return json.loads(b"[" + b",".join(payloads) + b"]")
    except ValueError as e:
        raise RecordingError(path, f"{topic}: invalid JSON message ({e})") from None


class _Numbers:
    """The numeric leaves of a channel's messages as columns: path -> (N,) floats (NaN for null)."""

    def __init__(self, channel: _Channel, times: np.ndarray, values: np.ndarray):
        self.topic, self.n, self.first, self.times = channel.topic, len(values), channel.first, times
        self.columns = {leaf: values[:, j] for j, leaf in enumerate(channel.paths or [])}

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
        channels = _read_channels(path, f, summary, wanted, list_topics={"/keyframes", "/events"})
        metadata: dict[str, str] = {}
        try:
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    metadata = dict(record.metadata)
        except Exception:  # metadata is optional
            metadata = {}
    counts = summary.statistics.channel_message_counts
    message_counts = {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}
    tick_times, tick_values = channels["/joint_states"].finish()
    if not len(tick_times):  # not a KeyError of the empty tables below
        raise RecordingError(path, "no ticks recorded (no /joint_states message)")

    def numbers(topic: str, per_tick: bool = True) -> _Numbers:
        """The topic's numbers; its channel is let go, so that its blocks are freed once its arrays are made."""
        channel = channels.pop(topic)
        times, values = (tick_times, tick_values) if topic == "/joint_states" else channel.finish()
        if per_tick and not np.array_equal(times, tick_times):
            raise RecordingError(path, f"{topic} has {len(times)} messages at other times than the "
                                       f"{len(tick_times)} of /joint_states")
        return _Numbers(channel, times, values)

    def listed(topic: str) -> list[tuple[dict, int]]:
        """(message, log time [ns]) of a list channel (/events, /keyframes)."""
        if topic not in channels:
            return []
        channel = channels.pop(topic)
        times, _ = channel.finish()
        return list(zip(_decode(path, topic, channel.payloads), times.tolist()))

    def joint_arrays(topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
        table = numbers(topic)
        names = tuple(table.first["name"]) if table.first else JOINT_NAMES
        return (*(table.block((key,), range(table.count((key,)) if table.first else len(names)))
                  for key in ("position", "velocity", "effort")), names)

    def pose_arrays(topic: str) -> tuple[np.ndarray, np.ndarray]:
        table = numbers(topic)
        return table.block(("pose", "position"), "xyz"), table.block(("pose", "orientation"), "xyzw")

    try:
        time_s = tick_times / 1e9
        q, qd, tau, joint_names = joint_arrays("/joint_states")
        tcp_position, tcp_quaternion = pose_arrays("/tcp")
        wrenches = {}
        for topic in sorted(t for t in channels if t.startswith("/wrench/")):
            table = numbers(topic)
            wrenches[topic.removeprefix("/wrench/")] = np.hstack([table.block(("force",), "xyz"),
                                                                  table.block(("torque",), "xyz")])
        recording = Recording(path=path, time_s=time_s, q=q, qd=qd, tau=tau, tcp_position=tcp_position,
                              tcp_quaternion_xyzw=tcp_quaternion, wrenches=wrenches, joint_names=joint_names,
                              metadata=metadata, message_counts=message_counts)
        if "/tf" in channels:
            table = numbers("/tf", per_tick=False)
            frames = tuple(tr["child_frame_id"] for tr in table.first["transforms"]) if table.first else ()
            recording.tf_time_s = table.times / 1e9
            recording.tf_frames = frames
            recording.tf_poses = np.stack(
                [np.hstack([table.block(("transforms", i, "translation"), "xyz"),
                            table.block(("transforms", i, "rotation"), "xyzw")]) for i in range(len(frames))],
                axis=1) if frames else np.zeros((table.n, 0, 7))
        if "/tcp_reference" in channels:
            recording.tcp_reference_position, recording.tcp_reference_quaternion_xyzw = pose_arrays("/tcp_reference")
        if "/joint_reference" in channels:
            q_ref, qd_ref, qdd_ref, _ = joint_arrays("/joint_reference")
            recording.q_reference, recording.qd_reference = q_ref, qd_ref
            recording.qdd_reference = qdd_ref if qdd_ref.shape[1] else None
        for m, t in listed("/keyframes"):
            tcp = m["tcp"]
            recording.keyframes.append({
                "time_s": t / 1e9, "index": m["index"], "kind": m["kind"], "label": m.get("label", ""),
                "q": np.array(m["q"], dtype=float),
                "tcp_position": np.array([tcp["position"][a] for a in "xyz"], dtype=float),
                "tcp_quaternion_xyzw": np.array([tcp["orientation"][a] for a in "xyzw"], dtype=float)})
        for m, t in listed("/events"):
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
