"""Reading what users give covcli: one reader for files, one JSON parser, one YAML loader.

Every map, artefact, config, sweep and starts file goes through these, so each protection holds
everywhere at once:

- only regular files are read (``/dev/zero`` would stream forever, a FIFO would block);
- JSON is the standard's (NaN and Infinity are refused);
- YAML mappings may not name a key twice (plain PyYAML keeps the last one silently);
- the parsed value is at most :data:`MAX_NESTING` deep, holds at most :data:`MAX_NODES` values once
  YAML aliases are expanded (a "billion laughs" file is a few lines), and has no cycles (YAML
  can build self-referencing lists);
- every failure is one :class:`CovcliError` naming the file, never a RecursionError.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path

from covcli import CovcliError

#: Deepest nesting of lists and mappings accepted in any input (artefacts use 4, maps 5).
MAX_NESTING = 64
#: Most values (numbers, strings, lists, mappings) in one input once aliases are expanded: an
#: artefact of the largest grid has about MAX_CELLS x 3.
MAX_NODES = 100_000_000


def read_regular_file(path: str | Path, what: str = "file") -> bytes:
    """The bytes of a regular file. CovcliError for devices, FIFOs and sockets; OSError (e.g.
    FileNotFoundError, IsADirectoryError) as open() raises it, for the caller to word."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)  # opening a FIFO must not block either
    fd = os.open(path, flags)
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(errno.EISDIR, "Is a directory", str(path))
        if not stat.S_ISREG(mode):
            raise CovcliError(f"{path} is not a regular file: give a {what} on disk")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read()
    finally:
        os.close(fd)


def read_input(path: str | Path, what: str = "file") -> bytes:
    """:func:`read_regular_file` with every OSError turned into one line naming the file."""
    try:
        return read_regular_file(path, what)
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise CovcliError(f"{path} is a directory, not a {what}") from None
    except OSError as exc:
        raise CovcliError(f"cannot read {path}: {exc.strerror or exc}") from None


def check_structure(data, where: str, max_depth: int = MAX_NESTING, max_nodes: int = MAX_NODES) -> None:
    """CovcliError unless ``data`` nests at most ``max_depth`` deep, has at most ``max_nodes``
    values with shared (aliased) parts counted each time they appear, and no cycles.

    Iterative, with each shared list or mapping measured once: linear in the distinct objects."""
    measured: dict[int, tuple[int, int]] = {}  # id -> (depth, expanded values) of a finished container
    on_path: set[int] = set()
    stack = [(data, False)]
    while stack:
        item, children_done = stack.pop()
        if not isinstance(item, (list, dict)) or (id(item) in measured and not children_done):
            continue
        children = [
            c for c in (item.values() if isinstance(item, dict) else item) if isinstance(c, (list, dict))
        ]
        if not children_done:
            if id(item) in on_path:
                raise CovcliError(f"{where}: a list or mapping contains itself (a YAML alias loop)")
            on_path.add(id(item))
            stack.append((item, True))
            for c in children:
                if id(c) in on_path:
                    raise CovcliError(f"{where}: a list or mapping contains itself (a YAML alias loop)")
                stack.append((c, False))
            continue
        on_path.discard(id(item))
        depth = 1 + max((measured[id(c)][0] for c in children), default=0)
        size = 1 + len(item) - len(children) + sum(measured[id(c)][1] for c in children)
        if depth > max_depth:
            raise CovcliError(f"{where}: lists or mappings nested more than {max_depth} deep")
        if size > max_nodes:
            raise CovcliError(f"{where}: more than {max_nodes:,} values (once YAML aliases are expanded)")
        measured[id(item)] = (depth, size)


