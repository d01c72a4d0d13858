"""Re-split: two adjacent regions divided again along an st-ordering of their union (covcli's step).

The balance (balance.py) moves boundary cells a few at a time and keeps every region connected
by taking only leaves of a region's search tree. Where two regions meet along a thin front, or
one of them is a one-cell strip, no leaf can move and the balance stops although the two
together could be split fairly. This step splits the union of two adjacent regions i and j again
from scratch, with any size for i that the union allows:

1. **st-ordering.** In a graph that stays connected without any one of its vertices
   (2-connected), with an edge s-t added if missing, the cells can be ordered from s (robot i's
   start) to t (robot j's) so that every cell but s and t has a neighbour before it and one after
   it (an st-numbering; Lempel, Even and Cederbaum 1967). Then every prefix of the order is
   connected and contains s, and every suffix is connected and contains t: the union splits
   into two connected regions of *any* sizes (the case k = 2 of Gyori and Lovasz's theorem). The
   order comes from one depth-first search (Tarjan's 1986 construction): a list that starts as
   [s, t]; each further cell, in preorder, goes just before or just after its parent depending
   on the side its low point lies on.
2. **Parts that hang by one cell.** Where the union is not 2-connected, a part that is joined to
   the rest through a single cell w (a dead end, a pocket behind a door) must stay with w, so it
   is counted as w's weight and the order runs over the rest. The sizes i can get are then the
   order's prefix sums of these weights; the step takes the one nearest the size asked for.
3. **Moves.** The search uses the moves along the axes when they join the union (no 2 x 2 square
   of crossing diagonals can then cut either region) and all legal moves otherwise, or when they
   get nearer the size asked for. The caller keeps a re-split only when every region, the other
   robots' included, is still joined to its start under the crossing rule (report 3.2.2).

:func:`resplit_rounds` runs it on the most unequal adjacent pairs while the division gets fairer;
covcli.divide.portfolio runs it, and the balance again, on the fairest division the balances
found when that one is still unfair (the step "re-split" of the artefact).
"""

from __future__ import annotations

import numpy as np

from covcli._jit import kernel
from covcli.divide import kernels
from covcli.divide.balance import region_adjacency
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_DIAGONAL = DIAGONAL.astype(np.bool_)
#: Work one call of the re-split rounds may spend by default, in passes over the cells (each
#: try costs two passes over its pair's union): deterministic, like the balance's bound.
RESPLIT_WORK = 60


