"""Bad input through the CLI: a non-zero exit, one line on stderr, no traceback, no output file left behind."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from covcli.artefacts import to_text
from covcli.maps import load_map
from covcli.movemap import movement_map

from .conftest import ARENA


def assert_clean_failure(result, output: Path, *, code: int | None = None, match: str | None = None) -> str:
    """The one-line error contract; returns the line."""
    assert result.exit_code != 0, result
    if code is not None:
        assert result.exit_code == code, result
    assert "Traceback" not in result.stderr
    assert "Traceback" not in result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.strip(), result.stderr
    assert line.startswith("covcli"), line
    if match is not None:
        assert match in line, line
    assert not output.exists(), f"{output} was left behind"
    if output.parent.is_dir():
        assert not list(output.parent.glob(".*.tmp")), "stray temporary files"
    return line


@pytest.fixture(scope="module")
def movemap_json(tmp_path_factory) -> Path:
    """A real movemap artefact of the arena at 0.5 m."""
    path = tmp_path_factory.mktemp("artefact") / "movemap.json"
    path.write_text(to_text(movement_map(load_map(ARENA), cell_size=0.5)))
    return path


def ros_map(folder: Path, image: bytes, extra: str = "") -> Path:
    (folder / "m.pgm").write_bytes(image)
    path = folder / "ros.yaml"
    path.write_text(
        "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: 0.196\noccupied_thresh: 0.65\n"
        + extra
    )
    return path


def pgm(pixels: np.ndarray) -> bytes:
    h, w = pixels.shape
    return f"P5\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes()


# ====================================================================================== movemap errors


def test_missing_map_file(run_cli, tmp_path):
    out = tmp_path / "out.json"
    result = run_cli("movemap", tmp_path / "nope.yaml", "-o", out)
    assert_clean_failure(result, out, code=1, match="no such file")


def test_wrong_extension(run_cli, tmp_path):
    (tmp_path / "map.txt").write_text("this is not a map\n")
    out = tmp_path / "out.json"
    result = run_cli("movemap", tmp_path / "map.txt", "-o", out)
    assert_clean_failure(result, out, code=1, match="unknown map format '.txt'")


def test_map_is_a_directory(run_cli, tmp_path):
    (tmp_path / "d.yaml").mkdir()
    out = tmp_path / "out.json"
    assert_clean_failure(run_cli("movemap", tmp_path / "d.yaml", "-o", out), out, code=1, match="directory")


def test_truncated_pgm(run_cli, tmp_path):
    image = pgm(np.full((20, 30), 254))[:-100]
    out = tmp_path / "out.json"
    result = run_cli("movemap", ros_map(tmp_path, image, "robot_radius: 0.1\n"), "-o", out)
    assert_clean_failure(result, out, code=1, match="truncated")


def test_self_intersecting_polygon(run_cli, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "bounds: {xmin: 0, ymin: 0, xmax: 4, ymax: 4}\nrobot_radius: 0.1\nobstacles:\n  - [[0, 0], [2, 2], [2, 0], [0, 2]]\n"
    )
    out = tmp_path / "out.json"
    result = run_cli("movemap", path, "-o", out)
    line = assert_clean_failure(result, out, code=1, match="invalid polygon")
    assert "self-intersection" in line and "obstacles[0]" in line


def test_malformed_yaml(run_cli, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("bounds: {xmin: 0\n  walls: [\n")
    out = tmp_path / "out.json"
    assert_clean_failure(run_cli("movemap", path, "-o", out), out, code=1, match="malformed YAML")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--cell-size", "0"], "cell size must be a number > 0, got 0"),
        (["--cell-size", "-1"], "cell size must be a number > 0, got -1"),
        (["--cell-size", "nan"], "cell size"),
        (["--cell-size", "inf"], "cell size"),
        (["--cell-size", "100"], "cell size 100 is larger than the map (6 x 3)"),
        (["--robot-radius", "-0.1"], "robot radius must be a number >= 0, got -0.1"),
        (["--robot-radius", "nan"], "robot radius"),
    ],
)
def test_bad_numbers(run_cli, tmp_path, args, match):
    out = tmp_path / "out.json"
    result = run_cli("movemap", ARENA, "-o", out, *args)
    assert_clean_failure(result, out, code=1, match=match)


@pytest.mark.parametrize("option", ["--cell-size", "--robot-radius"])
def test_number_that_is_not_a_number_is_a_usage_error(run_cli, tmp_path, option):
    out = tmp_path / "out.json"
    result = run_cli("movemap", ARENA, "-o", out, option, "abc")
    line = assert_clean_failure(result, out, code=2)
    assert option in line and "--help" in line


def test_missing_output_option_is_a_usage_error(run_cli, tmp_path):
    result = run_cli("movemap", ARENA)
    assert_clean_failure(result, tmp_path / "never.json", code=2, match="-o")


def test_output_folder_does_not_exist(run_cli, tmp_path):
    out = tmp_path / "no" / "such" / "folder" / "out.json"
    result = run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.5")
    assert_clean_failure(result, out, code=1, match="does not exist")
    assert not (tmp_path / "no").exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_output_is_a_directory(run_cli, tmp_path):
    result = run_cli("movemap", ARENA, "-o", tmp_path, "--cell-size", "0.5")
    assert_clean_failure(result, tmp_path / "x.json", code=1, match="is a directory")
    assert list(tmp_path.iterdir()) == []


def test_ros_map_without_robot_radius(run_cli, tmp_path):
    path = ros_map(tmp_path, pgm(np.full((20, 30), 254)))
    out = tmp_path / "out.json"
    result = run_cli("movemap", path, "-o", out)
    assert_clean_failure(result, out, code=1, match="--robot-radius")
    # and with the radius given it works
    ok = run_cli("movemap", path, "-o", out, "--robot-radius", "0.1")
    assert ok.exit_code == 0, ok.stderr
    assert out.is_file()


# ====================================================================================== render errors


def test_render_file_that_is_not_an_artefact(run_cli, tmp_path):
    path = tmp_path / "data.json"
    path.write_text('{"hello": "world"}')
    out = tmp_path / "pic.png"
    assert_clean_failure(run_cli("render", path, "-o", out), out, code=1, match="not a covcli artefact")


def test_render_a_map_file(run_cli, tmp_path):
    out = tmp_path / "pic.png"
    assert_clean_failure(run_cli("render", ARENA, "-o", out), out, code=1, match="not valid JSON")


def test_render_json_list(run_cli, tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2, 3]")
    out = tmp_path / "pic.png"
    assert_clean_failure(run_cli("render", path, "-o", out), out, code=1, match="not a covcli artefact")


def test_render_damaged_json(run_cli, tmp_path, movemap_json):
    text = movemap_json.read_text()
    path = tmp_path / "damaged.json"
    path.write_text(text[: len(text) // 2])
    out = tmp_path / "pic.png"
    assert_clean_failure(run_cli("render", path, "-o", out), out, code=1, match="damaged: not valid JSON")


def test_render_artefact_that_fails_validation(run_cli, tmp_path, movemap_json):
    data = json.loads(movemap_json.read_text())
    data["free"] = data["free"][:-1]  # one row short
    path = tmp_path / "short.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "pic.png"
    assert_clean_failure(run_cli("render", path, "-o", out), out, code=1, match="damaged")


def test_render_unknown_version(run_cli, tmp_path, movemap_json):
    data = json.loads(movemap_json.read_text())
    data["version"] = 99
    path = tmp_path / "v99.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "pic.png"
    line = assert_clean_failure(
        run_cli("render", path, "-o", out), out, code=1, match="version 99 is not supported"
    )
    assert "covcli.movemap" in line


def test_render_unknown_kind(run_cli, tmp_path, movemap_json):
    data = json.loads(movemap_json.read_text())
    data["kind"] = "covcli.teleporter"
    path = tmp_path / "kind.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "pic.svg"
    assert_clean_failure(
        run_cli("render", path, "-o", out), out, code=1, match="unknown artefact kind 'covcli.teleporter'"
    )


@pytest.mark.parametrize("name", ["pic.jpg", "pic.pdf", "pic"])
def test_render_bad_output_suffix(run_cli, tmp_path, movemap_json, name):
    out = tmp_path / name
    assert_clean_failure(
        run_cli("render", movemap_json, "-o", out), out, code=1, match="must be .png or .svg"
    )


def test_render_needs_a_picture_format(run_cli, tmp_path, movemap_json):
    # `render -o -` writes a PNG to standard output (tests/test_cli.py); other names need a suffix
    result = run_cli("render", movemap_json, "-o", tmp_path / "pic.txt")
    assert_clean_failure(result, tmp_path / "pic.txt", code=1, match="picture format must be .png or .svg")
    result = run_cli("render", movemap_json, "-o", tmp_path / "pic.png", "--format", "svg")
    assert_clean_failure(result, tmp_path / "pic.png", code=1, match="should end in .svg")


def test_render_unknown_start_set(run_cli, tmp_path, movemap_json):
    out = tmp_path / "pic.svg"
    result = run_cli("render", movemap_json, "-o", out, "--start-set", "nope")
    assert_clean_failure(result, out, code=1, match="no start set 'nope'")


def test_render_missing_artefact(run_cli, tmp_path):
    out = tmp_path / "pic.png"
    assert_clean_failure(
        run_cli("render", tmp_path / "nope.json", "-o", out), out, code=1, match="no such file"
    )


# ====================================================================================== success


def test_movemap_success(run_cli, tmp_path):
    out = tmp_path / "out.json"
    result = run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.5")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"{out}: 12 x 6 cells of 0.5, 64 free")
    data = json.loads(out.read_text())
    assert data["kind"] == "covcli.movemap"
    assert data["params"] == {"cell_size": 0.5, "robot_radius": 0.1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_movemap_quiet(run_cli, tmp_path):
    out = tmp_path / "out.json"
    result = run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.5", "-q")
    assert (result.exit_code, result.stdout, result.stderr) == (0, "", "")
    assert out.is_file()


def test_movemap_to_stdout(run_cli, tmp_path):
    out = tmp_path / "out.json"
    run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.5")
    result = run_cli("movemap", ARENA, "-o", "-", "--cell-size", "0.5")
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["kind"] == "covcli.movemap"
    assert data["counts"]["free_cells"] == 64
    assert result.stdout == out.read_text()  # the same bytes as the file
    assert len(result.stderr.strip().splitlines()) == 1


def test_render_success(run_cli, tmp_path, movemap_json):
    out = tmp_path / "pic.svg"
    result = run_cli("render", movemap_json, "-o", out)
    assert result.exit_code == 0, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert out.read_text().startswith("<svg")


def test_output_file_mode_follows_umask(run_cli, tmp_path):
    out = tmp_path / "out.json"
    old = os.umask(0o022)
    try:
        result = run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.5")
    finally:
        os.umask(old)
    assert result.exit_code == 0, result.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o644


def test_starts_file_errors_name_the_file(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    assert run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q").exit_code == 0
    sfile = tmp_path / "starts.yaml"
    for content in ('["a,b;c,d"]', "[[1, 2, 3, 4]]", "[[1, true]]", "[]", "{x: 1}"):
        sfile.write_text(content)
        out = tmp_path / "d.json"
        result = run_cli("divide", mm, "--starts-file", sfile, "-o", out)
        assert result.exit_code == 1 and str(sfile) in result.stderr, (content, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()


def test_a_missing_output_folder_fails_before_any_work(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    assert run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q").exit_code == 0
    result = run_cli("divide", mm, "--start-set", "good", "-o", tmp_path / "nope" / "d.json")
    assert result.exit_code == 1 and "does not exist" in result.stderr
