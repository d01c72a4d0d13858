"""Area-division speed and convergence: covcli's update against the report's, in the same process.

For each case the table gives, for the report's update (``--update darp --no-repair``, the
compounding eqs. 3.4/3.6 with A* distances and BFS connectivity) and for covcli's default
(``--update offset`` and covcli's steps after the iterations: repair, balance, restarts): iterations, wall time, time per iteration, the final
cell difference (max - min region size), whether the regions are connected, and the ratio of
the two wall times. A second table times the evaluation matrices: one A* search per robot per
cell (the report's code; plain Python, measured on a sample of cells and scaled) against one
Dijkstra search per robot (numba).

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_divide.py [--quick]``.
"""

from __future__ import annotations

import heapq
import math
import sys
import time
from pathlib import Path

import numpy as np

from covcli import CovcliError
from covcli.divide import divide
from covcli.divide.darp import DarpParams, _Problem
from covcli.grid import MOVE_DX, MOVE_DY, MOVE_LENGTH
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import movement_map

ROOT = Path(__file__).resolve().parent.parent


def random_map(n: int, seed: int = 0):
    """n x n cells, 10 % random obstacles (as in the DARP anchors), the largest component kept."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < 0.10
    model = MapModel(name=f"random-{n}", format="movingai", bounds=(0, 0, n, n),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    return movement_map(model, cell_size=1.0, robot_radius=0.25)


def random_starts(mm, robots: int, seed: int = 1):
    free = np.argwhere(np.array(mm.free) == 1)
    rng = np.random.default_rng(seed)
    g = mm.grid
    return [(g.xmin + (x + 0.5) * g.cell_size, g.ymin + (y + 0.5) * g.cell_size, 0.0)
            for y, x in free[rng.choice(len(free), robots, replace=False)]]  # fmt: skip


def run(mm, starts, params):
    """(iterations, seconds, max - min size, connected, Table 3.2 row); a run that ends without
    connected regions counts all its iterations and shows connected = no, row = -."""
    t0 = time.perf_counter()
    try:
        d = divide(mm, starts, params=params, ignore_unreachable=True)
    except CovcliError as exc:
        dt = time.perf_counter() - t0
        iterations = int(exc.args[0].split(" iterations")[0].split()[-1])
        return iterations, dt, -1, False, 0
    dt = time.perf_counter() - t0
    sizes = [r.cells for r in d.robots]
    return d.metrics.iterations, dt, max(sizes) - min(sizes), d.metrics.connected, d.metrics.ending.row


def astar(moves2d, start, goal):
    """One A* search over the legal moves (octile heuristic), as the report's code ran per cell."""
    ny, nx = moves2d.shape
    gy, gx = divmod(goal, nx)

    def h(v):
        y, x = divmod(v, nx)
        dx, dy = abs(x - gx), abs(y - gy)
        return max(dx, dy) + (math.sqrt(2) - 1) * min(dx, dy)

    best = {start: 0.0}
    heap = [(h(start), 0.0, start)]
    while heap:
        _, d, v = heapq.heappop(heap)
        if v == goal:
            return d
        if d > best.get(v, math.inf):
            continue
        y, x = divmod(v, nx)
        for k in range(8):
            if (moves2d[y, x] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                nd = d + MOVE_LENGTH[k]
                if nd < best.get(t, math.inf):
                    best[t] = nd
                    heapq.heappush(heap, (nd + h(t), nd, t))
    return math.inf


def main() -> None:
    quick = "--quick" in sys.argv
    arena = load_map(ROOT / "maps" / "jetbot-arena.yaml")
    cases = [("arena 0.1 m, good (3 robots)", movement_map(arena, cell_size=0.1), None, 3)]
    cases.append(
        ("arena 0.2 m, six-middle-down (6)", movement_map(arena, cell_size=0.2), "six-middle-down", 6)
    )
    for n, robots in [(20, 3), (100, 3), (100, 8), (100, 16), (100, 32), (200, 8)]:
        if quick and n * robots > 800:
            continue
        cases.append((f"random {n}x{n} 10%, {robots} robots", random_map(n), None, robots))

    report = DarpParams(update="darp", repair=False)
    ours = DarpParams()
    print(f"{'case':<36} | {'report update (darp)':^38} | {'covcli (default)':^38} | {'time':>6}")
    print(f"{'':<36} | {'iter':>6} {'s':>7} {'ms/it':>6} {'diff':>5} {'conn':>5} {'row':>3} "
          f"| {'iter':>6} {'s':>7} {'ms/it':>6} {'diff':>5} {'conn':>5} {'row':>3} | {'ratio':>6}")  # fmt: skip
    for name, mm, start_set, robots in cases:
        if start_set is not None:
            starts = mm.start_sets[start_set]
        elif name.startswith("arena"):
            starts = mm.start_sets["good"]
        else:
            starts = random_starts(mm, robots)
        divide(mm, starts[:1], ignore_unreachable=True)  # load the numba kernels once
        cols = []
        times = []
        for params in (report, ours):
            it, dt, diff, conn, row = run(mm, starts, params)
            times.append(dt)
            diff_text = f"{diff:5d}" if diff >= 0 else f"{'-':>5}"
            row_text = f"{row:3d}" if row else f"{'-':>3}"
            cols.append(
                f"{it:6d} {dt:7.2f} {1000 * dt / max(it, 1):6.2f} {diff_text} {'yes' if conn else 'no':>5} {row_text}"
            )
        print(f"{name:<36} | {cols[0]} | {cols[1]} | {times[0] / times[1]:5.1f}x")

    # evaluation matrices: A* per robot per cell (report) vs one search per robot
    mm = movement_map(arena, cell_size=0.1)
    free = np.array(mm.free, bool)
    moves2d = np.array(mm.moves, np.uint8)
    g = mm.grid
    starts = [
        (int((y - g.ymin) // g.cell_size)) * g.nx + int((x - g.xmin) // g.cell_size)
        for x, y, _ in mm.start_sets["good"]
    ]
    problem = _Problem(free, moves2d, starts, np.ones(3), DarpParams())
    problem.distance_matrices()  # compile/load
    t0 = time.perf_counter()
    reps = 20
    for _ in range(reps):
        problem.distance_matrices()
    t_ours = (time.perf_counter() - t0) / reps
    cells = np.flatnonzero(free.ravel())
    sample = cells[:: max(1, len(cells) // 150)]
    t0 = time.perf_counter()
    for s in starts:
        for c in sample:
            astar(moves2d, s, int(c))
    t_astar = (time.perf_counter() - t0) * len(cells) / len(sample)
    print()
    print(f"evaluation matrices, arena 0.1 m, 3 robots, {len(cells)} free cells:")
    print(f"  one A* per robot per cell (Python, scaled from {len(sample)} cells): {t_astar:8.3f} s")
    print(f"  one Dijkstra per robot (numba):                                {t_ours * 1000:8.3f} ms")
    print(f"  ratio: {t_astar / t_ours:,.0f}x")


if __name__ == "__main__":
    main()
