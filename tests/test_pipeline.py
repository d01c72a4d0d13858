"""`covcli run`: caching, partial recomputation, byte-identical outputs, configs; diff and inspect."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .conftest import ARENA


def _run(run_cli, out, cache, *extra):
    result = run_cli("run", ARENA, "--start-set", "good", "-o", out, "--cell-size", "0.5",
                     "--cache-dir", cache, "--dt", "0.1", *extra)  # fmt: skip
    assert result.exit_code == 0, result.stderr
    return result.stderr


def test_cache_hits_partial_reruns_and_identical_outputs(run_cli, tmp_path):
    cache = tmp_path / "cache"
    first = _run(run_cli, tmp_path / "a", cache)
    assert "0 of 7 steps from the cache" in first
    second = _run(run_cli, tmp_path / "b", cache)
    assert "7 of 7 steps from the cache" in second and "computed" not in second
    third = _run(run_cli, tmp_path / "c", cache, "--weights", "0.5")
    for step in ("movemap: cached", "divide: cached", "division.png: cached"):
        assert step in third
    for step in ("plan: computed", "trajectory: computed", "mcap: computed", "plan.png: computed"):
        assert step in third
    fresh = _run(run_cli, tmp_path / "d", cache, "--no-cache")
    assert "0 of 7" in fresh
    for name in (
        "movemap.json",
        "division.json",
        "plan.json",
        "trajectory.json",
        "trajectory.mcap",
        "plan.png",
    ):
        assert (
            (tmp_path / "a" / name).read_bytes()
            == (tmp_path / "b" / name).read_bytes()
            == (tmp_path / "d" / name).read_bytes()
        ), name
    assert (tmp_path / "c" / "division.json").read_bytes() == (tmp_path / "a" / "division.json").read_bytes()
    assert (tmp_path / "c" / "plan.json").read_bytes() != (tmp_path / "a" / "plan.json").read_bytes()


def test_config_file_sets_stage_parameters(run_cli, tmp_path):
    config = tmp_path / "run.yaml"
    config.write_text("start_set: good\nmovemap: {cell_size: 0.5}\nplan: {heuristics: [vertical], weights: [1.0]}\n"
                      "trajectory: {dt: 0.1, max_turn_rate: 90}\n")  # fmt: skip
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "-o", out, "--config", config, "--no-cache", "--no-pictures")
    assert result.exit_code == 0, result.stderr
    p = json.loads((out / "plan.json").read_text())
    assert all(len(r["candidates"]) == 1 and r["heuristic"] == "vertical" for r in p["robots"])
    assert json.loads((out / "trajectory.json").read_text())["params"]["max_turn_rate"] == 90
    assert not (out / "plan.png").exists()
    config.write_text("plan: {zigzag: 1}\n")
    bad = run_cli("run", ARENA, "--start-set", "good", "-o", tmp_path / "x", "--config", config, "--no-cache")
    assert bad.exit_code == 1 and "unknown plan parameter(s) ['zigzag']" in bad.stderr
    bad = run_cli("run", ARENA, "-o", tmp_path / "x", "--no-cache")
    assert bad.exit_code == 1 and "exactly one of" in bad.stderr


def test_diff_and_inspect(run_cli, tmp_path):
    cache = tmp_path / "cache"
    _run(run_cli, tmp_path / "a", cache)
    _run(run_cli, tmp_path / "b", cache, "--seed", "5", "--update", "darp")
    same = run_cli("diff", tmp_path / "a" / "division.json", tmp_path / "a" / "division.json")
    assert same.exit_code == 0 and same.stdout.strip() == "identical"
    other = run_cli("diff", tmp_path / "a" / "division.json", tmp_path / "b" / "division.json", "--json")
    data = json.loads(other.stdout)
    assert (
        other.exit_code == 1 and data["differs"] and data["params"]["update"] == {"a": "offset", "b": "darp"}
    )
    kinds = run_cli("diff", tmp_path / "a" / "plan.json", tmp_path / "a" / "division.json")
    assert kinds.exit_code == 2 and "a covcli.plan artefact is needed" in kinds.stderr  # trouble, as cmp
    info = json.loads(run_cli("inspect", tmp_path / "a" / "plan.json").stdout)
    assert info["kind"] == "covcli.plan" and "division" in info["inputs"] and info["metrics"]["robots"] == 3
    mcap = json.loads(run_cli("inspect", tmp_path / "a" / "trajectory.mcap").stdout)
    assert mcap["topics"]["/map"]["schema"] == "foxglove.Grid" and "trajectory.json" in mcap["attachments"]
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"not an mcap file")
    bad = run_cli("inspect", broken)
    assert bad.exit_code == 1 and "not a readable MCAP file" in bad.stderr


def test_stages_chain_through_pipes(tmp_path):
    exe = f"{sys.executable} -m covcli"
    cmd = (f"{exe} movemap {ARENA} --cell-size 0.5 -o - -q | {exe} divide - --start-set good -o - -q | "
           f"{exe} plan - -o - -q --heuristics vertical | {exe} trajectory - -o {tmp_path / 't.json'} -q --dt 0.1")  # fmt: skip
    proc = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "t.json").read_text())["kind"] == "covcli.trajectory"


@pytest.mark.parametrize("where", ["-"])
def test_mcap_to_a_pipe_is_refused(run_cli, tmp_path, where):
    cache = tmp_path / "cache"
    _run(run_cli, tmp_path / "a", cache)
    result = run_cli("trajectory", tmp_path / "a" / "plan.json", "-o", tmp_path / "t.json", "--mcap", where)
    assert result.exit_code == 1 and "real, seekable file" in result.stderr


def test_a_damaged_cache_entry_is_recomputed(run_cli, tmp_path):
    cache = tmp_path / "cache"
    _run(run_cli, tmp_path / "a", cache)
    # damage the cached plan: find it by its content
    plan_text = (tmp_path / "a" / "plan.json").read_bytes()
    entry = next(p for p in cache.rglob("*.json") if p.read_bytes() == plan_text)
    entry.write_bytes(plan_text.replace(b'"covcli.plan"', b'"covcli.plam"'))
    log = _run(run_cli, tmp_path / "b", cache)
    assert "was damaged; recomputing" in log and "plan: computed" in log and "divide: cached" in log
    assert (tmp_path / "b" / "plan.json").read_bytes() == plan_text
    assert entry.read_bytes() == plan_text  # repaired in the cache too


def test_an_interrupted_run_leaves_no_half_written_file(run_cli, tmp_path, monkeypatch):
    import covcli.trajectory

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(covcli.trajectory, "trajectory", interrupted)
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--start-set", "good", "-o", out, "--cell-size", "0.5", "--no-cache")
    assert result.exit_code == 130 and "interrupted" in result.stderr
    assert not out.exists()  # nothing written: outputs go out only after every stage ran


def test_every_stage_parameter_reaches_run(run_cli, tmp_path):
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--start-set", "good", "-o", out, "--cell-size", "0.5", "--no-cache",
                     "--no-pictures", "--distance", "euclidean", "--connectivity", "euclidean", "--update", "darp",
                     "--no-repair", "--max-iter", "500", "--c", "0.2", "--random-level", "0.001", "--dt", "0.1",
                     "--smooth", "0.1", "--max-turn-rate", "120", "--clearance", "0.01")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    d = json.loads((out / "division.json").read_text())["params"]
    assert (d["distance"], d["connectivity"], d["update"], d["repair"], d["max_iter"], d["c"]) == (
        "euclidean", "euclidean", "darp", False, 500, 0.2)  # fmt: skip
    t = json.loads((out / "trajectory.json").read_text())["params"]
    assert t == {"clearance": 0.01, "dt": 0.1, "max_turn_rate": 120.0, "smooth": 0.1, "speed": 0.1}
