"""`covcli batch`: sweep files, checks before any job, results tables, executors, resuming."""

from __future__ import annotations

import csv
import io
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

from .conftest import ARENA

SMALL = f"""
maps: [{ARENA}]
starts:
  - set: [good, bad]
  - name: two
    poses: [[-2.1, -1, 90], [2.6, -1.2, 180]]
  - random: 3
    seed: [4, 5]
cell_sizes: [0.6, 0.5]
params:
  trajectory: {{dt: 0.1}}
  plan: {{planner: greedy}}  # batch mechanics, not planning: the quick planner
sweep:
  plan: {{weights: [[0.1], [0.5]]}}
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _table(path: Path) -> list[dict]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def _without_run_columns(path: Path) -> list[dict]:
    return [{k: v for k, v in row.items() if not k.startswith("run.")} for row in _table(path)]


def test_expansion_order_ids_and_checks(tmp_path):
    from covcli.batch import expand, load_sweep

    sweep = _write(tmp_path, SMALL)
    jobs = expand(load_sweep(sweep), tmp_path)
    assert len(jobs) == 5 * 2 * 2  # (2 sets + poses + 2 seeds) x cell sizes x weights
    assert [j.starts_label for j in jobs[::4]] == ["good", "bad", "two", "random3-seed4", "random3-seed5"]
    assert [j.swept for j in jobs[:4]] == [
        {"movemap.cell_size": c, "plan.weights": w} for c in (0.6, 0.5) for w in ([0.1], [0.5])
    ]
    assert jobs[0].params["trajectory"]["dt"] == 0.1 and jobs[0].params["divide"]["max_iter"] == 2000
    assert len({j.id for j in jobs}) == len(jobs)
    again = expand(load_sweep(sweep), tmp_path)
    assert [j.id for j in again] == [j.id for j in jobs]  # ids depend on content only
    # a job's id does not depend on where it sits in the sweep
    reordered = _write(tmp_path, SMALL.replace("[[0.1], [0.5]]", "[[0.5], [0.1]]"), "b.yaml")
    assert {j.id for j in expand(load_sweep(reordered), tmp_path)} == {j.id for j in jobs}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (SMALL + "colour: red\n", "unknown key 'colour'"),
        (SMALL.replace("- name: two", "- nam: two"), "unknown key 'nam'"),
        (SMALL.replace(str(ARENA), "no-such-map.yaml"), "map no-such-map.yaml: no such file"),
        (SMALL.replace("[0.6, 0.5]", "[0.6, -0.5]"), "cell_size must be a number > 0"),
        (SMALL.replace("{dt: 0.1}", "{dt: 0}"), "trajectory: dt must be a positive number"),
        (SMALL.replace("[[0.1], [0.5]]", "[[0.1], [-1]]"), "weights must be positive"),
        (SMALL + "  divide: {max_iter: [0]}\n", "max iter must be >= 1"),
        (SMALL + "  divide: {update: [sideways]}\n", "update must be"),
        (SMALL.replace("{planner: greedy}", "{planner: greedy, heuristics: [up]}"), "unknown heuristic 'up'"),
        (SMALL.replace("sweep:\n  plan", "sweep:\n  plam"), "sweep: unknown stage 'plam'"),
        (SMALL.replace("{weights:", "{weight:"), "unknown plan parameter 'weight'"),
        (SMALL.replace("set: [good, bad]", "set: [good, nowhere]"), "no start set 'nowhere'"),
        (SMALL.replace("[2.6, -1.2, 180]", "[26, -1.2, 180]"), "start 1 (26, -1.2) lies outside the map"),
        (SMALL.replace("random: 3", "random: 0"), "'random' is a number of robots >= 1"),
        (SMALL.replace("- name: two", "- name: good"), "the name 'good' is used twice"),
        (SMALL + "  movemap: {cell_size: [0.3]}\n", "given twice"),
        ("maps: []\nstarts: [{set: good}]\n", "maps: must not be empty"),
        # decided on the movement map, still before any job
        (SMALL.replace("random: 3", "random: 1000"), "the largest set of joined free cells has 39"),
        (SMALL.replace("[2.6, -1.2, 180]", "[-2.05, -1.05, 180]"), "are in the same cell"),
        (SMALL.replace("[2.6, -1.2, 180]", "[0.8, -0.6, 0]"), "start 1 (0.8, -0.6) is on a blocked cell"),
        (SMALL.replace("[0.6, 0.5]", "[0.6, 100]"), "movemap.cell_size=100"),
        ("- just\n- a list\n", "expected a mapping"),
        ("maps: [\n", "malformed sweep file"),
    ],
)
def test_bad_sweep_files_fail_before_any_job(run_cli, tmp_path, text, message):
    sweep = _write(tmp_path, text)
    out = tmp_path / "results"
    result = run_cli("batch", sweep, "-o", out, "--cache-dir", tmp_path / "cache")
    assert result.exit_code == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"covcli: error: {sweep}: "), result.stderr
    assert message in lines[0]
    assert not out.exists() and not (tmp_path / "cache").exists()  # nothing started


def test_random_starts_are_valid_and_repeatable(tmp_path):
    """Against a plain breadth-first search: distinct joined free cells of the largest set."""
    from covcli.divide import random_starts
    from covcli.grid import MOVE_DX, MOVE_DY
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    mm = movement_map(load_map(ARENA), 0.3, 0.1)
    free = np.array(mm.free, bool)
    moves = np.array(mm.moves, np.uint8)
    # the plain reference: components by BFS, largest one
    comp = {}
    for start in zip(*np.nonzero(free)):
        if start in comp:
            continue
        comp[start] = start
        queue = deque([start])
        while queue:
            y, x = queue.popleft()
            for k in range(8):
                if moves[y, x] >> k & 1:
                    t = (y + int(MOVE_DY[k]), x + int(MOVE_DX[k]))
                    if t not in comp:
                        comp[t] = start
                        queue.append(t)
    roots = list(comp.values())
    largest = max(set(roots), key=roots.count)
    g = mm.grid
    for seed in range(20):
        poses = random_starts(mm, 5, seed)
        assert poses == random_starts(mm, 5, seed)
        cells = [(int((y - g.ymin) // g.cell_size), int((x - g.xmin) // g.cell_size)) for x, y, _ in poses]
        assert len(set(cells)) == 5
        assert all(comp[c] == largest for c in cells)
        assert all(h % 45 == 0 and -180 < h <= 180 for _, _, h in poses)
    assert random_starts(mm, 5, 1) != random_starts(mm, 5, 2)


def test_sweep_results_failures_and_second_run(run_cli, tmp_path):
    # 50 m between robots is more than the arena has: those jobs fail at their last stage
    text = SMALL.replace("{dt: 0.1}", "{max_turn_rate: 90}") + "  trajectory: {clearance: [0.0, 50.0]}\n"
    sweep = _write(tmp_path, text.replace("seed: [4, 5]", "seed: [4]"))
    out = tmp_path / "results"
    first = run_cli("batch", sweep, "-o", out, "--cache-dir", tmp_path / "cache", "--pictures")
    assert first.exit_code == 1
    assert first.stderr.strip().splitlines()[-1] == (
        f"covcli: error: 16 of 32 jobs failed (their errors are in {out}/results.csv)"
    )
    rows = _table(out / "results.csv")
    assert len(rows) == 32 and [int(r["index"]) for r in rows] == list(range(32))
    failed = [r for r in rows if r["status"] == "failed"]
    assert {r["sweep.trajectory.clearance"] for r in failed} == {"50.0"} and len(failed) == 16
    for r in failed:
        assert r["failed_stage"] == "trajectory" and "resolve it" in r["error"]
        assert float(r["plan.overlap"]) >= 0 and r["trajectory.makespan"] == ""  # earlier stages kept
        assert {p.name for p in (out / "jobs" / r["job"]).iterdir()} == {
            "movemap.json", "division.json", "plan.json", "division.png", "plan.png", "result.json"}  # fmt: skip
    done = [r for r in rows if r["status"] == "done"]
    assert all(float(r["plan.overlap"]) >= 0 and r["plan.uncovered_cells"] == "0" for r in done)
    assert all(
        int(r["movemap.free_cells"]) == (39 if r["sweep.movemap.cell_size"] == "0.6" else 64) for r in done
    )
    for r in done:
        per_robot = json.loads(r["divide.per_robot"])
        assert sum(p["cells"] for p in per_robot) == int(r["movemap.free_cells"])
        assert float(r["run.seconds.divide"]) > 0 and float(r["run.peak_mib.plan"]) > 10
        folder = out / "jobs" / r["job"]
        for name in ("movemap.json", "division.json", "plan.json", "trajectory.json", "trajectory.mcap",
                     "division.png", "plan.png", "result.json"):  # fmt: skip
            assert (folder / name).is_file(), name
        from covcli.artefacts import content_hash, load_artefact

        assert content_hash(load_artefact(folder / "plan.json", "covcli.plan")) == r["hashes.plan"]
    lines = (out / "results.jsonl").read_text().splitlines()
    assert [json.loads(x)["job"] for x in lines] == [r["job"] for r in rows]
    # the sweep's job list says what each job is
    assert len(json.loads((out / "sweep.json").read_text())["jobs"]) == 32

    second = run_cli("batch", sweep, "-o", out, "--cache-dir", tmp_path / "cache", "--pictures")
    assert "0 run now, 32 done before, 16 failed" in second.stderr
    assert _table(out / "results.csv") == rows
    retry = run_cli("batch", sweep, "-o", out, "--cache-dir", tmp_path / "cache", "--retry-failed", "-q")
    assert retry.exit_code == 1 and retry.stderr.count("\n") == 1


def test_results_do_not_depend_on_workers_or_executor(run_cli, tmp_path):
    pytest.importorskip("distributed", reason="the Dask executor is the optional extra covcli[dask]")
    sweep = _write(tmp_path, SMALL)
    tables = []
    for name, args in (
        ("one", ["-j", "1"]),
        ("two", ["-j", "2", "--no-cache"]),
        ("dask", ["--executor", "dask", "-j", "2", "--no-cache"]),
    ):
        result = run_cli("batch", sweep, "-o", tmp_path / name, "--cache-dir", tmp_path / "cache", *args)
        assert result.exit_code == 0, result.stderr
        assert "20 jobs, 20 run now" in result.stderr
        tables.append(_without_run_columns(tmp_path / name / "results.csv"))
    assert tables[0] == tables[1] == tables[2]
    workers = {r["run.worker"] for r in _table(tmp_path / "dask" / "results.csv")}
    assert len(workers) == 2  # two Dask worker processes shared the jobs
    assert (tmp_path / "one" / "results.jsonl").read_text().count("\n") == 20


def test_dask_executor_against_an_existing_local_cluster(tmp_path):
    distributed = pytest.importorskip(
        "distributed", reason="the Dask executor is the optional extra covcli[dask]"
    )
    from covcli.batch import run_sweep

    sweep = _write(tmp_path, SMALL.replace("seed: [4, 5]", "seed: [4]"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        dask = run_sweep(sweep, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address)
    local = run_sweep(sweep, tmp_path / "local", jobs=1)
    assert dask.computed == local.computed == 16 and dask.failed == 0
    assert _without_run_columns(tmp_path / "dask" / "results.csv") == _without_run_columns(
        tmp_path / "local" / "results.csv"
    )


def test_unreachable_scheduler_is_one_error_line(run_cli, tmp_path):
    pytest.importorskip("distributed", reason="the Dask executor is the optional extra covcli[dask]")
    sweep = _write(tmp_path, SMALL)
    result = run_cli(
        "batch", sweep, "-o", tmp_path / "r", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9"
    )
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines()[-1].startswith("covcli: error: cannot reach the Dask scheduler")


def test_killed_sweep_resumes_with_the_unfinished_jobs_only(tmp_path):
    sweep = _write(tmp_path, SMALL)
    out = tmp_path / "results"
    env = {**os.environ, "COVCLI_CACHE": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "covcli", "batch", str(sweep), "-o", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while len(list(out.glob("jobs/*/result.json"))) < 5:
        assert proc.poll() is None and time.monotonic() < deadline, "the sweep ended before it was killed"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("jobs/*/result.json")}
    assert 5 <= len(finished) < 20
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"20 jobs, {20 - len(finished)} run now, {len(finished)} done before, 0 failed" in again.stderr
    for name, mtime in finished.items():  # the finished jobs were not run again
        assert (out / "jobs" / name / "result.json").stat().st_mtime_ns == mtime
    ran = [line.split(":")[0].strip() for line in again.stderr.splitlines() if line.startswith("  ")]
    assert len(ran) == 20 - len(finished) and not set(ran) & set(finished)
    fresh = tmp_path / "fresh"
    subprocess.run([*cmd[:-1], str(fresh)], env=env, check=True, capture_output=True, timeout=300)
    assert _without_run_columns(out / "results.csv") == _without_run_columns(fresh / "results.csv")


def test_dry_run_lists_the_jobs(run_cli, tmp_path):
    sweep = _write(tmp_path, SMALL)
    result = run_cli("batch", sweep, "-o", tmp_path / "r", "--dry-run")
    assert result.exit_code == 0
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 20 and lines[0].split("\t")[3] == "good"
    assert not (tmp_path / "r").exists()


def test_csv_flattening():
    from covcli.batch import flatten, results_csv_text

    rows = [
        {"index": 0, "job": "a", "status": "done", "plan": {"overlap": 0.5, "per_robot": [{"r": 1}]},
         "run": {"seconds": {"plan": 1.0}}, "flag": True},
        {"index": 1, "job": "b", "status": "failed", "error": "boom, bang", "run": {}},
    ]  # fmt: skip
    assert flatten(rows[0])["plan.per_robot"] == '[{"r":1}]'
    text = results_csv_text(rows)
    table = list(csv.DictReader(io.StringIO(text)))
    assert list(table[0]) == ["index", "job", "status", "error", "plan.overlap", "plan.per_robot", "flag",
                              "run.seconds.plan"]  # fmt: skip
    assert table[0]["flag"] == "true" and table[1]["error"] == "boom, bang" and table[1]["plan.overlap"] == ""


def test_cached_runs_report_the_compute_time_and_memory(tmp_path):
    from covcli.pipeline import merge_params, run

    params = merge_params({"movemap": {"cell_size": 0.5}, "trajectory": {"dt": 0.1}}, {})
    first = run(
        ARENA, tmp_path / "a", start_set="good", params=params, cache_dir=tmp_path / "c", pictures=False
    )
    second = run(
        ARENA, tmp_path / "b", start_set="good", params=params, cache_dir=tmp_path / "c", pictures=False
    )
    assert not any(first.cached.values()) and all(second.cached.values())
    assert second.compute_seconds == first.compute_seconds
    assert second.peak_bytes == first.peak_bytes and first.peak_bytes["divide"] > 20 * 2**20


def test_the_readme_sweep_and_the_experiment_sweeps_are_valid(tmp_path):
    from covcli.batch import expand, load_sweep

    from .conftest import ROOT

    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Sweeps", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    sweep = _write(tmp_path, block.replace("maps/jetbot-arena.yaml", str(ARENA)))
    assert len(expand(load_sweep(sweep), tmp_path)) == 24
    counts = {}
    for path in sorted((ROOT / "experiments" / "sweeps").glob("*.yaml")):
        counts[path.stem] = len(expand(load_sweep(path), path.parent))
    assert counts == {
        "cell_size": 4,
        "heuristics": 10,
        "initial_positions": 7,
        "robots": 6,
        "weights": 6,
        "team": 60,
    }


def test_an_edited_sweep_reuses_its_jobs_under_the_new_names(tmp_path):
    from covcli.batch import run_sweep

    text = (
        f"maps: [{ARENA}]\nstarts: [{{set: good}}]\ncell_sizes: [0.6]\nparams: {{trajectory: {{dt: 0.5}}}}\n"
    )
    first = _write(tmp_path, text + "sweep: {plan: {weights: [[0.1], [0.5]]}}\n")
    run_sweep(first, tmp_path / "r", cache_dir=tmp_path / "c")
    edited = _write(tmp_path, text.replace("{set: good}", "{set: good, name: fair}")
                    + "sweep: {plan: {weights: [[0.5], [0.1], [1.0]]}}\n", "edited.yaml")  # fmt: skip
    result = run_sweep(edited, tmp_path / "r", cache_dir=tmp_path / "c")
    assert (result.already_done, result.computed) == (2, 1)
    rows = _table(tmp_path / "r" / "results.csv")
    assert [r["sweep.plan.weights"] for r in rows] == ["[0.5]", "[0.1]", "[1.0]"]
    assert [r["index"] for r in rows] == ["0", "1", "2"] and {r["starts_label"] for r in rows} == {"fair"}


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_keeps_the_finished_jobs_and_exits_130(tmp_path, workers):
    sweep = _write(tmp_path, SMALL)
    out = tmp_path / "results"
    env = {**os.environ, "COVCLI_CACHE": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-m", "covcli", "batch", str(sweep), "-o", str(out), "-j", workers],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while len(list(out.glob("jobs/*/result.json"))) < 3:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "covcli: interrupted"
    done = len(list(out.glob("jobs/*/result.json")))
    assert 3 <= done < 20
    assert len(_table(out / "results.csv")) == done  # the tables hold every finished job


def test_progress_bar_on_a_terminal_and_lines_otherwise(monkeypatch):
    from covcli.cli import _SweepProgress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    row = {"job": "arena-good-abc", "status": "failed", "error": "start 0 is on a blocked cell"}
    info = {"done": 3, "failed": 1, "total": 12, "row": row, "seconds_left": 75.0}
    screen = Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    bar = _SweepProgress(quiet=False)
    bar(info)
    bar.close()
    drawn = screen.getvalue()  # a rich bar: done/total, the failures so far, and the failed job's line
    assert "3/12" in drawn and "jobs (1 failed)" in drawn and "━" in drawn
    assert "arena-good-abc: FAILED: start 0 is on a blocked cell" in drawn
    piped = io.StringIO()
    monkeypatch.setattr(sys, "stderr", piped)
    _SweepProgress(quiet=False)(info)
    assert piped.getvalue() == (
        "  arena-good-abc: FAILED: start 0 is on a blocked cell (3/12 jobs, 1 failed, about 1 min 15 s left)\n"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (SMALL.replace("[0.6, 0.5]", "[0.6, true]"), "cell_sizes.1: Input should be a valid number"),
        (SMALL.replace("[0.6, 0.5]", "[0.6, '0.5']"), "cell_sizes.1: Input should be a valid number"),
        (SMALL.replace("random: 3", "random: true"), "starts.2.random: Input should be a valid integer"),
        (SMALL + "pictures: 'yes'\n", "pictures: Input should be a valid boolean"),
        (SMALL + "cell_sizes: [0.3]\n", "line 15: the key 'cell_sizes' is given twice"),
        (SMALL + "  divide: {ignore_unreachable: [maybe]}\n", "ignore_unreachable must be true or false"),
        (
            SMALL.replace("{dt: 0.1}", "{dt: 0.1}\n  divide: {shares: [1, .inf, 1]}"),
            "shares must be a list of positive",
        ),
    ],
)
def test_wrong_types_are_refused_not_converted(run_cli, tmp_path, text, message):
    sweep = _write(tmp_path, text)
    result = run_cli("batch", sweep, "-o", tmp_path / "r", "--dry-run")
    assert result.exit_code == 1 and message in result.stderr, result.stderr
    assert result.stderr.count("\n") == 1


def test_bad_output_and_cache_folders_and_options(run_cli, tmp_path):
    sweep = _write(tmp_path, SMALL)
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args, message in (
        (["-o", afile / "sub"], "cannot make the results folder"),
        (["-o", afile], "exists and is not a folder"),
        (["-o", tmp_path / "r", "--cache-dir", afile], "exists and is not a folder"),
        (["-o", tmp_path / "r", "--dry-run", "--jobs", "0"], "--jobs must be >= 1"),
        (["-o", tmp_path / "r", "--dry-run", "--executor", "ray"], "'ray' is not one of 'local', 'dask'"),
    ):
        result = run_cli("batch", sweep, *args)
        assert result.exit_code == (2 if "is not one of" in message else 1) and message in result.stderr, (
            args, result.stderr)  # fmt: skip
        assert result.stderr.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_resumed_tables_equal_fresh_ones_and_requested_files_appear(tmp_path):
    from covcli.batch import run_sweep

    sweep = _write(tmp_path, SMALL.replace("seed: [4, 5]", "seed: [4]"))
    run_sweep(sweep, tmp_path / "fresh", cache_dir=tmp_path / "c")
    part = run_sweep(sweep, tmp_path / "part", cache_dir=tmp_path / "c", artefacts=False)
    assert part.computed == 16
    for folder in list((tmp_path / "part" / "jobs").iterdir())[::3]:  # forget some jobs
        (folder / "result.json").unlink()
    again = run_sweep(sweep, tmp_path / "part", cache_dir=tmp_path / "c", pictures=True)
    assert again.computed == 16 and again.already_done == 0  # every job lacked its files
    assert (tmp_path / "part" / "results.csv").read_text().splitlines()[0] == (
        tmp_path / "fresh" / "results.csv"
    ).read_text().splitlines()[0]  # the same columns in the same order
    assert _without_run_columns(tmp_path / "part" / "results.csv") == _without_run_columns(
        tmp_path / "fresh" / "results.csv"
    )
    for folder in (tmp_path / "part" / "jobs").iterdir():
        assert (folder / "plan.png").is_file() and (folder / "trajectory.mcap").is_file()
    third = run_sweep(sweep, tmp_path / "part", cache_dir=tmp_path / "c")
    assert (
        third.computed == 0
        and (tmp_path / "part" / "results.csv").read_text().splitlines()[0]
        == (tmp_path / "fresh" / "results.csv").read_text().splitlines()[0]
    )


def test_a_renamed_job_gets_its_new_id_in_the_tables(tmp_path):
    from covcli.batch import run_sweep

    text = f"maps: [{ARENA}]\nstarts: [{{name: two, poses: [[-2.1, -1, 90], [2.6, -1.2, 180]]}}]\ncell_sizes: [0.6]\n"
    run_sweep(_write(tmp_path, text), tmp_path / "r", cache_dir=tmp_path / "c")
    result = run_sweep(
        _write(tmp_path, text.replace("name: two", "name: pair")), tmp_path / "r", cache_dir=tmp_path / "c"
    )
    assert result.already_done == 1
    (row,) = _table(tmp_path / "r" / "results.csv")
    assert row["job"].startswith("jetbot-arena-pair-") and (tmp_path / "r" / "jobs" / row["job"]).is_dir()
    assert [p.name for p in (tmp_path / "r" / "jobs").iterdir()] == [row["job"]]


def test_a_dead_worker_fails_only_its_own_job(tmp_path):
    """A job that kills its worker process (as the kernel's OOM killer would) is recorded as
    failed; the other jobs the broken pool held run again and succeed."""
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "sitecustomize.py").write_text(
        "import os\n"
        "if os.environ.get('COVCLI_TEST_KILL'):\n"
        "    import covcli.pipeline as p\n"
        "    real = p.run\n"
        "    def run(*a, **k):\n"
        "        if k['params']['movemap']['cell_size'] == 0.6 and k.get('start_set') == 'bad':\n"
        "            os._exit(9)\n"
        "        return real(*a, **k)\n"
        "    p.run = run\n"
    )
    sweep = _write(tmp_path, SMALL)
    env = {
        **os.environ,
        "COVCLI_TEST_KILL": "1",
        "PYTHONPATH": str(shim),
        "COVCLI_CACHE": str(tmp_path / "c"),
    }
    proc = subprocess.run([sys.executable, "-m", "covcli", "batch", str(sweep), "-o", str(tmp_path / "r"), "-j", "2"],
                          env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 1
    rows = _table(tmp_path / "r" / "results.csv")
    failed = [(r["starts_label"], r["sweep.movemap.cell_size"]) for r in rows if r["status"] == "failed"]
    assert failed == [("bad", "0.6"), ("bad", "0.6")]  # the two weights of that one run
    assert all("worker process died" in r["error"] for r in rows if r["status"] == "failed")
    assert sum(r["status"] == "done" for r in rows) == 18