@kernel
def _st_split(assign, moves, nx, dx, dy, diagonal, cells, i, j, s, t, want, axes_only, out):
    """Label the union of regions i and j (``cells``) into ``out`` (i or j per cell; the other
    entries are left alone) so that both parts are connected, s is i's and t is j's, and i's part
    has the size nearest ``want`` that an st-ordering of the union with hanging parts contracted
    offers. Returns that size, or -1 when the union is not joined under the moves used."""
    n = assign.shape[0]
    count = cells.shape[0]
    pre = np.empty(n, dtype=np.int64)
    for c in range(count):
        pre[cells[c]] = -1
    parent = np.empty(n, dtype=np.int64)
    low = np.empty(n, dtype=np.int64)
    order = np.empty(count, dtype=np.int64)
    stack = np.empty(count, dtype=np.int64)
    next_move = np.empty(n, dtype=np.int64)
    # depth-first search from s, whose first child is t (the edge s-t, real or added)
    pre[s] = 0
    parent[s] = -1
    order[0] = s
    next_move[s] = 0
    pre[t] = 1
    parent[t] = s
    order[1] = t
    next_move[t] = 0
    seen = 2
    stack[0] = s
    stack[1] = t
    depth = 2
    while depth > 0:
        v = stack[depth - 1]
        m = moves[v]
        k = next_move[v]
        found = -1
        while k < 8:
            if (m >> k) & 1 and not (axes_only and diagonal[k]):
                w = v + dy[k] * nx + dx[k]
                aw = assign[w]
                if (aw == i or aw == j) and pre[w] < 0:  # noqa: SIM109 (kept plain for numba)
                    found = w
                    k += 1
                    break
            k += 1
        next_move[v] = k
        if found < 0:
            depth -= 1
            continue
        pre[found] = seen
        parent[found] = v
        order[seen] = found
        next_move[found] = 0
        seen += 1
        stack[depth] = found
        depth += 1
    if seen < count:
        return -1
    # low points: the smallest preorder number a subtree reaches by one non-tree edge (children
    # come after their parent in preorder, so in reverse preorder each is done before it)
    for c in range(count):
        low[order[c]] = pre[order[c]]
    for c in range(count - 1, -1, -1):
        v = order[c]
        lo = low[v]
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1 and not (axes_only and diagonal[k]):
                w = v + dy[k] * nx + dx[k]
                aw = assign[w]
                if (aw == i or aw == j) and w != parent[v] and pre[w] < lo:  # noqa: SIM109
                    lo = pre[w]
        low[v] = lo
        if c > 0 and lo < low[parent[v]]:
            low[parent[v]] = lo
    # hanging parts: a child c of w (not t) whose subtree reaches nothing above w; at s, every
    # child but t. root[v] is the cell of the order that carries v.
    root = np.empty(n, dtype=np.int64)
    weight = np.empty(n, dtype=np.int64)
    for c in range(count):  # (only the union's entries are read: a try costs its cells)
        weight[cells[c]] = 0
    root[s] = s
    for c in range(1, count):
        v = order[c]
        p = parent[v]
        if root[p] != p:
            root[v] = root[p]  # inside a hanging part
        elif v != t and (p == s or low[v] >= pre[p]):
            root[v] = p  # hangs from p
        else:
            root[v] = v
    for c in range(count):
        weight[root[order[c]]] += 1
    # Tarjan's st-numbering of the cells that carry themselves: a list, s first and t last
    after = np.empty(n, dtype=np.int64)
    before = np.empty(n, dtype=np.int64)
    sign = np.empty(n, dtype=np.int8)
    for c in range(count):  # (only the union's entries are read: a try costs its cells)
        sign[cells[c]] = 0
    after[s] = t
    before[s] = -1
    after[t] = -1
    before[t] = s
    sign[s] = -1
    for c in range(2, count):
        v = order[c]
        if root[v] != v:
            continue
        p = parent[v]
        if sign[order[low[v]]] == -1:  # v goes just before its parent
            q = before[p]
            before[v] = q
            after[v] = p
            before[p] = v
            if q >= 0:
                after[q] = v
            sign[p] = 1
        else:  # just after it
            q = after[p]
            after[v] = q
            before[v] = p
            after[p] = v
            if q >= 0:
                before[q] = v
            sign[p] = -1
    # the prefix (never t) whose weight is nearest want
    best_end = s
    best_size = weight[s]
    total = weight[s]
    v = after[s]
    while v != t:
        total += weight[v]
        if abs(total - want) < abs(best_size - want):
            best_end = v
            best_size = total
        v = after[v]
    # i's part: the prefix up to best_end, with what hangs from it
    side = np.empty(n, dtype=np.int8)
    for c in range(count):  # (only the union's entries are read: a try costs its cells)
        side[cells[c]] = 0
    v = s
    while True:
        side[v] = 1
        if v == best_end:
            break
        v = after[v]
    for c in range(count):
        v = order[c]
        out[v] = i if side[root[v]] == 1 else j
    return best_size


def _split_labels(a, moves, nx, cells, i, j, s, t, want, scratch):
    """(labels of ``cells``, i's size) of the re-split of regions i and j (their cells), from the
    moves along the axes or all legal moves, whichever gets nearer ``want``; None when the
    union is not joined. ``scratch`` holds two work arrays of the assignment's size."""
    best = None
    for axes_only, out in ((True, scratch[0]), (False, scratch[1])):
        got = _st_split(a, moves, nx, _DX, _DY, _DIAGONAL, cells, i, j, s, t, int(want), axes_only, out)
        if got >= 0 and (best is None or abs(got - want) < abs(best[1] - want)):
            best = (out[cells].copy(), int(got))
        if best is not None and best[1] == want:
            break
    return best


@kernel
def _regions_beside(assign, nx, cells, n_robots):
    """Regions with a cell among the eight cells around any of ``cells`` (the regions a new
    split of those cells can affect: the crossing rule looks at 2 x 2 squares)."""
    n = assign.shape[0]
    ny = n // nx
    mark = np.zeros(n_robots, dtype=np.bool_)
    for c in range(cells.shape[0]):
        v = cells[c]
        x = v % nx
        y = v // nx
        for oy in range(-1, 2):
            for ox in range(-1, 2):
                tx = x + ox
                ty = y + oy
                if 0 <= tx < nx and 0 <= ty < ny:
                    r = assign[ty * nx + tx]
                    if r >= 0:
                        mark[r] = True
    return mark


