"""Coverage-planning speed and the report's section 4.5 table.

1. All 55 heuristic/weight candidates per robot, covcli's numba planner (threads) against the
   plain-Python planner of the tests (the same algorithm, one candidate at a time, as the
   report's code ran it), on the report's arena at 0.1 m with 3 robots and on a 1,000-cell region.
2. The full 10 x 6 grid of overlap and action cost for one robot on the arena at 0.2 m, in the
   shape of the report's Tables 4.4 and 4.5.

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_plan.py``.
"""

from __future__ import annotations

import heapq
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from covcli.divide import divide  # noqa: E402
from covcli.grid import MOVE_DX, MOVE_DY  # noqa: E402
from covcli.maps import MapModel, RasterObstacles, load_map  # noqa: E402
from covcli.movemap import movement_map  # noqa: E402
from covcli.plan import plan  # noqa: E402
from covcli.plan.heuristics import HEURISTICS, WEIGHTS, candidates, heuristic_field  # noqa: E402
from tests.test_plan import ref_greedy  # noqa: E402  the plain-Python reference planner


def plain_escape(moves, nx, cur, heading, covered):
    """The dead-end escape as the report describes it: a plain shortest path (Dijkstra, the A* of
    an unknown target) to the nearest uncovered cell. covcli's escape also picks the
    least-turning of the equally short paths, which costs more in plain Python; with this escape
    the plain planner is the closer stand-in for the report's code."""
    lengths = [math.hypot(MOVE_DX[k], MOVE_DY[k]) for k in range(8)]
    dist, prev, done, heap, target = {cur: 0.0}, {cur: -1}, set(), [(0.0, cur)], -1
    while heap:
        d, v = heapq.heappop(heap)
        if v in done:
            continue
        done.add(v)
        if v not in covered:
            target = v
            break
        vy, vx = divmod(v, nx)
        for k in range(8):
            if (moves[v] >> k) & 1:
                t = (vy + MOVE_DY[k]) * nx + vx + MOVE_DX[k]
                if t not in done and d + lengths[k] < dist.get(t, math.inf):
                    dist[t], prev[t] = d + lengths[k], v
                    heapq.heappush(heap, (dist[t], t))
    steps, v = [], target
    while v != cur:
        steps.append(v)
        v = prev[v]
    steps.reverse()
    a, b = prev[target], target
    return steps, math.atan2(b // nx - a // nx, b % nx - a % nx)


def report_style_greedy(moves, nx, region, start, heading_deg, field, weight):
    """The test's plain planner with the report's plain escape."""
    return ref_greedy(moves, nx, region, start, heading_deg, field, weight, escape=plain_escape)


def reference_all(division, planner=ref_greedy) -> float:
    """Seconds for a plain-Python planner to run every candidate for every robot."""
    a = np.array(division.assignment)
    moves = np.array(division.moves, np.uint8).ravel().tolist()
    nx = a.shape[1]
    t0 = time.perf_counter()
    for robot in division.robots:
        region = (a == robot.index).ravel().tolist()
        start = robot.cell[1] * nx + robot.cell[0]
        for h, w in candidates():
            field = heuristic_field(h, a.shape, tuple(robot.cell)).ravel().tolist()
            planner(moves, nx, region, start, robot.pose[2], field, w)
    return time.perf_counter() - t0


def best_time(fn, repeat=3) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def region_of_about(cells: int):
    rng = np.random.default_rng(4)
    side = int(np.ceil(np.sqrt(cells / 0.8)))
    blocked = rng.random((side, side)) < 0.12
    model = MapModel(name="region", format="movingai", bounds=(0, 0, side, side),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    free = np.argwhere(np.array(mm.free) == 1)
    y, x = free[len(free) // 2]
    return divide(mm, [(x + 0.5, y + 0.5, 0.0)], ignore_unreachable=True)


def main() -> None:
    arena = load_map(ROOT / "maps" / "jetbot-arena.yaml")
    mm01 = movement_map(arena, cell_size=0.1)
    three = divide(mm01, mm01.start_sets["good"])
    one_k = region_of_about(1000)
    plan(one_k, planner="greedy")  # load the numba kernels once
    print("plain Python A: the report's planner (plain shortest-path escapes); B: covcli's algorithm")
    print(f"{'case':<34} {'candidates':>10} {'covcli':>8} {'1 thread':>9} {'plain A':>8} {'ratio':>6}"
          f" {'plain B':>8} {'ratio':>6}")  # fmt: skip
    for name, division in (
        ("arena 0.1 m, good, 3 robots", three),
        (f"one region of {one_k.robots[0].cells} cells", one_k),
    ):
        n = 55 * len(division.robots)
        t_ours = best_time(lambda d=division: plan(d, planner="greedy"))
        t_one = best_time(lambda d=division: plan(d, planner="greedy", jobs=1))
        t_a = reference_all(division, report_style_greedy)
        t_b = reference_all(division)
        print(f"{name:<34} {n:>10} {t_ours:7.3f}s {t_one:8.3f}s {t_a:7.2f}s {t_a / t_ours:5.0f}x"
              f" {t_b:7.2f}s {t_b / t_ours:5.0f}x")  # fmt: skip
    t_three = best_time(lambda: plan(three, planner="greedy"))
    print(f"report's published time for the arena case: 21.5 s, {21.5 / t_three:.0f}x (other machine)")

    mm02 = movement_map(arena, cell_size=0.2)
    single = divide(mm02, [mm02.start_sets["good"][0]])
    p = plan(single, planner="greedy").robots[0]
    table = {(c.heuristic, c.weight): c for c in p.candidates}
    print()
    print("one robot at (-2.1, -1, 90 deg), arena 0.2 m: overlap % / action cost (eq. 4.3) / turns")
    print(f"{'heuristic':<20}" + "".join(f"{w:>20}" for w in WEIGHTS))
    for h in HEURISTICS:
        cells = []
        for w in WEIGHTS:
            c = table.get((h, w))
            cells.append(
                f"{100 * c.overlap:6.2f}/{c.action_cost:6.1f}/{c.turns:3d}" if c else f"{'(as 0.1)':>18}"
            )
        print(f"{h:<20}" + "".join(f"{c:>20}" for c in cells))
    print(
        f"chosen: {p.heuristic} {p.weight}: overlap {100 * p.metrics.overlap:.2f} %, action cost {p.metrics.action_cost:.2f}"
    )
    null_lowest, null_more_overlap, poses = section_4_5_over_start_poses(mm02, 40)
    print(
        f"over {poses} single-robot start poses (random free cells, headings 0 and 90 deg), weight 0.1: "
        f"Null has the lowest action cost in {null_lowest}, more overlap than the best other "
        f"heuristic in {null_more_overlap}"
    )


def section_4_5_over_start_poses(mm, count: int, seed: int = 1):
    """How often the report's Table 4.4 finding holds beyond its one start pose."""
    grid = mm.grid
    free = np.argwhere(np.array(mm.free) == 1)
    rng = np.random.default_rng(seed)
    null_lowest = more_overlap = poses = 0
    for y, x in free[rng.choice(len(free), size=count, replace=False)]:
        for heading in (0.0, 90.0):
            pose = (grid.xmin + (x + 0.5) * grid.cell_size, grid.ymin + (y + 0.5) * grid.cell_size, heading)
            c = {
                k.heuristic: k
                for k in plan(divide(mm, [pose]), planner="greedy", weights=[0.1]).robots[0].candidates
            }
            others = [k for h, k in c.items() if h != "null"]
            poses += 1
            null_lowest += c["null"].action_cost <= min(k.action_cost for k in others)
            more_overlap += c["null"].overlap > min(k.overlap for k in others)
    return null_lowest, more_overlap, poses


if __name__ == "__main__":
    main()
