"""The improved planner's all-pairs distances: the bucket queue against the heap search, in one process.

The improvement (covcli.plan.improve) starts from the exact distance between every two cells of a
region up to MAX_CELLS cells: one shortest-path search from each cell. Every move is 1 or sqrt 2
long, so covcli searches with a ring of three buckets of width 1 (``_bucket_distances``) instead
of a binary heap (``_heap_distances``, which it was before). Both must give the same matrix to
the bit; this benchmark checks that on every region and prints the seconds of each and their
ratio, on the full matrices of regions of 200 cells up to MAX_CELLS (larger regions have no
matrix: their distances are found on demand).

Regions: each robot's region of divisions of maps of ../shared/maps (Moving AI and LS-MCPP at 1 m
cells, radius 0.25 m) and of the generated maps, 1, 3 and 8 robots at random joined cells (seed 1),
regions of 200 cells or more. Best of ``--repeat`` runs (default 2) per kernel, numba compiled.

Run: ``.venv/bin/python benchmarks/bench_plan_distances.py [--repeat N]`` (about two minutes).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("COVCLI_JIT", "compiled")

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps"
sys.path.insert(0, str(ROOT / "benchmarks"))

MAPS = ["movingai/den520d", "movingai/maze-128-128-2", "movingai/random-64-64-10", "ls-mcpp/AR0205SR"]


def _movemaps():
    import generated_maps as gm

    from covcli.maps import load_map
    from covcli.movemap import movement_map

    out = []
    if SHARED.exists():
        for stem in MAPS:
            out.append(
                (stem, movement_map(load_map(SHARED / f"{stem}.map"), cell_size=1.0, robot_radius=0.25))
            )
    out.append(("random-128-10%", gm.movemap_of(gm.random_obstacles(128, 0.10, 0), "random-128-10%")))
    out.append(("rooms-128", gm.movemap_of(gm.rooms(128, 8, 0), "rooms-128")))
    return out


def _best(fn, args: tuple, repeat: int) -> tuple[float, np.ndarray]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    from covcli.divide import divide, random_starts
    from covcli.plan import improve as I

    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 2
    rows = []
    for name, mm in _movemaps():
        for k in (1, 3, 8):
            d = divide(mm, random_starts(mm, k, 1), ignore_unreachable=True)
            a = np.array(d.assignment).ravel()
            moves = np.ascontiguousarray(np.array(d.moves, dtype=np.uint8).ravel())
            nx = d.grid.nx
            for r in d.robots:
                cells = np.flatnonzero(a == r.index).astype(np.int64)
                if len(cells) < 200:
                    continue
                local = np.full(a.size, -1, dtype=np.int64)
                local[cells] = np.arange(len(cells))
                if len(cells) > I.MAX_CELLS:
                    continue
                search = (cells, local, moves, nx, I._DX, I._DY, I._LEN)
                heap_s, heap = _best(I._heap_distances, search, repeat)
                bucket_s, bucket = _best(I._bucket_distances, search, repeat)
                same = bool(np.array_equal(heap, bucket))
                rows.append((name, k, r.index, len(cells), heap_s, bucket_s, same))
                print(f"{name:<26} k={k:<2} robot {r.index:<2} {len(cells):>6} cells  heap {heap_s:7.3f} s  "
                      f"bucket {bucket_s:7.3f} s  heap / bucket {heap_s / bucket_s:5.2f}  "
                      f"{'same matrix' if same else 'DIFFERENT'}", flush=True)  # fmt: skip
    ratios = [r[4] / r[5] for r in rows]
    big = [r[4] / r[5] for r in rows if r[3] >= 1000]
    print(f"\n{len(rows)} regions; identical matrices: {sum(r[6] for r in rows)}/{len(rows)}")
    print(
        f"heap / bucket: median {statistics.median(ratios):.2f}, worst {min(ratios):.2f}, best {max(ratios):.2f}"
    )
    if big:
        print(f"full matrices of 1,000 cells or more ({len(big)}): median {statistics.median(big):.2f}, "
              f"worst {min(big):.2f}")  # fmt: skip
    print(f"seconds in all: heap {sum(r[4] for r in rows):.1f}, bucket {sum(r[5] for r in rows):.1f}")
    if not all(r[6] for r in rows):
        sys.exit("bench_plan_distances.py: the two searches disagree")


if __name__ == "__main__":
    main()
