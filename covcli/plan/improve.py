"""Improving a coverage path: its order of first visits, by 2-opt and Or-opt on exact distances.

What a coverage path costs is fixed by the order in which it first reaches each cell: between two
consecutive first visits it can always take a shortest path through the region (that is what the
greedy planner's dead-end escapes do, less well). So a path is improved by improving that order,
an open travelling-salesman path from the start cell under the region's shortest-path metric
(moves of length 1 and sqrt 2 over the region's own legal moves):

1. :func:`_region_distances` - the exact distance between every two cells of the region
   (Dijkstra from each cell, numba; an N x N float32 matrix, up to :data:`MAX_CELLS` cells).
   A larger region gets the same distances on demand instead (:func:`_sparse_oracle`): each
   cell keeps the exact distances around it, and any other pair is searched (A* guided by
   landmarks) the first time a move needs it - only when a lower bound says the move can pay;
2. :func:`_improve_order` - 2-opt (reverse a stretch of the order) and Or-opt (move a run of 1-3
   cells elsewhere, also reversed), trying for each cell only its :data:`NEIGHBOURS` nearest
   cells as new neighbours, first improvement, until no move makes the order cheaper or the
   work bound is spent. The price of an order is the robot's time in cell lengths: its length
   plus its turning at the robot's turn rate (:func:`_turning`; legs as straight lines between
   cell centres, exact for the single moves most legs are). A move changes the turns at a few
   cells only (:func:`_reversal_turns`, :func:`_or_turns`), so its price is known in constant
   time. After a kick of the iterated local search only the cells beside the kick's joins are
   tried, then those whose neighbours changed (don't-look bits; large regions search so from the
   start, in rounds: :func:`_rounds`);
3. :func:`_expand` - consecutive cells joined again by a shortest path (Dijkstra).

The orders improved are the greedy candidates' and two constructions of covcli's own
(:func:`_sweeps`): the region's cells row by row and column by column, each line the other way
from the one before (a boustrophedon). On open floor the greedy planner sweeps diagonally or in
short runs; the local search shortens such a path but cannot straighten it (on a 7,045-cell
region of den520d: 9,959 m and 1,841 turns -> 7,309 m and 3,319 turns), while from a sweep it
reaches long straight runs that are shorter and turn less (7,127 m and 1,197 turns there).
Sweeps whose lines are broken into many pieces (mazes) are skipped (:data:`SWEEP_JUMPS`).

Regions above :data:`ONE_ROUND_CELLS` cells get one round of that search (the later rounds of a
236,000-cell region gain half a percent for as long again).

:func:`improve_paths` keeps a result only if it is no longer than the greedy path and quicker
for the trajectory stage's robot (length at its speed plus turning at its turn rate), so the
greedy path is never made slower, with or without turning time.
"""

from __future__ import annotations

import math

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, moves_between
from covcli.plan.metrics import mission_time

#: Largest region improved with its full distance matrix (4 N^2 bytes: 100 MB at 5,000 cells);
#: larger ones get their distances on demand (_sparse_oracle).
MAX_CELLS = 5000
#: Regions above this many cells get a single round of the local search (_rounds): on the 1024 x
#: 1024 map's four regions of 236,000 cells the first round takes about 8 s each and cuts the greedy
#: path's mission time by 16 %, the three rounds after it as long again for 0.5 % more.
ONE_ROUND_CELLS = 120_000
#: New neighbours tried per cell in 2-opt and Or-opt.
NEIGHBOURS = 10
#: Passes over the order at most (each pass tries every cell once).
MAX_PASSES = 60
#: Passes of a round of a large region's local search at most (most try a few cells: see _rounds).
ROUND_PASSES = 1200
#: Passes per call of a large region's round under a time limit (the time is looked at between
#: calls; each call also sets up the positions and turns of every cell again).
TIMED_PASSES = 1
#: A large region's rounds end once one moves fewer than this share of its cells (the last rounds
#: of 98,000 cells cost 2 s each for a few dozen moves).
ROUND_STOP = 0.001
#: Kicks of the iterated local search on the kept order: KICKS, fewer on large regions (at most
#: KICK_WORK / cells), a count and not a time so that the same inputs give the same plan.
KICKS = 200
KICK_WORK = 200_000
#: Boustrophedon constructions (_sweeps, by rows and by columns) improved beside the greedy
#: candidates, on regions up to SWEEP_CELLS cells (above it a sweep would cost as long as the
#: greedy path's own improvement, which is most of the plan's time on a 1024 x 1024 map); above
#: MAX_CELLS only the one with fewer jumps (see SWEEP_JUMPS).
SWEEPS = True
SWEEP_CELLS = ONE_ROUND_CELLS
#: ... and only a sweep whose lines are mostly joined: at most this share of its steps may jump
#: (not one legal move apart). Open floors jump at 2-5 % of their steps, mazes at 20-27 %, where
#: a sweep is a poor start and its far pairs make a large region's distances on demand slow.
SWEEP_JUMPS = 0.1

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_LEN = np.where(DIAGONAL, math.sqrt(2.0), 1.0)
#: _UNIT_TURN[ax + 1, ay + 1, bx + 1, by + 1]: the turning between two single moves (a table:
#: most legs of an order are single moves, and the local search prices many turns)
_UNIT_TURN = np.zeros((3, 3, 3, 3))
for _a in np.ndindex(3, 3, 3, 3):
    _ax, _ay, _bx, _by = (c - 1 for c in _a)
    _UNIT_TURN[_a] = abs(math.atan2(_ax * _by - _ay * _bx, _ax * _bx + _ay * _by))

# The distance matrix is float32. Where its values meet a Python float (eps, a sum) the kernels
# convert them with float(): numba compares and sums them as doubles anyway, and numpy, running the
# same kernel interpreted (covcli._jit), would otherwise round the Python float to float32.


def _region_distances(cells, local, moves, nx, dx, dy, length):
    """dist[i, j]: shortest path length from cells[i] to cells[j] over the moves (inf if none)."""
    return _bucket_distances(cells, local, moves, nx, dx, dy, length)


