"""Stage 2: area division (report chapter 3): one connected, fair region per robot.

:func:`divide` validates the robots' starts and shares against a movement map, runs the loop of
``darp.py`` and returns a ``covcli.division`` artefact. ``metrics.py`` holds the fairness measures,
``balance.py``, ``resplit.py``, ``anneal.py``, ``bound.py`` and ``portfolio.py`` covcli's steps after the
iterations (a balance of the cells, re-splits of pairs of regions, an annealed flip chain, the bound on fairness,
restarts), ``kernels.py`` the numba searches.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from covcli import CovcliError, _jit
from covcli.artefacts import (
    PRODUCER,
    DivisionBound,
    DivisionEnding,
    DivisionMetrics,
    DivisionStep,
    DivisionV1,
    MovemapV1,
    RobotRegion,
    content_hash,
)
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, OPPOSITE, GridGeometry

#: Bumped whenever the division of the same inputs changes (part of the `run` cache key).
# 4: no diagonal steps out of a start past a neighbouring start (docks); 5: lanes to centres;
# 6: re-split pairs of regions when the balances end unfair; 7: the bound's bottleneck for groups
# of robots starting near each other (a higher bound is also a nearer aim for the finisher);
# 8: the anneal when the result is unfair and the bound does not prove that it must be;
# 9: the bound counts the way in of a robot entering a part behind one cell from outside;
# 10: robots that stay in a part (or a ball) leave the rest of the map to the others;
# 11: the bound's parts behind a narrow cut (at most c robots come in through c cells);
# 12: the time balance leaves turning out of the times when the trajectory has no turn rate,
# and takes back its last handovers when they cost waits; 13: handovers from the next slowest
# robot when the slowest has none (leximax), each region planned once; 14: a starting division
# equal to one balanced before is skipped (the same regions; fewer steps listed); 15: a docked
# team's bound also where its ways out first drop (higher bounds on some docks)
STAGE_VERSION = 15

__all__ = [
    "divide",
    "check_starts",
    "parse_starts",
    "parse_shares",
    "random_starts",
    "unfair_warning",
    "with_assignment",
    "region_moves",
    "division_moves",
    "start_safe_moves",
    "STAGE_VERSION",
]


def parse_starts(text: str) -> list[tuple[float, float, float]]:
    """``"x,y,heading;x,y,heading;..."`` (heading in degrees, optional: 0) -> poses."""
    poses = []
    for n, part in enumerate(p for p in text.replace("\n", ";").split(";") if p.strip()):
        fields = [f.strip() for f in part.split(",")]
        if len(fields) not in (2, 3):
            raise CovcliError(f"start {n}: expected 'x,y' or 'x,y,heading', got {part.strip()!r}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise CovcliError(f"start {n}: not a number in {part.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise CovcliError(f"start {n}: numbers must be finite, got {part.strip()!r}")
        poses.append((values[0], values[1], values[2] if len(values) == 3 else 0.0))
    return poses


def parse_shares(text: str) -> list[float]:
    try:
        shares = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise CovcliError(f"--shares must be numbers separated by commas, got {text!r}") from None
    return shares


def _grid(mm: MovemapV1) -> GridGeometry:
    g = mm.grid
    return GridGeometry(g.xmin, g.ymin, g.cell_size, g.nx, g.ny)


def _reachable(free: np.ndarray, moves: np.ndarray, start_cells: list[int]) -> np.ndarray:
    """Free cells joined to some start by legal moves (flat mask)."""
    from covcli.divide import kernels
    from covcli.grid import MOVE_LENGTH

    ny, nx = free.shape
    weights = np.ascontiguousarray(np.broadcast_to(MOVE_LENGTH, (free.size, 8)))
    dist = kernels.geodesic_distances(
        np.ascontiguousarray(moves.ravel()), nx, MOVE_DX.astype(np.int64), MOVE_DY.astype(np.int64), weights,
        np.asarray(start_cells, dtype=np.int64), np.ascontiguousarray(free.ravel()),
    )  # fmt: skip
    return np.isfinite(dist)


def random_starts(mm: MovemapV1, n: int, seed: int) -> list[tuple[float, float, float]]:
    """``n`` start poses at distinct random cells of the largest set of free cells joined by legal
    moves (so every robot can reach every other's start), headings a random multiple of 45 degrees.

    The same movement map, ``n`` and ``seed`` always give the same poses.
    """
    from collections import deque

    if not (isinstance(n, int) and n >= 1):
        raise CovcliError(f"the number of random starts must be an integer >= 1, got {n!r}")
    free = np.array(mm.free, dtype=bool)
    moves = np.array(mm.moves, dtype=np.uint8)
    ny, nx = free.shape
    label = np.full(free.shape, -1, dtype=np.int64)
    sizes: list[int] = []
    for iy0, ix0 in zip(*np.nonzero(free)):
        if label[iy0, ix0] >= 0:
            continue
        comp = len(sizes)
        label[iy0, ix0] = comp
        queue, count = deque([(iy0, ix0)]), 0
        while queue:
            iy, ix = queue.popleft()
            count += 1
            m = int(moves[iy, ix])
            for k in range(8):
                if (m >> k) & 1:
                    ty, tx = iy + int(MOVE_DY[k]), ix + int(MOVE_DX[k])
                    if label[ty, tx] < 0:
                        label[ty, tx] = comp
                        queue.append((ty, tx))
        sizes.append(count)
    if not sizes or max(sizes) < n:
        raise CovcliError(
            f"{n} random starts need {n} joined free cells; the largest set of joined free cells has {max(sizes, default=0)}"
        )
    cells = np.argwhere(label == int(np.argmax(sizes)))  # (iy, ix), row-major: stable order
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(cells), size=n, replace=False)
    headings = rng.integers(0, 8, size=n) * 45.0
    grid = _grid(mm)
    poses = []
    for c, h in zip(chosen, headings):
        iy, ix = (int(v) for v in cells[c])
        x, y = grid.centre(ix, iy)
        poses.append((round(float(x), 9), round(float(y), 9), float(h if h <= 180 else h - 360)))
    return poses


def start_safe_moves(moves: np.ndarray, start_flat, radius: float, cell: float) -> np.ndarray:
    """The moves without the diagonal steps out of a start cell that pass the start cell of
    another robot next to it, when a robot on such a step comes closer than two radii to one
    standing there (cell / sqrt 2 < 2 radius: robots side by side at a dock). Two robots whose
    first steps are such diagonals past each other's starts could not leave: neither can move
    while the other stands, and no wait helps (covcli.trajectory.collisions)."""
    if 2 * radius <= cell / math.sqrt(2) + 1e-12 or len(start_flat) < 2:
        return moves
    ny, nx = moves.shape
    out = moves.copy()
    starts = {int(v) for v in start_flat}
    for v in starts:
        x, y = v % nx, v // nx
        for k in np.flatnonzero(DIAGONAL):
            if not (out[y, x] >> k) & 1:
                continue
            dx, dy = int(MOVE_DX[k]), int(MOVE_DY[k])
            if y * nx + x + dx in starts or (y + dy) * nx + x in starts:
                out[y, x] &= np.uint8(~(1 << k) & 0xFF)
                out[y + dy, x + dx] &= np.uint8(~(1 << int(OPPOSITE[k])) & 0xFF)
    return out


def region_moves(assignment: np.ndarray, moves: np.ndarray) -> np.ndarray:
    """The legal moves that stay inside the cell's region and do not cross another region's diagonal."""
    from covcli.divide import kernels

    ny, nx = assignment.shape
    a = np.ascontiguousarray(assignment.ravel().astype(np.int64))
    m = np.ascontiguousarray(moves.ravel().astype(np.uint8))
    out = kernels.region_moves(
        a, m, nx, MOVE_DX.astype(np.int64), MOVE_DY.astype(np.int64), DIAGONAL.astype(np.bool_)
    )
    return out.reshape(ny, nx)


_ROW_TEXT = {
    (1, False): "first run (eq. 3.10), cell difference within the initial limit",
    (1, True): "first run (eq. 3.10), relaxed cell difference",
    (2, False): "second run (eq. 3.12), cell difference within the initial limit",
    (2, True): "second run (eq. 3.12), relaxed cell difference",
}


def check_starts(
    movemap: MovemapV1,
    starts: Sequence,
    shares: Sequence[float] | None = None,
    ignore_unreachable: bool = False,
) -> None:
    """Raise the error :func:`divide` would raise for these starts and shares, without dividing:
    a start outside the grid or on a blocked cell, two starts in one cell, shares that do not fit,
    free cells no robot can reach (unless ``ignore_unreachable``)."""
    free = np.array(movemap.free, dtype=bool)
    moves = np.array(movemap.moves, dtype=np.uint8)
    _checked_starts(movemap, free, moves, starts, shares, ignore_unreachable, None)


def _checked_starts(movemap, free, moves, starts, shares, ignore_unreachable, warn):
    """(start cells, flat start cells, reachable mask, shares, unreachable count) after the checks
    of :func:`check_starts`."""
    grid = _grid(movemap)
    n = len(starts)
    if n == 0:
        raise CovcliError("no robots: give at least one start pose")
    cells = []
    for i, (x, y, _h) in enumerate(starts):
        cell = grid.cell_of(x, y)
        if cell is None:
            raise CovcliError(f"start {i} ({x:g}, {y:g}) lies outside the map's grid")
        ix, iy = cell
        if not free[iy, ix]:
            raise CovcliError(
                f"start {i} ({x:g}, {y:g}) is on a blocked cell ({ix}, {iy}): the robot does not fit there"
            )
        if cell in cells:
            j = cells.index(cell)
            raise CovcliError(f"starts {j} and {i} are in the same cell ({ix}, {iy}): one robot per cell")
        cells.append(cell)
    if shares is None:
        shares = [1.0 / n] * n
    shares = [float(s) for s in shares]
    if len(shares) != n:
        raise CovcliError(f"{len(shares)} shares for {n} robots")
    if any(not (s > 0 and math.isfinite(s)) for s in shares):
        raise CovcliError("shares must be positive numbers")
    if min(shares) < 1e-6:
        raise CovcliError(f"shares must be at least 1e-6, got {min(shares):g}")
    if abs(sum(shares) - 1.0) > 1e-6:
        raise CovcliError(f"shares must sum to 1, they sum to {sum(shares):g}")

    start_flat = [iy * grid.nx + ix for ix, iy in cells]
    reachable = _reachable(free, moves, start_flat).reshape(free.shape)
    unreachable = int(np.count_nonzero(free & ~reachable))
    if unreachable:
        if not ignore_unreachable:
            raise CovcliError(
                f"{unreachable} free cell{'s' if unreachable != 1 else ''} cannot be reached by any robot "
                "(the free space is split); add starts there or use --ignore-unreachable"
            )
        if warn is not None:
            warn(
                f"leaving out {unreachable} free cell{'s' if unreachable != 1 else ''} that no robot can reach"
            )
    return cells, start_flat, reachable, shares, unreachable


#: Interpreted kernel work of a division per free cell and robot, in covcli._jit's units (its
#: fixed part: distances, lanes, the bound; measured on the arena at 0.5 to 0.1 m).
WORK_PER_CELL_ROBOT = 40


def expected_work(free_cells: int, robots: int) -> int:
    """What a division is expected to cost in covcli._jit's units (see :func:`covcli._jit.expect`)."""
    return free_cells * robots * WORK_PER_CELL_ROBOT


def divide(
    movemap: MovemapV1,
    starts: Sequence[tuple[float, float, float]],
    shares: Sequence[float] | None = None,
    params=None,
    ignore_unreachable: bool = False,
    progress: Callable | None = None,
    warn: Callable[[str], None] | None = None,
) -> DivisionV1:
    """Split the free cells of a movement map among robots starting at ``starts`` ([x, y, heading]).

    ``shares`` (default equal) are the wanted fractions of the cells, summing to 1; ``params`` a
    :class:`covcli.divide.darp.DarpParams`. Free cells that no robot can reach are an error unless
    ``ignore_unreachable``, which leaves them out (and reports how many through ``warn``).
    """
    from covcli.divide.darp import DarpParams, run_darp, stages
    from covcli.divide.metrics import summary

    params = params or DarpParams()
    free = np.array(movemap.free, dtype=bool)
    moves = np.array(movemap.moves, dtype=np.uint8)
    _jit.expect(expected_work(int(free.sum()), len(starts)))
    cells, start_flat, reachable, shares, unreachable = _checked_starts(
        movemap, free, moves, starts, shares, ignore_unreachable, warn
    )
    n = len(starts)
    usable = free & reachable
    usable_moves = moves.copy()
    usable_moves[~usable] = 0
    docked = start_safe_moves(usable_moves, start_flat, movemap.robot_radius, movemap.grid.cell_size)
    if (
        _reachable(usable, docked, start_flat).ravel() == usable.ravel()
    ).all():  # never at the cost of a cell
        usable_moves = docked
    n_cells = int(usable.sum())
    targets = np.array(shares) * n_cells

    result = run_darp(usable, usable_moves, start_flat, targets, params, progress=progress)
    if not result.connected:
        raise CovcliError(
            f"no division with connected regions found in {result.iterations} iterations; try another --seed or starts"
        )
    assignment = result.assignment.reshape(free.shape)
    stats = summary(result.sizes)
    whole = bool(np.all(np.abs(targets - np.round(targets)) < 1e-9))  # as darp.run_darp decides d0
    relaxed = not math.isinf(result.stage.allowed) and result.stage.allowed > (0 if whole else 1)
    by_covcli = result.strategy not in ("darp", "darp + repair")  # the loop's own endings (and its repair)
    if math.isinf(result.stage.allowed):
        if by_covcli:
            text = "no row's cell difference reached: the fairest division covcli found"
        else:
            text = f"{'first' if result.stage.run == 1 else 'second'} run, lowest Gini coefficient kept"
    else:
        text = _ROW_TEXT[(result.stage.run, relaxed)]
        if by_covcli:
            text = f"cell difference {'relaxed' if relaxed else 'within the initial limit'}, reached by covcli's balance"
    ending = DivisionEnding(
        row=result.stage.row,
        run=result.stage.run,
        allowed_cell_difference=None if math.isinf(result.stage.allowed) else result.stage.allowed,
        description=text,
    )
    spread = float(np.round(result.spread, 9))
    fair_limit = max(st.allowed for st in stages(params, 0 if whole else 1) if not math.isinf(st.allowed))
    fair = spread <= fair_limit + 1e-9
    bound = result.bound
    metrics = DivisionMetrics(
        iterations=result.iterations,
        average=stats["average"],
        std=stats["std"],
        gini=float(np.round(_relative_gini(result.sizes, targets), 12)),
        connected=True,
        cell_difference=spread,
        repaired_cells=result.repaired_cells,
        ending=ending,
        fair=fair,
        bound=DivisionBound(
            cell_difference=float(bound.spread), reasons=list(bound.reasons), robots=list(bound.robots)
        ),
        strategy=result.strategy,
        steps=[
            DivisionStep(
                name=st.name,
                start=st.start,
                iterations=st.iterations,
                cells_moved=st.cells_moved,
                cell_difference=None
                if not math.isfinite(st.cell_difference)
                else float(np.round(st.cell_difference, 9)),
            )
            for st in result.steps
        ],  # fmt: skip
    )
    robots = [
        RobotRegion(
            index=i,
            pose=tuple(float(v) for v in starts[i]),
            cell=cells[i],
            share=shares[i],
            target=float(targets[i]),
            cells=int(result.sizes[i]),
        )  # fmt: skip
        for i in range(n)
    ]
    param_record = {
        "starts": [list(map(float, p)) for p in starts],
        "shares": shares,
        "ignore_unreachable": bool(ignore_unreachable),
        **{k: getattr(params, k) for k in params.__dataclass_fields__},
    }
    return DivisionV1(
        producer=PRODUCER,
        inputs={"movemap": content_hash(movemap)},
        params=param_record,
        map=movemap.map,
        grid=movemap.grid,
        robot_radius=movemap.robot_radius,
        move_order=movemap.move_order,
        obstacles=movemap.obstacles,
        robots=robots,
        unreachable_cells=unreachable,
        metrics=metrics,
        assignment=assignment.astype(int).tolist(),
        moves=region_moves(assignment, moves).astype(int).tolist(),
    )


def with_assignment(
    division: DivisionV1, movemap: MovemapV1, assignment: np.ndarray, step: DivisionStep
) -> DivisionV1:
    """The division with its cells handed out anew by a step after it (covcli.team's time balance):
    the new regions' moves, sizes and metrics, every robot's share set to the cells it now has (so
    the division is its own target), the step appended to ``metrics.steps``. The bound on the
    cell difference no longer applies (the cells are unequal on purpose) and is left out."""
    from covcli.divide.metrics import summary

    a = np.asarray(assignment, dtype=np.int64)
    sizes = np.array([int(np.count_nonzero(a == r.index)) for r in division.robots])
    if (sizes == 0).any():
        raise CovcliError("a region would be empty")
    total = int(sizes.sum())
    stats = summary(sizes)
    m = division.metrics
    metrics = m.model_copy(update={
        "average": stats["average"], "std": stats["std"], "gini": 0.0, "cell_difference": 0.0, "fair": True,
        "bound": None, "steps": [*m.steps, step],
        "strategy": f"{m.strategy or 'darp'} + {step.name}",
    })  # fmt: skip
    robots = [
        r.model_copy(update={"share": int(c) / total, "target": float(c), "cells": int(c)})
        for r, c in zip(division.robots, sizes)
    ]
    moves = region_moves(a, division_moves(division, movemap))
    data = division.model_dump()
    data.update(
        robots=[r.model_dump() for r in robots], metrics=metrics.model_dump(),
        assignment=a.astype(int).tolist(), moves=moves.astype(int).tolist(),
    )  # fmt: skip
    return DivisionV1.model_validate(data)


def division_moves(division: DivisionV1, movemap: MovemapV1) -> np.ndarray:
    """The movement map's moves as the division used them: the dock rule of :func:`start_safe_moves`
    applied where the division applied it (a move it dropped is in no region's moves)."""
    moves = np.array(movemap.moves, dtype=np.uint8)
    nx = division.grid.nx
    safe = start_safe_moves(moves, [r.cell[1] * nx + r.cell[0] for r in division.robots], division.robot_radius,
                            division.grid.cell_size)  # fmt: skip
    if (safe == moves).all():
        return moves
    kept = np.array(division.moves, dtype=np.uint8)
    # divide() dropped the dock's diagonals unless that would have cut a cell off: then a region
    # may hold one of them
    return safe if not (kept & (moves & ~safe)).any() else moves


def unfair_warning(division: DivisionV1) -> str | None:
    """One line for a user when the division is not fair: how unfair, which robots, and whether
    the map and starts force it (the bound) or covcli found nothing better; None when it is fair."""
    m = division.metrics
    if m.fair is None or m.fair:
        return None
    dev = [r.cells - r.target for r in division.robots]
    hi = max(range(len(dev)), key=lambda i: (dev[i], -i))
    lo = min(range(len(dev)), key=lambda i: (dev[i], i))
    robot = {r.index: r for r in division.robots}
    equal = max(r.target for r in division.robots) - min(r.target for r in division.robots) < 1e-9

    def has(i):
        n = robot[i].cells
        return f"{n} cell{'s' if n != 1 else ''}" + ("" if equal else f" for a target of {robot[i].target:g}")

    head = f"the division is not fair: cell difference {m.cell_difference:g} (robot {hi} has {has(hi)}, robot {lo} {has(lo)})"
    bound = m.bound
    if bound is None:
        return f"{head}; a fairer connected division may exist, covcli found none"
    whole = all(abs(r.target - round(r.target)) < 1e-9 for r in division.robots)
    d0 = 0 if whole else 1
    fair_limit = max(d0, int(division.params.get("dcells", 2)) - (1 - d0))
    why = "; ".join(bound.reasons[:2])
    if bound.cell_difference <= fair_limit + 1e-9:
        return (
            f"{head}; a fair connected division may exist (no connected division can do better than "
            f"{bound.cell_difference:g}), covcli found none"
        )
    if m.cell_difference <= bound.cell_difference + 1e-9:
        return (
            f"{head}; no connected division can do better: {why or 'the map and starts allow no fairer one'}"
        )
    return (
        f"{head}; no connected division can do better than {bound.cell_difference:g} ({why}); covcli's is "
        f"{m.cell_difference - bound.cell_difference:g} cells above that"
    )


def _relative_gini(sizes, targets) -> float:
    from covcli.divide.metrics import gini

    return gini(np.asarray(sizes, float) / np.asarray(targets, float))
