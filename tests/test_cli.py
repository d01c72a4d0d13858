"""The command line: entry points, lazy imports, outputs, determinism, pictures."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from PIL import Image

from .conftest import ARENA, PROJECT_MAPS, ROOT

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


def test_maps_lists_and_copies_the_example_maps(run_cli, tmp_path):
    from covcli.maps import bundled_maps

    listed = run_cli("maps")
    assert listed.exit_code == 0 and "jetbot-arena.yaml: 6 m x 3 m" in listed.stdout
    assert run_cli("maps", "--copy", tmp_path / "m").exit_code == 0
    copied = sorted(p.name for p in (tmp_path / "m").iterdir())
    assert copied == [p.name for p in bundled_maps()] and "jetbot-arena.yaml" in copied
    assert (tmp_path / "m" / "office.yaml").read_bytes() == (ROOT / "maps" / "office.yaml").read_bytes()
    again = run_cli("maps", "--copy", tmp_path / "m")
    assert again.exit_code == 1 and "exists" in again.stderr


def test_the_wheel_carries_the_example_maps_and_the_licence(tmp_path):
    import subprocess
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                    "-q", "-w", str(tmp_path)], check=True, capture_output=True)  # fmt: skip
    (wheel,) = tmp_path.glob("covcli-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {
        f"covcli/maps/bundled/{n}"
        for n in ("jetbot-arena.yaml", "maze.yaml", "office.yaml", "open-room.yaml")
    } <= set(names)
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA"))).decode()
    assert "License-Expression: MIT" in meta and "License-File: LICENSE" in meta
    assert any(n.endswith("licenses/LICENSE") for n in names)


def test_diff_exit_codes(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    other = tmp_path / "other.json"
    run_cli("movemap", ARENA, "-o", other, "--cell-size", "0.6", "-q")
    assert run_cli("diff", mm, mm).exit_code == 0
    assert run_cli("diff", mm, other).exit_code == 1
    trouble = run_cli("diff", mm, tmp_path / "missing.json")
    assert trouble.exit_code == 2 and "no such file" in trouble.stderr


def test_help_shows_brackets_and_choices(run_cli):
    help_text = run_cli("divide", "--help").stdout
    assert "[x, y," in help_text  # not eaten as markup
    assert "offset|darp" in help_text and "geodesic|euclidean" in help_text
    assert "improved|greedy|stc" in run_cli("plan", "--help").stdout
    assert max(len(line) for line in help_text.splitlines()) <= 100


def test_a_command_alone_parses_as_in_the_whole_app(run_cli):
    """main() hands typer only the command asked for (covcli.cli._app_for): its help, its usage
    errors and the root's --version are those of the whole app."""
    import typer
    from typer.testing import CliRunner

    from covcli.cli import _app_for, app

    runner = CliRunner()
    for name in [c.name for c in app.registered_commands]:
        assert _app_for([name, "--help"]) is not app
        alone = runner.invoke(_app_for([name]), [name, "--help"], prog_name="covcli")
        whole = runner.invoke(app, [name, "--help"], prog_name="covcli")
        assert alone.exit_code == whole.exit_code == 0
        assert alone.output == whole.output, name
    assert _app_for(["--version"]) is app and _app_for(["nope"]) is app and _app_for([]) is app
    assert isinstance(_app_for(["plan"]), typer.Typer)
    missing = run_cli("plan")
    assert missing.exit_code == 2 and missing.stderr.strip() == (
        "covcli plan: error: Missing argument 'division_file'. (see --help)"
    )
    assert run_cli("nope").stderr.strip() == "covcli: error: No such command 'nope'. (see --help)"


def test_covcli_alone_prints_the_help(run_cli):
    bare = run_cli()
    assert bare.exit_code == 2
    assert bare.stderr.startswith("Usage: covcli [OPTIONS] COMMAND") and "error" not in bare.stderr
    assert "movemap" in bare.stderr and "trajectory" in bare.stderr


def test_shell_completion_script():
    import shlex
    import shutil
    import subprocess

    if shutil.which("bash") is None:
        pytest.skip("no bash on this machine")
    # typer finds the user's shell among the parent processes: run under bash, as a user would
    # (the second command keeps bash from replacing itself with python)
    command = f"{shlex.quote(sys.executable)} -m covcli --show-completion; true"
    out = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=60)
    assert "complete" in out.stdout and "_covcli_completion" in out.stdout, out.stderr


