"""What one iteration of the division loop costs, against a survey from scratch in the same process.

Issue 12, point 3: the iteration should approach its floor (about 0.3 ms for a lean numba
iteration on 100 x 100 cells with 8 robots). Each iteration assigns every cell (``assign``),
then looks at the result (``survey``: the cells joined to their robot's start, the region sizes,
the boundary counts for the offset update) and updates the offsets (``step``). The loop's survey
searches again only the regions within one cell of a cell that changed robot
(``kernels.survey_changes``); the reference here is the same loop with every survey from scratch
(``kernels.survey_regions``), so the ratio is what the incremental survey saves, and the
results must be the same (the benchmark checks it).

Per case: iterations of ``--no-repair`` (the loop alone; 900 + 900 + 900 iterations at most),
time per iteration for both (a 1-iteration run subtracted, best of 3), the ratio, and the cost of
each part timed alone on the final division.

Run: ``.venv/bin/python benchmarks/bench_divide_iteration.py`` (about a minute).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from covcli.divide import _reachable, divide, kernels, random_starts
from covcli.divide.darp import DarpParams, _OffsetUpdate, _Problem


def from_scratch(self, assignment):
    """_Problem.survey without its memory of the last assignment: the reference."""
    reached, sizes, borders, _flag = kernels.survey_regions(
        assignment, self.moves, self.nx, self.dx, self.dy, self.diagonal, self.starts
    )
    return reached, np.count_nonzero(reached) == self.n_candidates, sizes, borders


def per_iteration(mm, starts) -> tuple[float, int, list[int]]:
    """(seconds per iteration, iterations, region sizes) of the loop alone."""

    def timed(iters: int):
        params = DarpParams(repair=False, max_iter=iters, second_run_iter=iters, final_iter=iters)
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            d = divide(mm, starts, params=params)
            best = min(best, time.perf_counter() - t0)
        return best, d.metrics.iterations, [r.cells for r in d.robots]

    timed(1)
    one, i1, _ = timed(1)
    full, iters, sizes = timed(900)
    return (full - one) / max(iters - i1, 1), iters, sizes


def parts(mm, starts) -> dict[str, float]:
    """Milliseconds of each part of an iteration, timed alone on the division the loop ends with."""
    free = np.array(mm.free, bool)
    moves = np.array(mm.moves, np.uint8)
    nx = mm.grid.nx
    cells = [int((y - mm.grid.ymin) // 1) * nx + int((x - mm.grid.xmin) // 1) for x, y, _ in starts]
    usable = _reachable(free, moves, cells).reshape(free.shape)
    n = int(usable.sum())
    p = _Problem(usable, np.where(usable, moves, 0), cells, np.full(len(cells), n / len(cells)), DarpParams())
    update = _OffsetUpdate(p, p.distance_matrices())
    a = update.assign()
    reached, connected, sizes, borders = p.survey(a)
    update.borders = borders

    def ms(f, reps=1000):
        f()
        t0 = time.perf_counter()
        for _ in range(reps):
            f()
        return (time.perf_counter() - t0) / reps * 1e3

    b = a.copy()
    return {
        "assign": ms(update.assign),
        "survey from scratch": ms(lambda: from_scratch(p, a)),
        "survey, nothing changed": ms(lambda: p.survey(a)),
        "step": ms(lambda: update.step(sizes, [None] * len(cells))),
        "copy (for the stall test)": ms(lambda: np.array_equal(a, b)),
    }


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import generated_maps as gm

    mm = gm.movemap_of(gm.random_obstacles(100, 0.10, 0), "random-100-10%")
    cases = [
        ("random", random_starts(mm, 8, 1)),
        ("random", random_starts(mm, 8, 2)),
        ("dock", gm.dock_starts(mm, 8, 1)),
    ]
    print("100 x 100 map, 10 % random obstacles, 8 robots, --no-repair (the loop alone), offset update")
    print(f"{'starts':8s} {'iterations':>10s} {'ms / iteration':>15s} {'from scratch':>13s} {'ratio':>6s}")
    incremental = _Problem.survey
    for kind, starts in cases:
        fast, iters, sizes = per_iteration(mm, starts)
        _Problem.survey = from_scratch
        try:
            slow, iters_ref, sizes_ref = per_iteration(mm, starts)
        finally:
            _Problem.survey = incremental
        if (iters, sizes) != (iters_ref, sizes_ref):
            raise SystemExit(f"the incremental survey changed the division: {sizes} against {sizes_ref}")
        print(f"{kind:8s} {iters:10d} {fast * 1e3:15.3f} {slow * 1e3:13.3f} {fast / slow:6.2f}")
    print("\nparts of an iteration, timed alone on the final division of the first case (ms):")
    for name, value in parts(mm, cases[0][1]).items():
        print(f"  {name:28s} {value:.3f}")


if __name__ == "__main__":
    main()
