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
   cell index) and continue from there; the cells on the way are revisits. Of the equally short
   paths, the one that turns least: a plain shortest path zig-zags between equally long mixes of
   straight and diagonal moves, and the robot pays every turn (eq. 4.3). Measured on the arena at
   0.2 m (80 single-robot start poses, benchmarks/bench_plan.py's sample): the chosen paths' action
   cost drops from 708.8 to 702.5 on average, overlap 10.48 % -> 10.52 %, and the Null heuristic
   gets the lowest action cost at w = 0.1 far more often (the report's Table 4.4 finding).

"Allowed moves" are the division's ``moves``: legal moves that stay inside the robot's region and
do not cross another region's diagonal. The kernel is private; :func:`plan_path` validates.
"""

from __future__ import annotations

import math

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import MOVE_DX, MOVE_DY, MOVE_LENGTH

#: Direction of each move (radians), from the one move table.
MOVE_ANGLE = np.arctan2(MOVE_DY.astype(float), MOVE_DX.astype(float))
_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_LEN = MOVE_LENGTH.astype(np.float64)
_QUARTER = math.pi / 4.0
#: Relative tolerance for "as short as the shortest path" in the escape search (path lengths are
#: sums of 1 and sqrt 2, added in different orders).
_SAME = 1e-9


@kernel
def _turn(heading, angle):
    """Absolute angle between two directions, in [0, pi]."""
    d = (angle - heading) % (2.0 * math.pi)
    if d > math.pi:
        d = 2.0 * math.pi - d
    return d


@kernel
def _action_cost(heading, k, angles, lengths):
    return lengths[k] + _turn(heading, angles[k]) / (math.pi / 4.0)


@kernel
def nearest_uncovered(moves, nx, dx, dy, lengths, angles, turn_units, source, heading, covered,
                      dist, done, touched, pos, order, best, via, hd, hv, back):  # fmt: skip
    """The escape from a dead end: the least-turning shortest path to the nearest uncovered cell.

    1. Dijkstra over cells from ``source`` (move lengths 1 and sqrt 2, ties by cell index) until
       every uncovered cell as near as the nearest one is taken (uncovered cells are ends, not
       ways through).
    2. Over the cells taken, in the order taken, the least turning (eq. 4.3's turn term, in
       eighths) of a shortest path arriving at each cell by each move, starting from ``heading``
       at ``source``. A move u -> v is on a shortest path when dist[u] + length == dist[v]
       (within ``_SAME`` relative). Ties go to the lower move index.
    3. The target: the nearest uncovered cell with the least turning; ties to the first taken.

    Scratch space (left clean for the next call): ``dist``/``done``/``pos`` over the grid
    (``pos`` all -1), ``touched`` over the grid, ``order`` over the region, ``best``/``via`` 8 per
    region cell, the heap ``hd``/``hv``. Returns ``(target, steps, heading at the target)``: the
    cells after ``source`` up to the target are ``back[:steps]`` in reverse order; target is -1
    when no uncovered cell can be reached.
    """
    n_touched = 0
    n_taken = 0
    dist[source] = 0.0
    touched[n_touched] = source
    n_touched += 1
    size = heap_push(hd, hv, 0, 0.0, source)
    nearest = np.inf
    while size > 0:
        d, v, size = heap_pop(hd, hv, size)
        if d > nearest * (1.0 + _SAME):
            break  # every uncovered cell as near as the nearest one is taken
        if done[v]:
            continue
        done[v] = True
        pos[v] = n_taken
        order[n_taken] = v
        n_taken += 1
        if not covered[v]:
            nearest = min(nearest, d)
            continue  # a candidate target: not a way through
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
                    size = heap_push(hd, hv, size, nd, t)
    steps = 0
    end_heading = heading
    target = -1
    if nearest < np.inf:
        # least turning per (cell taken, arriving move), in the order the cells were taken
        for p in range(1, n_taken):
            v = order[p]
            x = v % nx
            y = v // nx
            for k in range(8):
                best[8 * p + k] = np.inf
                via[8 * p + k] = -1
                u = (y - dy[k]) * nx + (x - dx[k])
                if x - dx[k] < 0 or x - dx[k] >= nx or u < 0 or u >= moves.shape[0]:
                    continue
                if pos[u] < 0 or pos[u] >= p or not covered[u] or not (moves[u] >> k) & 1:
                    continue
                if abs(dist[u] + lengths[k] - dist[v]) > _SAME * dist[v]:
                    continue
                if pos[u] == 0:
                    best[8 * p + k] = _turn(heading, angles[k]) / _QUARTER
                    via[8 * p + k] = 8
                    continue
                q = pos[u]
                for h in range(8):
                    c = best[8 * q + h] + turn_units[h, k]
                    if c < best[8 * p + k]:
                        best[8 * p + k] = c
                        via[8 * p + k] = h
        # the target: of the nearest uncovered cells, the one reached with the least turning
        # (ties: the first taken), and the move it is reached by
        k = -1
        least = np.inf
        for p in range(1, n_taken):
            if not covered[order[p]]:
                for h in range(8):
                    if best[8 * p + h] < least:
                        least = best[8 * p + h]
                        target = order[p]
                        k = h
        end_heading = angles[k]
        v = target
        while v != source:
            back[steps] = v
            steps += 1
            h = via[8 * pos[v] + k]
            v = v - dy[k] * nx - dx[k]
            k = h
    for i in range(n_touched):
        dist[touched[i]] = np.inf
        done[touched[i]] = False
        pos[touched[i]] = -1
    return target, steps, end_heading


@kernel(nogil=True)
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
    turn_units = np.empty((8, 8))
    for h in range(8):
        for k in range(8):
            turn_units[h, k] = _turn(angles[h], angles[k]) / _QUARTER
    dist = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    pos = np.full(n, -1, dtype=np.int64)
    cells = remaining + 1  # searches stay inside the region: size the scratch space by it
    hd = np.empty(8 * cells + 1)
    hv = np.empty(8 * cells + 1, dtype=np.int64)
    touched = np.empty(cells, dtype=np.int64)
    order = np.empty(cells, dtype=np.int64)
    best = np.empty(8 * cells)
    via = np.empty(8 * cells, dtype=np.int64)
    back = np.empty(cells, dtype=np.int64)
    current = start
    while remaining > 0:
        m = moves[current]
        x = current % nx
        y = current // nx
        best_k = -1
        best_cost = np.inf
        for k in range(8):
            if (m >> k) & 1:
                t = (y + dy[k]) * nx + (x + dx[k])
                if covered[t]:
                    continue
                cost = weight * _action_cost(heading, k, angles, lengths) + field[t]
                if cost < best_cost:
                    best_cost = cost
                    best_k = k
        if best_k >= 0:
            current = (y + dy[best_k]) * nx + (x + dx[best_k])
            heading = angles[best_k]
            steps = 1
            back[0] = current
        else:
            target, steps, heading = nearest_uncovered(
                moves, nx, dx, dy, lengths, angles, turn_units, current, heading, covered,
                dist, done, touched, pos, order, best, via, hd, hv, back,
            )  # fmt: skip
            if target < 0:
                break  # the rest of the region cannot be reached (the caller checks)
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


@kernel(nogil=True)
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
