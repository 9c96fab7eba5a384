"""The compiled number parsing of the reader (wtp.recording.numbers.Template) against json.loads."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wtp.recording.numbers import Template, blank_numbers, leaf_paths


def _parse(messages: list[bytes]) -> np.ndarray | None:
    """Template.parse of the messages laid end to end, the template taken from the first."""
    first = messages[0]
    template = Template.of(first, leaf_paths(json.loads(first)))
    assert template is not None
    chunk = b"".join(messages)
    lengths = np.array([len(m) for m in messages], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return template.parse(np.frombuffer(chunk, dtype=np.uint8), starts, lengths)


def _expected(message: bytes) -> list[float]:
    values = json.loads(message)
    return [np.nan if v is None else float(v) for v in (values["a"], values["b"]["c"], *values["d"])]


def _message(numbers: list[str], width: int) -> bytes:
    a, c, *d = (n.rjust(width) for n in numbers)
    return f'{{"a":{a},"b":{{"name":"x y","c":{c}}},"d":[{",".join(d)}]}}'.encode()


_plain_number = st.one_of(
    st.floats(min_value=-999.0, max_value=999.0, allow_nan=False).map(lambda x: f"{x:.9f}"),
    st.integers(min_value=-10 ** 14, max_value=10 ** 14).map(str),
    st.sampled_from(["null", "-0.000000000", "0", "-0", "123456789012345", "0.000000001"]))


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.lists(_plain_number, min_size=5, max_size=5), min_size=1, max_size=20))
def test_plain_fixed_width_numbers_parse_as_json_does(rows):
    """Messages of one layout with plain decimals (and null) parse to exactly json.loads' floats, signs of zero included."""
    messages = [_message(numbers, 22) for numbers in rows]
    values = _parse(messages)
    assert values is not None
    expected = np.array([_expected(m) for m in messages])
    np.testing.assert_array_equal(values, expected)
    np.testing.assert_array_equal(np.signbit(values), np.signbit(expected))


@pytest.mark.parametrize("number", ["1e5", "1.5E-3", "1234567890123456", "01", "1.", ".5", "-", "1-2", "1.2.3",
                                    "--1", "1 2", "nul", "nulll", "true"])
def test_anything_but_a_plain_decimal_is_left_to_json(number):
    """An exponent, more than 15 digits or what is not a JSON number at all: the compiled pass declines (json.loads
    then parses or rejects it), it never guesses a value."""
    good = _message(["1.5", "2", "3", "4", "5"], 22)
    assert _parse([good, _message(["1.5", "2", number, "4", "5"], 22)]) is None


def test_another_layout_is_declined():
    """A message whose literal bytes differ (a name, the numbers shifted) is not read with the first one's slots."""
    first = _message(["1", "2", "3", "4", "5"], 22)
    shifted = first.replace(b'"a": ', b'"a":').replace(b'"c":', b'"c": ')  # same length, other slots
    renamed = first.replace(b"x y", b"x z")
    assert len(shifted) == len(first) and blank_numbers(shifted) != blank_numbers(first)
    assert _parse([first, shifted]) is None
    assert _parse([first, renamed]) is None
    assert _parse([first, first[:-1]]) is None  # another length
