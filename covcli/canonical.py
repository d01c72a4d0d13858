"""Deterministic JSON text: a diff-friendly layout for files and RFC 8785 (JCS) text for hashes.

Files use :func:`dumps_pretty`: keys sorted, two-space indent, and every list whose items are all
scalars written on one line, so a grid (a list of rows) is one row per line and a changed cell is a
one-line diff. Hashes use :func:`dumps_jcs`, the JSON Canonicalization Scheme of RFC 8785 (sorted
keys by UTF-16 code units, no whitespace, ECMAScript number text), so a hash does not depend on how
any JSON library prints floats.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from typing import Any

from covcli import CovcliError

_SCALARS = (str, int, float, bool, type(None))


def _check_float(value: float) -> None:
    if not math.isfinite(value):
        raise CovcliError(f"cannot write {value!r} to JSON: artefacts hold finite numbers only")


def _scalar(value: Any) -> str:
    if isinstance(value, float):
        _check_float(value)
    return json.dumps(value, ensure_ascii=False, allow_nan=False)


#: Top-level keys written first, in this order, so a file opens with what it is.
LEADING_KEYS = ("kind", "version", "producer", "inputs", "params")


def _ordered(items: dict, top: bool) -> list:
    if not top:
        return sorted(items.items())
    lead = [(k, items[k]) for k in LEADING_KEYS if k in items]
    return lead + sorted((k, v) for k, v in items.items() if k not in LEADING_KEYS)


def dumps_pretty(data: Any) -> str:
    """The file layout: envelope keys first, other keys sorted, scalar lists on one line."""
    out: list[str] = []

    def emit(value: Any, indent: str) -> None:
        if isinstance(value, dict):
            if not value:
                out.append("{}")
                return
            inner = indent + "  "
            out.append("{\n")
            items = _ordered(value, top=indent == "")
            for n, (key, item) in enumerate(items):
                if not isinstance(key, str):
                    raise CovcliError(f"JSON keys must be strings, got {key!r}")
                out.append(f"{inner}{json.dumps(key, ensure_ascii=False)}: ")
                emit(item, inner)
                out.append(",\n" if n < len(items) - 1 else "\n")
            out.append(indent + "}")
        elif isinstance(value, (list, tuple)):
            kinds = set(map(type, value))  # types checked in C: the hot cases hold a million items
            if kinds <= {int}:  # grid rows: str(int) is JSON
                out.append("[" + ", ".join(map(str, value)) + "]")
                return
            if kinds <= {int, float}:  # a trajectory's times and coordinates: repr is JSON's text
                for v in value:
                    if type(v) is float and not math.isfinite(v):
                        _check_float(v)
                out.append("[" + ", ".join(map(repr, value)) + "]")
                return
            if kinds == {list} and set(map(type, itertools.chain.from_iterable(value))) <= {int}:
                # cells [ix, iy] (paths, regions), one per line: json writes the rows as we would,
                # and "], [" is found only between them
                inner = indent + "  "
                rows = json.dumps(value)[1:-1].replace("], [", "],\n" + inner + "[")
                out.append("[\n" + inner + rows + "\n" + indent + "]")
                return
            if all(isinstance(v, _SCALARS) for v in value):
                out.append("[" + ", ".join(_scalar(v) for v in value) + "]")
                return
            inner = indent + "  "
            out.append("[\n")
            for n, item in enumerate(value):
                out.append(inner)
                emit(item, inner)
                out.append(",\n" if n < len(value) - 1 else "\n")
            out.append(indent + "]")
        elif isinstance(value, _SCALARS):
            out.append(_scalar(value))
        else:
            raise CovcliError(f"cannot write a {type(value).__name__} to JSON")

    emit(data, "")
    out.append("\n")
    return "".join(out)


def _jcs_number(value: float | int) -> str:
    """ECMAScript Number::toString, as RFC 8785 section 3.2.2.3 requires."""
    if isinstance(value, bool):
        raise TypeError("bool is not a number here")
    if isinstance(value, int):
        if abs(value) >= 2**53:
            # JSON numbers are IEEE doubles in JCS; a larger integer would not round-trip.
            value = float(value)
        else:
            return str(value)
    _check_float(value)
    if value == 0:
        return "0"
    sign = "-" if value < 0 else ""
    # repr gives the shortest digits that round-trip, as ECMAScript requires; re-lay them out.
    digits, exponent = _shortest_digits(abs(value))
    k = len(digits)
    n = exponent  # value = 0.digits * 10**n
    if k <= n <= 21:
        text = digits + "0" * (n - k)
    elif 0 < n <= 21:
        text = digits[:n] + "." + digits[n:]
    elif -6 < n <= 0:
        text = "0." + "0" * (-n) + digits
    else:
        e = n - 1
        exp = f"e{'+' if e >= 0 else '-'}{abs(e)}"
        text = digits[0] + ("." + digits[1:] if k > 1 else "") + exp
    return sign + text


def _shortest_digits(value: float) -> tuple[str, int]:
    """Shortest round-trip decimal digits of a positive float and n with value = 0.d1d2... * 10**n."""
    text = repr(value)
    if "e" in text or "E" in text:
        mant, _, exp = text.lower().partition("e")
        exp_i = int(exp)
    else:
        mant, exp_i = text, 0
    if "." in mant:
        int_part, frac_part = mant.split(".")
    else:
        int_part, frac_part = mant, ""
    digits = (int_part + frac_part).lstrip("0")
    # position of the decimal point relative to the first significant digit
    lead_zeros = len(int_part + frac_part) - len((int_part + frac_part).lstrip("0"))
    n = len(int_part) - lead_zeros + exp_i
    digits = digits.rstrip("0") or "0"
    return digits, n


def dumps_jcs(data: Any) -> str:
    """RFC 8785 canonical JSON text of plain JSON data."""
    if isinstance(data, dict):
        keys = sorted(data, key=lambda k: k.encode("utf-16-be"))
        return (
            "{" + ",".join(json.dumps(k, ensure_ascii=False) + ":" + dumps_jcs(data[k]) for k in keys) + "}"
        )
    if isinstance(data, (list, tuple)):
        # the hot cases, a million items in a large map's artefacts: grid rows, and lists of cells
        # [ix, iy] (paths, regions); JSON writes such integers as JCS does (types checked in C)
        if _safe_ints(data):
            return "[" + ",".join(map(str, data)) + "]"
        if set(map(type, data)) == {list} and _safe_ints(list(itertools.chain.from_iterable(data))):
            return json.dumps(data, separators=(",", ":"))
        return "[" + ",".join(dumps_jcs(v) for v in data) + "]"
    if isinstance(data, bool) or data is None:
        return json.dumps(data)
    if isinstance(data, (int, float)):
        return _jcs_number(data)
    if isinstance(data, str):
        return json.dumps(data, ensure_ascii=False)
    raise CovcliError(f"cannot hash a {type(data).__name__}")


def _safe_ints(items) -> bool:
    """Are all items ints (not bools) that JSON numbers hold exactly (|v| < 2**53)?"""
    return set(map(type, items)) <= {int} and (not items or (min(items) > -(2**53) and max(items) < 2**53))


def sha256_of_data(data: Any) -> str:
    """Hex sha256 of the canonical (JCS) text of plain JSON data."""
    return hashlib.sha256(dumps_jcs(data).encode("utf-8")).hexdigest()


def sha256_of_bytes(blob: bytes) -> str:
    return hashlib.sha256(blob).hexdigest()
