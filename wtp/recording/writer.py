"""The Recorder: each control tick into preallocated buffers, one MCAP chunk per flush, written by wtp's own framer.

A `Recorder` copies each tick's numbers into preallocated numpy buffers (a few microseconds) and,
every `flush_every_s` of simulated time (default 1 s), encodes the whole buffer at once into the
JSON messages of one MCAP chunk (wtp.recording.encoding), vectorised, in the calling thread; a
writer thread then compresses it with zstd and writes it (`background_writes`, default; zstd
releases the GIL, and the file's bytes are the same as when everything runs in the calling
thread). The records are framed here and in wtp.recording.framing rather than by mcap's Writer,
which is measured slower.
"""

from __future__ import annotations

import json
import os
import queue
import struct
import threading
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Header, Metadata, MetadataIndex, Schema

from wtp import __version__
from wtp.recording.channels import (EVENT_KINDS, FIELD_WIDTHS, KEYFRAME_KINDS, METADATA_NAME, NUMBER_FORMAT,
                                    PART_SUFFIX, REQUIRED_TOPICS, SCHEMAS, TEACH_CHANNELS, ChannelSpec, Layout,
                                    RecordingError, RecordingParams, field_width)
from wtp.recording.encoding import (EncodedChunk, NumberFormatter, PendingMessage, RowLayout, format_timestamps,
                                    json_template, jsonable, prepare_rendering, render_messages, timestamp_dict)
from wtp.recording.framing import MAGIC, chunk_header, summary_section

__all__ = ["Recorder", "chunk_compressor"]


