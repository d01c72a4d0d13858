"""Movement-map speed: covcli's builders against the report's cell-by-cell shapely method.

Prints, for each case, the time of covcli's builder and, where the reference is affordable, the
time of the reference in the same process and the ratio. The reference is the report's method
(section 2.3): for each cell a disk buffer intersected with the obstacles, for each move a widened
segment intersected with the obstacles, one shapely call at a time.

Run: ``make bench`` (or ``.venv/bin/python benchmarks/bench_movemap.py``).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import shapely

from covcli.artefacts import to_text
from covcli.grid import MOVE_DX, MOVE_DY, GridGeometry
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import free_and_moves, movement_map

ROOT = Path(__file__).resolve().parent.parent
ARENA = ROOT / "maps" / "jetbot-arena.yaml"


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def report_method(map_model: MapModel, grid: GridGeometry, radius: float) -> int:
    """The report's way: one shapely intersects per cell and per move (returns the move count)."""
    if map_model.raster is not None:  # blocked pixels as boxes
        r = map_model.raster
        jj, ii = np.nonzero(r.blocked)
        x0, y0, res = r.origin[0], r.origin[1], r.resolution
        obstacles = shapely.union_all(
            shapely.box(x0 + ii * res, y0 + jj * res, x0 + (ii + 1) * res, y0 + (jj + 1) * res)
        )
    else:
        obstacles = shapely.union_all(map_model.polygons)
    free = np.zeros(grid.shape, bool)
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            free[iy, ix] = not shapely.Point(grid.centre(ix, iy)).buffer(radius).intersects(obstacles)
    moves = 0
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            if not free[iy, ix]:
                continue
            for k in range(8):
                tx, ty = ix + MOVE_DX[k], iy + MOVE_DY[k]
                if 0 <= tx < grid.nx and 0 <= ty < grid.ny and free[ty, tx]:
                    seg = shapely.LineString([grid.centre(ix, iy), grid.centre(tx, ty)]).buffer(radius)
                    moves += not seg.intersects(obstacles)
    return moves


def synthetic_raster(n: int, density: float, seed: int = 0) -> MapModel:
    """An n x n occupancy grid: walls of rooms every 64 pixels with doors, plus random clutter."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < density
    blocked[::64, :] = True
    blocked[:, ::64] = True
    for k in range(0, n, 64):  # doors
        blocked[k, 30:34] = False
        blocked[30:34, k] = False
    raster = RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0))
    return MapModel(name=f"synthetic-{n}", format="movingai", bounds=raster.bounds, raster=raster,
                    robot_radius=0.25, cell_size=1.0)  # fmt: skip


def warm_process_time(args: list[str], repeat: int = 7) -> float:
    exe = [sys.executable, "-m", "covcli"]
    subprocess.run(exe + args, check=True, capture_output=True)  # warm the numba and bytecode caches
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(exe + args, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    arena = load_map(ARENA)
    rows = []

    # 1. the report's own reference point: the arena at 0.1 m cells (1,800 cells)
    grid = GridGeometry.covering(*arena.bounds, 0.1)
    t_ref = best_of(lambda: report_method(arena, grid, 0.10), repeat=1)
    t_ours = best_of(lambda: free_and_moves(arena, grid, 0.10))
    rows.append(("arena 0.1 m (1,800 cells)", t_ours, t_ref))

    # 2. the arena at 0.02 m (45,000 cells): reference measured on a 0.05 m grid and scaled per cell
    grid_fine = GridGeometry.covering(*arena.bounds, 0.02)
    t_fine = best_of(lambda: free_and_moves(arena, grid_fine, 0.10))
    grid_mid = GridGeometry.covering(*arena.bounds, 0.05)
    t_mid_ref = best_of(lambda: report_method(arena, grid_mid, 0.10), repeat=1)
    scaled_ref = t_mid_ref * grid_fine.n_cells / grid_mid.n_cells
    rows.append(
        (f"arena 0.02 m ({grid_fine.n_cells:,} cells), reference scaled from 0.05 m", t_fine, scaled_ref)
    )

    # 3. rasters of 1024 x 1024 cells: empty, and cluttered (cost grows with cells near obstacles)
    small = synthetic_raster(96, 0.10)
    grid_small = GridGeometry.covering(*small.bounds, 1.0)
    t_small_ref = best_of(lambda: report_method(small, grid_small, 0.25), repeat=1)
    for density in (0.0, 0.10, 0.30):
        model = synthetic_raster(1024, density)
        grid_r = GridGeometry.covering(*model.bounds, 1.0)
        free_and_moves(model, grid_r, 0.25)  # numba is cached on disk; this loads it once
        t_r = best_of(lambda model=model, grid_r=grid_r: free_and_moves(model, grid_r, 0.25))
        ref = t_small_ref * grid_r.n_cells / grid_small.n_cells if density == 0.10 else None
        label = ", reference scaled from 96x96" if ref is not None else ""
        rows.append((f"raster 1024x1024, walls + {density:.0%} clutter{label}", t_r, ref))
    model = synthetic_raster(1024, 0.10)
    t_full = best_of(lambda: to_text(movement_map(model)), repeat=1)
    rows.append(("raster 1024x1024 10%, whole artefact and its JSON text", t_full, None))

    # 4. the whole `covcli movemap` process, warm, as a Makefile batch calls it
    out = Path("/tmp/covcli-bench-mm.json")
    t_proc = warm_process_time(["movemap", str(ARENA), "-o", str(out), "--cell-size", "0.5", "-q"])
    rows.append(("process: covcli movemap arena 0.5 m (median of 7)", t_proc, None))
    shared = ROOT.parent / "shared" / "maps" / "movingai" / "den520d.map"
    if shared.is_file():
        t_den = warm_process_time(["movemap", str(shared), "-o", str(out), "-q"], repeat=3)
        rows.append(("process: covcli movemap den520d (256x257 Moving AI)", t_den, None))

    print(f"{'case':<62} {'covcli':>10} {'reference':>10} {'ratio':>8}")
    for name, ours, ref in rows:
        ref_text = f"{ref:9.3f}s" if ref is not None else f"{'-':>10}"
        ratio = f"{ref / ours:7.0f}x" if ref is not None else f"{'-':>8}"
        print(f"{name:<62} {ours:9.3f}s {ref_text} {ratio}")


if __name__ == "__main__":
    main()
