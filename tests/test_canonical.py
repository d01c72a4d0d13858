"""Canonical JSON: RFC 8785 text for hashes, and the diff-friendly file layout."""

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.canonical import dumps_jcs, dumps_pretty, sha256_of_data


@pytest.mark.parametrize(
    ("value", "text"),
    [
        # RFC 8785 appendix B and the ECMAScript number formatting rules
        (0.0, "0"),
        (-0.0, "0"),
        (1.0, "1"),
        (5e-324, "5e-324"),
        (1.7976931348623157e308, "1.7976931348623157e+308"),
        (333333333.3333333, "333333333.3333333"),
        (1e21, "1e+21"),
        (1e20, "100000000000000000000"),
        (1e-7, "1e-7"),
        (1e-6, "0.000001"),
        (0.000001234, "0.000001234"),
        (-2.5, "-2.5"),
        (123.45, "123.45"),
        (9007199254740992, "9007199254740992"),
        (42, "42"),
    ],
)
def test_jcs_numbers(value, text):
    assert dumps_jcs(value) == text


def test_jcs_sorts_keys_by_utf16_and_drops_whitespace():
    data = {"b": [1, 2.0, True, None], "a": {"z": "x", "\ufb33": 1, "\U0001f600": 2}}
    text = dumps_jcs(data)
    assert text.startswith('{"a":{"z":"x",')
    # U+1F600 is a surrogate pair (0xD83D 0xDE00): before U+FB33 in UTF-16 order, after it by code point
    assert text.index("\U0001f600") < text.index("\ufb33")
    assert " " not in text
    assert json.loads(text) == data


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_jcs_numbers_round_trip(value):
    assert float(dumps_jcs(value)) == value


def test_non_finite_numbers_are_refused():
    for bad in (math.nan, math.inf):
        with pytest.raises(CovcliError):
            dumps_jcs(bad)
        with pytest.raises(CovcliError):
            dumps_pretty({"x": bad})


def test_pretty_layout_writes_one_grid_row_per_line():
    grid = [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    text = dumps_pretty({"kind": "k", "grid": grid, "a": 1})
    lines = text.splitlines()
    assert lines[1] == '  "kind": "k",'  # envelope keys lead, the rest is sorted
    assert "    [3, 4, 5]," in lines
    changed = dumps_pretty({"kind": "k", "grid": [[0, 1, 2], [3, 9, 5], [6, 7, 8]], "a": 1}).splitlines()
    assert sum(a != b for a, b in zip(lines, changed)) == 1
    assert json.loads(text) == {"kind": "k", "grid": grid, "a": 1}


def test_hash_does_not_depend_on_layout_or_key_order():
    a = {"x": 1.0, "y": [1, 2], "z": {"b": 0.1, "a": 2}}
    b = json.loads(dumps_pretty(a))
    b = dict(reversed(list(b.items())))
    assert sha256_of_data(a) == sha256_of_data(b)
    assert sha256_of_data(a) != sha256_of_data({**a, "x": 1.5})


def _jcs_item_by_item(data):
    """The canonical text written item by item, without dumps_jcs's fast paths for lists."""
    if isinstance(data, dict):
        keys = sorted(data, key=lambda k: k.encode("utf-16-be"))
        return (
            "{"
            + ",".join(json.dumps(k, ensure_ascii=False) + ":" + _jcs_item_by_item(data[k]) for k in keys)
            + "}"
        )
    if isinstance(data, (list, tuple)):
        return "[" + ",".join(_jcs_item_by_item(v) for v in data) + "]"
    return dumps_jcs(data)


_ints = st.one_of(
    st.integers(-(2**53) - 3, 2**53 + 3),
    st.booleans(),
    st.floats(-1e3, 1e3),
    st.sampled_from([2**60, -(2**60)]),
)


@given(
    st.lists(st.one_of(st.lists(_ints, max_size=4), _ints), max_size=8)
    | st.lists(st.lists(st.integers(-5, 5), max_size=3))
)
def test_the_fast_paths_for_lists_of_integers_write_what_item_by_item_writes(data):
    """Grid rows and lists of cells take a quicker path (a million of them in a large plan);
    the text is the same, also with bools, floats and integers beyond 2**53 among them."""
    assert dumps_jcs(data) == _jcs_item_by_item(data)


def _pretty_item_by_item(value, indent=""):
    """The file layout written the slow, plain way (what dumps_pretty did before its fast paths):
    a list of scalars on one line, json.dumps for each; anything else one item per line."""
    if isinstance(value, dict):
        if not value:
            return "{}"
        inner = indent + "  "
        items = sorted(value.items())
        body = ",\n".join(
            f"{inner}{json.dumps(k, ensure_ascii=False)}: {_pretty_item_by_item(v, inner)}" for k, v in items
        )
        return "{\n" + body + "\n" + indent + "}"
    if isinstance(value, list):
        if all(isinstance(v, (str, int, float, bool, type(None))) for v in value):
            return "[" + ", ".join(json.dumps(v, ensure_ascii=False) for v in value) + "]"
        inner = indent + "  "
        return "[\n" + ",\n".join(inner + _pretty_item_by_item(v, inner) for v in value) + "\n" + indent + "]"
    return json.dumps(value, ensure_ascii=False)


_numbers = st.one_of(st.integers(-(2**70), 2**70), st.booleans(), st.floats(allow_nan=False, allow_infinity=False),
                     st.none(), st.just("a], [b"))  # fmt: skip


@given(
    st.lists(st.one_of(st.lists(_numbers, max_size=4), _numbers), max_size=8)
    | st.lists(st.lists(st.integers(-5, 5), max_size=3), max_size=6)
    | st.lists(st.floats(allow_nan=False, allow_infinity=False) | st.integers(-9, 9), max_size=6)
)
def test_the_fast_paths_of_the_file_layout_write_what_item_by_item_writes(data):
    """Lists of integers, of numbers (a trajectory's times and coordinates) and of integer cells
    (a path) take quicker paths in dumps_pretty (a million items in a large map's plan); the text
    is the same, also with bools, None, strings and huge integers among them."""
    assert dumps_pretty({"x": data}) == _pretty_item_by_item({"x": data}) + "\n"
