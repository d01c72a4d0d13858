"""Compiling covcli's kernels before the first real run (``covcli warmup``; ``make setup`` runs it).

numba compiles a kernel the first time a process calls it and keeps the machine code on disk
(``cache=True``: in ``__pycache__`` beside the module), where every later process finds it in
milliseconds. So the first run after an install pays for all of it: the README's quick start (the
arena at 0.2 m, three robots) took 37 s on a fresh checkout, 31 s of it compiling (divide 7.5 s,
plan 23 s), and 1.5 s once compiled.

:func:`compile_kernels` runs the stages on small inputs with compiled kernels, so that the
kernels (and the argument types) that the stages use are compiled and cached once: the movement
map of a raster map, the division's iterations (both updates, geodesic and straight-line
distances) and the steps of its finisher (a dock of robots in the bundled maze; the anneal on its
own), the planners (the improvement with its full matrix and with distances on demand), the
trajectory with and without turning. A process compiles later only what these runs did not reach.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def _dock(movemap, n: int) -> list[tuple[float, float, float]]:
    """``n`` start poses in neighbouring free cells of the movement map's first row that has them
    (a dock: robots side by side, which sends the division through its finisher)."""
    import numpy as np

    free = np.array(movemap.free, dtype=bool)
    g = movemap.grid
    for iy in range(free.shape[0]):
        xs = np.flatnonzero(free[iy])
        for x0 in xs:
            if x0 + n <= free.shape[1] and free[iy, x0 : x0 + n].all():
                return [(g.xmin + (x + 0.5) * g.cell_size, g.ymin + (iy + 0.5) * g.cell_size, 90.0)
                        for x in range(x0, x0 + n)]  # fmt: skip
    raise ValueError(f"no {n} free cells side by side")


#: A Moving AI map (raster, as are ROS maps): the movement map's raster kernels.
_RASTER = "type octile\nheight 12\nwidth 16\nmap\n" + "\n".join(
    "".join("@" if (x in (5, 10) and y != 6) or (y == 3 and x > 12) else "." for x in range(16))
    for y in range(12)
)


def _divisions(say) -> None:
    """The movement map's raster kernels and the division's: the iterations (both updates, both
    distances), the finisher's steps, the anneal."""
    import tempfile
    from pathlib import Path

    import numpy as np

    from covcli.divide import divide
    from covcli.divide.anneal import anneal
    from covcli.divide.darp import DarpParams
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    with tempfile.TemporaryDirectory() as folder:
        raster = Path(folder) / "warmup.map"
        raster.write_text(_RASTER)
        _step(
            say,
            "movemap (a raster map)",
            lambda: movement_map(load_map(raster), cell_size=1.0, robot_radius=0.25),
        )
    arena, good = _arena()
    division = _step(say, "divide", lambda: divide(arena, good))
    _step(say, "divide (the report's update)", lambda: divide(arena, good, params=DarpParams(update="darp")))
    straight = DarpParams(distance="euclidean", connectivity="euclidean")
    _step(say, "divide (straight-line distances)", lambda: divide(arena, good, params=straight))
    maze = _movemap("maze")
    _step(say, "divide (a dock: lanes, balance, re-split)", lambda: divide(maze, _dock(maze, 6)))
    a = np.array(division.assignment).ravel()
    starts = [r.cell[1] * division.grid.nx + r.cell[0] for r in division.robots]
    _step(say, "divide (anneal)", lambda: anneal(a, np.array(division.moves, dtype=np.uint8).ravel(),
                                                 division.grid.nx, starts, [r.target for r in division.robots],
                                                 proposals=1000))  # fmt: skip


def _plans(say) -> None:
    """The planners' and the trajectory's kernels, on a division made interpreted (as a small
    command makes it: the division's kernels are the other process's work)."""
    from covcli import _jit
    from covcli.divide import divide
    from covcli.plan import improve, plan
    from covcli.trajectory import trajectory

    arena, good = _arena()
    with _jit.mode("interpreted"):
        division = divide(arena, good)
    improved = _step(say, "plan", lambda: plan(division, planner="improved", jobs=1))
    _step(
        say, "plan (greedy, stc)", lambda: (plan(division, planner="greedy"), plan(division, planner="stc"))
    )
    saved = improve.MAX_CELLS
    improve.MAX_CELLS = 50  # the arena's regions as large ones: distances on demand
    try:
        _step(say, "plan (large regions)", lambda: plan(division, planner="improved", jobs=1))
    finally:
        improve.MAX_CELLS = saved
    _step(
        say,
        "trajectory",
        lambda: (trajectory(improved), trajectory(improved, max_turn_rate=90.0, smooth=0.05)),
    )


def _movemap(stem: str):
    from covcli.maps import bundled_maps, load_map
    from covcli.movemap import movement_map

    return movement_map(load_map(next(p for p in bundled_maps() if p.stem == stem)))


def _arena():
    arena = _movemap("jetbot-arena")
    return arena, [tuple(p) for p in arena.start_sets["good"]]


def _step(say, name: str, fn):
    t0 = time.perf_counter()
    out = fn()
    say(f"{name}: {time.perf_counter() - t0:.1f} s")
    return out


def _compiled(part: str) -> list[str]:
    """One part of the work (a worker process's), compiled; returns its log lines."""
    from covcli import _jit

    lines: list[str] = []
    with _jit.mode("compiled"):
        {"divisions": _divisions, "plans": _plans}[part](lines.append)
    return lines


def compile_kernels(log: Callable[[str], None] | None = None, jobs: int = 2) -> float:
    """Compile (or load, when cached already) the kernels the stages use, the division's and the
    planners' in ``jobs`` processes side by side (they share few kernels; numba writes its cache
    files whole, so two processes compiling one kernel do no harm); returns the seconds taken.
    ``log`` gets one line per step."""
    start = time.perf_counter()
    parts = ["divisions", "plans"]
    if jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_compiled, parts))
    else:
        results = [_compiled(part) for part in parts]
    for line in (line for lines in results for line in lines):
        (log or (lambda _line: None))(line)
    return time.perf_counter() - start
