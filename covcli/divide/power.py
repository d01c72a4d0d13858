"""Power division: the fair additively weighted Voronoi division on smooth geodesic distances.

A division that gives robot i the cells where ``T_i + w_i`` is smallest, ``T_i`` a distance from
robot i's start and ``w_i`` one number per robot, is an optimal transport of the cells to the
robots; the right offsets ``w`` make every region its target size. On the grid's own metric
(moves of 1 and sqrt 2) this fails exactly where it matters: the difference ``T_i - T_j`` of two
robots that start side by side is constant over whole cones of cells, so an offset moves a cone
at once and the inner robots of a dock get strips or nothing. This module uses instead:

1. **Smooth distances** (:func:`travel_times`): the fast marching method (first-order upwind
   solution of the eikonal equation ``|grad T| = 1``) over the cells and legal moves, so ``T`` is
   close to the shortest Euclidean path length around obstacles and ``T_i - T_j`` varies
   smoothly: boundaries become hyperbola-like curves and the regions of a dock fan out.
2. **Offsets by Newton's method** (:func:`power_division`): the sizes' derivatives are the
   lengths of the borders between regions (cells within ``BAND`` of a tie, per unit of offset),
   a graph Laplacian; each step solves it for the size errors, with a step-halving line search
   on the sum of squared errors.

The result is close to fair and usually connected; covcli.divide.balance then joins stray cells
and moves the last cells. Used as one of the starting divisions of covcli.divide.portfolio.
"""

from __future__ import annotations

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import MOVE_DX, MOVE_DY, MOVE_NAMES

#: Width of the band of near-tied cells that measures the border lengths (cells).
BAND = 1.0
#: Newton steps at most; each costs one assignment pass over the cells.
MAX_STEPS = 40

_AXES = np.array([MOVE_NAMES.index(name) for name in ("left", "right", "down", "up")], dtype=np.int64)


@kernel
def _fast_marching(moves, nx, dx, dy, axes, source, passable):
    """Travel times from ``source`` (fast marching, unit speed, cells of size 1): each cell's
    time solves the upwind quadratic with its smallest known neighbours along x and along y
    (joined by legal moves), or the one-sided update where only one axis is known."""
    n = moves.shape[0]
    t = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    cap = 4 * n + 2
    hd = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    t[source] = 0.0
    size = heap_push(hd, hv, 0, 0.0, source)
    while size > 0:
        d, v, size = heap_pop(hd, hv, size)
        if done[v]:
            continue
        done[v] = True
        m = moves[v]
        x = v % nx
        y = v // nx
        for a in range(4):
            k = axes[a]
            if not (m >> k) & 1:
                continue
            u = (y + dy[k]) * nx + (x + dx[k])
            if done[u] or not passable[u]:
                continue
            # smallest frozen neighbour of u along x and along y
            mu = moves[u]
            ux = u % nx
            uy = u // nx
            tx = np.inf
            ty = np.inf
            for b in range(4):
                kb = axes[b]
                if (mu >> kb) & 1:
                    w = (uy + dy[kb]) * nx + (ux + dx[kb])
                    if done[w]:
                        if b < 2:
                            if t[w] < tx:
                                tx = t[w]
                        elif t[w] < ty:
                            ty = t[w]
            lo = min(tx, ty)
            hi = max(tx, ty)
            # both axes when they are close: (T - tx)^2 + (T - ty)^2 = 1; else from the nearer one
            cand = 0.5 * (tx + ty + np.sqrt(2.0 - (tx - ty) ** 2)) if hi - lo < 1.0 else lo + 1.0
            if cand < t[u]:
                t[u] = cand
                size = heap_push(hd, hv, size, cand, u)
    return t


def travel_times(usable, moves, nx, starts) -> np.ndarray:
    """Fast-marching travel time from each start over the usable cells (one row per robot, in
    cells; inf where unreachable)."""
    usable = np.ascontiguousarray(usable, dtype=np.bool_)
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    out = np.empty((len(starts), usable.size))
    for r, s in enumerate(starts):
        out[r] = _fast_marching(moves, nx, MOVE_DX, MOVE_DY, _AXES, int(s), usable)
    return out


@kernel
def _assign(times, offsets, candidates, starts, band):
    """Assignment to the smallest ``times + offsets``, sizes, and the border densities: for each
    pair, the cells whose best two robots are that pair and within ``band`` of a tie."""
    n_robots, n = times.shape
    out = np.full(n, -1, dtype=np.int64)
    sizes = np.zeros(n_robots)
    border = np.zeros((n_robots, n_robots))
    for v in range(n):
        if not candidates[v]:
            continue
        b1 = -1
        b2 = -1
        v1 = np.inf
        v2 = np.inf
        for r in range(n_robots):
            val = times[r, v] + offsets[r]
            if val < v1:
                v2 = v1
                b2 = b1
                v1 = val
                b1 = r
            elif val < v2:
                v2 = val
                b2 = r
        out[v] = b1
        if b2 >= 0 and v2 - v1 < band:
            border[b1, b2] += 1.0
            border[b2, b1] += 1.0
    for r in range(n_robots):
        out[starts[r]] = r
    for v in range(n):
        if out[v] >= 0:
            sizes[out[v]] += 1.0
    return out, sizes, border


def power_division(times, candidates, starts, targets) -> tuple[np.ndarray, int]:
    """(assignment, Newton steps) of the module docstring for travel times ``times`` (one row
    per robot) over the candidate cells (flat bool)."""
    times = np.ascontiguousarray(np.where(np.isfinite(times), times, 1e12))
    candidates = np.ascontiguousarray(candidates, dtype=np.bool_)
    starts = np.asarray(starts, dtype=np.int64)
    targets = np.asarray(targets, dtype=float)
    n_robots = len(starts)
    w = np.zeros(n_robots)
    a, sizes, border = _assign(times, w, candidates, starts, BAND)
    err = sizes - targets
    base = float(np.sum(err**2))
    radius = 4.0  # trust region: the largest change of one offset in a step (cells)
    steps = 0
    for steps in range(1, MAX_STEPS + 1):  # noqa: B007 (the count is returned)
        if np.max(np.abs(err)) <= 0.5:
            break
        # d sizes / d w = -L, L the Laplacian of the border densities; damped (Levenberg-
        # Marquardt) so that robots with short borders do not take huge steps
        lap = (np.diag(border.sum(axis=1)) - border) / (2.0 * BAND)
        damp = 1e-3 * max(1.0, float(np.max(np.diag(lap))))
        delta = np.linalg.solve(lap + damp * np.eye(n_robots), err)
        delta -= delta.mean()
        top = float(np.max(np.abs(delta)))
        accepted = False
        while radius > 1e-3:
            trial = w + delta * min(1.0, radius / max(top, 1e-12))
            a2, s2, b2 = _assign(times, trial, candidates, starts, BAND)
            e2 = s2 - targets
            value = float(np.sum(e2**2))
            if value < base:
                w, a, sizes, border, err, base = trial, a2, s2, b2, e2, value
                radius = min(2.0 * radius, 1e6)
                accepted = True
                break
            radius *= 0.5
        if not accepted:
            break
    return a, steps
