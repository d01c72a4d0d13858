"""The greedy, epsilon*-based coverage planner (report section 4.2), one robot at a time.

From the start cell and the start heading, repeat until every cell of the region is covered:

1. among the *uncovered* neighbours reachable by one allowed move, go to the one with the lowest
   ``w * action_cost + heuristic`` (eq. 4.4), where the action cost of a move is
   ``length / cell + turn / (pi / 4)`` (eq. 4.3): 1 or sqrt 2 for the step, plus the angle between
   the robot's current heading and the move's direction in units of 45 degrees. The heading is the
   true current one (diagonal headings included), so a straight diagonal step costs sqrt 2 and
   no turn. Ties go to the lower move bit (covcli.grid.MOVES order);
2. at a dead end (no uncovered neighbour), take the shortest path through the region to the
   nearest uncovered cell (Dijkstra over the allowed moves with lengths 1 and sqrt 2; ties by
   cell index) and continue from there. The cells on the way are revisits.

"Allowed moves" are the division's ``moves``: legal moves that stay inside the robot's region and
do not cross another region's diagonal. The kernel is private; :func:`plan_path` validates.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from covcli._heap import heap_pop, heap_push
from covcli.grid import MOVE_DX, MOVE_DY, MOVE_LENGTH

#: Direction of each move (radians), from the one move table.
MOVE_ANGLE = np.arctan2(MOVE_DY.astype(float), MOVE_DX.astype(float))
_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_LEN = MOVE_LENGTH.astype(np.float64)
_QUARTER = math.pi / 4.0


@njit(cache=True)
def _turn(heading, angle):
    """Absolute angle between two directions, in [0, pi]."""
    d = (angle - heading) % (2.0 * math.pi)
    if d > math.pi:
        d = 2.0 * math.pi - d
    return d


@njit(cache=True)
def _action_cost(heading, k, angles, lengths):
    return lengths[k] + _turn(heading, angles[k]) / (math.pi / 4.0)


@njit(cache=True)
def nearest_uncovered(moves, nx, dx, dy, lengths, source, covered, dist, prev, done, hd, hv, touched):
    """Shortest path from ``source`` to the nearest uncovered cell over the allowed moves.

    Returns the target cell (-1 if none). ``dist``/``prev``/``done``/``hd``/``hv``/``touched`` are
    scratch arrays (``dist`` and ``done`` are reset here for the cells touched); the path is read
    back through ``prev``.
    """
    n_touched = 0
    dist[source] = 0.0
    prev[source] = -1
    touched[n_touched] = source
    n_touched += 1
    size = heap_push(hd, hv, 0, 0.0, source)
    target = -1
    while size > 0:
        d, v, size = heap_pop(hd, hv, size)
        if done[v]:
            continue
        done[v] = True
        if not covered[v]:
            target = v
            break
        m = moves[v]
        x = v % nx
        y = v // nx
        for k in range(8):
            if (m >> k) & 1:
                t = (y + dy[k]) * nx + (x + dx[k])
                if done[t]:
                    continue
                nd = d + lengths[k]
                if nd < dist[t]:
                    if dist[t] == np.inf:
                        touched[n_touched] = t
                        n_touched += 1
                    dist[t] = nd
                    prev[t] = v
                    size = heap_push(hd, hv, size, nd, t)
    # leave the scratch arrays clean for the next search, but keep prev for the caller
    for i in range(n_touched):
        dist[touched[i]] = np.inf
        done[touched[i]] = False
    return target


@njit(cache=True, nogil=True)
def greedy_path(moves, nx, region, start, heading, field, weight, dx, dy, lengths, angles):
    """Waypoints (flat cell indices) of one greedy coverage path; see the module docstring."""
    n = moves.shape[0]
    covered = np.zeros(n, dtype=np.bool_)
    for v in range(n):
        if not region[v]:
            covered[v] = True  # outside the region: nothing to cover (and never entered)
    remaining = 0
    for v in range(n):
        if not covered[v]:
            remaining += 1
    path = np.empty(max(16, 4 * remaining), dtype=np.int64)
    length = 0
    path[length] = start
    length += 1
    if not covered[start]:
        covered[start] = True
        remaining -= 1
    dist = np.full(n, np.inf)
    prev = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    cells = remaining + 1  # searches stay inside the region: size the scratch space by it
    hd = np.empty(8 * cells + 1)
    hv = np.empty(8 * cells + 1, dtype=np.int64)
    touched = np.empty(cells, dtype=np.int64)
    back = np.empty(cells, dtype=np.int64)
    current = start
    while remaining > 0:
        m = moves[current]
        x = current % nx
        y = current // nx
        best_k = -1
        best = np.inf
        for k in range(8):
            if (m >> k) & 1:
                t = (y + dy[k]) * nx + (x + dx[k])
                if covered[t]:
                    continue
                cost = weight * _action_cost(heading, k, angles, lengths) + field[t]
                if cost < best:
                    best = cost
                    best_k = k
        if best_k >= 0:
            current = (y + dy[best_k]) * nx + (x + dx[best_k])
            heading = angles[best_k]
            steps = 1
            back[0] = current
        else:
            target = nearest_uncovered(
                moves, nx, dx, dy, lengths, current, covered, dist, prev, done, hd, hv, touched
            )
            if target < 0:
                break  # the rest of the region cannot be reached (the caller checks)
            steps = 0
            v = target
            while v != current:
                back[steps] = v
                steps += 1
                v = prev[v]
            # heading after the escape: direction of its last move
            last_from = prev[target]
            lx = target % nx - last_from % nx
            ly = target // nx - last_from // nx
            for k in range(8):
                if dx[k] == lx and dy[k] == ly:
                    heading = angles[k]
            current = target
        if length + steps > path.shape[0]:
            bigger = np.empty(2 * (length + steps), dtype=np.int64)
            bigger[:length] = path[:length]
            path = bigger
        for i in range(steps - 1, -1, -1):
            path[length] = back[i]
            length += 1
            if not covered[back[i]]:
                covered[back[i]] = True
                remaining -= 1
    return path[:length].copy()


def plan_path(
    moves: np.ndarray,
    nx: int,
    region: np.ndarray,
    start: int,
    heading_deg: float,
    field: np.ndarray,
    weight: float,
) -> np.ndarray:
    """One greedy path (flat cell indices) over a region from flat cell ``start``.

    ``moves`` is the flat uint8 mask of allowed moves, ``region`` a flat boolean mask, ``field``
    the flat heuristic values, ``nx`` the grid width, ``heading_deg`` the start heading.
    """
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    region = np.ascontiguousarray(region, dtype=np.bool_)
    field = np.ascontiguousarray(field, dtype=np.float64)
    if not (moves.shape == region.shape == field.shape) or moves.ndim != 1:
        raise ValueError("moves, region and field must be flat arrays of one entry per cell")
    if not region[start]:
        raise ValueError("the start cell must belong to the region")
    return greedy_path(
        moves,
        int(nx),
        region,
        int(start),
        math.radians(heading_deg),
        field,
        float(weight),
        _DX,
        _DY,
        _LEN,
        MOVE_ANGLE,
    )


@njit(cache=True, nogil=True)
def path_stats(path, nx, heading, dx, dy, lengths, angles):
    """(waypoints, revisits, length in cells, action cost, turns, turning radians) of a path:
    the fast twin of covcli.plan.metrics.path_metrics, used to rank the candidates."""
    n = path.shape[0]
    seen = np.zeros(int(path.max()) + 1 if n else 1, dtype=np.bool_)
    revisits = 0
    for i in range(n):
        if seen[path[i]]:
            revisits += 1
        seen[path[i]] = True
    length = 0.0
    action = 0.0
    turns = 0
    turning = 0.0
    for i in range(n - 1):
        a = path[i]
        b = path[i + 1]
        ddx = b % nx - a % nx
        ddy = b // nx - a // nx
        for k in range(8):
            if dx[k] == ddx and dy[k] == ddy:
                t = _turn(heading, angles[k])
                length += lengths[k]
                action += lengths[k] + t / (math.pi / 4.0)
                if t > 1e-9:
                    turns += 1
                    turning += t
                heading = angles[k]
                break
    return n, revisits, length, action, turns, turning


def candidate_stats(path: np.ndarray, nx: int, heading_deg: float):
    return path_stats(np.ascontiguousarray(path, dtype=np.int64), int(nx), math.radians(heading_deg), _DX, _DY, _LEN,
                      MOVE_ANGLE)  # fmt: skip
