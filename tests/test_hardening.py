"""Issue 13's reproducers: hostile or broken input ends in one `covcli: error:` line and exit 1.

Each test feeds what an adversarial pass found (edited artefacts, hostile YAML, unwritable places,
cache damage, ...) through the real entry point and checks the contract: exit 1, one line, no
traceback, nothing written. The fuzz property at the end mutates valid artefacts at random.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.artefacts import content_hash, load_artefact, parse_artefact, to_text
from covcli.divide import divide
from covcli.grid import MOVE_DX, MOVE_DY
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.trajectory import trajectory

from .conftest import ARENA, ROOT
from .test_cli_errors import assert_clean_failure

COVCLI = [sys.executable, "-m", "covcli"]


@pytest.fixture(scope="module")
def chain(tmp_path_factory) -> dict[str, Path]:
    """movemap -> division -> plan -> trajectory of the arena at 0.5 m, `good` starts, as files."""
    folder = tmp_path_factory.mktemp("chain")
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    p = plan(d)
    t = trajectory(p)
    paths = {}
    for name, art in (("movemap", mm), ("division", d), ("plan", p), ("trajectory", t)):
        paths[name] = folder / f"{name}.json"
        paths[name].write_text(to_text(art))
    return paths


def edited(chain, name: str, tmp_path: Path, edit) -> Path:
    data = json.loads(chain[name].read_text())
    edit(data)
    path = tmp_path / f"edited-{name}.json"
    path.write_text(json.dumps(data))
    return path


# ------------------------------------------------------------------------- artefact validation


def test_division_moves_off_the_grid_or_into_blocked_cells_are_refused(chain, tmp_path, run_cli):
    def everything(d):
        d["moves"] = [[255 if a >= 0 else 0 for a in row] for row in d["assignment"]]

    def off_top(d):
        d["moves"][-1] = [8 if a >= 0 else 0 for a in d["assignment"][-1]]  # bit 3 = down ... and up
        d["moves"][-1] = [4 if a >= 0 else 0 for a in d["assignment"][-1]]  # bit 2 = up, off the top row

    def from_blocked(d):
        iy, ix = next((j, i) for j, row in enumerate(d["assignment"]) for i, a in enumerate(row) if a < 0)
        d["moves"][iy][ix] = 1

    for edit in (everything, off_top, from_blocked):
        bad = edited(chain, "division", tmp_path, edit)
        out = tmp_path / "p.json"
        assert_clean_failure(run_cli("plan", bad, "-o", out), out, code=1, match="damaged")


def test_start_cells_outside_the_grid_or_their_region_are_refused(chain, tmp_path, run_cli):
    def far(d):
        d["robots"][0]["cell"] = [999, 999]

    def other_region(d):
        d["robots"][0]["cell"] = d["robots"][1]["cell"]

    for edit, match in ((far, "outside"), (other_region, "not in its own region")):
        bad = edited(chain, "division", tmp_path, edit)
        out = tmp_path / "p.json"
        assert_clean_failure(run_cli("plan", bad, "-o", out), out, code=1, match=match)


def test_plans_that_jump_leave_the_grid_or_step_on_other_cells_are_refused(chain, tmp_path, run_cli):
    def jump(p):
        p["robots"][0]["waypoints"][3] = [0, 0]

    def off_grid(p):
        p["robots"][0]["waypoints"].append([-1, p["robots"][0]["waypoints"][-1][1]])
        p["robots"][0]["metrics"]["waypoints"] += 1

    def other_region(p):
        p["robots"][0]["waypoints"] = p["robots"][1]["waypoints"]
        p["robots"][0]["metrics"]["waypoints"] = len(p["robots"][1]["waypoints"])

    for edit, match in ((jump, "not neighbours"), (off_grid, "outside the grid"), (other_region, "region")):
        bad = edited(chain, "plan", tmp_path, edit)
        out = tmp_path / "t.json"
        line = assert_clean_failure(run_cli("trajectory", bad, "-o", out), out, code=1, match="damaged")
        assert match in line, line


def _thin_wall_step(division) -> tuple[int, list, tuple]:
    """(robot, a legal path from its start, a neighbouring cell of its region behind a wall)."""
    a = np.array(division.assignment)
    moves = np.array(division.moves)
    mm = movement_map(load_map(ARENA), cell_size=0.2)
    legal = np.array(mm.moves)
    ny, nx = a.shape
    for r in division.robots:
        start = tuple(r.cell)
        parent = {start: None}
        queue = deque([start])
        while queue:  # BFS over the region's own moves
            cx, cy = queue.popleft()
            for k in range(8):
                if (moves[cy, cx] >> k) & 1:
                    nxt = (cx + int(MOVE_DX[k]), cy + int(MOVE_DY[k]))
                    if nxt not in parent:
                        parent[nxt] = (cx, cy)
                        queue.append(nxt)
        for cx, cy in parent:
            for k in range(4):  # straight steps only: a diagonal may be illegal for its corners alone
                tx, ty = cx + int(MOVE_DX[k]), cy + int(MOVE_DY[k])
                if 0 <= tx < nx and 0 <= ty < ny and a[ty, tx] == r.index and not (legal[cy, cx] >> k) & 1:
                    path, at = [], (cx, cy)
                    while at is not None:
                        path.append(list(at))
                        at = parent[at]
                    return r.index, path[::-1], (tx, ty)
    raise AssertionError("the arena at 0.2 m has no wall between two cells of one region")


def test_a_step_through_a_thin_wall_is_refused(tmp_path, run_cli):
    mm = movement_map(load_map(ARENA), cell_size=0.2)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    data = json.loads(to_text(plan(d)))
    robot, path, behind = _thin_wall_step(d)
    waypoints = [*path, list(behind)]
    data["robots"][robot]["waypoints"] = waypoints
    data["robots"][robot]["metrics"]["waypoints"] = len(waypoints)
    bad = tmp_path / "wall.json"
    bad.write_text(json.dumps(data))
    out = tmp_path / "t.json"
    assert_clean_failure(run_cli("trajectory", bad, "-o", out), out, code=1, match="runs into an obstacle")


def test_non_finite_numbers_are_refused_in_every_artefact(chain, tmp_path, run_cli):
    for name, edit in (
        ("trajectory", lambda t: t["robots"][0]["x"].__setitem__(5, float("nan"))),
        ("trajectory", lambda t: t["robots"][0]["t"].__setitem__(5, float("inf"))),
        ("plan", lambda p: p["robots"][0]["metrics"].__setitem__("length_m", float("inf"))),
        ("division", lambda d: d["metrics"].__setitem__("gini", float("nan"))),
        ("movemap", lambda m: m["grid"].__setitem__("xmin", float("-inf"))),
    ):
        bad = edited(chain, name, tmp_path, edit)
        assert "NaN" in bad.read_text() or "Infinity" in bad.read_text()
        assert_clean_failure(run_cli("report", bad), tmp_path / "none", code=1, match="not allowed")
    # through pydantic too (a float field given a huge integer that is no float)
    bad = edited(
        chain, "plan", tmp_path, lambda p: p["robots"][0]["metrics"].__setitem__("length_m", 10**400)
    )
    assert_clean_failure(run_cli("report", bad), tmp_path / "none", code=1, match="damaged")


def test_trajectories_that_go_back_in_time_or_jump_are_refused_by_track(chain, tmp_path, run_cli):
    def backwards(t):
        t["robots"][0]["t"][5] = t["robots"][0]["t"][3]

    def teleport(t):
        t["robots"][0]["x"][7] += 0.4

    for edit, match in ((backwards, "does not increase"), (teleport, "speed")):
        bad = edited(chain, "trajectory", tmp_path, edit)
        result = run_cli("track", bad, "--robot", "0=udp://127.0.0.1:9", "--insecure")
        assert_clean_failure(result, tmp_path / "none", code=1, match=match)


def test_movemap_counts_must_agree_with_the_grids(chain, tmp_path, run_cli):
    for field, value in (("free_cells", 3), ("legal_moves", 1), ("components", 7), ("cells", 1)):
        bad = edited(chain, "movemap", tmp_path, lambda m, f=field, v=value: m["counts"].__setitem__(f, v))
        out = tmp_path / "d.json"
        result = run_cli("divide", bad, "--start-set", "good", "-o", out)
        assert_clean_failure(result, out, code=1, match=f"counts.{field}")


def test_every_golden_and_experiment_artefact_passes_the_checks():
    files = sorted((ROOT / "tests" / "golden").rglob("*.json")) + sorted(
        (ROOT / "experiments").rglob("*.json")
    )
    read = 0
    for f in files:
        head = f.read_text()[:200]
        if '"kind": "covcli.' in head:
            load_artefact(f)
            read += 1
    assert read >= 20


# ------------------------------------------------------------------------- hostile input files


def test_deep_nesting_anywhere_is_one_error_line(chain, tmp_path, run_cli):
    deep_yaml = "bounds: " + "[" * 20000 + "]" * 20000 + "\n"
    deep_json = '{"kind": "covcli.plan", "version": 1, "x": ' + "[" * 20000 + "]" * 20000 + "}"
    (tmp_path / "map.yaml").write_text(deep_yaml)
    (tmp_path / "art.json").write_text(deep_json)
    (tmp_path / "config.yaml").write_text(deep_yaml.replace("bounds", "movemap"))
    (tmp_path / "starts.yaml").write_text(deep_yaml.replace("bounds", "starts"))
    (tmp_path / "sweep.yaml").write_text(deep_yaml.replace("bounds", "maps"))
    out = tmp_path / "out"
    assert_clean_failure(run_cli("movemap", tmp_path / "map.yaml", "-o", out), out, code=1, match="nested")
    assert_clean_failure(run_cli("report", tmp_path / "art.json"), out, code=1, match="nested")
    assert_clean_failure(
        run_cli("run", ARENA, "--config", tmp_path / "config.yaml", "-o", out), out, code=1, match="nested"
    )
    result = run_cli("divide", chain["movemap"], "--starts-file", tmp_path / "starts.yaml", "-o", out)
    assert_clean_failure(result, out, code=1, match="nested")
    assert_clean_failure(run_cli("batch", tmp_path / "sweep.yaml", "-o", out), out, code=1, match="nested")


def test_yaml_alias_bombs_loops_and_repeated_keys_are_refused(tmp_path, run_cli):
    bomb = "a: &a [1,1,1,1,1,1,1,1,1,1]\n"
    for level, name in enumerate("bcdefghij"):
        prev = "abcdefghij"[level]
        bomb += f"{name}: &{name} [{', '.join(['*' + prev] * 10)}]\n"
    cases = {
        "bomb.yaml": (bomb + "bounds: [0, 0, 1, 1]\n", "aliases"),
        "loop.yaml": ("bounds: &x [0, 0, 1, *x]\n", "contains itself"),
        "twice.yaml": ("robot_radius: 0.1\nbounds: [0, 0, 1, 1]\nbounds: [0, 0, 2, 2]\n", "given twice"),
    }
    out = tmp_path / "mm.json"
    for name, (text, match) in cases.items():
        (tmp_path / name).write_text(text)
        t0 = time.perf_counter()
        assert_clean_failure(run_cli("movemap", tmp_path / name, "-o", out), out, code=1, match=match)
        assert time.perf_counter() - t0 < 10


def test_huge_coordinates_are_refused(tmp_path, run_cli):
    out = tmp_path / "mm.json"
    texts = [
        "robot_radius: 0.1\nbounds: {xmin: -1.0e+308, ymin: 0, xmax: 1.0e+308, ymax: 1}\n",
        "robot_radius: 0.1\nwall_width: 0.1\nbounds: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\n"
        "walls:\n  - [[0, 0], [1.0e+308, 5]]\n",
    ]
    for i, text in enumerate(texts):
        path = tmp_path / f"huge{i}.yaml"
        path.write_text(text)
        assert_clean_failure(run_cli("movemap", path, "-o", out), out, code=1, match="beyond")
    result = run_cli("movemap", ARENA, "--cell-size", "1e-300", "-o", out)
    assert_clean_failure(result, out, code=1, match="more than covcli handles")


def test_ros_images_must_be_regular_files(tmp_path, run_cli):
    fifo = tmp_path / "fifo.pgm"
    os.mkfifo(fifo)
    out = tmp_path / "mm.json"
    for image in ("/dev/zero", str(fifo)):
        (tmp_path / "ros.yaml").write_text(
            f"image: {image}\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: 0.196\noccupied_thresh: 0.65\n"
        )
        t0 = time.perf_counter()
        result = run_cli("movemap", tmp_path / "ros.yaml", "--robot-radius", "0.1", "-o", out)
        assert_clean_failure(result, out, code=1, match="not a regular file")
        assert time.perf_counter() - t0 < 10
    assert_clean_failure(run_cli("report", "/dev/zero"), out, code=1, match="not a regular file")


def test_memory_estimate_names_a_cell_size_that_fits():
    from covcli.grid import BYTES_PER_CELL, check_memory

    check_memory(1000, 0.1, available=1000 * BYTES_PER_CELL)
    with pytest.raises(CovcliError, match=r"choose --cell-size 0\.2\d* or larger"):
        check_memory(4_000_000, 0.1, available=1_000_000 * BYTES_PER_CELL)


# ------------------------------------------------------------------------- run, outputs, places


@pytest.mark.parametrize(
    "config, match",
    [
        ("movemap: {cell_size: abc}\n", "cell_size must be a number"),
        ("divide: {max_iter: x}\n", "max_iter must be a number"),
        ("plan: {planner: foo}\n", "planner"),
        ("trajectory: {speed: fast}\n", "speed must be a number"),
        ("starts: 5\n", "expected a list"),
        ("start_set: [1]\n", "start_set must be a name"),
    ],
)
def test_run_checks_its_config_before_anything_and_creates_nothing(tmp_path, run_cli, config, match):
    (tmp_path / "c.yaml").write_text(config + ("start_set: good\n" if "start" not in config else ""))
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--config", tmp_path / "c.yaml", "-o", out, "--cache-dir", tmp_path / "k")
    assert_clean_failure(result, out, code=1, match=match)
    assert not (tmp_path / "k").exists()


def test_run_refuses_unknown_start_sets_and_dash_before_any_stage(tmp_path, run_cli):
    out = tmp_path / "out"
    k = tmp_path / "k"
    assert_clean_failure(
        run_cli("run", ARENA, "--start-set", "nope", "-o", out, "--cache-dir", k), out, code=1
    )
    assert not k.exists()
    result = run_cli("run", ARENA, "--start-set", "good", "-o", "-", "--cache-dir", k)
    assert_clean_failure(result, Path("-"), code=1, match="not '-'")


def test_places_that_cannot_be_written_are_one_error_line(chain, tmp_path, run_cli):
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    (tmp_path / "a-file").write_text("x")
    div = chain["division"]
    for args in (
        ("plan", div, "-o", "/proc/x.json"),
        ("plan", div, "-o", tmp_path / "loop1"),
        ("plan", div, "-o", f"{tmp_path / 'newdir'}/"),
        ("schemas", "/proc/x"),
        ("run", ARENA, "--start-set", "good", "-o", tmp_path / "o", "--cache-dir", tmp_path / "a-file"),
        ("run", ARENA, "--start-set", "good", "-o", tmp_path / "o", "--cache-dir", "/proc/k"),
    ):
        result = run_cli(*args)
        assert_clean_failure(result, tmp_path / "o", code=1)
    assert not (tmp_path / "newdir").exists()


def test_outputs_never_replace_inputs(chain, tmp_path, run_cli):
    copy = tmp_path / "o.yaml"
    copy.write_bytes(ARENA.read_bytes())
    result = run_cli("movemap", copy, "-o", copy)
    assert result.exit_code == 1 and "would replace the input" in result.stderr
    assert copy.read_bytes() == ARENA.read_bytes()
    mm = tmp_path / "mm.json"
    mm.write_bytes(chain["movemap"].read_bytes())
    os.chdir(tmp_path)
    for out in ("mm.json", "./mm.json", str(mm)):
        result = run_cli("divide", "mm.json", "--start-set", "good", "-o", out)
        assert result.exit_code == 1 and "would replace the input" in result.stderr
    assert mm.read_bytes() == chain["movemap"].read_bytes()


def test_a_failing_picture_leaves_no_movement_map(tmp_path, run_cli):
    out = tmp_path / "mm.json"
    result = run_cli("movemap", ARENA, "-o", out, "--render", tmp_path / "nodir" / "x.png")
    assert_clean_failure(result, out, code=1, match="does not exist")


def test_run_writes_its_set_of_files_at_once(tmp_path, monkeypatch):
    """Everything is computed before the folder appears: a failure in the last step (pictures)
    leaves no folder, and a run into an existing folder leaves the old set there."""
    from covcli import pipeline, render

    def broken(_artefact):
        raise CovcliError("no pictures today")

    monkeypatch.setattr(render, "png_bytes", broken)
    out = tmp_path / "out"
    with pytest.raises(CovcliError, match="no pictures"):
        pipeline.run(ARENA, out, start_set="good", params=_fast_params(), cache_dir=None)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir()], "a staging folder was left behind"


def test_sigterm_during_a_run_leaves_no_partial_folder(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([*COVCLI, "run", str(ARENA), "--start-set", "good", "--cell-size", "0.03",
                             "-o", str(out), "--no-cache", "-q"], stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(2.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.fail("the run finished before SIGTERM; make it longer")
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert not out.exists() or sorted(p.name for p in out.iterdir()) == sorted(
        [
            "movemap.json",
            "division.json",
            "plan.json",
            "trajectory.json",
            "trajectory.mcap",
            "division.png",
            "plan.png",
        ]
    )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "staging folder left behind"


def _fast_params():
    from covcli.pipeline import merge_params

    return merge_params(None, {"movemap": {"cell_size": 0.5}})


# ------------------------------------------------------------------------- batch


def test_a_sweep_of_a_million_jobs_is_refused_with_its_count(tmp_path, run_cli):
    values = "[" + ", ".join(str(0.1 + i / 100) for i in range(10)) + "]"
    (tmp_path / "s.yaml").write_text(
        f"maps: [{ARENA}]\nstarts: [{{set: good}}]\nsweep:\n  divide:\n"
        + "".join(f"    {n}: {values}\n" for n in ("c", "cc_variation", "random_level"))
        + "  trajectory:\n"
        + "".join(f"    {n}: {values}\n" for n in ("speed", "dt", "smooth"))
    )
    out = tmp_path / "out"
    t0 = time.perf_counter()
    result = run_cli("batch", tmp_path / "s.yaml", "-o", out, "--dry-run")
    assert_clean_failure(result, out, code=1, match="1,000,000 jobs")
    assert time.perf_counter() - t0 < 30


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the workers")
def test_batch_workers_exit_when_the_batch_is_killed(tmp_path):
    (tmp_path / "s.yaml").write_text(
        f"maps: [{ARENA}]\nstarts: [{{random: 3, seed: [1, 2, 3, 4, 5, 6]}}]\ncell_sizes: [0.1]\n"
    )
    proc = subprocess.Popen([*COVCLI, "batch", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "out"),
                             "--jobs", "2", "--cache-dir", str(tmp_path / "k"), "-q"])  # fmt: skip
    workers: list[int] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.2)
        workers = [
            c for c in _children(proc.pid) if "multiprocessing" in Path(f"/proc/{c}/cmdline").read_text()
        ]
    assert len(workers) >= 2, "the batch never started its workers"
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "workers outlived their batch"


# ------------------------------------------------------------------------- the cache


def test_the_cache_key_holds_the_map_name(tmp_path):
    """Copies of one map under other names: a cached run gives the fresh run's bytes."""
    from covcli import pipeline

    source = "".join(line for line in ARENA.read_text().splitlines(True) if not line.startswith("name:"))
    for name in ("a", "b"):
        (tmp_path / f"{name}.yaml").write_text(source)
    k = tmp_path / "k"
    params = _fast_params()
    for name in ("a", "b"):
        pipeline.run(tmp_path / f"{name}.yaml", tmp_path / f"o{name}", start_set="good", params=params,
                     cache_dir=k, pictures=False)  # fmt: skip
    pipeline.run(tmp_path / "b.yaml", tmp_path / "fresh", start_set="good", params=params, cache_dir=None,
                 pictures=False)  # fmt: skip
    for f in ("movemap.json", "division.json", "plan.json", "trajectory.json", "trajectory.mcap"):
        assert (tmp_path / "ob" / f).read_bytes() == (tmp_path / "fresh" / f).read_bytes(), f


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    name=st.sampled_from(["a", "b", "arena"]),
    cell=st.sampled_from([0.4, 0.5, 0.6]),
    seed=st.integers(0, 2),
    speed=st.sampled_from([0.1, 0.2]),
)
def test_cached_bytes_are_fresh_bytes(tmp_path_factory, name, cell, seed, speed):
    """Over varied inputs sharing one cache, every served file equals what a fresh run writes."""
    from covcli import pipeline

    root = tmp_path_factory.getbasetemp() / "cache-vs-fresh"
    root.mkdir(exist_ok=True)
    map_path = root / f"{name}.yaml"
    if not map_path.exists():
        map_path.write_text(ARENA.read_text())
    params = pipeline.merge_params(None, {"movemap": {"cell_size": cell}, "divide": {"seed": seed},
                                          "trajectory": {"speed": speed}})  # fmt: skip
    tag = f"{name}-{cell}-{seed}-{speed}"
    cached = pipeline.run(map_path, root / f"c-{tag}", start_set="good", params=params, cache_dir=root / "k")
    fresh = pipeline.run(map_path, root / f"f-{tag}", start_set="good", params=params, cache_dir=None)
    for f in cached.outputs:
        assert cached.outputs[f].read_bytes() == fresh.outputs[f].read_bytes(), f