def resplit_pair(assignment, moves, nx, starts, i, j, want):
    """A copy of the flat ``assignment`` in which regions i and j are split again, i's part as
    near ``want`` cells as the union allows (module docstring), and i's new size; None when the
    union is not joined. Only these two regions are checked: the caller checks the others."""
    a = np.ascontiguousarray(assignment, dtype=np.int64)
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    cells = np.flatnonzero((a == i) | (a == j)).astype(np.int64)
    scratch = (np.empty_like(a), np.empty_like(a))
    found = _split_labels(a, moves, nx, cells, i, j, int(starts[i]), int(starts[j]), want, scratch)
    if found is None:
        return None
    b = a.copy()
    b[cells] = found[0]
    return b, found[1]


def resplit_rounds(assignment, moves, nx, starts, targets, allowed, max_work=None):
    """Re-split the most unequal adjacent pair that can be made more equal, again and again,
    while the size spread is above ``allowed`` and the work bound lasts. Each kept re-split lowers
    the sum of squared deviations from the targets and leaves every region joined to its start
    (checked on the two regions and those beside them: a try costs about its pair's cells, not
    the map's). Returns (assignment, re-splits kept, cells moved, work spent: cells visited)."""
    a = np.ascontiguousarray(assignment, dtype=np.int64).copy()
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    starts = np.asarray(starts, dtype=np.int64)
    targets = np.asarray(targets, dtype=float)
    k = len(starts)
    sizes = np.bincount(a[a >= 0], minlength=k).astype(float)
    budget = allowance = int((RESPLIT_WORK if max_work is None else max_work) * max(int(sizes.sum()), 1))
    order = np.argsort(a, kind="stable")
    ends = np.searchsorted(a[order], np.arange(k + 1))
    cells_of = [order[ends[r] : ends[r + 1]].astype(np.int64) for r in range(k)]
    scratch = (np.empty_like(a), np.empty_like(a))
    kept = 0
    moved = 0
    tried: set = set()  # (pair, sizes) already tried without success
    adj = region_adjacency(a, moves, nx, _DX, _DY, k)
    while budget > 0:
        dev = sizes - targets
        if dev.max() - dev.min() <= allowed + 1e-9:
            break
        pairs = sorted(
            ((abs(dev[p] - dev[q]), p, q) for p in range(k) for q in range(p + 1, k)
             if adj[p, q] + adj[q, p] > 0 and abs(dev[p] - dev[q]) > 1 + 1e-9),
            key=lambda x: (-x[0], x[1], x[2]),
        )  # fmt: skip
        before = float(np.sum(dev**2))
        done = False
        for _gap, p, q in pairs:
            key = (p, q, sizes[p], sizes[q])
            if key in tried or budget <= 0:
                continue
            tried.add(key)
            want = int(round((sizes[p] + sizes[q] + targets[p] - targets[q]) / 2.0))
            cells = np.concatenate([cells_of[p], cells_of[q]])
            budget -= 2 * len(cells)
            found = _split_labels(a, moves, nx, cells, p, q, int(starts[p]), int(starts[q]), want, scratch)
            if found is None:
                continue
            labels, got = found
            new_sizes = sizes.copy()
            new_sizes[p], new_sizes[q] = got, len(cells) - got
            if float(np.sum((new_sizes - targets) ** 2)) >= before - 1e-9:
                continue
            old = a[cells].copy()
            a[cells] = labels
            joined = True
            for r in np.flatnonzero(
                _regions_beside(a, nx, cells, k) | (np.arange(k) == p) | (np.arange(k) == q)
            ):
                budget -= int(new_sizes[r])
                reached = kernels.region_reached(a, moves, nx, _DX, _DY, _DIAGONAL, int(r), int(starts[r]))
                if np.count_nonzero(reached) != int(new_sizes[r]):
                    joined = False
                    break
            if not joined:
                a[cells] = old
                continue
            moved += int(np.count_nonzero(old != labels))
            sizes = new_sizes
            cells_of[p], cells_of[q] = cells[labels == p], cells[labels == q]
            adj = region_adjacency(a, moves, nx, _DX, _DY, k)
            budget -= len(a)
            kept += 1
            done = True
            break
        if not done:
            break
    return a, kept, moved, allowance - max(budget, 0)