def test_maps_and_pictures_through_standard_streams(tmp_path):
    import subprocess

    arena = (ROOT / "maps" / "jetbot-arena.yaml").read_bytes()
    cmd = [sys.executable, "-m", "covcli"]
    mm = subprocess.run(cmd + ["movemap", "-", "--cell-size", "0.5", "-o", "-", "-q"], input=arena,
                        capture_output=True, timeout=120, check=True).stdout  # fmt: skip
    assert json.loads(mm)["counts"]["free_cells"] == 64
    (tmp_path / "mm.json").write_bytes(mm)
    png = subprocess.run(cmd + ["render", str(tmp_path / "mm.json"), "-o", "-"], capture_output=True, timeout=120,
                         check=True).stdout  # fmt: skip
    assert png.startswith(b"\x89PNG")
    moving_ai = b"type octile\nheight 2\nwidth 3\nmap\n...\n.@.\n"
    out = subprocess.run(cmd + ["movemap", "-", "-o", "-", "-q", "--map-scale", "0.5"], input=moving_ai,
                         capture_output=True, timeout=120, check=True).stdout  # fmt: skip
    assert json.loads(out)["grid"]["cell_size"] == 0.5


def test_track_progress_bars_on_a_terminal(monkeypatch):
    import io
    from types import SimpleNamespace

    from covcli.cli import _TrackProgress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    robots = {
        i: SimpleNamespace(state="running", status={"progress": 0.25 * (i + 1), "error": 0.004})
        for i in range(2)
    }
    bars = _TrackProgress(enabled=True)
    bars(SimpleNamespace(robots=robots))
    bars.close()
    drawn = screen.getvalue()
    assert "robot 0 running" in drawn and "robot 1 running" in drawn and "error  0.40 cm" in drawn
    assert "25%" in drawn and "50%" in drawn


def test_a_plan_that_leaves_cells_out_says_how_much_it_covers(run_cli, tmp_path):
    """STC on the arena at 0.5 m cannot use most cells (tape walls through them): the run's summary
    and the report put the coverage beside the ratios (which count only the covered cells)."""
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--start-set", "good", "--cell-size", "0.5", "--planner", "stc",
                     "-o", out, "--no-cache")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    plan = json.loads((out / "plan.json").read_text())
    cells = sum(r["region_cells"] for r in plan["robots"])
    uncovered = plan["team"]["uncovered_cells"]
    assert 0 < uncovered < cells
    assert f"covers {cells - uncovered} of {cells} cells" in result.stderr
    assert "lower bound of the covered cells" in result.stderr
    report = run_cli("report", out / "plan.json", "--json")
    assert json.loads(report.stdout)["coverage"] == pytest.approx(1 - uncovered / cells, abs=1e-6)


def test_stc_covers_a_grid_map_at_a_quarter_cell_radius(run_cli, tmp_path):
    """A robot half a cell wide fills its sub-cell: beside a wall it touches it, which STC allows
    (as the movement map allows touching the boundary), so every cell of a Moving AI map is
    covered at the default radius, and the trajectory stage accepts the steps."""
    rows = ["........", "..@@....", "..@@....", "........", "....@...", "........"]
    (tmp_path / "m.map").write_text("type octile\nheight 6\nwidth 8\nmap\n" + "\n".join(rows) + "\n")
    out = tmp_path / "out"
    result = run_cli("run", tmp_path / "m.map", "--map-scale", "1", "--starts", "0.5,0.5,0;7.5,5.5,180",
                     "--planner", "stc", "-o", out, "--no-cache")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    plan = json.loads((out / "plan.json").read_text())
    assert plan["team"]["uncovered_cells"] == 0 and plan["team"]["overlap"] == 0
    assert sum(r["region_cells"] for r in plan["robots"]) == 43
    assert "cells (" not in result.stderr  # no "covers N of M cells (P %)"


def test_run_refuses_a_bad_time_limit_before_any_stage(run_cli, tmp_path):
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--start-set", "good", "--time-limit", "-1", "-o", out, "--no-cache")
    assert result.exit_code == 1 and "time_limit must be a positive number" in result.stderr
    assert not out.exists()
    ok = run_cli("run", ARENA, "--start-set", "good", "--cell-size", "0.5", "--time-limit", "30", "-o", out,
                 "--no-cache", "-q")  # fmt: skip
    assert ok.exit_code == 0, ok.stderr
    assert json.loads((out / "plan.json").read_text())["params"]["time_limit"] == 30.0
