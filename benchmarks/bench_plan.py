"""Coverage-planning speed and the report's section 4.5 table.

1. All 55 heuristic/weight candidates per robot, covcli's numba planner (threads) against the
   plain-Python planner of the tests (the same algorithm, one candidate at a time, as the
   report's code ran it), on the report's arena at 0.1 m with 3 robots and on a 1,000-cell region.
2. The full 10 x 6 grid of overlap and action cost for one robot on the arena at 0.2 m, in the
   shape of the report's Tables 4.4 and 4.5.

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_plan.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from covcli.divide import divide  # noqa: E402
from covcli.maps import MapModel, RasterObstacles, load_map  # noqa: E402
from covcli.movemap import movement_map  # noqa: E402
from covcli.plan import plan  # noqa: E402
from covcli.plan.heuristics import HEURISTICS, WEIGHTS, candidates, heuristic_field  # noqa: E402
from tests.test_plan import ref_greedy  # noqa: E402  the plain-Python reference planner


def reference_all(division) -> float:
    """Seconds for the plain-Python planner to run every candidate for every robot."""
    a = np.array(division.assignment)
    moves = np.array(division.moves, np.uint8).ravel().tolist()
    nx = a.shape[1]
    t0 = time.perf_counter()
    for robot in division.robots:
        region = (a == robot.index).ravel().tolist()
        start = robot.cell[1] * nx + robot.cell[0]
        for h, w in candidates():
            field = heuristic_field(h, a.shape, tuple(robot.cell)).ravel().tolist()
            ref_greedy(moves, nx, region, start, robot.pose[2], field, w)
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
    plan(one_k)  # load the numba kernels once
    print(f"{'case':<44} {'candidates':>10} {'covcli':>9} {'1 thread':>9} {'plain Python':>13} {'ratio':>7}")
    for name, division in (
        ("arena 0.1 m, good, 3 robots", three),
        (f"one region of {one_k.robots[0].cells} cells", one_k),
    ):
        n = 55 * len(division.robots)
        t_ours = best_time(lambda d=division: plan(d))
        t_one = best_time(lambda d=division: plan(d, jobs=1))
        t_ref = reference_all(division)
        print(f"{name:<44} {n:>10} {t_ours:8.3f}s {t_one:8.3f}s {t_ref:12.2f}s {t_ref / t_ours:6.0f}x")

    mm02 = movement_map(arena, cell_size=0.2)
    single = divide(mm02, [mm02.start_sets["good"][0]])
    p = plan(single).robots[0]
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


if __name__ == "__main__":
    main()