@kernel(inline="always")
def _bucket_search(
    source, radius, cells, local, moves, nx, dx, dy, length, best, done, seen, settled, ring, fill
):
    """Dijkstra from local cell ``source`` up to ``radius`` (inf: the whole region) with a bucket
    queue instead of a heap: every move is at least 1 long and at most sqrt 2 < 2, so the cells
    whose distance lies in [k, k + 1) can no longer improve one another once the bucket k is
    reached (anything relaxed from them lands in bucket k + 1 or k + 2), and three buckets in a
    ring hold all that is pending. Each label is the same smallest sum as a heap search finds (the
    same float64 additions, the same tolerance: :func:`_heap_distances`), without the heap's log n
    per move. Leaves the labels in ``best``, the cells settled in ``settled`` (in the order they
    were) and every cell labelled in ``seen``; returns (labelled, settled). The caller resets
    ``best`` (inf) and ``done`` (False) at the labelled cells."""
    n_seen = 1
    n_settled = 0
    seen[0] = source
    best[source] = 0.0
    fill[:] = 0
    ring[0, 0] = source
    fill[0] = 1
    pending = 1
    k = 0
    while pending > 0 and k <= radius:
        b = k % 3
        while fill[b] > 0:
            fill[b] -= 1
            pending -= 1
            i = ring[b, fill[b]]
            if done[i] or int(best[i]) != k:
                continue  # settled already, or a stale entry of a label that improved
            d = best[i]
            if d > radius:
                continue  # beyond the search (only in the last bucket it looks at)
            done[i] = True
            settled[n_settled] = i
            n_settled += 1
            v = cells[i]
            mv = moves[v]
            for q in range(8):
                if (mv >> q) & 1:
                    j = local[v + dy[q] * nx + dx[q]]
                    if j >= 0 and not done[j]:
                        nd = d + length[q]
                        if nd < best[j] - 1e-12:
                            if best[j] == np.inf:
                                seen[n_seen] = j
                                n_seen += 1
                            best[j] = nd
                            t = int(nd) % 3
                            ring[t, fill[t]] = j
                            fill[t] += 1
                            pending += 1
        k += 1
    return n_seen, n_settled


@kernel(nogil=True)
def _bucket_distances(cells, local, moves, nx, dx, dy, length):
    """dist[i, j]: shortest path length from cells[i] to cells[j] over the moves through
    ``cells``, inf where there is no path: :func:`_bucket_search` from each cell, 1.5-3 x quicker
    than a heap on regions of thousands of cells, where these matrices are most of the
    improvement's time."""
    n = cells.shape[0]
    dist = np.full((n, n), np.inf, dtype=np.float32)
    best = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    seen = np.empty(n, dtype=np.int64)
    settled = np.empty(n, dtype=np.int64)
    ring = np.empty((3, 8 * n + 8), dtype=np.int64)
    fill = np.zeros(3, dtype=np.int64)
    for s in range(n):
        n_seen, n_settled = _bucket_search(
            s, np.inf, cells, local, moves, nx, dx, dy, length, best, done, seen, settled, ring, fill
        )
        for t in range(n_settled):
            i = settled[t]
            dist[s, i] = best[i]
        for t in range(n_seen):
            best[seen[t]] = np.inf
            done[seen[t]] = False
    return dist


@kernel(nogil=True)
def _nearest(dist, k):
    """For each cell the k others nearest to it (ties: lower index), as an (n, k) array."""
    n = dist.shape[0]
    k = min(k, n - 1)
    out = np.empty((n, max(k, 0)), dtype=np.int64)
    for i in range(n):
        bd = np.full(k, np.inf)
        bi = np.full(k, -1, dtype=np.int64)
        for j in range(n):
            if j == i:
                continue
            d = dist[i, j]
            if d < bd[k - 1]:
                p = k - 1
                while p > 0 and bd[p - 1] > d:
                    bd[p] = bd[p - 1]
                    bi[p] = bi[p - 1]
                    p -= 1
                bd[p] = d
                bi[p] = j
        out[i, :] = bi
    return out


# The local search reads distances with :func:`_d` from ``dist``, ``oracle``, ``table`` and
# ``search``. A region of at most MAX_CELLS cells has its full matrix as ``dist`` (``oracle[0]``
# None; the rest unused). A larger one has none; ``dist`` is then, per cell (float32 rows):
#   - its x and y;
#   - its *box*: the exact distances to the cells of the square of side 2 * BOX + 1 around it that
#     lie within BOX_RADIUS (-1 where not);
#   - its distances from LANDMARKS landmark cells (far apart), whose differences bound the
#     distance between any two cells from below (the triangle inequality, as in ALT searches).
# Any other pair is searched the first time it is asked for (A* guided by that bound, with the
# arrays of ``search``) and kept in ``table``, a hash table (float64: key, value, key, value, ...,
# then its count; cleared when half full). Both give the same exact distances. ``oracle`` holds
# scalars only: (kind, half, cells, capacity). (The lookup is small and inlined; the search is a
# call made on a miss only.)

#: Half the side of the square of exact distances each cell of a large region keeps.
BOX = 3
#: Those searches stop at this distance (further cells of the square are searched on demand; the
#: square's corners are 3 sqrt 2 = 4.24 away in the open). 9 cost a 236,000-cell region 4.2 s of
#: searches against 1.9 s, and the same rounds took as long: few pairs of the square need a detour.
BOX_RADIUS = 5.0
#: Landmarks of a large region (8 float32 per cell).
LANDMARKS = 8


def _dense_oracle():
    """(oracle, table, search) of a region whose ``dist`` is its full matrix (all unused)."""
    i64, f64 = np.zeros(0, np.int64), np.zeros(0)
    return (None, 0, 0, 0), f64, (0, i64, i64, np.zeros(0, np.uint8), f64, i64, f64, i64)


