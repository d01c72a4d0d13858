"""Consistency checks of artefact payloads: what every stage relies on, checked when a file is read.

The pydantic models (covcli.artefacts) check types, ranges and finiteness; these functions check
what spans fields: grids of the declared shape, moves that stay inside the grid and join cells
both ways, start cells inside their own region, counts that agree with the grids, paths that step
between neighbouring cells of their own region, times that only go forward. The stages index
numpy arrays and numba kernels with these values unchecked, so a file that breaks one of them
must be refused here, with a message that names the field (raised as ValueError; the models turn
it into "<file> is damaged: <field>: <message>").

Every check is vectorised: reading a 1024 x 1024 artefact costs a few tenths of a second.
"""

from __future__ import annotations

import math

import numpy as np

from covcli.grid import MAX_CELLS, MOVE_DX, MOVE_DY, MOVE_NAMES, OPPOSITE

#: Largest absolute coordinate (map units) covcli accepts: far beyond any map, far below where
#: cell arithmetic in float64 loses whole cells.
MAX_COORDINATE = 1e9


def grid_size(nx: int, ny: int) -> None:
    if nx * ny > MAX_CELLS:
        raise ValueError(f"grid of {nx} x {ny} cells is larger than covcli handles ({MAX_CELLS:,} cells)")


def coordinates(name: str, values) -> None:
    if any(abs(v) > MAX_COORDINATE for v in values):
        raise ValueError(f"'{name}' has coordinates beyond +-{MAX_COORDINATE:g}")


def move_order(order: list[str]) -> None:
    if tuple(order) != MOVE_NAMES:
        raise ValueError(f"'move_order' must be {list(MOVE_NAMES)} (bit 0 first)")


def int_grid(name: str, rows: list[list[int]], ny: int, nx: int, low: int, high: int) -> np.ndarray:
    """The rows as an (ny, nx) int64 array; ValueError unless the shape and every value fit."""
    if len(rows) != ny or any(len(r) != nx for r in rows):
        raise ValueError(f"'{name}' must have {ny} rows of {nx} values (grid ny x nx)")
    array = np.array(rows, dtype=np.int64).reshape(ny, nx)
    if array.size and (array.min() < low or array.max() > high):
        raise ValueError(f"'{name}' values must be in {low}..{high}")
    return array


def moves_within(moves: np.ndarray, label: np.ndarray, what: str, inside: str) -> None:
    """Every move leaves a cell with a label >= 0, stays in the grid, ends on a cell of the same
    label and has its way back (free cells for a movement map, a region for a division)."""
    ny, nx = label.shape
    if (moves[label < 0] != 0).any():
        raise ValueError(f"'moves' has moves from {what}")
    for k in range(8):
        iy, ix = np.nonzero((moves >> k) & 1)
        ty, tx = iy + MOVE_DY[k], ix + MOVE_DX[k]
        if ((ty < 0) | (ty >= ny) | (tx < 0) | (tx >= nx)).any():
            raise ValueError("'moves' has moves that leave the grid")
        if (label[ty, tx] != label[iy, ix]).any() or not ((moves[ty, tx] >> OPPOSITE[k]) & 1).all():
            raise ValueError(f"'moves' has a move that leaves {inside} or has no way back")


def popcount(moves: np.ndarray) -> int:
    return int(sum(int(((moves >> k) & 1).sum()) for k in range(8)))


# --------------------------------------------------------------------------------------- kinds


def _numbers_in_range(check):
    """An integer beyond 64 bits (JSON allows any) cannot become an array index: say so."""

    def checked(artefact) -> None:
        try:
            check(artefact)
        except OverflowError:
            raise ValueError("a whole number is out of range (more than 64 bits)") from None

    checked.__doc__, checked.__name__ = check.__doc__, check.__name__
    return checked