def _check_json_structure(data, where: str, max_depth: int = MAX_NESTING, max_nodes: int = MAX_NODES) -> None:
    """:func:`check_structure` for what ``json.loads`` made: nothing in it is shared and nothing
    contains itself, so it is measured level by level, with the lists of plain values (most of a
    large artefact: a million cells [ix, iy]) looked at in C. The same limits, the same errors."""
    containers = (list, dict)
    level = [data] if type(data) in containers else []
    depth, nodes = 0, 1
    while level:
        depth += 1
        if depth > max_depth:
            raise CovcliError(f"{where}: lists or mappings nested more than {max_depth} deep")
        below = []
        for item in level:
            values = item.values() if type(item) is dict else item
            nodes += len(item)
            kinds = set(map(type, values))
            if kinds <= {list, dict}:
                below.extend(values)
            elif not kinds.isdisjoint(containers):
                below.extend(v for v in values if type(v) in containers)
        if nodes > max_nodes:
            raise CovcliError(f"{where}: more than {max_nodes:,} values (once YAML aliases are expanded)")
        level = below


def _no_constants(name: str):
    raise ValueError(f"{name} is not a JSON number")


def parse_json(text: str | bytes, where: str):
    """Standard JSON (no NaN or Infinity), checked by :func:`check_structure`."""
    try:
        data = json.loads(text, parse_constant=_no_constants)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        detail = f" at line {exc.lineno} column {exc.colno}" if isinstance(exc, json.JSONDecodeError) else ""
        raise CovcliError(f"{where} is damaged: not valid JSON{detail}") from None
    except ValueError as exc:
        raise CovcliError(f"{where} is damaged: {exc} (NaN and infinities are not allowed)") from None
    except RecursionError:
        raise CovcliError(
            f"{where} is damaged: lists or objects nested more than {MAX_NESTING} deep"
        ) from None
    _check_json_structure(data, f"{where} is damaged")
    return data


def _unique_key_loader():
    import yaml

    # libyaml's parser where PyYAML has it (about 5 x quicker), the same constructors
    base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

    class UniqueKeyLoader(base):
        """SafeLoader that refuses a mapping naming a key twice."""

    def mapping(loader, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # '<<: *anchor' merges, it names no key
                continue
            key = loader.construct_object(key_node, deep=deep)
            try:
                repeated = key in seen
                seen.add(key)
            except TypeError:  # an unhashable key: construct_mapping refuses it with a YAML error
                continue
            if repeated:
                raise _DuplicateKey(key, key_node.start_mark.line + 1)
        return base.construct_mapping(loader, node, deep)

    UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return UniqueKeyLoader


class _DuplicateKey(Exception):
    def __init__(self, key, line: int):
        super().__init__(key, line)
        self.key, self.line = key, line


_LOADER = None


def parse_yaml(text: str | bytes, where: str, expect: str = "YAML"):
    """YAML (a superset of JSON) with unique keys, checked by :func:`check_structure`."""
    import yaml

    global _LOADER
    _LOADER = _LOADER or _unique_key_loader()
    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        data = yaml.load(text, Loader=_LOADER)  # noqa: S506 - a SafeLoader subclass
    except UnicodeDecodeError:
        raise CovcliError(f"{where}: not a text file (expected {expect})") from None
    except _DuplicateKey as exc:
        raise CovcliError(f"{where}: line {exc.line}: the key {exc.key!r} is given twice") from None
    except RecursionError:
        raise CovcliError(f"{where}: lists or mappings nested more than {MAX_NESTING} deep") from None
    except yaml.YAMLError as exc:
        if "nesting depth" in str(getattr(exc, "problem", "")):  # libyaml's own limit
            raise CovcliError(f"{where}: lists or mappings nested more than {MAX_NESTING} deep") from None
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        raise CovcliError(f"{where}: malformed {expect}{at}") from None
    except (ValueError, TypeError, OverflowError) as exc:  # a value YAML cannot build: 2001-13-45, !!int "0x"
        raise CovcliError(f"{where}: malformed {expect} ({exc})"[:300]) from None
    check_structure(data, where)
    return data


def load_yaml(path: str | Path, what: str = "YAML file"):
    """Read and parse a YAML (or JSON) file given by the user."""
    return parse_yaml(read_input(path, what), str(path), expect=what)
