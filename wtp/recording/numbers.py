"""The numbers of a channel's JSON messages as float columns, without decoding each message.

The Recorder writes every message of a chunk from one template, its numbers right-aligned in
fixed-width slots (wtp.recording.encoding). A `Template` learns a message's layout once (its
numeric leaves, the slots, the literal bytes around them); `Template.parse` then checks and parses
a whole chunk's messages of that layout in one compiled pass, straight from the decompressed
chunk. `fixed_width_numbers` handles several layouts in one list of messages (vectorised numpy);
whatever neither accepts (another tool's JSON, an exponent) is left to json.loads by the reader.
Both parse a number exactly as float() does.
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

from wtp.jit import kernel

__all__ = ["Template", "blank_numbers", "fixed_width_numbers", "leaf_paths"]

_BLANK_NUMBER_CHARACTERS = bytes.maketrans(b"0123456789.-nul", b" " * 15)
_JSON_NUMBER_TOKEN = re.compile(rb'"(?:[^"\\]|\\.)*"|(-?[0-9][0-9.eE+-]*|null)')
_MAX_DIGITS = 15  # the mantissa is exact in a double, so one division by an exact power of ten rounds correctly
_POWERS_OF_TEN = np.array([10.0 ** k for k in range(_MAX_DIGITS + 1)])


def blank_numbers(message: bytes) -> bytes:
    """The message with its number characters blanked: equal for messages of one fixed-width layout."""
    return message.translate(_BLANK_NUMBER_CHARACTERS)


def leaf_paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths of the numeric (or null) leaves of a decoded JSON value, in document order."""
    if isinstance(value, dict):
        return [p for key, item in value.items() for p in leaf_paths(item, prefix + (key,))]
    if isinstance(value, list):
        return [p for i, item in enumerate(value) for p in leaf_paths(item, prefix + (i,))]
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return [prefix]
    return []


def _slots(message: bytes, n_leaves: int) -> list[tuple[int, int]] | None:
    """(start, stop) of each number of a message with the spaces around it; None unless one per leaf."""
    spans = [m.span(1) for m in _JSON_NUMBER_TOKEN.finditer(message) if m.group(1) is not None]
    if len(spans) != n_leaves:
        return None
    slots = []
    for start, stop in spans:
        while start > 0 and message[start - 1] == 32:
            start -= 1
        while stop < len(message) and message[stop] == 32:
            stop += 1
        slots.append((start, stop))
    return slots


class Template:
    """The layout of one fixed-width message: its leaf paths, number slots and literal bytes."""

    def __init__(self, paths: list[tuple], slots: list[tuple[int, int]], message: bytes):
        self.paths = paths
        self.length = len(message)
        self.bytes = np.frombuffer(message, dtype=np.uint8).copy()
        self.literal = np.ones(self.length, dtype=np.bool_)
        for start, stop in slots:
            self.literal[start:stop] = False
        self.slot_start = np.array([start for start, _ in slots], dtype=np.int64)
        self.slot_stop = np.array([stop for _, stop in slots], dtype=np.int64)

    @classmethod
    def of(cls, message: bytes, paths: list[tuple]) -> Template | None:
        """The template of `message` whose leaves are `paths`; None if it has other leaves or is not JSON."""
        try:
            if leaf_paths(json.loads(message)) != paths:
                return None
        except ValueError:
            return None
        slots = _slots(message, len(paths))
        return None if slots is None else cls(paths, slots, message)

    def parse(self, chunk: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray | None:
        """(n, leaves) floats of the messages chunk[starts[i]:starts[i] + lengths[i]] (uint8), NaN for
        null; None unless every one is this template with plain decimal numbers in its slots."""
        out = np.empty((len(starts), len(self.paths)))
        ok = _parse_messages(chunk, starts, lengths, self.bytes, self.literal, self.slot_start, self.slot_stop,
                             _POWERS_OF_TEN, out)
        return out if ok else None


@kernel
def _parse_messages(chunk, starts, lengths, template, literal, slot_start, slot_stop, powers_of_ten, out):
    """Template.parse's loop; False at the first message or number that does not fit."""
    length = template.shape[0]
    for i in range(starts.shape[0]):
        if lengths[i] != length:
            return False
        base = starts[i]
        for p in range(length):
            if literal[p] and chunk[base + p] != template[p]:
                return False
        for j in range(slot_start.shape[0]):
            p, stop = base + slot_start[j], base + slot_stop[j]
            while p < stop and chunk[p] == 32:
                p += 1
            end = stop
            while end > p and chunk[end - 1] == 32:
                end -= 1
            if end - p == 4 and chunk[p] == 110 and chunk[p + 1] == 117 and chunk[p + 2] == 108 and chunk[p + 3] == 108:
                out[i, j] = np.nan
                continue
            negative = p < end and chunk[p] == 45
            if negative:
                p += 1
            if p == end or not 48 <= chunk[p] <= 57 or (chunk[p] == 48 and p + 1 < end and 48 <= chunk[p + 1] <= 57):
                return False  # JSON: a digit first, no leading zero
            mantissa, digits, decimals, dot = 0, 0, 0, False
            while p < end:
                c = chunk[p]
                if 48 <= c <= 57:
                    mantissa = mantissa * 10 + (np.int64(c) - 48)
                    digits += 1
                    if dot:
                        decimals += 1
                elif c == 46 and not dot:
                    dot = True
                else:
                    return False  # an exponent, a space inside, a second dot: left to json.loads
                p += 1
            if digits > _MAX_DIGITS or (dot and decimals == 0):
                return False
            value = mantissa / powers_of_ten[decimals]
            out[i, j] = -value if negative and (dot or mantissa != 0) else value  # JSON's -0 is the integer 0
    return True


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
    if n_digits.max(initial=0) > _MAX_DIGITS or (n_digits[~null] == 0).any():
        return None
    mantissa = np.zeros(chars.shape[:2], dtype=np.int64)
    decimals = np.zeros(chars.shape[:2], dtype=np.int64)
    seen_dot = np.zeros(chars.shape[:2], dtype=bool)
    for p in range(chars.shape[2]):
        d = digit[..., p]
        mantissa = np.where(d, mantissa * 10 + chars[..., p].astype(np.int64) - 48, mantissa)
        decimals += d & seen_dot
        seen_dot |= dot[..., p]
    values = mantissa / np.power(10.0, decimals)
    np.negative(values, out=values, where=minus.any(axis=-1) & (dot.any(axis=-1) | (mantissa != 0)))  # -0: int 0
    values[null] = np.nan
    return values


def fixed_width_numbers(payloads: list[bytes]) -> tuple[list[tuple], np.ndarray] | None:
    """(leaf paths, (N, K) numbers) of messages that are fixed-width renderings of one JSON template
    (as the Recorder writes them: same bytes but for space-padded numbers), parsed vectorised;
    None when they are not (then json.loads decodes them)."""
    groups: dict[bytes, list[int]] = {}  # messages by template: the bytes with number characters blanked
    for i, payload in enumerate(payloads):
        groups.setdefault(blank_numbers(payload), []).append(i)
    if not payloads or len(groups) > 64:
        return None
    paths, out = None, None
    for indices in groups.values():
        first = payloads[indices[0]]
        length = len(first)
        try:
            leaves = leaf_paths(json.loads(first))
        except ValueError:
            return None
        if paths is None:
            paths, out = leaves, np.empty((len(payloads), len(leaves)))
        elif leaves != paths:
            return None
        slots = _slots(first, len(paths))
        if slots is None:
            return None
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
