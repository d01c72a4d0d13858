"""Balanced region growing: a fair, connected starting division (covcli's step).

Every robot starts with its start cell. Then, one cell at a time, the robot furthest below its
target that still has a free cell next to its region takes one: the cell it has the best claim
to (``d_i - min_{j != i} d_j``, the geodesic distances of the evaluation matrices, then the
nearest to its start). Robots that start side by side thus leave the dock at the same pace
instead of the outer ones closing the inner ones in, as a Voronoi division does. Each new cell
touches its region and no move creates a 2 x 2 square of crossing region diagonals (report
section 3.2.2), so the regions are connected by construction. A cell no robot may take for that
reason goes, at the end, to a region it is joined to (covcli.divide.balance.join_strays).
"""

from __future__ import annotations

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.divide.balance import _creates_crossing, join_strays
from covcli.divide.kernels import _CROSS
from covcli.grid import MOVE_DX, MOVE_DY

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)


def empty_heaps(n_robots: int):
    """(keys, cells, sizes): one empty heap per robot for :func:`_push` and :func:`_pop`."""
    return (
        np.empty((n_robots, 16)),
        np.empty((n_robots, 16), dtype=np.int64),
        np.zeros(n_robots, dtype=np.int64),
    )


@kernel
def _push(keys, cells, sizes, r, key, cell):
    """Add (key, cell) to robot r's binary heap (row r of ``keys`` and ``cells``, ``sizes[r]``
    long); returns the two arrays, twice as wide when the row was full. Plain arrays, not a list
    of arrays: numba's typed lists cannot be cached and cost every process 0.7 s to compile."""
    width = keys.shape[1]
    if sizes[r] == width:
        wider_keys = np.empty((keys.shape[0], 2 * width))
        wider_cells = np.empty((keys.shape[0], 2 * width), dtype=np.int64)
        wider_keys[:, :width] = keys
        wider_cells[:, :width] = cells
        keys, cells = wider_keys, wider_cells
    sizes[r] = heap_push(keys[r], cells[r], sizes[r], key, cell)
    return keys, cells


@kernel
def _pop(keys, cells, sizes, r):
    """Remove the smallest (key, cell) of robot r's heap; returns the cell."""
    _key, cell, size = heap_pop(keys[r], cells[r], sizes[r])
    sizes[r] = size
    return cell


@kernel
def _grow(moves, nx, dx, dy, cross, usable, starts, targets, key, keys, cells, sizes):
    n = moves.shape[0]
    n_robots = starts.shape[0]
    assign = np.full(n, -1, dtype=np.int64)
    count = np.zeros(n_robots)
    for r in range(n_robots):
        assign[starts[r]] = r
        count[r] = 1.0
    for r in range(n_robots):
        s = starts[r]
        m = moves[s]
        for k in range(8):
            if (m >> k) & 1:
                t = (s // nx + dy[k]) * nx + (s % nx + dx[k])
                if usable[t] and assign[t] < 0:
                    keys, cells = _push(keys, cells, sizes, r, key[r, t], t)
    while True:
        # the robot furthest below its target that can still grow (ties: the lower index)
        r = -1
        best = np.inf
        for i in range(n_robots):
            if sizes[i] > 0 and count[i] - targets[i] < best:
                best = count[i] - targets[i]
                r = i
        if r < 0:
            break
        x = _pop(keys, cells, sizes, r)
        if assign[x] >= 0 or _creates_crossing(assign, moves, nx, dx, dy, cross, x, r):
            continue
        assign[x] = r
        count[r] += 1.0
        m = moves[x]
        for k in range(8):
            if (m >> k) & 1:
                t = (x // nx + dy[k]) * nx + (x % nx + dx[k])
                if usable[t] and assign[t] < 0:
                    keys, cells = _push(keys, cells, sizes, r, key[r, t], t)
    return assign


def balanced_growth(usable, moves, nx, starts, targets, e0) -> np.ndarray | None:
    """The division of the module docstring (flat robot index per cell, -1 where not usable), or
    None if some cell could not be joined to any region."""
    usable = np.ascontiguousarray(usable, dtype=np.bool_)
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    starts = np.asarray(starts, dtype=np.int64)
    n_robots = len(starts)
    finite = np.where(np.isfinite(e0), e0, 1e300)
    if n_robots > 1:
        # best claim first: own distance minus the nearest other robot's, then the own distance
        two = np.partition(finite, 1, axis=0)[:2] if n_robots > 2 else np.sort(finite, axis=0)
        first, second = two[0], two[1]
        others = np.where(finite == first[None, :], second[None, :], first[None, :])
        key = (finite - others) + 1e-3 * finite
    else:
        key = finite.copy()
    keys, cells, sizes = empty_heaps(n_robots)
    a = _grow(moves, nx, _DX, _DY, _CROSS, usable, starts, np.asarray(targets, dtype=float),
              np.ascontiguousarray(key), keys, cells, sizes)  # fmt: skip
    return join_strays(a, moves, nx, starts, usable)
