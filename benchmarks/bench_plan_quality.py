"""Coverage path quality against a near-optimal reference: LKH-3 (through ``elkai``) per region.

Regions of 50 to 1,000 cells: each robot's region of divisions of every map in ``../shared/maps``
(Moving AI and LS-MCPP at 1 m cells, radius 0.25 m; the ROS map at radius 0.2 m) and of the arena
at 0.1/0.2/0.4 m, among 1, 2, 4 and 8 robots at random joined cells (seed 1).

Reference: the open path from the robot's start cell through every cell of the region that LKH-3
finds on the region's shortest-path metric closure (the exact all-pairs distances of
covcli.plan.improve, diagonal sqrt 2; a dummy city joined to the start at 0 and to every other
city at one large constant makes the tour an open path from the start), expanded back to moves
by shortest paths. Per region: cells; length (cells), turns, eq. 4.3 action cost and mission
time (the trajectory stage's robot: 0.1 m/s, turning in place at 90 degrees/s; what the improved
planner optimises, while LKH optimises length alone) of greedy (``--planner greedy``), improved
(``--planner improved``) and LKH; seconds of each. Summary: median and worst of length / LKH
for greedy and improved, and of LKH / (cells - 1); the same for action cost and mission time;
the regions where improved is more than 5 % longer than LKH, and its mission time there.

``elkai`` is a development dependency (``pip install -e '.[dev]'``). Run:
``.venv/bin/python benchmarks/bench_plan_quality.py [--max-regions N]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plan_regions import map_specs, spread  # noqa: E402  (benchmarks/ is not a package)

SIZES = (50, 1000)
#: LKH runs per region (elkai's default is 10; one run is already within a fraction of a percent here)
RUNS = 1


def lkh_path(dist: np.ndarray, start: int) -> np.ndarray:
    """LKH-3's open path from ``start`` through every city of the (symmetric) distance matrix."""
    import elkai

    n = dist.shape[0]
    scale = 1000.0
    big = int(scale * float(dist.max()) * 4 + 1)
    m = np.zeros((n + 1, n + 1), dtype=np.int64)
    m[:n, :n] = np.rint(dist * scale).astype(np.int64)
    m[n, :n] = big
    m[:n, n] = big
    m[n, start] = m[start, n] = 0
    tour = elkai.DistanceMatrix(m.tolist()).solve_tsp(runs=RUNS)
    tour = tour[:-1]  # a closed tour: the first city again at the end
    k = tour.index(n)
    cycle = tour[k + 1 :] + tour[:k]  # from the city after the dummy round to the one before it
    if cycle[0] != start:
        cycle = cycle[::-1]
    return np.array(cycle, dtype=np.int64)


