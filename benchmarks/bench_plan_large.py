"""Coverage paths on regions too large for one distance matrix: greedy against improved.

Regions above covcli.plan.improve.MAX_CELLS cells are improved on distances found on demand
(covcli.plan.improve._sparse_oracle), in rounds of the local search (one round above
ONE_ROUND_CELLS: covcli.plan.improve._rounds), starting from the best of one greedy candidate per
heuristic (covcli.plan._candidates_per_robot). This benchmark puts that beside the
report's greedy planner (all 55 candidates, the reference), in one process, per region:

- generated maps with 10 % random obstacles (whole map as one robot's region, 80^2 to 330^2
  cells), rooms with doors and a maze with 2-cell corridors (benchmarks/generated_maps.py);
- den520d of ../shared/maps (when present) as one region, and split among 4 robots;
- the 1024 x 1024 map with 10 % obstacles split among 4 robots (bench_pipeline.py's largest case;
  skipped with ``--quick``).

Per case: cells, then for greedy and improved the team's length (m, cells are 1 m), revisits,
turns, mission time (0.1 m/s, 90 deg/s: the trajectory stage's defaults) and the seconds of the
whole ``plan`` call; then the ratios improved / greedy. Summary: median and worst of the length
and mission-time ratios, and the worst seconds.

Run: ``.venv/bin/python benchmarks/bench_plan_large.py [--quick]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
SHARED = ROOT.parent / "shared" / "maps"


def cases(quick: bool):
    import generated_maps as gm

    from covcli.maps import load_map
    from covcli.movemap import movement_map

    for n in (80, 160, 330):
        yield f"random-{n}-10%", gm.movemap_of(gm.random_obstacles(n, 0.1, 0), f"random-{n}"), 1
    yield "rooms-160", gm.movemap_of(gm.rooms(160, 9, 0), "rooms-160"), 1
    yield "maze-160", gm.movemap_of(gm.maze(160, 2, 0), "maze-160"), 1
    if SHARED.exists():
        den = movement_map(load_map(SHARED / "movingai" / "den520d.map"), cell_size=1.0, robot_radius=0.25)
        yield "den520d", den, 1
        yield "den520d", den, 4
    if not quick:
        yield "random-1024-10%", gm.movemap_of(gm.random_obstacles(1024, 0.1, 0), "random-1024"), 4


def main() -> None:
    from covcli import _jit
    from covcli.divide import divide, random_starts
    from covcli.divide.darp import DarpParams
    from covcli.plan import plan
    from covcli.plan.improve import MAX_CELLS, ONE_ROUND_CELLS

    _jit.expect(10**12)  # compiled kernels from the start: this is about large regions
    quick = "--quick" in sys.argv
    rows = []
    header = (f"{'case':<22} {'cells':>8} | {'greedy: length':>14} {'revisits':>8} {'turns':>7} {'time s':>8} {'secs':>6} | "
              f"{'improved: length':>16} {'revisits':>8} {'turns':>7} {'time s':>8} {'secs':>6} | length x  time x")  # fmt: skip
    print(
        f"regions above {MAX_CELLS} cells are improved on distances on demand, above {ONE_ROUND_CELLS} in one round"
    )
    print(header)
    for name, mm, k in cases(quick):
        params = DarpParams(max_iter=100, second_run_iter=50, final_iter=100)
        division = divide(mm, random_starts(mm, k, 1), params=params, ignore_unreachable=True)
        result = {}
        for planner in ("greedy", "improved"):
            t0 = time.perf_counter()
            p = plan(division, planner=planner)
            secs = time.perf_counter() - t0
            length = sum(r.metrics.length_m for r in p.robots)
            mission = max(r.metrics.length_m / 0.1 + r.metrics.turning_deg / 90.0 for r in p.robots)
            revisits = sum(r.metrics.revisits for r in p.robots)
            turns = sum(r.metrics.turns for r in p.robots)
            result[planner] = (length, revisits, turns, mission, secs)
        g, i = result["greedy"], result["improved"]
        row = (f"{name + (f' k={k}' if k > 1 else ''):<22} {sum(r.cells for r in division.robots):8d} | "
               f"{g[0]:14.0f} {g[1]:8d} {g[2]:7d} {g[3]:8.0f} {g[4]:6.1f} | {i[0]:16.0f} {i[1]:8d} {i[2]:7d} "
               f"{i[3]:8.0f} {i[4]:6.1f} | {i[0] / g[0]:8.3f} {i[3] / g[3]:7.3f}")  # fmt: skip
        print(row, flush=True)
        rows.append((i[0] / g[0], i[3] / g[3], i[4]))

    def median(values):
        values = sorted(values)
        return values[len(values) // 2]

    lengths, times, secs = zip(*rows)
    print(f"{len(rows)} cases: length improved / greedy median {median(lengths):.3f} (worst {max(lengths):.3f}); "
          f"makespan improved / greedy median {median(times):.3f} (worst {max(times):.3f}); "
          f"improved plan seconds worst {max(secs):.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
