"""Regression: every golden scenario regenerated and compared with its committed artefacts by
``covcli diff`` (``make golden`` updates them deliberately; see tests/golden_scenarios.py)."""

from __future__ import annotations

import pytest

from .golden_scenarios import ARTEFACTS, GOLDEN, SCENARIOS, generate


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_scenario_matches_its_golden_artefacts(run_cli, tmp_path, name):
    fresh = generate(name, tmp_path)
    for path in fresh:
        golden = GOLDEN / name / path.name
        assert golden.is_file(), f"{golden} is missing: run `make golden` and commit it"
        result = run_cli("diff", golden, path)
        assert result.exit_code == 0, f"{name}/{path.name} differs from its golden copy:\n{result.stdout}"


def test_every_golden_folder_is_a_scenario():
    folders = {p.name for p in GOLDEN.iterdir() if p.is_dir()}
    assert folders == set(SCENARIOS)
    for name in folders:
        assert sorted(p.name for p in (GOLDEN / name).iterdir()) == sorted(ARTEFACTS)


def test_diff_notices_a_changed_plan(run_cli, tmp_path):
    """The comparison is not vacuous: a planner option change shows up as a difference."""
    from covcli.pipeline import merge_params, run

    from .golden_scenarios import ROOT

    run(ROOT / "maps/jetbot-arena.yaml", tmp_path, start_set="good", cache_dir=None, pictures=False,
        params=merge_params({"movemap": {"cell_size": 0.5}, "plan": {"planner": "greedy", "weights": [1.5]}, "trajectory": {"dt": 0.5}}, {}))  # fmt: skip
    result = run_cli("diff", GOLDEN / "arena-0.5-good" / "plan.json", tmp_path / "plan.json")
    assert result.exit_code == 1 and "paths changed" in result.stdout
    same = run_cli("diff", GOLDEN / "arena-0.5-good" / "division.json", tmp_path / "division.json")
    assert same.exit_code == 0