def main() -> None:
    from covcli.divide import divide, random_starts
    from covcli.maps import load_map
    from covcli.movemap import movement_map
    from covcli.plan import improve as I
    from covcli.plan import plan
    from covcli.plan.metrics import mission_time, path_metrics

    speed, turn_rate = 0.1, 90.0  # covcli.plan.plan's defaults, the trajectory stage's robot

    limit = int(sys.argv[sys.argv.index("--max-regions") + 1]) if "--max-regions" in sys.argv else 10**9
    rows = []
    print(f"{'region':40} {'cells':>5} | {'greedy':>7} {'improved':>8} {'LKH':>7} | {'turns g/i/L':>13} | "
          f"{'action g/i/L':>20} | {'mission s g/i/L':>20} | {'s g':>5} {'s i':>5} {'s L':>5}")  # fmt: skip
    for name, path, cell, radius in map_specs((0.1, 0.2, 0.4)):
        mm = movement_map(load_map(path), cell_size=cell, robot_radius=radius)
        for k in (1, 2, 4, 8):
            if len(rows) >= limit:
                break
            try:
                d = divide(mm, random_starts(mm, k, 1), ignore_unreachable=True)
            except Exception:  # noqa: BLE001 - a map too small for k robots
                continue
            if not any(SIZES[0] <= r.cells <= SIZES[1] for r in d.robots):
                continue
            t0 = time.perf_counter()
            greedy = plan(d, planner="greedy")
            t1 = time.perf_counter()
            improved = plan(d, planner="improved")
            t2 = time.perf_counter()
            a = np.array(d.assignment)
            nx = a.shape[1]
            moves = np.array(d.moves, dtype=np.uint8).ravel()
            for g, i, robot in zip(greedy.robots, improved.robots, d.robots):
                if not SIZES[0] <= robot.cells <= SIZES[1] or len(rows) >= limit:
                    continue
                region = (a == robot.index).ravel()
                cells = np.flatnonzero(region).astype(np.int64)
                local = np.full(region.size, -1, dtype=np.int64)
                local[cells] = np.arange(len(cells))
                t3 = time.perf_counter()
                dist = I._region_distances(cells, local, moves, nx, I._DX, I._DY, I._LEN)
                start = int(local[robot.cell[1] * nx + robot.cell[0]])
                order = lkh_path(dist, start)
                ref = I._expand(order, cells, local, moves, nx, dist)
                t4 = time.perf_counter()
                step = d.grid.cell_size
                lm = path_metrics(ref, nx, 1.0, robot.pose[2])
                lkh_time = mission_time({"length_m": lm["length_m"] * step, "turning_deg": lm["turning_deg"]}, speed,
                                        turn_rate)  # fmt: skip
                times = tuple(mission_time(m.metrics.model_dump(), speed, turn_rate) for m in (g, i)) + (
                    lkh_time,
                )
                row = {"region": f"{name}, {k} robots, robot {robot.index}", "cells": robot.cells,
                       "g": g.metrics.length_m / step, "i": i.metrics.length_m / step, "L": lm["length_m"],
                       "turns": (g.metrics.turns, i.metrics.turns, lm["turns"]),
                       "action": (g.metrics.action_cost, i.metrics.action_cost, lm["action_cost"]), "time": times,
                       "s": ((t1 - t0) / len(d.robots), (t2 - t1) / len(d.robots), t4 - t3)}  # fmt: skip
                rows.append(row)
                t, ac, s = row["turns"], row["action"], row["s"]
                print(f"{row['region']:40} {row['cells']:5d} | {row['g']:7.1f} {row['i']:8.1f} {row['L']:7.1f} | "
                      f"{t[0]:4d}/{t[1]:4d}/{t[2]:4d} | {ac[0]:6.0f}/{ac[1]:6.0f}/{ac[2]:6.0f} | "
                      f"{times[0]:6.0f}/{times[1]:6.0f}/{times[2]:6.0f} | "
                      f"{s[0]:5.2f} {s[1]:5.2f} {s[2]:5.2f}", flush=True)  # fmt: skip

    print()
    print(f"{len(rows)} regions of {SIZES[0]}-{SIZES[1]} cells")
    print("length / LKH: greedy " + spread([r["g"] / r["L"] for r in rows])
          + "; improved " + spread([r["i"] / r["L"] for r in rows]))  # fmt: skip
    print("LKH length / (cells - 1): " + spread([r["L"] / max(r["cells"] - 1, 1) for r in rows]))
    print("action cost / LKH's: greedy " + spread([r["action"][0] / r["action"][2] for r in rows])
          + "; improved " + spread([r["action"][1] / r["action"][2] for r in rows]))  # fmt: skip
    print("mission time / LKH's: greedy " + spread([r["time"][0] / r["time"][2] for r in rows])
          + "; improved " + spread([r["time"][1] / r["time"][2] for r in rows]))  # fmt: skip
    long = [r for r in rows if r["i"] > 1.05 * r["L"]]
    print(f"improved more than 5 % longer than LKH: {len(long)} regions"
          + (f"; its mission time there / LKH's: {spread([r['time'][1] / r['time'][2] for r in long])}" if long else ""))  # fmt: skip


if __name__ == "__main__":
    main()
