"""The artefact envelope: round trips, clear errors, committed schemas."""

from __future__ import annotations

import json

import jsonschema
import pytest

from covcli import CovcliError
from covcli.artefacts import (
    MovemapV1,
    content_hash,
    json_schema,
    load_artefact,
    parse_artefact,
    save_artefact,
    schema_files,
    to_text,
)
from covcli.maps import load_map
from covcli.movemap import movement_map

from .conftest import ARENA, ROOT


@pytest.fixture(scope="module")
def arena_movemap() -> MovemapV1:
    return movement_map(load_map(ARENA), cell_size=0.5)


def test_round_trip_keeps_content_and_hash(tmp_path, arena_movemap):
    path = tmp_path / "mm.json"
    save_artefact(arena_movemap, path)
    back = load_artefact(path, expect="covcli.movemap")
    assert back == arena_movemap
    assert content_hash(back) == content_hash(arena_movemap)
    assert path.read_text() == to_text(back)


def test_file_starts_with_the_envelope_and_has_one_grid_row_per_line(arena_movemap):
    lines = to_text(arena_movemap).splitlines()
    assert lines[1:4] == [
        '  "kind": "covcli.movemap",',
        '  "version": 1,',
        f'  "producer": "{arena_movemap.producer}",',
    ]
    free_rows = [
        ln
        for ln in lines
        if ln.startswith("    [") and ln.rstrip(",").count(",") == arena_movemap.grid.nx - 1
    ]
    assert len(free_rows) >= 2 * arena_movemap.grid.ny  # free and moves, one line per row


def test_inputs_record_the_map_hash(arena_movemap):
    import hashlib

    assert arena_movemap.inputs == {"map": hashlib.sha256(ARENA.read_bytes()).hexdigest()}
    assert arena_movemap.params == {"cell_size": 0.5, "robot_radius": 0.1}


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(kind="covcli.nonsense"), "unknown artefact kind"),
        (lambda d: d.update(version=99), "version 99 is not supported"),
        (lambda d: d.pop("kind"), "not a covcli artefact"),
        (lambda d: d["free"].pop(), "free"),
        (lambda d: d["moves"][0].__setitem__(0, 256), "moves"),
        (lambda d: d.pop("grid"), "grid"),
        (lambda d: d.update(extra_field=1), "extra_field"),
    ],
)
def test_bad_artefacts_are_clear_errors(arena_movemap, mutate, message):
    data = json.loads(to_text(arena_movemap))
    mutate(data)
    with pytest.raises(CovcliError, match=message):
        parse_artefact(json.dumps(data), "mm.json")


def test_damaged_json_names_the_position(arena_movemap):
    text = to_text(arena_movemap)
    with pytest.raises(CovcliError, match=r"mm.json is damaged: not valid JSON at line \d+"):
        parse_artefact(text[: len(text) // 2], "mm.json")
    with pytest.raises(CovcliError, match="damaged"):
        parse_artefact(b"\xff\xfe garbage", "mm.json")


def test_wrong_kind_for_a_stage_is_refused(tmp_path, arena_movemap):
    path = tmp_path / "mm.json"
    save_artefact(arena_movemap, path)
    with pytest.raises(
        CovcliError, match="is a covcli.movemap artefact, but a covcli.division artefact is needed"
    ):
        load_artefact(path, expect="covcli.division")


def test_missing_artefact_file(tmp_path):
    with pytest.raises(CovcliError, match="no such file"):
        load_artefact(tmp_path / "nope.json")


def test_committed_schemas_are_up_to_date():
    committed = ROOT / "schemas"
    for name, text in schema_files().items():
        path = committed / name
        assert path.is_file(), f"schemas/{name} is missing: run 'make schemas'"
        assert path.read_text() == text, f"schemas/{name} is stale: run 'make schemas' and commit"
    extra = {p.name for p in committed.glob("*.json")} - set(schema_files())
    assert not extra, f"schemas/ holds files no model produces: {sorted(extra)}"


def test_arena_movemap_validates_against_its_committed_schema(arena_movemap):
    schema = json.loads((ROOT / "schemas" / "covcli.movemap.v1.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(json.loads(to_text(arena_movemap)), schema)
    broken = json.loads(to_text(arena_movemap))
    broken["grid"]["cell_size"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema)


def test_schema_names_kind_and_version():
    schema = json_schema("covcli.movemap", 1)
    assert schema["properties"]["kind"]["const"] == "covcli.movemap"
    assert schema["properties"]["version"]["const"] == 1


def test_remembered_hashes_hash_each_artefact_once_and_only_inside_the_block(arena_movemap, monkeypatch):
    from covcli import artefacts

    plain = content_hash(arena_movemap)
    copy = arena_movemap.model_copy(update={"params": {**arena_movemap.params, "note": 1}})
    dumps = []
    real = type(arena_movemap).model_dump
    monkeypatch.setattr(
        type(arena_movemap), "model_dump", lambda self, **kw: dumps.append(1) or real(self, **kw)
    )
    with artefacts.remembered_hashes():
        with artefacts.remembered_hashes():  # (nested: the outer block's memory)
            assert content_hash(arena_movemap) == plain
        assert content_hash(arena_movemap) == plain and len(dumps) == 1
        assert content_hash(copy) != plain and len(dumps) == 2  # another object, hashed for itself
    assert content_hash(arena_movemap) == plain and len(dumps) == 3  # outside: hashed every time
    assert artefacts._remembered is None