def chunk_compressor(params: RecordingParams) -> zstandard.ZstdCompressor:
    """The chunks' zstd compressor: `params.compression_level`, its match table sized by
    `params.compression_hash_log`, a checksum in each frame."""
    table = {} if params.compression_hash_log is None else {"hash_log": params.compression_hash_log}
    return zstandard.ZstdCompressor(compression_params=zstandard.ZstdCompressionParameters.from_level(
        params.compression_level, write_checksum=1, **table))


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
            width = field_width(name)
            self.row_layout[name] = slice(column, column + width)
            column += width
        self.row_width = column
        capacity = self.params.flush_every_ticks
        self._capacity = capacity
        self._rows = np.zeros((capacity, self.row_width))
        self._time_s = np.zeros(capacity)
        # Numbers of the per-tick channels in message order (usually the row itself).
        self._dense_columns = np.concatenate([np.arange(self.row_layout[name].start, self.row_layout[name].stop)
                                              for _, spec in self._dense for name in spec.fields if name is not None])
        self._dense_is_row = np.array_equal(self._dense_columns, np.arange(self.row_width))
        self._formatter = NumberFormatter(capacity, len(self._dense_columns))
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
        self._tf_formatter = NumberFormatter(len(self._tf_poses), n_frames * 7)
        prepare_rendering(self._rows, None if self._dense_is_row else self._dense_columns, self._tf_poses)

        self._n = 0
        self._ticks = 0
        self._last_time_s = 0.0
        self._pending: list[PendingMessage] = []
        self._dense_parts = [(channel_id, json_template(spec, self.params)) for channel_id, spec in self._dense]
        self._tf_part = ((self._channel_ids[self._tf_spec.topic], json_template(self._tf_spec, self.params))
                         if self._tf_spec else None)
        self._layouts: dict[tuple, RowLayout] = {}
        self._compressor = chunk_compressor(self.params)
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
        self._pending.append(PendingMessage(self._n, time_ns, channel_id, header + data))

    def event(self, kind: str, message: str = "", data: Mapping[str, Any] | None = None,
              t: float | None = None) -> None:
        """Writes an event on /events at time t [s] (default: the last recorded tick's)."""
        if not isinstance(kind, str) or not kind:
            raise RecordingError(self.part_path, f"event kind must be a non-empty string (e.g. "
                                                 f"{', '.join(EVENT_KINDS)}), got {kind!r}")
        time_ns = self._event_time_ns(t)
        body = {"timestamp": timestamp_dict(time_ns), "kind": kind, "message": str(message)}
        if data is not None:
            if not isinstance(data, Mapping):
                raise RecordingError(self.part_path, f"event data must be a mapping, got {type(data).__name__}")
            body["data"] = jsonable(data)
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
        p, o = jsonable(position), jsonable(quaternion)
        body = {"timestamp": timestamp_dict(time_ns), "index": int(index), "kind": kind, "label": str(label),
                "q": jsonable(q), "frame_id": "world",
                "tcp": {"position": dict(zip("xyz", p)), "orientation": dict(zip("xyzw", o))}}
        self._queue(Layout.KEYFRAME, time_ns, body)

    def scene(self, update: Mapping[str, Any], t: float | None = None) -> None:
        """Writes a foxglove.SceneUpdate (wtp.recording.scene builds them) on /scene at time t [s] (default: the
        last recorded tick's)."""
        if not isinstance(update, Mapping) or "entities" not in update:
            raise RecordingError(self.part_path, "scene: expected a foxglove.SceneUpdate (a mapping with entities)")
        self._queue(Layout.SCENE, self._event_time_ns(t), dict(update))

    # -- file -------------------------------------------------------------------------------

    def _open(self) -> None:
        try:
            self.part_path.parent.mkdir(parents=True, exist_ok=True)
            # created, never opened: an existing PATH.part (an interrupted recording, or a planted link) is refused
            fd = os.open(self.part_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            self._file = os.fdopen(fd, "wb")
        except FileExistsError:
            raise RecordingError(self.part_path, "exists (an interrupted recording, or not wtp's): recover it "
                                                 "(`wtp recover`) or remove it") from None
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
        head = MAGIC + builder.end()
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
                capacity: int) -> RowLayout:
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = RowLayout(parts, ts_width, number_words, capacity)
        return layout

    def _encode_chunk(self) -> EncodedChunk | None:
        """Encodes the buffered ticks and pending messages into the uncompressed chunk and its message
        indexes; changes no recorder state."""
        n = self._n
        pending = list(self._pending)
        time_ns = np.rint(self._time_s[:n] * 1e9).astype(np.int64)
        row_size, flat, record_starts = 0, memoryview(b""), []
        if n:
            timestamps = format_timestamps(time_ns)
            values = self._rows[:n] if self._dense_is_row else self._rows[:n][:, self._dense_columns]
            layout, rows = render_messages(self._layout, "ticks", self._dense_parts, time_ns, timestamps, values,
                                           self._formatter, self._capacity)
            row_size, flat, record_starts = layout.size, memoryview(rows.reshape(-1)), layout.record_starts
            n_tf = self._n_tf
            if n_tf:
                tf_ticks = self._tf_rows[:n_tf]
                _, tf_rows = render_messages(self._layout, "tf", [self._tf_part], time_ns[tf_ticks],
                                             timestamps[tf_ticks], self._tf_poses[:n_tf].reshape(n_tf, -1),
                                             self._tf_formatter, len(self._tf_poses))
                tf_channel = self._tf_part[0]
                pending += [PendingMessage(int(k) + 1, int(time_ns[k]), tf_channel, memoryview(tf_rows[i]))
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
        return EncodedChunk(b"".join(pieces), min(times), max(times), index_records)

    def _write_chunk(self, job: EncodedChunk) -> None:
        """Compresses a chunk, writes it and its message indexes, and books it for the summary.

        The chunk's uncompressed_crc is 0 (not computed): the zstd frame carries a checksum of the
        content instead, checked on decompression, and computed inside the compression call."""
        compressed = self._compressor.compress(job.payload)  # one shot: it releases the GIL, streaming does not
        chunk_head = chunk_header(job.start_time, job.end_time, len(job.payload), len(compressed))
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
        self._wait_for_writer()  # the last chunk must be out (reused buffers); its error first, if it failed
        if self._failed:
            raise RecordingError(self.part_path, "an earlier write failed: the recording stopped there")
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
        return summary_section(summary_start, self._data_crc, self._schema_records, self._channel_records,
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
