"""Numba kernels of the area division (private; covcli.divide.darp validates and calls them).

Cells are flat indices ``iy * nx + ix``. ``moves`` is the flat uint8 move mask of the movement map
(bit k = move k of covcli.grid.MOVES is legal); ``dx``/``dy`` are the move table's offsets.
"""

from __future__ import annotations

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import MOVE_DX, MOVE_DY

INF = np.inf
# For each diagonal move k, the move (-dx_k, dy_k): the other diagonal of the same 2 x 2 square,
# taken from the cell beside the start. Filled from the move table in covcli.grid.
_CROSS = np.zeros(8, dtype=np.int64)
for _k in range(8):
    for _j in range(8):
        if MOVE_DX[_j] == -MOVE_DX[_k] and MOVE_DY[_j] == MOVE_DY[_k]:
            _CROSS[_k] = _j


@kernel
def geodesic_distances(moves, nx, dx, dy, weights, sources, passable):
    """Shortest path lengths from a set of source cells over the legal moves (Dijkstra).

    ``weights[cell, k]`` is the length of move k from ``cell``; ``passable[cell]`` False keeps a
    cell out of every path (it is neither reached nor crossed). Unreached cells get inf.
    """
    n = moves.shape[0]
    dist = np.full(n, INF)
    done = np.zeros(n, dtype=np.bool_)
    cap = 8 * n + sources.shape[0] + 1
    heap_d = np.empty(cap)
    heap_v = np.empty(cap, dtype=np.int64)
    size = 0
    for s in sources:
        if passable[s] and dist[s] > 0.0:
            dist[s] = 0.0
            size = heap_push(heap_d, heap_v, size, 0.0, s)
    while size > 0:
        d, v, size = heap_pop(heap_d, heap_v, size)
        if done[v]:
            continue
        done[v] = True
        m = moves[v]
        if m == 0:
            continue
        for k in range(8):
            if (m >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                if passable[t] and not done[t]:
                    nd = d + weights[v, k]
                    if nd < dist[t]:
                        dist[t] = nd
                        size = heap_push(heap_d, heap_v, size, nd, t)
    return dist


@kernel(inline="always")  # a few operations, called per diagonal edge of every search
def crossing_blocked(assign, moves, nx, dx, dy, a, k):
    """True when diagonal move k from cell a must not count as a connection (report 3.2.2).

    The two other cells of the 2 x 2 square belong to one other region and are joined by the
    opposite diagonal: two robots could cross at the square's centre.
    """
    b = a + dx[k]  # beside a, below or above d
    c = a + dy[k] * nx
    rb = assign[b]
    if rb < 0 or rb != assign[c] or rb == assign[a]:
        return False
    return (moves[b] >> _CROSS[k]) & 1 == 1


@kernel
def region_reached(assign, moves, nx, dx, dy, diagonal, robot, start):
    """Cells of ``robot``'s region connected to ``start`` by legal moves inside the region,
    not counting crossing diagonals. Returns a boolean mask (all False if start is not the robot's)."""
    seeds = np.full(1, start, dtype=np.int64) if assign[start] == robot else np.empty(0, dtype=np.int64)
    return _reach_within_regions(assign, moves, nx, dx, dy, diagonal, seeds)


@kernel
def assign_argmin(values, candidates):
    """Index of the smallest value per cell (first index wins ties); -1 where ``candidates`` is False."""
    n_robots, n = values.shape
    out = np.full(n, -1, dtype=np.int64)
    for v in range(n):
        if not candidates[v]:
            continue
        best = INF
        arg = -1
        for r in range(n_robots):
            if values[r, v] < best:
                best = values[r, v]
                arg = r
        out[v] = arg
    return out


@kernel
def squared_edt_1d(f):
    """Felzenszwalb-Huttenlocher 1-D squared distance transform of a sampled function."""
    n = f.shape[0]
    d = np.empty(n)
    v = np.zeros(n, dtype=np.int64)
    z = np.empty(n + 1)
    k = 0
    # skip leading infinities: the lower envelope starts at the first finite sample
    first = -1
    for q in range(n):
        if f[q] < INF:
            first = q
            break
    if first < 0:
        d[:] = INF
        return d
    v[0] = first
    z[0] = -INF
    z[1] = INF
    for q in range(first + 1, n):
        if f[q] == INF:
            continue
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = INF
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        d[q] = (q - v[k]) * (q - v[k]) + f[v[k]]
    return d


@kernel
def euclidean_distance_to_set(mask2d):
    """Exact Euclidean distance (in cells) from every cell to the nearest True cell of mask2d."""
    ny, nx = mask2d.shape
    g = np.empty((ny, nx))
    for y in range(ny):
        for x in range(nx):
            g[y, x] = 0.0 if mask2d[y, x] else INF
    for x in range(nx):
        g[:, x] = squared_edt_1d(g[:, x].copy())
    for y in range(ny):
        g[y, :] = squared_edt_1d(g[y, :].copy())
    return np.sqrt(g)


@kernel
def assign_offsets(e0, offsets, product, use_product, candidates):
    """Per cell, the robot with the smallest ``product * (e0 + offset)`` (first index wins ties);
    -1 where ``candidates`` is False. Fuses the evaluation of covcli's offset update with eq. 3.7."""
    n_robots, n = e0.shape
    out = np.full(n, -1, dtype=np.int64)
    best = np.full(n, INF)
    for r in range(n_robots):  # robot-major: walks each row of e0 in memory order
        w = offsets[r]
        for v in range(n):
            value = e0[r, v] + w
            if use_product:
                value *= product[r, v]
            if value < best[v]:
                best[v] = value
                out[v] = r
    for v in range(n):
        if not candidates[v]:
            out[v] = -1
    return out


@kernel
def reached_from_starts(assign, moves, nx, dx, dy, diagonal, starts):
    """Cells joined to their own robot's start inside their region (all robots in one pass),
    with the crossing-diagonal rule. A cell whose robot's start is not its own is never reached."""
    seeds = np.empty(starts.shape[0], dtype=np.int64)
    n_seeds = 0
    for r in range(starts.shape[0]):
        if assign[starts[r]] == r:
            seeds[n_seeds] = starts[r]
            n_seeds += 1
    return _reach_within_regions(assign, moves, nx, dx, dy, diagonal, seeds[:n_seeds])


@kernel
def _reach_within_regions(assign, moves, nx, dx, dy, diagonal, seeds):
    """Breadth-first search from the seeds, each step staying in the region of the cell it
    leaves and skipping crossing diagonals (report 3.2.2)."""
    n = moves.shape[0]
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for s in seeds:
        if not seen[s]:
            seen[s] = True
            queue[tail] = s
            tail += 1
    _grow_within_regions(assign, moves, nx, dx, dy, diagonal, seen, queue, tail)
    return seen


@kernel(inline="always")
def _grow_within_regions(assign, moves, nx, dx, dy, diagonal, seen, queue, tail):
    """The search of :func:`_reach_within_regions` from the ``tail`` cells already queued (and
    marked in ``seen``)."""
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        robot = assign[v]
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                if seen[t] or assign[t] != robot:
                    continue
                if diagonal[k] and crossing_blocked(assign, moves, nx, dx, dy, v, k):
                    continue
                seen[t] = True
                queue[tail] = t
                tail += 1


@kernel
def survey_regions(assign, moves, nx, dx, dy, diagonal, starts):
    """One iteration's look at a division, in one pass: the cells joined to their own robot's
    start (:func:`reached_from_starts`), each region's cells, and each region's cells with a
    legal move into another region (its boundary), with every cell's boundary flag. The boundary
    of the cells the search reaches is found while it looks at their neighbours; the cells it
    does not reach get a pass of their own (none once the regions are connected)."""
    n = moves.shape[0]
    n_robots = starts.shape[0]
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    sizes = np.zeros(n_robots)
    borders = np.zeros(n_robots)
    flag = np.zeros(n, dtype=np.bool_)
    tail = 0
    for r in range(n_robots):
        s = starts[r]
        if assign[s] == r and not seen[s]:
            seen[s] = True
            queue[tail] = s
            tail += 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        robot = assign[v]
        m = moves[v]
        border = False
        for k in range(8):
            if (m >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                o = assign[t]
                if o != robot:
                    if o >= 0:
                        border = True
                    continue
                if seen[t]:
                    continue
                if diagonal[k] and crossing_blocked(assign, moves, nx, dx, dy, v, k):
                    continue
                seen[t] = True
                queue[tail] = t
                tail += 1
        if border:
            borders[robot] += 1.0
            flag[v] = True
    for v in range(n):
        r = assign[v]
        if r < 0:
            continue
        sizes[r] += 1.0
        if not seen[v] and on_border(assign, moves, nx, dx, dy, v):
            borders[r] += 1.0
            flag[v] = True
    return seen, sizes, borders, flag


@kernel(inline="always")
def on_border(assign, moves, nx, dx, dy, v):
    """Does cell v belong to a region and have a legal move into another region?"""
    r = assign[v]
    if r < 0:
        return False
    m = moves[v]
    for k in range(8):
        if (m >> k) & 1:
            o = assign[v + dy[k] * nx + dx[k]]
            if o >= 0 and o != r:
                return True
    return False


@kernel
def survey_changes(assign, prev, seen, flag, sizes, borders, moves, nx, dx, dy, diagonal, starts, mark):
    """:func:`survey_regions` of ``assign`` from that of ``prev`` (``seen``, ``flag`` - each cell
    on a boundary or not -, ``sizes`` and ``borders``, all updated in place; ``prev`` becomes
    ``assign``). Only the regions with a cell next to (or at) a cell that changed robot are
    searched again: a region's search reads its own cells, their neighbours and the two other
    cells of each 2 x 2 square it crosses diagonally, all within one cell of its own cells, so
    the others are as they were. Returns how many cells changed; ``mark`` (bool, one per cell,
    all False) is scratch space and is left all False."""
    n = moves.shape[0]
    ny = n // nx
    n_robots = starts.shape[0]
    hit = np.zeros(n_robots, dtype=np.bool_)
    touched = np.empty(n, dtype=np.int64)  # cells within one cell of a change, each once
    n_touched = 0
    changed = 0
    for c in range(n):
        old = prev[c]
        new = assign[c]
        if old == new:
            continue
        changed += 1
        if old >= 0:
            sizes[old] -= 1.0
        if new >= 0:
            sizes[new] += 1.0
        y = c // nx
        x = c - y * nx
        for yy in range(max(y - 1, 0), min(y + 2, ny)):
            for xx in range(max(x - 1, 0), min(x + 2, nx)):
                w = yy * nx + xx
                if not mark[w]:
                    mark[w] = True
                    touched[n_touched] = w
                    n_touched += 1
                if assign[w] >= 0:
                    hit[assign[w]] = True
                if prev[w] >= 0:
                    hit[prev[w]] = True
    if changed == 0:
        return 0
    # boundary flags of the cells near a change (their owner may be new, or a neighbour's)
    for i in range(n_touched):
        w = touched[i]
        mark[w] = False
        if flag[w]:
            borders[prev[w]] -= 1.0
        f = on_border(assign, moves, nx, dx, dy, w)
        flag[w] = f
        if f:
            borders[assign[w]] += 1.0
    for c in range(n):
        prev[c] = assign[c]
        r = assign[c]
        if r < 0 or hit[r]:
            seen[c] = False
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for r in range(n_robots):
        s = starts[r]
        if hit[r] and assign[s] == r and not seen[s]:
            seen[s] = True
            queue[tail] = s
            tail += 1
    _grow_within_regions(assign, moves, nx, dx, dy, diagonal, seen, queue, tail)
    return changed


@kernel
def bfs_hops(moves, nx, dx, dy, sources, passable):
    """Breadth-first number of moves from the nearest source cell over the legal moves (the
    report's BFS distances of eq. 3.10); inf where unreached."""
    return bfs_hops_within(moves, nx, dx, dy, sources, passable, moves.shape[0])


@kernel
def bfs_hops_within(moves, nx, dx, dy, sources, passable, limit):
    """:func:`bfs_hops` for the whole layers up to the first one after more than ``limit`` cells
    have been searched (inf beyond them): a ball around the sources at the cost of its size."""
    n = moves.shape[0]
    dist = np.full(n, INF)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for s in sources:
        if passable[s] and dist[s] == INF:
            dist[s] = 0.0
            queue[tail] = s
            tail += 1
    head = 0
    layer = 0.0
    while head < tail:
        v = queue[head]
        if dist[v] > layer:  # every cell of the next layer is labelled once this layer is done
            layer = dist[v]
            if head > limit:
                break
        head += 1
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                if passable[t] and dist[t] == INF:
                    dist[t] = dist[v] + 1.0
                    queue[tail] = t
                    tail += 1
    return dist


@kernel
def region_moves(assign, moves, nx, dx, dy, diagonal):
    """Per cell, the legal moves into the cell's own region, without the diagonals that do not
    count under the crossing rule (report 3.2.2); 0 outside the regions."""
    out = np.zeros(moves.shape[0], dtype=np.uint8)
    for v in range(moves.shape[0]):
        r = assign[v]
        if r < 0:
            continue
        m = moves[v]
        keep = 0
        for k in range(8):
            if (m >> k) & 1 and assign[v + dy[k] * nx + dx[k]] == r:
                if diagonal[k] and crossing_blocked(assign, moves, nx, dx, dy, v, k):
                    continue
                keep |= 1 << k
        out[v] = keep
    return out