def _entries(k: Path, ext: str) -> list[Path]:
    return sorted(p for p in k.rglob(f"*.{ext}"))


def test_cache_entries_that_are_not_what_their_key_says_are_recomputed(tmp_path):
    from covcli import pipeline

    k = tmp_path / "k"
    params = _fast_params()
    first = pipeline.run(ARENA, tmp_path / "o1", start_set="good", params=params, cache_dir=k)
    other = pipeline.merge_params(None, {"movemap": {"cell_size": 0.5}, "plan": {"planner": "stc"}})
    pipeline.run(ARENA, tmp_path / "o2", start_set="good", params=other, cache_dir=k)

    plan_entry = pipeline._Cache(k).path(first.keys["plan"], "json")
    division_entry = pipeline._Cache(k).path(first.keys["divide"], "json")
    stc_plan = (tmp_path / "o2" / "plan.json").read_bytes()
    cases = {
        "another kind": division_entry.read_bytes(),
        "another run's plan": stc_plan,
        "not JSON at all": b"{ broken",
    }
    for what, blob in cases.items():
        plan_entry.write_bytes(blob)
        seal = pipeline._Cache.seal(
            first.keys["plan"], blob
        )  # forged, as anyone could: the envelope check refuses
        plan_entry.with_name(plan_entry.name + ".sha256").write_text(seal + "\n")
        plan_entry.with_name(plan_entry.name + ".meta.json").write_text(
            '{"seconds": "abc", "peak_bytes": []}'
        )
        again = pipeline.run(ARENA, tmp_path / "o3", start_set="good", params=params, cache_dir=k)
        assert not again.cached["plan"], what
        assert (tmp_path / "o3" / "plan.json").read_bytes() == (tmp_path / "o1" / "plan.json").read_bytes(), (
            what
        )
    # the PNG and MCAP of another run
    for name, ext in (("plan.png", "png"), ("mcap", "mcap")):
        entry = pipeline._Cache(k).path(first.keys[name], ext)
        blob = (tmp_path / "o2" / ("plan.png" if ext == "png" else "trajectory.mcap")).read_bytes()
        entry.write_bytes(blob)
        entry.with_name(entry.name + ".sha256").write_text(
            pipeline._Cache.seal(first.keys[name], blob) + "\n"
        )
        again = pipeline.run(ARENA, tmp_path / "o4", start_set="good", params=params, cache_dir=k)
        assert not again.cached[name], name
        written = tmp_path / "o4" / ("plan.png" if ext == "png" else "trajectory.mcap")
        reference = tmp_path / "o1" / ("plan.png" if ext == "png" else "trajectory.mcap")
        assert written.read_bytes() == reference.read_bytes(), name