@_numbers_in_range
def movemap(m) -> None:
    g = m.grid
    grid_size(g.nx, g.ny)
    move_order(m.move_order)
    free = int_grid("free", m.free, g.ny, g.nx, 0, 1)
    moves = int_grid("moves", m.moves, g.ny, g.nx, 0, 255)
    moves_within(moves, np.where(free == 1, 0, -1), "blocked cells", "the free cells")
    c = m.counts
    actual = {"cells": g.nx * g.ny, "free_cells": int(free.sum()), "legal_moves": popcount(moves)}
    for name, value in actual.items():
        if getattr(c, name) != value:
            raise ValueError(f"'counts.{name}' is {getattr(c, name)}, but the grids hold {value}")
    from covcli.movemap import count_components

    components = count_components(free.astype(bool), moves.astype(np.uint8))
    if c.components != components:
        raise ValueError(f"'counts.components' is {c.components}, but the grids hold {components}")


def _cell_of(g, x: float, y: float) -> tuple[int, int] | None:
    from covcli.grid import GridGeometry

    return GridGeometry(g.xmin, g.ymin, g.cell_size, g.nx, g.ny).cell_of(x, y)


@_numbers_in_range
def division(d) -> None:
    g, n = d.grid, len(d.robots)
    grid_size(g.nx, g.ny)
    move_order(d.move_order)
    if [r.index for r in d.robots] != list(range(n)):
        raise ValueError("robots must be listed in index order 0, 1, ...")
    assignment = int_grid("assignment", d.assignment, g.ny, g.nx, -1, n - 1)
    moves = int_grid("moves", d.moves, g.ny, g.nx, 0, 255)
    moves_within(moves, assignment, "cells not to cover", "its region")
    sizes = np.bincount(assignment[assignment >= 0], minlength=n)
    for r in d.robots:
        ix, iy = r.cell
        if not (0 <= ix < g.nx and 0 <= iy < g.ny):
            raise ValueError(
                f"robot {r.index}: start cell {list(r.cell)} is outside the {g.nx} x {g.ny} grid"
            )
        if assignment[iy, ix] != r.index:
            raise ValueError(f"robot {r.index}: start cell {list(r.cell)} is not in its own region")
        if _cell_of(g, r.pose[0], r.pose[1]) != (ix, iy):
            raise ValueError(f"robot {r.index}: start pose {list(r.pose[:2])} is not in its start cell")
        if r.cells != sizes[r.index]:
            raise ValueError(f"robot {r.index}: 'cells' is {r.cells}, but its region has {sizes[r.index]}")