def _sparse_oracle(cells, local, moves, nx):
    """(dist, oracle, table, search, near) of a region too large for its matrix (see above);
    ``near`` holds each cell's NEIGHBOURS nearest cells as :func:`_nearest` finds them in the
    full matrix."""
    n, nx = len(cells), int(nx)
    box, near = _box_search(cells, local, moves, nx, BOX, float(BOX_RADIUS), NEIGHBOURS)
    # landmarks, each the cell farthest from those before (the first: farthest from cell 0)
    marks = np.empty((n, LANDMARKS), dtype=np.float64)
    nearest_mark = _distances_from(cells, local, moves, nx, 0)
    for q in range(LANDMARKS):
        marks[:, q] = _distances_from(cells, local, moves, nx, int(np.argmax(nearest_mark)))
        nearest_mark = np.minimum(nearest_mark, marks[:, q]) if q else marks[:, q]
    xy = np.stack([cells % nx, cells // nx], axis=1)
    dist = np.concatenate([xy, box, marks], axis=1).astype(np.float32)
    cap = 1 << max(16, (8 * n).bit_length())
    table = np.full(2 * cap + 1, -1.0)
    table[2 * cap] = 0.0
    search = (nx, cells, local, moves, np.full(n, np.inf), np.empty(n, np.int64), np.empty(8 * n + 8),
              np.empty(8 * n + 8, np.int64))  # fmt: skip
    return dist, (1, BOX, n, cap), table, search, near


@kernel(inline="always")
def _d(dist, oracle, table, search, a, b):
    """The distance between cells a and b (local indices), float32 (see above)."""
    if oracle[0] is None:  # (a type, so numba compiles one branch or the other)
        return dist[a, b]
    half = oracle[1]
    ox = int(dist[b, 0] - dist[a, 0])
    oy = int(dist[b, 1] - dist[a, 1])
    if -half <= ox <= half and -half <= oy <= half:
        v = dist[a, 2 + (oy + half) * (2 * half + 1) + ox + half]
        if v >= 0.0:
            return v
    return _far(dist, oracle, table, search, a, b)


@kernel
def _far(dist, oracle, table, search, a, b):
    """:func:`_d` of a pair outside the box: the table's value, else searched and kept."""
    n, cap = oracle[2], oracle[3]
    key = min(a, b) * n + max(a, b)
    h = (((key ^ (key >> 20)) * 40503) >> 4) & (cap - 1)
    while table[2 * h] >= 0.0:
        if table[2 * h] == key:
            return np.float32(table[2 * h + 1])
        h = (h + 1) & (cap - 1)
    d = _astar(dist, 2 + (2 * oracle[1] + 1) ** 2, search, min(a, b), max(a, b))
    if 2 * table[2 * cap] >= cap:  # half full: start again (a cache, not a record)
        table[:] = -1.0
        table[2 * cap] = 0.0
        h = (((key ^ (key >> 20)) * 40503) >> 4) & (cap - 1)
    table[2 * h] = key
    table[2 * h + 1] = d
    table[2 * cap] += 1.0
    return np.float32(d)


@kernel(inline="always")
def _lb(dist, oracle, a, b):
    """A lower bound of :func:`_d` that never searches: the matrix or the box where they know,
    else :func:`_bound`. The local search prices a move with it first on a large region, and
    looks a far pair up only when the move can still pay: the same moves as on the matrix."""
    if oracle[0] is None:
        return dist[a, b]
    # (the box lookup of _d, written out again: as a shared helper returning -1 it made the large
    # regions' local search about 20 % slower)
    half = oracle[1]
    ox = int(dist[b, 0] - dist[a, 0])
    oy = int(dist[b, 1] - dist[a, 1])
    if -half <= ox <= half and -half <= oy <= half:
        v = dist[a, 2 + (oy + half) * (2 * half + 1) + ox + half]
        if v >= 0.0:
            return v
    return np.float32(_bound(dist, 2 + (2 * half + 1) ** 2, a, b))


@kernel(inline="always")
def _bound(dist, marks, a, b):
    """The larger of the octile distance and the landmarks' bound (columns from ``marks``)
    between cells a and b of a large region's ``dist``, shaved by a millionth so that float32
    rounding never lifts it above the exact distance."""
    ax = abs(float(dist[b, 0] - dist[a, 0]))
    ay = abs(float(dist[b, 1] - dist[a, 1]))
    out = max(ax, ay) + (math.sqrt(2.0) - 1.0) * min(ax, ay)
    for q in range(marks, dist.shape[1]):
        da = float(dist[a, q])
        db = float(dist[b, q])
        out = max(out, abs(da - db) - 1e-6 * max(da, db))
    return out * (1.0 - 1e-6)


@kernel
def _astar(dist, marks, search, a, b):
    """Shortest path length from cell a to cell b (local indices) of a large region, by A* with
    :func:`_bound` as its guide (a lower bound, so the first time b comes out its length is
    exact); float32 as the matrix holds it, inf if there is no path."""
    nx, cells, local, moves, g, seen, hd, hv = search
    g[a] = 0.0
    seen[0] = a
    n_seen = 1
    size = heap_push(hd, hv, 0, _bound(dist, marks, a, b), a)
    out = np.inf
    while size > 0:
        f, i, size = heap_pop(hd, hv, size)
        if i == b:
            out = g[b]
            break
        gi = g[i]
        if f > gi + _bound(dist, marks, i, b) + 1e-9:
            continue  # a stale entry of a label that improved
        v = cells[i]
        mv = moves[v]
        for q in range(8):
            if (mv >> q) & 1:
                j = local[v + _DY[q] * nx + _DX[q]]
                if j >= 0:
                    nd = gi + _LEN[q]
                    if nd < g[j] - 1e-12:
                        if g[j] == np.inf:
                            seen[n_seen] = j
                            n_seen += 1
                        g[j] = nd
                        size = heap_push(hd, hv, size, nd + _bound(dist, marks, j, b), j)
    for t in range(n_seen):
        g[seen[t]] = np.inf
    return np.float32(out)


def _distances_from(cells, local, moves, nx, source):
    """Shortest path lengths (float64) from local cell ``source`` to every cell of the region
    (:func:`_bucket_search` over the whole region)."""
    n = len(cells)
    best = np.full(n, np.inf)
    scratch = (
        np.empty(n, np.int64),
        np.empty(n, np.int64),
        np.empty((3, 8 * n + 8), np.int64),
        np.zeros(3, np.int64),
    )
    _bucket_search(
        source, np.inf, cells, local, moves, nx, _DX, _DY, _LEN, best, np.zeros(n, np.bool_), *scratch
    )
    return best


@kernel(nogil=True)
def _box_search(cells, local, moves, nx, half, radius, k):
    """(box, near) of :func:`_sparse_oracle`: from each cell a search to ``radius``
    (:func:`_bucket_search`) fills its square of exact distances and gives its k nearest cells,
    ordered as :func:`_nearest` orders them (distance, then index; a cell with fewer than k
    cells within ``radius`` searches the whole region)."""
    n = cells.shape[0]
    side = 2 * half + 1
    box = np.full((n, side * side), -1.0, dtype=np.float32)
    k = min(k, n - 1)
    near = np.empty((n, max(k, 0)), dtype=np.int64)
    best = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    seen = np.empty(n, dtype=np.int64)
    settled = np.empty(n, dtype=np.int64)
    ring = np.empty((3, 8 * n + 8), dtype=np.int64)
    fill = np.zeros(3, dtype=np.int64)
    bd = np.empty(max(k, 1), dtype=np.float32)
    bi = np.empty(max(k, 1), dtype=np.int64)
    for s in range(n):
        sx = cells[s] % nx
        sy = cells[s] // nx
        n_seen, n_settled = _bucket_search(s, radius, cells, local, moves, nx, _DX, _DY, _LEN, best, done, seen,
                                           settled, ring, fill)  # fmt: skip
        if n_settled - 1 < k:  # too few within the radius: the whole region
            for t in range(n_seen):
                best[seen[t]] = np.inf
                done[seen[t]] = False
            n_seen, n_settled = _bucket_search(s, np.inf, cells, local, moves, nx, _DX, _DY, _LEN, best, done, seen,
                                               settled, ring, fill)  # fmt: skip
        # the k nearest, by (distance as float32, index)
        for q in range(k):
            bd[q] = np.inf
            bi[q] = n
        for t in range(n_settled):
            j = settled[t]
            if j == s:
                continue
            dj = np.float32(best[j])
            if dj < bd[k - 1] or (dj == bd[k - 1] and j < bi[k - 1]):
                p = k - 1
                while p > 0 and (bd[p - 1] > dj or (bd[p - 1] == dj and bi[p - 1] > j)):
                    bd[p] = bd[p - 1]
                    bi[p] = bi[p - 1]
                    p -= 1
                bd[p] = dj
                bi[p] = j
            ox = cells[j] % nx - sx
            oy = cells[j] // nx - sy
            if -half <= ox <= half and -half <= oy <= half and best[j] <= radius:
                box[s, (oy + half) * side + ox + half] = np.float32(best[j])
        box[s, half * side + half] = 0.0
        for q in range(k):
            near[s, q] = bi[q]
        for t in range(n_seen):
            best[seen[t]] = np.inf
            done[seen[t]] = False
    return box, near


@kernel(inline="always")
def _turn(xy, h0, u, v, w):
    """Turning (radians) at cell v between the legs u -> v and v -> w, taken as the straight
    lines between cell centres (exact for single moves, which most legs are); u = -1: arriving
    with the start heading ``h0``; w = -1: the path ends at v."""
    if w < 0:
        return 0.0
    bx = xy[w, 0] - xy[v, 0]
    by = xy[w, 1] - xy[v, 1]
    if u < 0:
        ax = h0[0]
        ay = h0[1]
    else:
        ax = xy[v, 0] - xy[u, 0]
        ay = xy[v, 1] - xy[u, 1]
        if abs(ax) <= 1.0 and abs(ay) <= 1.0 and abs(bx) <= 1.0 and abs(by) <= 1.0:
            return _UNIT_TURN[int(ax) + 1, int(ay) + 1, int(bx) + 1, int(by) + 1]  # single moves
    return _angle(ax, ay, bx, by)


@kernel(inline="always")
def _angle(ax, ay, bx, by):
    """Unsigned angle (radians) from direction (ax, ay) to (bx, by)."""
    return abs(math.atan2(ax * by - ay * bx, ax * bx + ay * by))


@kernel
def _turn_here(order, pos, tv, xy, h0, x):
    """tv[x] = the turning at cell x between its neighbours in the order now."""
    t = pos[x]
    tv[x] = _turn(xy, h0, _at(order, t - 1), x, _at(order, t + 1))


@kernel
def _cost(order, dist, oracle, table, search, xy, h0, tw):
    """Length of the order plus ``tw`` per radian of turning (the robot's time in cell lengths)."""
    c = 0.0
    n = order.shape[0]
    for t in range(n - 1):
        c += float(
            _d(dist, oracle, table, search, order[t], order[t + 1])
        )  # float(): a double sum, compiled or not
    if tw > 0.0:
        for t in range(n - 1):
            c += tw * _turn(xy, h0, order[t - 1] if t > 0 else -1, order[t], order[t + 1])
    return c


@kernel(inline="always")
def _at(order, t):
    """The cell at position t of the order, -1 outside it."""
    return order[t] if 0 <= t < order.shape[0] else -1


@kernel
def _reverse(order, pos, i, j):
    while i < j:
        a, b = order[i], order[j]
        order[i], order[j] = b, a
        pos[b], pos[a] = i, j
        i += 1
        j -= 1


@kernel
def _reversal_turns(order, lo, hi, xy, h0):
    """Turning added (radians, negative when saved) by reversing order[lo .. hi] (1 <= lo < hi):
    only the turns at its two ends and at the cells just outside it change."""
    u = _at(order, lo - 2)
    p = order[lo - 1]
    b = order[lo]
    b2 = order[lo + 1]
    c = order[hi]
    cj = order[hi - 1]
    e = _at(order, hi + 1)
    ee = _at(order, hi + 2)
    turned = _turn(xy, h0, u, p, c) + _turn(xy, h0, p, c, cj) + _turn(xy, h0, b2, b, e)
    turned -= _turn(xy, h0, u, p, b) + _turn(xy, h0, p, b, b2) + _turn(xy, h0, cj, c, e)
    if e >= 0:
        turned += _turn(xy, h0, b, e, ee) - _turn(xy, h0, c, e, ee)
    return turned


@kernel
def _two_opt(order, pos, dist, oracle, table, search, near, eps, xy, h0, tw, tv, active, touched):
    """One pass of 2-opt moves; returns how many were applied. With ``tw`` > 0 a move must also
    pay for the turning it adds at the four cells whose neighbours change (the stretch reversed
    turns by the same angles backwards); it can save at most the turning those four have now
    (``tv``, kept per cell), so only moves within that of a gain are priced."""
    n = order.shape[0]
    applied = 0
    # a new edge (a, c) no shorter than (a, b) cannot shorten the order; priced with turning, one
    # as long can pay (grids have many orders of one length)
    slack = -eps if tw == 0.0 else eps
    for i in range(n - 1):
        a = order[i]
        if not active[a]:
            continue
        b = order[i + 1]
        dab = _d(dist, oracle, table, search, a, b)
        for q in range(near.shape[1]):
            c = near[a, q]
            dac = _d(dist, oracle, table, search, a, c)
            if float(dac) >= float(dab) + slack:  # float(): compared as doubles, compiled or not
                break  # neighbours come nearest first: no later one can help
            j = pos[c]
            lo = -1
            if j > i + 1:  # new edges (a, c) and (b, after c): reverse order[i+1 .. j]
                e = _at(order, j + 1)
                raw = dac - dab
                saving = 0.0
                if tw > 0.0:
                    saving = tv[a] + tv[b] + tv[c] + (tv[e] if e >= 0 else 0.0)
                if e >= 0:
                    dce = _d(dist, oracle, table, search, c, e)
                    if (
                        oracle[0] is not None
                        and float(raw + (_lb(dist, oracle, b, e) - dce)) - tw * saving >= -eps
                    ):
                        continue  # (a large region: not even the bound of (b, e) pays; summed as
                        # below, so that rounding never prunes a move the exact sum would take)
                    raw += _d(dist, oracle, table, search, b, e) - dce
                delta = float(raw)  # (summed as the distances are, compiled or not)
                lo, hi = i + 1, j
                if tw > 0.0:
                    if delta - tw * saving >= -eps:
                        continue
                    delta += tw * _reversal_turns(order, lo, hi, xy, h0)
            elif j + 1 < i and j >= 0:  # new edges (c, a) and (after c, b): reverse order[j+1 .. i]
                f = order[j + 1]
                dcf = _d(dist, oracle, table, search, c, f)
                saving = 0.0
                if tw > 0.0:
                    saving = tv[c] + tv[f] + tv[a] + tv[b]
                if (
                    oracle[0] is not None
                    and float(dac + _lb(dist, oracle, f, b) - dcf - dab) - tw * saving >= -eps
                ):
                    continue
                delta = float(
                    dac + _d(dist, oracle, table, search, f, b) - dcf - dab
                )  # (as before turning counted)
                lo, hi = j + 1, i
                if tw > 0.0:
                    if delta - tw * saving >= -eps:
                        continue
                    delta += tw * _reversal_turns(order, lo, hi, xy, h0)
            if lo >= 0 and delta < -eps:
                _reverse(order, pos, lo, hi)
                for t in (lo - 1, lo, hi, hi + 1):  # the cells whose neighbours changed
                    if 0 <= t < n:
                        active[order[t]] = True
                        touched[order[t]] = True
                        if tw > 0.0:
                            _turn_here(order, pos, tv, xy, h0, order[t])
                applied += 1
                break
    return applied


@kernel
def _or_turns(order, pos, i, length, t, rev, xy, h0):
    """Turning added (radians, negative when saved) by moving the run order[i .. i+length-1]
    (reversed if ``rev``) between order[t] and order[t+1]: the sum over the cells whose
    neighbours change (the run's inner cells turn by the same angles either way)."""
    first = order[i + length - 1] if rev else order[i]
    last = order[i] if rev else order[i + length - 1]
    second = -1  # first's new next, and last's new previous, inside a run of 2 or 3
    before_last = -1
    if length >= 2:
        second = order[i + length - 2] if rev else order[i + 1]
        before_last = order[i + 1] if rev else order[i + length - 2]
    p = order[i - 1]
    nxt = _at(order, i + length)
    c = order[t]
    d = _at(order, t + 1)
    cells = (p, nxt, first, last, c, d)
    total = 0.0
    for q in range(6):
        x = cells[q]
        if x < 0:
            continue
        repeated = False
        for r in range(q):
            if cells[r] == x:
                repeated = True
        if repeated:
            continue
        old_prev = _at(order, pos[x] - 1)
        old_next = _at(order, pos[x] + 1)
        if x == first:
            prev = c
            nxt_x = d if length == 1 else second
        elif x == last:
            prev = before_last
            nxt_x = d
        else:
            prev = old_prev
            nxt_x = old_next
            if x == p:
                nxt_x = nxt
            if x == nxt:
                prev = p
            if x == c:
                nxt_x = first
            if x == d:
                prev = last
        total += _turn(xy, h0, prev, x, nxt_x) - _turn(xy, h0, old_prev, x, old_next)
    return total


@kernel(inline="always")
def _removal_turns(order, tv, i, length, xy, h0):
    """The part of an Or-opt move's turning (radians added) that does not depend on where the
    run order[i .. i+length-1] goes: p = order[i-1] and the cell after the run become neighbours,
    and the run's two ends lose the turns they have now (``tv``)."""
    p = order[i - 1]
    after = _at(order, i + length)
    turned = _turn(xy, h0, _at(order, i - 2), p, after) - tv[p] - tv[order[i]]
    if length > 1:
        turned -= tv[order[i + length - 1]]
    if after >= 0:
        turned += _turn(xy, h0, p, after, _at(order, i + length + 1)) - tv[after]
    return turned


@kernel(inline="always")
def _insert_turns(order, tv, i, length, t, rev, xy, h0, limit):
    """The rest of it when the run goes between order[t] and order[t+1] (reversed if ``rev``),
    for t not beside the gap (t != i - 2, i + length): order[t] and order[t+1] turn towards the
    run, whose ends turn anew (its inner cell turns by the same angle either way). Stops early
    with a partial sum of at least ``limit`` once the rest (new turns, never negative) cannot
    bring it below."""
    c = order[t]
    d = _at(order, t + 1)
    first = order[i + length - 1] if rev else order[i]
    last = order[i] if rev else order[i + length - 1]
    turned = _turn(xy, h0, _at(order, t - 1), c, first) - tv[c]
    if d >= 0:
        turned -= tv[d]
    if turned >= limit:
        return turned
    if d >= 0:
        turned += _turn(xy, h0, last, d, _at(order, t + 2))
    if length == 1:
        return turned + _turn(xy, h0, c, first, d)
    second = order[i + length - 2] if rev else order[i + 1]
    before_last = order[i + 1] if rev else order[i + length - 2]
    return turned + _turn(xy, h0, c, first, second) + _turn(xy, h0, before_last, last, d)


@kernel
def _or_opt(order, pos, dist, oracle, table, search, near, eps, scratch, xy, h0, tw, tv, active, touched):
    """One pass of Or-opt moves (runs of 1-3 cells, never the start); returns how many were
    applied. With ``tw`` > 0 a move also pays for the turning it adds, from the turns at the
    six cells whose neighbours change (:func:`_removal_turns` once per run, then
    :func:`_insert_turns`; :func:`_or_turns` beside the gap); a move whose length change minus
    all the turning those cells have now (``tv``) cannot beat the best is not priced."""
    n = order.shape[0]
    applied = 0
    for length in range(1, 4):
        i = 1
        while i + length <= n:
            s0 = order[i]
            s1 = order[i + length - 1]
            p = order[i - 1]
            nxt_cell = _at(order, i + length)
            if not (active[s0] or active[s1] or active[p] or (nxt_cell >= 0 and active[nxt_cell])):
                i += 1
                continue
            gain = _d(dist, oracle, table, search, p, s0)
            if nxt_cell >= 0:
                gain += _d(dist, oracle, table, search, s1, nxt_cell) - _d(
                    dist, oracle, table, search, p, nxt_cell
                )
            best = -eps
            where = -1
            flip = False
            # turning: the run's removal changes it at p and the next cell whatever the insertion
            # (except beside the gap, priced in full there), and the run's ends lose theirs
            removal = _removal_turns(order, tv, i, length, xy, h0) if tw > 0.0 else 0.0
            for end in range(2):
                anchor = s0 if end == 0 else s1
                for q in range(near.shape[1]):
                    c = near[anchor, q]
                    t = pos[c]
                    if t < 0 or i - 1 <= t < i + length:  # not in the order; inside the run, or where it is
                        continue
                    # insert between order[t] and order[t+1] (or after the last cell); t + 1 is
                    # never in the run, since t != i - 1
                    d_next = order[t + 1] if t + 1 < n else -1
                    dcd = _d(dist, oracle, table, search, c, d_next) if d_next >= 0 else np.float32(0.0)
                    for rev in range(2):
                        first = s0 if rev == 0 else s1
                        last = s1 if rev == 0 else s0
                        if oracle[0] is not None:  # a large region: the bound first (see _lb)
                            bound = _lb(dist, oracle, c, first)
                            if d_next >= 0:
                                bound += _lb(dist, oracle, last, d_next) - dcd
                            turn_bound = 0.0
                            if tw > 0.0:
                                turn_bound = tw * (removal - tv[c] - (tv[d_next] if d_next >= 0 else 0.0))
                            if float(bound - gain) + turn_bound >= best:
                                continue
                        add = _d(dist, oracle, table, search, c, first)
                        if d_next >= 0:
                            add += _d(dist, oracle, table, search, last, d_next) - dcd
                        delta = float(add - gain)
                        if tw > 0.0:
                            # at best the new turns are straight: no dearer than `best`, skip
                            if delta + tw * (removal - tv[c] - (tv[d_next] if d_next >= 0 else 0.0)) >= best:
                                continue
                            if t == i - 2 or t == i + length:  # beside the gap: p's or nxt's turn
                                turned = _or_turns(order, pos, i, length, t, rev == 1, xy, h0)
                            else:
                                limit = (best - delta) / tw - removal
                                turned = removal + _insert_turns(
                                    order, tv, i, length, t, rev == 1, xy, h0, limit
                                )
                            delta += tw * turned
                        if delta < best:
                            best = delta
                            where = t
                            flip = rev == 1
            if where >= 0:
                # the run moves after position `where`: only the cells between shift (by its
                # length), so a move costs what it displaces, not the whole order
                c_old = order[where]
                d_old = _at(order, where + 1)
                for r in range(length):
                    scratch[r] = order[i + length - 1 - r] if flip else order[i + r]
                if where > i:  # forward: order[i + length .. where] moves back
                    for t in range(i + length, where + 1):
                        order[t - length] = order[t]
                        pos[order[t - length]] = t - length
                    base = where - length + 1
                else:  # backward: order[where + 1 .. i - 1] moves on
                    for t in range(i - 1, where, -1):
                        order[t + length] = order[t]
                        pos[order[t + length]] = t + length
                    base = where + 1
                for r in range(length):
                    order[base + r] = scratch[r]
                    pos[scratch[r]] = base + r
                for x in (p, nxt_cell, s0, s1, c_old, d_old):  # the cells whose neighbours changed
                    if x >= 0:
                        active[x] = True
                        touched[x] = True
                        if tw > 0.0:
                            _turn_here(order, pos, tv, xy, h0, x)
                applied += 1
            i += 1
    return applied


@kernel(nogil=True)
def _improve_order(order, dist, oracle, table, search, near, max_passes, xy, h0, tw, active, quiet):
    """2-opt and Or-opt passes until neither makes the order cheaper (length, plus ``tw`` per
    radian of turning at the cells ``xy``, arriving with heading ``h0``); returns (passes, moves
    applied). ``active`` has one flag per cell of ``dist``: the cells tried. With ``quiet``
    (after a kick: the cells beside its cuts) a pass after the first tries only the cells whose
    neighbours changed in the pass before (don't-look bits: a cell with no improving move stays
    quiet until its surroundings change), and ``active`` is used up; without, every pass tries
    every marked cell."""
    n = order.shape[0]
    cells = dist.shape[0]  # (an order may skip cells of the region: those it cannot reach)
    pos = np.full(cells, -1, dtype=np.int64)  # -1: not in the order (the moves skip such cells)
    for t in range(n):
        pos[order[t]] = t
    scratch = np.empty(3, dtype=np.int64)  # an Or-opt run on its way
    tv = np.zeros(cells)  # the turning at each cell now
    if tw > 0.0:
        for t in range(n):
            _turn_here(order, pos, tv, xy, h0, order[t])
    touched = np.zeros(cells, dtype=np.bool_)
    eps = 1e-6
    moves = 0
    passes = 0
    while passes < max_passes:
        passes += 1
        got = _two_opt(order, pos, dist, oracle, table, search, near, eps, xy, h0, tw, tv, active, touched)
        got += _or_opt(
            order, pos, dist, oracle, table, search, near, eps, scratch, xy, h0, tw, tv, active, touched
        )
        moves += got
        if got == 0:
            break
        if quiet:
            for v in range(cells):
                active[v] = touched[v]
                touched[v] = False
    return passes, moves


def _rounds(order, dist, oracle, table, search, near, xy, h0, tw, out_of_time, max_rounds=None, chunk=None):
    """The local search of a large region, in rounds: each tries every cell once, then only the
    cells whose neighbours changed (don't-look bits), until a pass changes nothing; rounds go on
    until one moves fewer than ROUND_STOP of the cells, ``max_rounds`` have run or the time is
    out. Returns (passes, moves, rounds). (Full passes, as small regions run them, cost a second
    per 100,000 cells or so, most of them finding nothing; one round alone misses moves that the
    next finds: 1.035 against 1.0002 x the cells on a maze.) With ``chunk``, a round runs that
    many passes per call and the time is looked at between calls (a round of 236,000 cells takes
    8 s): the same moves, except that the pass which ends a chunk and finds nothing is run twice."""
    passes = applied = rounds = 0
    while True:
        active = np.ones(dist.shape[0], np.bool_)  # (the don't-look bits, kept from call to call)
        moved = done = 0
        while done < ROUND_PASSES:
            step = ROUND_PASSES - done if chunk is None else min(chunk, ROUND_PASSES - done)
            p, m = _improve_order(order, dist, oracle, table, search, near, step, xy, h0, tw, active, True)
            done, moved = done + p, moved + m
            if p < step or m == 0 or out_of_time():
                break
        passes, applied, rounds = passes + done, applied + moved, rounds + 1
        if moved <= ROUND_STOP * dist.shape[0] or rounds == max_rounds or out_of_time():
            return passes, applied, rounds


@kernel(nogil=True)
def _shortest_path(cells, local, moves, nx, dx, dy, length, a, b):
    """The cells (local indices) of one shortest path from a to b, both included (none when b
    cannot be reached)."""
    n = cells.shape[0]
    best = np.full(n, np.inf)
    prev = np.full(n, -1, dtype=np.int64)
    hd = np.empty(8 * n + 8, dtype=np.float64)
    hv = np.empty(8 * n + 8, dtype=np.int64)
    best[a] = 0.0
    size = heap_push(hd, hv, 0, 0.0, a)
    while size > 0:
        d, i, size = heap_pop(hd, hv, size)
        if i == b:
            break
        if d > best[i]:
            continue
        v = cells[i]
        for k in range(8):
            if (moves[v] >> k) & 1:
                j = local[v + dy[k] * nx + dx[k]]
                if j >= 0 and d + length[k] < best[j] - 1e-12:
                    best[j] = d + length[k]
                    prev[j] = i
                    size = heap_push(hd, hv, size, best[j], j)
    if best[b] == np.inf:
        return np.empty(0, dtype=np.int64)  # b cannot be reached through these cells
    steps = 0
    at = b
    while at != a:
        steps += 1
        at = prev[at]
    out = np.empty(steps + 1, dtype=np.int64)
    at = b
    for t in range(steps, -1, -1):
        out[t] = at
        at = prev[at]
    return out


def _expand(order, cells, local, moves, nx, dist=None):
    """Flat cells of the path that visits ``order`` (local indices) joined by shortest paths
    through ``cells``; ``dist`` (their distances, optional) spares the move test of far pairs.
    Consecutive cells one legal move apart (most of them) are kept as they are, found for the
    whole order at once; the others get a shortest path (:func:`_shortest_path`)."""
    order = np.asarray(order, dtype=np.int64)
    path = cells[order]
    direct = _single_moves(path, moves, nx)
    if dist is not None:
        direct &= dist[order[:-1], order[1:]] <= math.sqrt(2.0) + 1e-6
    pieces = [path[:1]]
    done = 0  # path[done] is the last cell placed
    for i in np.flatnonzero(~direct):
        pieces.append(path[done + 1 : i + 1])
        leg = _shortest_path(cells, local, moves, nx, _DX, _DY, _LEN, int(order[i]), int(order[i + 1]))
        if not len(leg):
            raise ValueError(f"no path from cell {int(path[i])} to cell {int(path[i + 1])} in the region")
        pieces.append(cells[leg[1:]])
        done = i + 1
    pieces.append(path[done + 1 :])
    return np.concatenate(pieces).astype(np.int64)


def improve_paths(paths, moves: np.ndarray, nx: int, region: np.ndarray, heading_deg: float,
                  cell_size: float = 1.0, speed: float = 0.1, turn_rate: float = 90.0, kicks: int = KICKS,
                  time_limit: float | None = None):  # fmt: skip
    """(index, path, record): of the improvements of the given paths (greedy candidates over one
    region from one start, the one the report's rule chose first) and of the region's sweeps
    (:func:`_sweeps`; ``record["construction"]`` says which won, ``index`` is then 0), the
    quickest for the robot (:func:`mission_time`) among those no longer than the first path - or
    the first path itself when none is quicker: never longer, never slower, with or without
    turning time. ``moves`` are the flat allowed moves, ``region`` the flat mask of the robot's
    cells. Regions above :data:`MAX_CELLS` cells have the first path improved (and one sweep), on
    distances found as they are needed (:func:`_sparse_oracle`) and in rounds (:func:`_rounds`).
    ``kicks`` bounds the kicks of the iterated local search from the best greedy order (fewer on
    large regions, see :data:`KICK_WORK`; 0 for a quick estimate).
    ``time_limit`` (seconds, optional) ends the improvement once that much time has passed, after
    the first candidate's local search at the least (anytime: the best path so far is kept, and
    the record says ``stopped``); without it the same inputs always give the same path."""
    import time

    from covcli.plan.metrics import path_metrics

    deadline = None if time_limit is None else time.perf_counter() + time_limit

    def out_of_time() -> bool:
        if deadline is not None and time.perf_counter() > deadline:
            record["stopped"] = "time limit"
            return True
        return False

    def measure(p):
        m = path_metrics(p, nx, cell_size, heading_deg)
        return m, mission_time(m, speed, turn_rate)

    paths = [np.ascontiguousarray(p, dtype=np.int64) for p in paths]
    base, base_time = measure(paths[0])
    record = {"method": "2-opt + or-opt (length + turning)", "tried": 0, "from_candidate": 0, "passes": 0, "moves": 0,
              "mission_time_before": base_time, "mission_time_after": base_time,
              "action_cost_before": base["action_cost"], "action_cost_after": base["action_cost"], "kept": False,
              "construction": "greedy"}  # fmt: skip
    best = 0
    cells = np.flatnonzero(region).astype(np.int64)
    if len(cells) < 3:
        record["skipped"] = "region too small"
        return best, paths[best], record
    local = np.full(region.shape[0], -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    flat_moves = np.ascontiguousarray(moves, dtype=np.uint8)
    large = len(cells) > MAX_CELLS
    if large:
        # too large for one distance matrix: the first candidate, distances on demand
        dist, oracle, table, search, near = _sparse_oracle(cells, local, flat_moves, int(nx))
        paths = paths[:1]
        record["method"] = "2-opt + or-opt (length + turning), distances on demand"
    else:
        matrix = _region_distances(cells, local, flat_moves, int(nx), _DX, _DY, _LEN)
        near = _nearest(matrix, NEIGHBOURS)
        (oracle, table, search), dist = _dense_oracle(), matrix
    xy, h0, tw = _turning(cells, int(nx), heading_deg, cell_size, speed, turn_rate)
    winner, winner_time, winner_order = paths[0], base_time, None

    def consider(order, index, passes, applied, rounds, construction) -> None:
        nonlocal winner, winner_time, winner_order
        new = _expand(order, cells, local, flat_moves, int(nx), None if large else dist)
        m, t = measure(new)
        # never longer than the first path (the mission time without turning time), and quicker
        # with the turning time
        if m["length_m"] <= base["length_m"] + 1e-9 and t < winner_time - 1e-9:
            if construction == "greedy":
                winner_order = order.copy()  # (the kicks start from the best greedy order)
            winner, winner_time = new, t
            record.update(from_candidate=index, passes=int(passes), moves=int(applied), kept=True,
                          action_cost_after=m["action_cost"], mission_time_after=t,
                          construction=construction)  # fmt: skip
            if rounds is not None:  # (a sweep's rounds, when it wins)
                record["rounds"] = int(rounds)

    def search_from(order):
        """The local search on one order (in place): (passes, moves, rounds or None)."""
        record["tried"] += 1
        if large:
            return _rounds(order, dist, oracle, table, search, near, xy, h0, tw, out_of_time,
                           1 if len(cells) > ONE_ROUND_CELLS else None,
                           None if deadline is None else TIMED_PASSES)  # fmt: skip
        passes, applied = _improve_order(order, dist, oracle, table, search, near, MAX_PASSES, xy, h0, tw,
                                         np.ones(len(cells), np.bool_), False)  # fmt: skip
        return passes, applied, None

    for index, path in enumerate(paths):
        if index > 0 and out_of_time():
            break
        first = list(dict.fromkeys(int(v) for v in path))  # the order of first visits
        order = local[np.array(first, dtype=np.int64)]
        passes, applied, rounds = search_from(order)
        if rounds is not None:
            record["rounds"] = int(rounds)
        consider(order, index, passes, applied, None, "greedy")
    if winner_order is not None:
        # iterated local search from the kept order: a random segment swap, local search again;
        # the kicked order is kept when it is shorter (then judged by the robot's time as above)
        rng = np.random.default_rng(len(cells))
        best, best_cost = winner_order.copy(), _cost(winner_order, dist, oracle, table, search, xy, h0, tw)
        budget, kicks = kicks, 0
        while kicks < min(budget, KICK_WORK // len(best)) and len(best) >= 8:
            if out_of_time():  # also when the candidates above ran out of it
                break
            kicks += 1
            a, b, c = np.sort(rng.choice(np.arange(1, len(best)), size=3, replace=False))
            trial = np.concatenate([best[:a], best[b:c], best[a:b], best[c:]])
            passes, applied = _improve_order(trial, dist, oracle, table, search, near, MAX_PASSES, xy, h0, tw,
                                             _kicked(trial, a, b, c, len(cells)), True)  # fmt: skip
            cost = _cost(trial, dist, oracle, table, search, xy, h0, tw)
            if cost < best_cost - 1e-6:
                best, best_cost = trial, cost
                consider(trial, record["from_candidate"], record["passes"] + passes, record["moves"] + applied,
                         None, "greedy")  # fmt: skip
        record["kicks"] = kicks
    if SWEEPS and len(cells) <= SWEEP_CELLS:
        # after the greedy candidates and their kicks, so that a sweep is kept only when it beats
        # them: a plan is never slower than without the sweeps
        sweeps = [(_jumps(cells[order], flat_moves, int(nx)), name, order)
                  for name, order in _sweeps(cells, int(nx), int(local[paths[0][0]]))]  # fmt: skip
        sweeps = [s for s in sweeps if s[0] <= SWEEP_JUMPS * len(cells)]
        if large:  # (each costs as long as the greedy path's improvement there): the less broken one
            sweeps = sorted(sweeps, key=lambda s: s[0])[:1]
        for _broken, name, order in sweeps:
            if out_of_time():
                break
            consider(order, 0, *search_from(order), name)
    return int(record["from_candidate"]), winner, record


@kernel(nogil=True)
def _heap_distances(cells, local, moves, nx, dx, dy, length):
    """:func:`_bucket_distances` by Dijkstra with a binary heap: what covcli searched with until
    session 17, kept as the bucket search's reference (tests/test_plan_improve.py and
    benchmarks/bench_plan_distances.py compare the two to the bit)."""
    n = cells.shape[0]
    dist = np.full((n, n), np.inf, dtype=np.float32)
    best = np.full(n, np.inf)
    seen = np.empty(n, dtype=np.int64)
    hd = np.empty(8 * n + 8, dtype=np.float64)
    hv = np.empty(8 * n + 8, dtype=np.int64)
    for s in range(n):
        n_seen = 0
        best[s] = 0.0
        seen[n_seen] = s
        n_seen += 1
        size = heap_push(hd, hv, 0, 0.0, s)
        while size > 0:
            d, i, size = heap_pop(hd, hv, size)
            if d > best[i]:
                continue
            dist[s, i] = d
            v = cells[i]
            mv = moves[v]
            for k in range(8):
                if (mv >> k) & 1:
                    j = local[v + dy[k] * nx + dx[k]]
                    if j >= 0:
                        nd = d + length[k]
                        if nd < best[j] - 1e-12:
                            if best[j] == np.inf:
                                seen[n_seen] = j
                                n_seen += 1
                            best[j] = nd
                            size = heap_push(hd, hv, size, nd, j)
        for t in range(n_seen):
            best[seen[t]] = np.inf
    return dist


def _sweeps(cells, nx: int, start: int) -> list[tuple[str, np.ndarray]]:
    """Boustrophedon orders of the region's cells (local indices), the start cell first: row by
    row, each row the other way from the one before, from the end of the region nearer the
    start (and the same by columns). Constructions for the local search beside the greedy
    paths: on open floor the greedy planner sweeps diagonally or in short runs, and 2-opt and
    Or-opt cannot turn that into long straight sweeps, which are shorter and turn less."""
    ys, xs = np.divmod(cells, nx)
    out = []
    for name, major, minor in (("rows", ys, xs), ("columns", xs, ys)):
        near_low = major[start] - major.min() <= major.max() - major[start]
        rank = major - major.min() if near_low else major.max() - major
        # the first sweep heads away from the start's side of its row
        first_up = minor[start] - minor.min() <= minor.max() - minor[start]
        along = np.where((rank % 2 == 0) == first_up, minor, -minor)
        order = np.lexsort((along, rank))
        order = np.concatenate([[start], order[order != start]]).astype(np.int64)
        out.append((name, order))
    return out


def _single_moves(path, moves, nx: int) -> np.ndarray:
    """Per step of a sequence of flat cells: is it one legal move?"""
    k = moves_between(path[:-1], path[1:], nx)
    return (k >= 0) & ((moves[path[:-1]] >> np.maximum(k, 0)) & 1).astype(np.bool_)


def _jumps(path, moves, nx: int) -> int:
    """Steps of a sequence of flat cells that are not one legal move."""
    return int(np.count_nonzero(~_single_moves(path, moves, nx)))


def _kicked(trial, a: int, b: int, c: int, cells: int) -> np.ndarray:
    """The cells beside the three new joins of a kick (best[:a] + best[b:c] + best[a:b] + best[c:]),
    as the first cells the local search tries (flags for ``cells`` cells)."""
    active = np.zeros(cells, dtype=np.bool_)
    for t in (a - 1, a, a + c - b - 1, a + c - b, c - 1, c):
        if 0 <= t < len(trial):
            active[trial[t]] = True
    return active


def _turning(cells, nx: int, heading_deg: float, cell_size: float, speed: float, turn_rate: float):
    """(xy, h0, tw) of the turn-aware local search: the cells' centres (n x 2, in cells), the
    start heading as a unit vector, and the robot's seconds per radian of turning in cell lengths
    of travel (its mission time, :func:`covcli.plan.metrics.mission_time`, over seconds per cell)."""
    xy = np.empty((len(cells), 2))
    xy[:, 0] = cells % nx
    xy[:, 1] = cells // nx
    h = math.radians(heading_deg)
    h0 = np.array([math.cos(h), math.sin(h)])
    tw = math.degrees(1.0) / turn_rate / (cell_size / speed)
    return xy, h0, float(tw)


__all__ = ["improve_paths", "MAX_CELLS"]
