"""Coverage paths: the report's greedy planner against covcli's improved one, region by region.

Regions: every map of ``../shared/maps`` (Moving AI and LS-MCPP at 1 m cells, radius 0.25 m; the
ROS map at radius 0.2 m) and the JetBot arena at 0.1 m and 0.2 m, divided among 1, 2 and 4 robots
at seeded random joined cells (``--ignore-unreachable``); each robot's region is one case (the
largest regions of these maps have about 90,000 cells; benchmarks/bench_plan_large.py measures
larger ones). Regions above MAX_CELLS get their distances on demand; the summary gives them again
on their own.

Per region: cells, then for the greedy plan (``--planner greedy``, the report's rule over its 55
candidates) and the improved one (``--planner improved``): path length in cells, revisits, turns,
eq. 4.3's action cost, seconds (both planners' whole ``plan`` call for the division, shared by
its regions); and the ratio of each length to the lower bound (cells - 1 moves). Summary: median
and worst of improved / greedy for length, turns and action cost, and of length / lower bound
for both. No LKH reference yet (issue 14 asks for one).

Run: ``.venv/bin/python benchmarks/bench_plan_improve.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plan_regions import map_specs, spread  # noqa: E402  (benchmarks/ is not a package)


def main() -> None:
    from covcli.divide import divide, random_starts
    from covcli.maps import load_map
    from covcli.movemap import movement_map
    from covcli.plan import plan
    from covcli.plan.improve import MAX_CELLS

    rows = []
    header = (f"{'region':34} {'cells':>6} | {'greedy len':>10} {'rev':>5} {'turns':>5} {'action':>8} | "
              f"{'improved len':>12} {'rev':>5} {'turns':>5} {'action':>8} | {'len/LB g':>8} {'i':>6} | {'s g':>5} {'s i':>5}")  # fmt: skip
    print(header)
    for name, path, cell, radius in map_specs((0.1, 0.2)):
        mm = movement_map(load_map(path), cell_size=cell, robot_radius=radius)
        for k in (1, 2, 4):
            starts = random_starts(mm, k, 1)
            d = divide(mm, starts, ignore_unreachable=True)
            t0 = time.perf_counter()
            greedy = plan(d, planner="greedy")
            t1 = time.perf_counter()
            improved = plan(d, planner="improved")
            t2 = time.perf_counter()
            for g, i in zip(greedy.robots, improved.robots):
                cells = g.region_cells
                step = d.grid.cell_size
                gl, il = g.metrics.length_m / step, i.metrics.length_m / step
                lb = max(cells - 1, 1)
                row = {"region": f"{name}, {k} robots, robot {g.index}", "cells": cells, "g": g.metrics, "i": i.metrics,
                       "gl": gl, "il": il, "lb": lb, "sg": t1 - t0, "si": t2 - t1}  # fmt: skip
                rows.append(row)
                print(f"{row['region']:34} {cells:6d} | {gl:10.1f} {g.metrics.revisits:5d} {g.metrics.turns:5d} "
                      f"{g.metrics.action_cost:8.1f} | {il:12.1f} {i.metrics.revisits:5d} {i.metrics.turns:5d} "
                      f"{i.metrics.action_cost:8.1f} | {gl / lb:8.3f} {il / lb:6.3f} | {t1 - t0:5.2f} {t2 - t1:5.2f}", flush=True)  # fmt: skip

    print()
    large = [r for r in rows if r["cells"] > MAX_CELLS]
    print(f"{len(rows)} regions ({len(large)} above {MAX_CELLS} cells)")
    for label, group in (("", rows), (f"above {MAX_CELLS} cells: ", large)):
        if not group:
            continue
        print(label + "improved / greedy: length " + spread([r["il"] / r["gl"] for r in group])
              + "; turns " + spread([r["i"].turns / max(r["g"].turns, 1) for r in group])
              + "; action cost " + spread([r["i"].action_cost / r["g"].action_cost for r in group]))  # fmt: skip
        print(label + "length / lower bound (cells - 1): greedy " + spread([r["gl"] / r["lb"] for r in group])
              + "; improved " + spread([r["il"] / r["lb"] for r in group]))  # fmt: skip
    print("regions where improved is longer than greedy: "
          f"{sum(r['il'] > r['gl'] + 1e-9 for r in rows)}; with more turns: {sum(r['i'].turns > r['g'].turns for r in rows)}")  # fmt: skip


if __name__ == "__main__":
    main()
