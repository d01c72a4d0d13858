"""The command line: entry points, lazy imports, outputs, determinism, pictures."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from PIL import Image

from .conftest import ARENA, PROJECT_MAPS

HEAVY = ("numpy", "shapely", "numba", "PIL", "yaml", "mcap")


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["movemap", "--help"],
        ["divide", "--help"],
        ["plan", "--help"],
        ["report", "--help"],
        ["trajectory", "--help"],
        ["run", "--help"],
        ["diff", "--help"],
        ["inspect", "--help"],
        ["render", "--help"],
        ["schemas", "--help"],
    ],
)
def test_help_imports_no_heavy_module(args):
    code = (
        "import sys, atexit\n"
        f"atexit.register(lambda: print('LOADED', *sorted(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr))\n"
        "from covcli.cli import main\n"
        f"main({args!r})\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Usage" in proc.stdout
    loaded = [ln for ln in proc.stderr.splitlines() if ln.startswith("LOADED")]
    assert loaded == ["LOADED"], f"--help imported heavy modules: {loaded}"


def test_python_dash_m_works():
    proc = subprocess.run(
        [sys.executable, "-m", "covcli", "--version"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.startswith("covcli ")


def test_movemap_to_stdout_and_rerun_byte_identical(run_cli, tmp_path):
    out = tmp_path / "mm.json"
    first = run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.4")
    assert first.exit_code == 0 and first.stdout == ""
    assert len(first.stderr.strip().splitlines()) == 1
    piped = run_cli("movemap", ARENA, "-o", "-", "--cell-size", "0.4", "--quiet")
    assert piped.exit_code == 0 and piped.stderr == ""
    assert piped.stdout == out.read_text()
    assert json.loads(piped.stdout)["counts"]["free_cells"] == 85


def test_cli_options_reach_the_stage(run_cli, tmp_path):
    out = tmp_path / "mm.json"
    assert run_cli("movemap", ARENA, "-o", out, "--cell-size", "0.3", "--robot-radius", "0.05").exit_code == 0
    data = json.loads(out.read_text())
    assert data["params"] == {"cell_size": 0.3, "robot_radius": 0.05}
    assert data["grid"]["nx"] == 20 and data["robot_radius"] == 0.05


@pytest.mark.parametrize("name", ["jetbot-arena", "open-room", "office", "maze"])
def test_shipped_maps_are_connected(run_cli, tmp_path, name):
    out = tmp_path / "mm.json"
    assert run_cli("movemap", PROJECT_MAPS / f"{name}.yaml", "-o", out).exit_code == 0
    data = json.loads(out.read_text())
    assert data["counts"]["components"] == 1
    assert data["counts"]["free_cells"] > 100
    # every named start pose lies on a free cell, one robot per cell (the arena's sets were made
    # for particular cell sizes: 'bad-for-0.2' is bad at 0.2 m by design, see test_movemap)
    g = data["grid"]
    for set_name, poses in data["start_sets"].items():
        if name == "jetbot-arena" and set_name != "good":
            continue
        cells = {
            (int((x - g["xmin"]) // g["cell_size"]), int((y - g["ymin"]) // g["cell_size"]))
            for x, y, _ in poses
        }
        assert len(cells) == len(poses)
        assert all(data["free"][iy][ix] == 1 for ix, iy in cells)


def test_render_png_and_svg(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    assert run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5").exit_code == 0
    png, svg = tmp_path / "mm.png", tmp_path / "mm.svg"
    assert run_cli("render", mm, "-o", png, "--start-set", "good", "--width", "800").exit_code == 0
    with Image.open(png) as img:
        assert img.format == "PNG" and max(img.size) == 800
        colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
    assert len(colours) > 10  # cells, walls, arrows and robots, not a blank page
    assert run_cli("render", mm, "-o", svg, "--width", "800").exit_code == 0
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    paths = [el for el in root.iter() if el.tag.endswith("path")]
    assert len(paths) >= 2  # grid lines and move arrows
    polygons = [el for el in root.iter() if el.tag.endswith("polygon")]
    assert len(polygons) == 22  # one per tape wall


def test_render_unknown_start_set(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5")
    result = run_cli("render", mm, "-o", tmp_path / "x.png", "--start-set", "nope")
    assert result.exit_code == 1 and "no start set 'nope'" in result.stderr
    assert not (tmp_path / "x.png").exists()


def test_schemas_check(run_cli, tmp_path):
    assert run_cli("schemas", tmp_path / "s").exit_code == 0
    assert run_cli("schemas", tmp_path / "s", "--check").exit_code == 0
    (tmp_path / "s" / "covcli.movemap.v1.json").write_text("{}")
    result = run_cli("schemas", tmp_path / "s", "--check")
    assert result.exit_code == 1 and "stale" in result.stderr


def test_readme_quick_start_command_works(run_cli, tmp_path, monkeypatch):
    """The README's main command, run as written from the repository root (output redirected)."""
    import re
    import shlex

    readme = (ARENA.parent.parent / "README.md").read_text()
    block = re.search(r"## Quick start\s+```sh\n(.*?)```", readme, re.S).group(1).strip().splitlines()
    assert block[0] == "make setup"
    args = shlex.split(block[1])
    assert args[:2] == [".venv/bin/covcli", "run"]
    monkeypatch.chdir(ARENA.parent.parent)
    out = tmp_path / "out"
    args = [str(out) if a == "out" else a for a in args[1:]]
    result = run_cli(*args, "--cache-dir", tmp_path / "cache")
    assert result.exit_code == 0, result.stderr
    for name in (
        "movemap.json",
        "division.json",
        "plan.json",
        "trajectory.json",
        "trajectory.mcap",
        "plan.png",
    ):
        assert (out / name).stat().st_size > 0, name
    with Image.open(out / "plan.png") as img:
        assert img.format == "PNG"
    assert json.loads((out / "trajectory.json").read_text())["kind"] == "covcli.trajectory"
    again = run_cli(*args, "--cache-dir", tmp_path / "cache")
    assert "7 of 7 steps from the cache" in again.stderr


def test_movemap_render_option_checks_the_suffix_first(run_cli, tmp_path):
    result = run_cli("movemap", ARENA, "-o", tmp_path / "mm.json", "--render", tmp_path / "mm.gif")
    assert result.exit_code == 1 and "must be .png or .svg" in result.stderr
    assert not (tmp_path / "mm.json").exists()
