"""Fast fixed-width JSON for the recorder: (n, k) float blocks to text, JSON templates, row layouts.

Every float is written in fixed point with 9 decimal places, right-aligned in 16 characters
(wider in a chunk that holds |x| >= 1e5); non-finite as null. A whole chunk's numbers are
formatted at once, vectorised (|x| < 1000; larger values by Python's "%.9f").
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.opcode import Opcode

from wtp.jit import kernel, prepare
from wtp.recording.channels import ChannelSpec, Layout, RecordingParams

__all__ = ["NUMBER_WORDS", "EncodedChunk", "NumberFormatter", "PendingMessage", "RowLayout", "format_timestamps",
           "json_template", "jsonable", "prepare_rendering", "render_messages", "timestamp_dict"]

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


class NumberFormatter:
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


@kernel
def _format_into_rows(values, integer_words, dot3_words, digit4_words, digit2_words, rows, slots):
    """NumberFormatter.format's fast path, value by value, written straight into the number slots of
    the rows (uint32 words; number j of row i at words slots[j] .. slots[j] + 3). The same floating-point
    operations in the same order, hence the same text. Returns False, at the first value that needs
    the slow path (not finite, or |x| >= 1000)."""
    n, k = values.shape
    for i in range(n):
        for j in range(k):
            x = values[i, j]
            magnitude = abs(x)
            if not magnitude < _FAST_LIMIT:
                return False
            whole = np.floor(magnitude)
            fraction = (magnitude - whole) * 1e9
            fraction = (fraction + _ROUND) - _ROUND
            if fraction >= 1e9:
                fraction -= 1e9
                whole += 1.0
            sign = 1000.0 if (x < 0.0 and whole + fraction > 0.0) else 0.0
            slot = slots[j]
            rows[i, slot] = integer_words[int(sign + whole)]
            scratch = np.floor((fraction + 0.5) * (1.0 / 1e6))
            rows[i, slot + 1] = dot3_words[int(scratch)]
            fraction -= scratch * 1e6
            scratch = np.floor((fraction + 0.5) * (1.0 / 1e2))
            rows[i, slot + 2] = digit4_words[int(scratch)]
            fraction -= scratch * 1e2
            rows[i, slot + 3] = digit2_words[int(fraction)]
    return True


def format_timestamps(time_ns: np.ndarray) -> np.ndarray:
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


def json_template(spec: ChannelSpec, params: RecordingParams) -> str:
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


class RowLayout:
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
        self.slots = np.array(slots, dtype=np.intp)
        self.word_columns = (self.slots[:, None] + np.arange(number_words)).ravel()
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
        if words is not None and len(self.word_columns):
            rows.view(_WORD)[:, self.word_columns] = words.reshape(n, -1)
        return rows

    def render_values(self, time_ns: np.ndarray, timestamps: np.ndarray, values: np.ndarray) -> np.ndarray | None:
        """`render` with the (n, k) floats formatted straight into the rows (NumberFormatter's text, in
        one compiled pass); None, leaving the numbers to `render`, when a value needs the slow path
        or this layout's numbers are not NUMBER_WORDS wide."""
        n = len(time_ns)
        if self.number_words != NUMBER_WORDS or not _format_into_rows(
                values, _INTEGER_WORDS, _DOT3_WORDS, _DIGIT4_WORDS, _DIGIT2_WORDS, self.rows.view(_WORD)[:n],
                self.slots):
            return None
        return self.render(time_ns, timestamps, None)


def prepare_rendering(rows: np.ndarray, columns: np.ndarray | None, tf_poses: np.ndarray) -> None:
    """Load the compiled pass of `RowLayout.render_values` now, not at a recorder's first flush inside a loop,
    for the blocks it renders: its (n, width) rows (those `columns` of them, if not None) and its /tf poses
    (n, frames, 7) (wtp.jit.prepare)."""
    two = min(2, len(rows))  # one row would be C- and F-contiguous: two give a chunk's block its layout
    blocks = [rows[:two] if columns is None else rows[:two][:, columns]]
    if tf_poses.shape[1]:
        blocks.append(tf_poses[:two].reshape(two, -1))
    for values in blocks:
        prepare(_format_into_rows, values, _INTEGER_WORDS, _DOT3_WORDS, _DIGIT4_WORDS, _DIGIT2_WORDS,
                np.zeros((1, NUMBER_WORDS), dtype=_WORD), np.zeros(0, dtype=np.intp))


def render_messages(layout_for, name: str, parts: Sequence[tuple[int, str]], time_ns: np.ndarray,
                    timestamps: np.ndarray, values: np.ndarray, formatter: NumberFormatter,
                    capacity: int) -> tuple[RowLayout, np.ndarray]:
    """The (n, size) message records of `parts` for n ticks of (n, k) `values`, and their layout.

    `layout_for(key, parts, ts_width, number_words, capacity)` keeps the layouts (`RowLayout`) by key.
    The numbers go straight into the rows (`RowLayout.render_values`) unless one needs the slow
    path, which `formatter` then takes for the block (the text is the same either way)."""
    ts_width = timestamps.shape[1]
    layout = layout_for((name, ts_width, NUMBER_WORDS), parts, ts_width, NUMBER_WORDS, capacity)
    rows = layout.render_values(time_ns, timestamps, values)
    if rows is None:
        words = formatter.format(values)
        layout = layout_for((name, ts_width, words.shape[2]), parts, ts_width, words.shape[2], capacity)
        rows = layout.render(time_ns, timestamps, words)
    return layout, rows


def jsonable(value: Any) -> Any:
    """A JSON-ready copy of event data: numpy to Python, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)


def timestamp_dict(time_ns: int) -> dict:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


@dataclass
class PendingMessage:
    """A message written between ticks (tf, keyframe, event): placed before tick row `position`."""

    position: int
    time_ns: int
    channel_id: int
    record: bytes | memoryview


@dataclass
class EncodedChunk:
    """An encoded chunk: its uncompressed records, the time range [ns] and, per channel id, the
    message index record (log times, offsets in the chunk) and the number of messages."""

    payload: bytes
    start_time: int
    end_time: int
    index_records: dict[int, tuple[bytes, int]]