# ------------------------------------------------------------------------- fuzz


def _mutations(draw, data):
    """Change one value somewhere in the JSON tree: another type, a huge or negative number, NaN,
    a removed key, a shortened or lengthened list."""
    node, path = data, []
    for _ in range(draw(st.integers(1, 8))):
        if isinstance(node, dict) and node:
            key = draw(st.sampled_from(sorted(node)))
        elif isinstance(node, list) and node:
            key = draw(st.integers(0, len(node) - 1))
        else:
            break
        path.append(key)
        if not isinstance(node[key], (dict, list)):
            break
        node = node[key]
    if not path:
        return data
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    choice = draw(st.sampled_from(["value", "delete", "shorten", "lengthen"]))
    value = draw(
        st.one_of(
            st.integers(-(2**70), 2**70),
            st.sampled_from([0, -1, 1, 255, 256, 10**9, float("nan"), float("inf"), -1e308]),
            st.floats(allow_nan=False, allow_infinity=False),
            st.text(max_size=5),
            st.none(),
            st.booleans(),
            st.just([]),
            st.just({}),
            st.just([[1, 2], [3]]),
        )
    )
    if choice == "delete":
        del parent[key]
    elif choice == "shorten" and isinstance(parent[key], list):
        parent[key] = parent[key][: len(parent[key]) // 2]
    elif choice == "lengthen" and isinstance(parent[key], list) and parent[key]:
        parent[key] = parent[key] + parent[key][-1:]
    else:
        parent[key] = value
    return data


_COMMANDS = {
    "movemap": [("divide", "{f}", "--start-set", "good", "-o", "{o}"), ("render", "{f}", "-o", "{o}.png")],
    "division": [
        ("plan", "{f}", "-o", "{o}"),
        ("plan", "{f}", "--planner", "stc", "-o", "{o}"),
        ("plan", "{f}", "--planner", "improved", "-o", "{o}"),
    ],
    "plan": [("trajectory", "{f}", "-o", "{o}"), ("report", "{f}")],
    "trajectory": [("report", "{f}"), ("inspect", "{f}"), ("diff", "{f}", "{f}")],
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_artefacts_end_in_a_clean_exit(chain, tmp_path_factory, run_cli, data):
    kind = data.draw(st.sampled_from(sorted(_COMMANDS)))
    tree = _mutations(data.draw, json.loads(chain[kind].read_text()))
    folder = tmp_path_factory.mktemp("fuzz")
    f = folder / "in.json"
    f.write_text(json.dumps(tree))
    command = data.draw(st.sampled_from(_COMMANDS[kind]))
    args = [a.format(f=f, o=folder / "out") for a in command]
    t0 = time.perf_counter()
    result = run_cli(*args)
    # diff, as diff and cmp: 0 equal, 1 different, 2 trouble (a damaged input)
    assert result.exit_code in ((0, 1, 2) if args[0] == "diff" else (0, 1)), (args, result.stderr)
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert time.perf_counter() - t0 < 30


def test_a_valid_artefact_still_reads(chain):
    for path in chain.values():
        art = load_artefact(path)
        assert parse_artefact(to_text(art), "again").model_dump() == art.model_dump()
        assert content_hash(art)


# ------------------------------------------------------------------------- track log


def test_a_killed_track_leaves_a_readable_log_of_what_it_recorded(chain, tmp_path):
    from covcli.mcap_io import read_summary
    from covcli.track import robot_agent as A

    from .test_track import udp_agent

    one = load_artefact(chain["trajectory"])
    one = one.model_copy(update={"robots": one.robots[:1], "makespan": one.robots[0].mission_time})
    traj_file = tmp_path / "one.json"
    traj_file.write_text(to_text(one))
    robot, url = udp_agent()
    log = tmp_path / "track.mcap"
    with robot:
        proc = subprocess.Popen([*COVCLI, "track", str(traj_file), "--robot", f"0={url}", "--log", str(log), "-q", "--insecure"],
                                stderr=subprocess.PIPE, text=True)  # fmt: skip
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and robot.agent.state != A.RUNNING:
            time.sleep(0.05)
        assert robot.agent.state == A.RUNNING
        time.sleep(2.0)
        proc.kill()
        proc.communicate(timeout=20)
    partial = Path(str(log) + ".partial")
    assert not log.exists() and partial.stat().st_size > 0
    summary = read_summary(partial)
    assert summary["complete"] is False
    assert summary["topics"]["/robot_0/pose"]["messages"] > 0
    assert summary["duration_s"] > 0.5  # at most FLUSH_SECONDS of the two seconds are lost


# ------------------------------------------------------------------------- the robot link


KEY = b"the lab's shared robot key"


class _Stranger:
    """Someone else on the robot's link: sends frames from its own UDP port, or writes them into
    the serial line beside the host."""

    def __init__(self, transport: str, target):
        self.transport = transport
        if transport == "udp":
            import socket

            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", 0))
            self.target = target
        else:
            self.fd = os.open(target, os.O_RDWR | os.O_NOCTTY)

    def send(self, frame: bytes) -> None:
        from covcli.track import protocol as P

        if self.transport == "udp":
            self.sock.sendto(frame, self.target)
        else:
            os.write(self.fd, b"\x00" + P.cobs_encode(frame) + b"\x00")

    def close(self) -> None:
        self.sock.close() if self.transport == "udp" else os.close(self.fd)


@pytest.mark.parametrize("transport", ["udp", "serial"])
def test_the_robot_takes_frames_only_from_its_host(transport):
    """Forged frames (no key, a wrong key), frames of another host, and a replay of a whole earlier
    mission are dropped and counted, over UDP and serial: the robot never acts on them, a new
    mission runs to its end beside them, and after the host is gone nobody restarts the robot."""
    import threading
    import tty

    from covcli.track import protocol as P
    from covcli.track import robot_agent as A
    from covcli.track.host import Host

    from .test_track import AgentThread, make_trajectory

    traj = make_trajectory([(2.6, -1.2, 180.0)], cell_size=0.6)
    if transport == "udp":
        link = A.UdpLink("127.0.0.1", 0)
        url, target = f"udp://127.0.0.1:{link.address[1]}", link.address
    else:
        master, slave = os.openpty()
        tty.setraw(slave)
        link = A.SerialLink(fd=master)
        url = target = os.ttyname(slave)
        url = f"serial://{url}?baud=115200"
    robot = AgentThread(link, key=KEY, limit=240.0, speedup=40.0)
    captured: list[bytes] = []
    handle = robot.agent.handle
    robot.agent.handle = lambda data, addr: (captured.append(bytes(data)), handle(data, addr))
    stranger = _Stranger(transport, target)
    try:
        with robot:
            first = Host(traj, {0: url}, keys={0: KEY}).run()
            assert first.ok, first.reason
            old = list(captured)
            session = robot.agent.session

            def forged(msg_type, seq, payload, key):
                return P.encode_frame(msg_type, 0, seq, P.json_payload(payload), session, key, P.HOST)

            attacks = [
                forged(P.HEARTBEAT, 0xFFFFFFFF, {"state": "running"}, b""),  # no key
                forged(P.START, 0xFFFFFFF0, {"traj": 1, "start_at": 0.0}, b"someone else's key"),
                forged(P.ESTOP, 0xFFFFFFF1, {}, b"not the key either"),
                P.encode_frame(P.HELLO, 0, 1, P.json_payload({"nonce": "ab" * 8, "robot": 0}), 0, b"other host", P.HOST),
            ]  # fmt: skip
            counts0 = dict(robot.agent.counts)
            stop = threading.Event()

            def attack():
                while not stop.is_set():
                    for frame in attacks + old:  # forged frames and the whole first mission again
                        stranger.send(frame)
                        time.sleep(0.002)
                        if stop.is_set():
                            return

            attacker = threading.Thread(target=attack, daemon=True)
            attacker.start()
            try:
                second = Host(traj, {0: url}, keys={0: KEY}, link_timeout=2.0).run()
            finally:
                stop.set()
                attacker.join(5)
            assert second.ok, second.reason
            counts = robot.agent.counts
            assert counts["tag"] - counts0["tag"] > 0  # forged frames and the other host's hello
            assert counts["other_session"] - counts0["other_session"] > 0  # the first mission, replayed
            # the host is gone: a stranger's START and heartbeats do not move the robot
            state = robot.agent.state
            for i in range(50):
                stranger.send(forged(P.START, 2**31 + i, {"traj": 1, "start_at": 0.0}, b""))
                stranger.send(forged(P.HEARTBEAT, 2**31 + 100 + i, {"state": "running"}, b""))
                for frame in old:
                    stranger.send(frame)
                time.sleep(0.01)
            time.sleep(0.5)
            assert robot.agent.state == state == A.DONE and robot.sim.target == (0.0, 0.0)
    finally:
        stranger.close()
        if transport == "serial":
            os.close(slave)


def test_track_needs_a_key_or_insecure(chain, run_cli, tmp_path):
    out = tmp_path / "none"
    result = run_cli("track", chain["trajectory"], "--robot", "0=udp://127.0.0.1:9")
    assert_clean_failure(result, out, code=1, match="--key-file")
    (tmp_path / "short.key").write_text("short")
    result = run_cli(
        "track", chain["trajectory"], "--robot", "0=udp://127.0.0.1:9", "--key-file", tmp_path / "short.key"
    )
    assert_clean_failure(result, out, code=1, match="at least 16 bytes")
    result = run_cli("sim-robot", "--udp", "127.0.0.1:0")
    assert_clean_failure(result, out, code=1, match="--insecure")


def test_image_bombs_are_refused_before_decoding(tmp_path, run_cli):
    """A few hundred bytes of PNG or PGM that claim 60,000 x 60,000 pixels."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0)
    (tmp_path / "bomb.png").write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                                        + chunk(b"IDAT", zlib.compress(b"\0" * 100)) + chunk(b"IEND", b""))  # fmt: skip
    (tmp_path / "bomb.pgm").write_bytes(b"P5\n60000 60000\n255\n" + b"\0" * 100)
    out = tmp_path / "mm.json"
    for image in ("bomb.png", "bomb.pgm"):
        (tmp_path / "ros.yaml").write_text(
            f"image: {image}\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.196\noccupied_thresh: 0.65\n"
        )
        result = run_cli("movemap", tmp_path / "ros.yaml", "--robot-radius", "0.2", "-o", out)
        assert_clean_failure(result, out, code=1, match="too large" if image.endswith("png") else "at most")


def test_a_cache_entry_copied_under_another_key_is_not_served(tmp_path):
    """The smoothed trajectory's entry (and its seal) under the key of the run without smoothing:
    the seal does not fit the key; forged to fit, the recorded smoothing does not fit the key."""
    from covcli import pipeline

    k = tmp_path / "k"
    plain = pipeline.merge_params(None, {"movemap": {"cell_size": 0.5}})
    smooth = pipeline.merge_params(None, {"movemap": {"cell_size": 0.5}, "trajectory": {"smooth": 0.1}})
    first = pipeline.run(ARENA, tmp_path / "a", start_set="good", params=plain, cache_dir=k, pictures=False)
    second = pipeline.run(ARENA, tmp_path / "b", start_set="good", params=smooth, cache_dir=k, pictures=False)
    cache = pipeline._Cache(k)
    target = cache.path(first.keys["trajectory"], "json")
    source = cache.path(second.keys["trajectory"], "json")
    for forged in (False, True):
        target.write_bytes(source.read_bytes())
        seal = pipeline._Cache.seal(first.keys["trajectory"], source.read_bytes()) if forged else None
        target.with_name(target.name + ".sha256").write_text(
            (seal or source.with_name(source.name + ".sha256").read_text().strip()) + "\n"
        )
        again = pipeline.run(
            ARENA, tmp_path / "c", start_set="good", params=plain, cache_dir=k, pictures=False
        )
        assert not again.cached["trajectory"], forged
        assert (tmp_path / "c" / "trajectory.json").read_bytes() == (
            tmp_path / "a" / "trajectory.json"
        ).read_bytes()


def test_damaged_seals_and_unreadable_entries_are_recomputed(tmp_path):
    from covcli import pipeline

    k = tmp_path / "k"
    params = _fast_params()
    first = pipeline.run(ARENA, tmp_path / "a", start_set="good", params=params, cache_dir=k, pictures=False)
    entry = pipeline._Cache(k).path(first.keys["plan"], "json")
    entry.with_name(entry.name + ".sha256").write_bytes(b"\xff\xfe")
    again = pipeline.run(ARENA, tmp_path / "b", start_set="good", params=params, cache_dir=k, pictures=False)
    assert not again.cached["plan"] and again.cached["divide"]


def test_hostile_yaml_values_and_merge_keys(tmp_path, run_cli):
    out = tmp_path / "o"
    for text in ("divide: {seed: 2001-13-45}\n", 'divide: {seed: !!int "0x"}\n'):
        (tmp_path / "c.yaml").write_text(text + "start_set: good\n")
        assert_clean_failure(run_cli("run", ARENA, "--config", tmp_path / "c.yaml", "-o", out), out, code=1,
                             match="malformed")  # fmt: skip
    # a merge key is no repeated key
    (tmp_path / "m.yaml").write_text(
        "robot_radius: 0.1\nbounds: [0, 0, 4, 4]\nbase: &b {circle: [1, 1], radius: 0.3}\n"
        "obstacles:\n  - {<<: *b, circle: [3, 3]}\n"
    )
    result = run_cli("movemap", tmp_path / "m.yaml", "-o", tmp_path / "mm.json")
    assert "malformed" not in result.stderr and "given twice" not in result.stderr, result.stderr


def test_degenerate_rings_and_huge_moving_ai_headers(chain, tmp_path, run_cli):
    def hole(p):
        p["obstacles"]["polygons"][0]["holes"] = [[[0, 0]]]

    bad = edited(chain, "plan", tmp_path, hole)
    assert_clean_failure(run_cli("trajectory", bad, "-o", tmp_path / "t.json"), tmp_path / "t.json", code=1)
    for width in ("10000000000000000000", "10000000000000"):
        (tmp_path / "big.map").write_text(f"type octile\nheight 1\nwidth {width}\nmap\n....\n")
        out = tmp_path / "mm.json"
        assert_clean_failure(run_cli("movemap", tmp_path / "big.map", "-o", out), out, code=1, match="width")


def test_fifos_are_refused_by_inspect_and_key_files(tmp_path, run_cli):
    fifo = tmp_path / "x.mcap"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    assert_clean_failure(run_cli("inspect", fifo), tmp_path / "none", code=1, match="regular file")
    result = run_cli("sim-robot", "--udp", "127.0.0.1:0", "--key-file", fifo)
    assert_clean_failure(result, tmp_path / "none", code=1, match="regular file")
    assert time.perf_counter() - t0 < 10


def test_a_planted_partial_log_link_is_not_followed(chain, tmp_path, run_cli):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "log.mcap.partial").symlink_to(victim)
    result = run_cli("track", chain["trajectory"], "--robot", "0=udp://127.0.0.1:9", "--insecure",
                     "--connect-timeout", "0.3", "--log", tmp_path / "log.mcap")  # fmt: skip
    assert result.exit_code == 1
    assert victim.read_text() == "keep me"


def test_a_spoofed_frame_of_another_version_does_not_end_a_mission():
    """41 junk bytes whose first byte says 'version 3', from anywhere: dropped and counted."""
    import threading

    from covcli.track import robot_agent as A
    from covcli.track.host import Host

    from .test_track import AgentThread, make_trajectory

    traj = make_trajectory([(2.6, -1.2, 180.0)], cell_size=0.6)
    link = A.UdpLink("127.0.0.1", 0)
    robot = AgentThread(link, key=KEY, speedup=40.0)
    stop = threading.Event()
    host = Host(traj, {0: f"udp://127.0.0.1:{link.address[1]}"}, keys={0: KEY})

    def spoof():
        # from the robot's own address (a connected UDP socket takes nothing else): as if spoofed
        while not stop.is_set():
            r = host.robots[0]
            if r.link is not None:
                with contextlib.suppress(AttributeError, OSError):
                    link.sock.sendto(bytes([3]) + b"\x00" * 40, r.link.sock.getsockname())
            time.sleep(0.01)

    with robot:
        t = threading.Thread(target=spoof, daemon=True)
        t.start()
        try:
            result = host.run()
        finally:
            stop.set()
            t.join(5)
    assert result.ok, result.reason
    assert result.robots[0].dropped["host"]["version"] > 0  # the junk arrived, and was dropped


_json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-9, 9)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=3),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=2), inner, max_size=4),
    max_leaves=40,
)


@given(_json_values, st.integers(1, 6), st.integers(1, 60))
def test_the_json_structure_check_agrees_with_the_general_one(data, depth, nodes):
    """What json.loads made is checked level by level (nothing in it is shared); it refuses
    exactly what the general check (made for YAML's aliases) refuses, with the same message."""
    from covcli.input_files import _check_json_structure, check_structure

    def outcome(check, max_depth, max_nodes):
        try:
            check(json.loads(json.dumps(data)), "f", max_depth, max_nodes)
        except CovcliError as exc:
            return str(exc).split(":")[1].split(" ")[1]  # "lists" (too deep) or "more" (too many)
        return None

    too_deep = outcome(check_structure, depth, 10**9) is not None
    too_many = outcome(check_structure, 10**9, nodes) is not None
    assert too_deep == (outcome(_check_json_structure, depth, 10**9) is not None)
    assert too_many == (outcome(_check_json_structure, 10**9, nodes) is not None)
    got = outcome(_check_json_structure, depth, nodes)
    if too_deep and too_many:
        assert got in ("lists", "more")  # (which limit is met first may differ)
    else:
        assert got == ("lists" if too_deep else "more" if too_many else None)
