"""Reading a wtp recording back: `read_recording` decodes it into numpy arrays, `summarize` counts its messages.

Messages as the Recorder writes them (fixed-width numbers) are parsed vectorised
(`fixed_width_numbers`); any other JSON rendering of the same schemas is decoded with json.loads.
"""

from __future__ import annotations

import json
import os
import re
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

from wtp.recording.channels import JOINT_NAMES, METADATA_NAME, PART_SUFFIX, REQUIRED_TOPICS, RecordingError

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


def fixed_width_numbers(payloads: list[bytes]) -> tuple[list[tuple], np.ndarray] | None:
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
        fast = fixed_width_numbers(payloads)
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
    if not tick_times:  # not a KeyError of the empty tables below
        raise RecordingError(path, "no ticks recorded (no /joint_states message)")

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