@_numbers_in_range
def plan(p) -> None:
    g, n, sub = p.grid, len(p.robots), p.subdivision
    grid_size(g.nx, g.ny)
    if [r.index for r in p.robots] != list(range(n)):
        raise ValueError("robots must be listed in index order 0, 1, ...")
    if p.team.robots != n:
        raise ValueError(f"'team.robots' is {p.team.robots}, but the plan has {n} paths")
    assignment = int_grid("assignment", p.assignment, g.ny, g.nx, -1, n - 1)
    for r in p.robots:
        w = np.array(r.waypoints, dtype=np.int64).reshape(-1, 2)
        ix, iy = w[:, 0], w[:, 1]
        where = f"robot {r.index}"
        if ((ix < 0) | (ix >= g.nx * sub) | (iy < 0) | (iy >= g.ny * sub)).any():
            raise ValueError(f"{where}: a waypoint lies outside the grid")
        if (assignment[iy // sub, ix // sub] != r.index).any():
            k = int(np.argmax(assignment[iy // sub, ix // sub] != r.index))
            raise ValueError(f"{where}: waypoint {k} {w[k].tolist()} is not a cell of its region")
        step = np.abs(np.diff(w, axis=0)).max(axis=1) if len(w) > 1 else np.ones(0, np.int64)
        if (step != 1).any():
            k = int(np.argmax(step != 1))
            raise ValueError(
                f"{where}: waypoints {k} and {k + 1} ({w[k].tolist()} -> {w[k + 1].tolist()}) are not neighbours"
            )
        if _cell_of(g, r.pose[0], r.pose[1]) != (int(ix[0]) // sub, int(iy[0]) // sub):
            raise ValueError(
                f"{where}: the path does not begin in the cell of the start pose {list(r.pose[:2])}"
            )
        if r.metrics.waypoints != len(w):
            raise ValueError(
                f"{where}: 'metrics.waypoints' is {r.metrics.waypoints}, but the path has {len(w)}"
            )
        for cell in r.uncovered:
            if not (0 <= cell[0] < g.nx and 0 <= cell[1] < g.ny) or assignment[cell[1], cell[0]] != r.index:
                raise ValueError(f"{where}: uncovered cell {list(cell)} is not a cell of its region")


@_numbers_in_range
def trajectory(t) -> None:
    g = t.grid
    grid_size(g.nx, g.ny)
    if [r.index for r in t.robots] != list(range(len(t.robots))):
        raise ValueError("robots must be listed in index order 0, 1, ...")
    speed, dt = t.params.get("speed"), t.params.get("dt")
    fast = (
        isinstance(speed, (int, float)) and not isinstance(speed, bool) and math.isfinite(speed) and speed > 0
    )
    margin = g.cell_size  # smoothed arcs stay in their cells; a cell of slack for rounding
    knots = t.version >= 2  # version 1 lists setpoints, version 2 knots (equal times allowed)
    name = "knot" if knots else "setpoint"
    for r in t.robots:
        where = f"robot {r.index}"
        times = np.array(r.t, dtype=float)
        x, y, heading = (np.array(v, dtype=float) for v in (r.x, r.y, r.heading))
        if times[0] != 0.0:
            raise ValueError(f"{where}: the first {name} must be at t = 0, not {times[0]:g}")
        step = np.diff(times)
        if ((step < 0) if knots else (step <= 0)).any():
            k = int(np.argmax((step < 0) if knots else (step <= 0)))
            raise ValueError(f"{where}: t does not increase from {name} {k} to {k + 1}")
        slack = 1e-6 if knots else max(1e-6, 1.01 * (dt if isinstance(dt, (int, float)) else 0.0))
        if abs(times[-1] - r.mission_time) > slack:
            raise ValueError(f"{where}: 'mission_time' {r.mission_time:g} does not match its last {name}")
        outside = (x < g.xmin - margin) | (x > g.xmin + g.nx * g.cell_size + margin)
        outside |= (y < g.ymin - margin) | (y > g.ymin + g.ny * g.cell_size + margin)
        if outside.any():
            k = int(np.argmax(outside))
            raise ValueError(f"{where}: {name} {k} ({x[k]:g}, {y[k]:g}) lies outside the map's grid")
        if not knots and ((heading < -180.0) | (heading > 180.0)).any():
            raise ValueError(f"{where}: headings must be in -180..180 degrees")
        if fast and len(times) > 1:
            # values are rounded to 1e-6 m and s; allow that much beyond the stated speed
            jump = np.hypot(np.diff(x), np.diff(y)) > speed * step * (1 + 1e-6) + 1e-5
            if jump.any():
                k = int(np.argmax(jump))
                raise ValueError(
                    f"{where}: {name}s {k} and {k + 1} are further apart than speed {speed:g} m/s allows"
                )
    if t.robots and abs(t.makespan - max(r.mission_time for r in t.robots)) > 1e-6:
        raise ValueError("'makespan' is not the largest mission time")
    n = len(t.robots)
    for w in t.waits:
        if w.robot >= n or w.gives_way_to >= n or w.robot == w.gives_way_to:
            raise ValueError(f"a wait names robots {w.robot} and {w.gives_way_to} of a team of {n}")
        if w.time + w.duration > t.robots[w.robot].mission_time + 1e-6:
            raise ValueError(f"a wait of robot {w.robot} ends after its mission")
    if t.priority is not None and sorted(t.priority) != list(range(n)):
        raise ValueError("'priority' must list every robot once")
