"""Small scenarios whose artefacts are committed under tests/golden/<name>/ as regression anchors.

``tests/test_golden.py`` regenerates every scenario and compares each artefact with the committed
one through ``covcli diff``; a change in any stage's result fails it with the diff's summary.
When a change is deliberate, ``make golden`` (``python -m tests.golden_scenarios``) rewrites them,
and the commit shows what moved.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden"
ARTEFACTS = ("movemap.json", "division.json", "plan.json", "trajectory.json")

#: name -> (map, start set or poses, run config). Trajectory steps are coarse to keep files small.
SCENARIOS: dict[str, tuple[str, dict, dict]] = {
    "arena-0.5-good": ("maps/jetbot-arena.yaml", {"start_set": "good"},
                       {"movemap": {"cell_size": 0.5}, "trajectory": {"dt": 0.5}}),
    "arena-0.6-blocking": ("maps/jetbot-arena.yaml", {"start_set": "all-middle-down"},
                           {"movemap": {"cell_size": 0.6}, "trajectory": {"dt": 0.5}}),
    "arena-0.4-stc": ("maps/jetbot-arena.yaml", {"start_set": "good"},
                      {"movemap": {"cell_size": 0.4}, "plan": {"planner": "stc"}, "trajectory": {"dt": 0.5}}),
    "office-shares": ("maps/office.yaml", {"starts": [[0.45, 1.35, 90], [8.55, 5.55, 180]]},
                      {"divide": {"shares": [0.6, 0.4]}, "trajectory": {"dt": 0.5, "max_turn_rate": 90}}),
    "maze-three-smooth": ("maps/maze.yaml", {"start_set": "three"},
                          {"plan": {"heuristics": ["vertical", "horizontal"]},
                           "trajectory": {"dt": 0.5, "smooth": 0.1, "max_turn_rate": 90}}),
}  # fmt: skip


def generate(name: str, out: Path) -> list[Path]:
    """Run one scenario (no cache) into ``out``; returns the artefact paths."""
    from covcli.pipeline import merge_params, run

    map_file, start, config = SCENARIOS[name]
    run(ROOT / map_file, out, params=merge_params(config, {}), cache_dir=None, pictures=False, **start)
    return [out / a for a in ARTEFACTS]


def update() -> None:
    """Rewrite every scenario's golden artefacts (``make golden``)."""
    import shutil
    import tempfile

    for name in SCENARIOS:
        with tempfile.TemporaryDirectory() as tmp:
            paths = generate(name, Path(tmp))
            folder = GOLDEN / name
            folder.mkdir(parents=True, exist_ok=True)
            for p in paths:
                shutil.copyfile(p, folder / p.name)
        print(f"{GOLDEN / name}: {', '.join(ARTEFACTS)}", file=sys.stderr)


if __name__ == "__main__":
    update()
