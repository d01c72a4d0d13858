"""Balance: make a connected division fair by moving whole runs of boundary cells (covcli's step).

DARP's iterations (darp.py) get the regions connected and roughly fair; on real maps the last
part often never comes: behind a door a whole pocket of cells is the same distance further from
one robot than from another, so any change of the evaluation matrices moves it all at once, and
robots that start side by side oscillate. This step finishes the job directly on the assignment.

Top to bottom:

1. **Routing.** The regions and their adjacency form a small graph. While the size spread is above
   the allowed difference, take the most unequal pair (donor with surplus, taker with deficit)
   joined by a chain of adjacent regions and send ``amount`` cells along the chain: each region
   of the chain gives ``amount`` cells to the next one, the last link first, so only the donor
   shrinks and only the taker grows. The amount never overshoots, so the sum of squared
   deviations falls with every transfer and the loop ends.
2. **Transfer** of m cells from region A to its neighbour B (numba, :func:`_transfer`): a
   breadth-first tree of A from its start, in which each cell's parent is the neighbour one step
   nearer the start that lies deepest inside A (so cells next to B tend to be leaves); then B
   takes A's cells in the order of ``d_B - d_A`` (the geodesic distances of the evaluation
   matrices: the cells A holds most weakly first; inside a pocket, where that difference is
   constant, the ones nearest B's start), but only a cell that is a leaf of what is left of A's
   tree and touches B. Removing a leaf never splits a tree, so A stays connected; a cell that
   joins B touches B, so B stays connected. When no leaf is left to take, B takes a whole subtree
   that touches it and is no larger than what is still owed (a pocket behind a door in one go),
   and then the tree is rebuilt and peeling goes on.
3. **The crossing rule** (report section 3.2.2): no move may create a 2 x 2 square whose two
   diagonals are both legal moves and each joins two cells of one region, the two regions
   different. Such squares are the only way a diagonal stops counting as a connection, so
   forbidding new ones keeps every tree edge and every joining move valid, and the regions stay
   connected under the division's own rule (the tests check it after every balance of thousands
   of generated maps; covcli.divide.portfolio checks each result before it may win).

Everything is deterministic: ties go to the lower cell index and the lower robot index.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.divide import kernels
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_DIAGONAL = DIAGONAL.astype(np.bool_)

#: STEP[dy + 1, dx + 1] is the move (from covcli.grid's table) by (dx, dy).
STEP = np.zeros((3, 3), dtype=np.int64)
for _k in range(8):
    STEP[MOVE_DY[_k] + 1, MOVE_DX[_k] + 1] = _k

#: Half-width of the window in which the local test looks for a way round a cell (cells).
RADIUS = 2
#: Weight of a cell's side neighbours in the order of a transfer (cells; see _shape_key).
SHAPE = 1.0
#: Rounds of tree and local peeling per transfer (each rebuilds the giving region's tree).
ROUNDS = 64
#: Random spanning trees tried per recombination of two regions.
TREES = 8

#: Cells one balance may move in all, as a multiple of the free cells: bounds the time
#: deterministically when chains keep failing (each transfer costs about one pass over its regions).
MAX_WORK = 40


@dataclass
class BalanceResult:
    assignment: np.ndarray
    moved: int  # cells that changed region
    transfers: int  # successful region-to-region transfers
    spread: float
    work: int = 0  # work units spent (cells of the regions each attempt went through)


# ----------------------------------------------------------------------------------- kernels


@kernel
def _creates_crossing(assign, moves, nx, dx, dy, cross, x, dst):
    """Would giving cell x to region dst make a 2 x 2 square of two crossing region diagonals?"""
    m = moves[x]
    for k in range(4, 8):  # the diagonal moves
        if not (m >> k) & 1:
            continue
        q = x + dy[k] * nx + dx[k]
        if assign[q] != dst:
            continue
        h = x + dx[k]
        v = x + dy[k] * nx
        r = assign[h]
        if r >= 0 and r != dst and assign[v] == r and (moves[h] >> cross[k]) & 1:
            return True
    return False


@kernel
def _touches(assign, moves, nx, dx, dy, x, region):
    """Has cell x a legal move into a cell of ``region``?"""
    m = moves[x]
    for k in range(8):  # noqa: SIM110 (numba: no generator expressions)
        if (m >> k) & 1 and assign[x + dy[k] * nx + dx[k]] == region:
            return True
    return False


@kernel
def _shape_key(assign, moves, nx, dx, dy, x, src, dst, base):
    """The order of cell x in a transfer from src to dst: its ``base`` key (the most dst-like
    first) plus SHAPE per side neighbour of src, minus SHAPE per side neighbour of dst, and a
    penalty when x touches dst only across a corner. Cells that stick out of src into dst go
    first, so the border moves as a smooth front instead of growing one-cell tentacles."""
    m = moves[x]
    own = 0
    other = 0
    for k in range(8):
        if dx[k] != 0 and dy[k] != 0:
            continue  # side neighbours only
        if (m >> k) & 1:
            r = assign[x + dy[k] * nx + dx[k]]
            if r == src:
                own += 1
            elif r == dst:
                other += 1
    value = base + SHAPE * (own - other)
    if other == 0:
        value += 2.0 * SHAPE
    return value


@kernel
def _build_tree(
    assign, moves, nx, dx, dy, diagonal, src, dst, start, key, depth, parent, nchild, order, head, sib, touch
):
    """Breadth-first tree of region ``src`` from ``start`` under the crossing rule.

    Fills ``order`` with the cells reached (parents before children) and returns their number;
    ``depth`` is set for them (the caller resets it to -1 afterwards), ``parent`` is the
    neighbour one step nearer the start with the largest ``key`` (the one deepest inside src),
    ``nchild`` the number of children, ``head``/``sib`` the children as linked lists, and
    ``touch`` is True at those with a legal move into region ``dst`` (the caller resets it too;
    it is False elsewhere)."""
    # one pass: a cell is discovered from its first neighbour one step nearer the start, and each
    # later such neighbour (same search layer) may take over as its parent (every edge looked at
    # once; legal moves and the crossing rule are symmetric, so the parent is the same as when
    # each cell looks back at its neighbours)
    depth[start] = 0
    parent[start] = -1
    nchild[start] = 0
    order[0] = start
    count = 1
    qh = 0
    while qh < count:
        v = order[qh]
        qh += 1
        dv = depth[v]
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                at = assign[t]
                if at != src:
                    if at == dst:
                        touch[v] = True
                    continue
                dt = depth[t]
                if dt >= 0 and dt != dv + 1:
                    continue
                if diagonal[k] and kernels.crossing_blocked(assign, moves, nx, dx, dy, v, k):
                    continue
                if dt < 0:
                    depth[t] = dv + 1
                    parent[t] = v
                    nchild[t] = 0
                    order[count] = t
                    count += 1
                else:
                    p = parent[t]
                    if key[v] > key[p] or (key[v] == key[p] and v < p):
                        parent[t] = v
    for i in range(count):
        head[order[i]] = -1
    for i in range(count - 1, 0, -1):  # children lists, in search order
        v = order[i]
        nchild[parent[v]] += 1
        sib[v] = head[parent[v]]
        head[parent[v]] = v
    return count


@kernel
def _keeps_region_joined(assign, moves, nx, dx, dy, step, x, src, radius):
    """Local test that region src stays connected without cell x (x already given away in
    ``assign``): the cells of src that x has a legal move to are joined to each other by legal
    moves of src's cells inside the window of ``radius`` cells around x (diagonals under the
    crossing rule). Sufficient, not necessary: a path through x can always go round it instead."""
    n = assign.shape[0]
    ny = n // nx
    cx = x % nx
    cy = x // nx
    w = 2 * radius + 1
    seen = np.zeros(w * w, dtype=np.bool_)
    queue = np.empty(w * w, dtype=np.int64)
    m = moves[x]
    need = 0
    head = 0
    tail = 0
    for k in range(8):
        if (m >> k) & 1:
            t = x + dy[k] * nx + dx[k]
            if assign[t] == src:
                need += 1
                if tail == 0:
                    seen[(dy[k] + radius) * w + (dx[k] + radius)] = True
                    queue[0] = t
                    tail = 1
    if need <= 1:
        return True
    while head < tail:
        v = queue[head]
        head += 1
        vx = v % nx
        vy = v // nx
        mv = moves[v]
        for k in range(8):
            if not (mv >> k) & 1:
                continue
            tx = vx + dx[k]
            ty = vy + dy[k]
            if tx < cx - radius or tx > cx + radius or ty < cy - radius or ty > cy + radius:
                continue
            li = (ty - cy + radius) * w + (tx - cx + radius)
            if seen[li]:
                continue
            t = ty * nx + tx
            if assign[t] != src:
                continue
            if dx[k] != 0 and dy[k] != 0 and kernels.crossing_blocked(assign, moves, nx, dx, dy, v, k):
                continue
            seen[li] = True
            queue[tail] = t
            tail += 1
    for k in range(8):
        if (m >> k) & 1:
            t = x + dy[k] * nx + dx[k]
            if assign[t] == src and not seen[(dy[k] + radius) * w + (dx[k] + radius)]:
                return False
    _ = ny
    _ = step
    return True


@kernel
def _peel_simple(
    assign,
    moves,
    nx,
    dx,
    dy,
    cross,
    step,
    src,
    dst,
    wanted,
    key,
    is_start,
    heap_k,
    heap_v,
    radius,
    cells,
    count,
):
    """Give dst the cells of src (among ``cells[:count]``) that touch it and whose loss the local
    test allows, most dst-like first, until ``wanted`` have moved or none is left. Returns the
    number moved."""
    size = 0
    for i in range(count):
        v = cells[i]
        if assign[v] == src and not is_start[v] and _touches(assign, moves, nx, dx, dy, v, dst):
            size = heap_push(
                heap_k, heap_v, size, _shape_key(assign, moves, nx, dx, dy, v, src, dst, key[v]), v
            )
    moved = 0
    while moved < wanted and size > 0:
        _k, x, size = heap_pop(heap_k, heap_v, size)
        if assign[x] != src or is_start[x] or not _touches(assign, moves, nx, dx, dy, x, dst):
            continue
        if _creates_crossing(assign, moves, nx, dx, dy, cross, x, dst):
            continue
        assign[x] = dst
        if not _keeps_region_joined(assign, moves, nx, dx, dy, step, x, src, radius):
            assign[x] = src
            continue
        moved += 1
        m = moves[x]
        for k in range(8):  # src's cells beside x now touch dst, and x's leaving may free others
            if (m >> k) & 1:
                t = x + dy[k] * nx + dx[k]
                if assign[t] == src and not is_start[t]:
                    size = heap_push(
                        heap_k, heap_v, size, _shape_key(assign, moves, nx, dx, dy, t, src, dst, key[t]), t
                    )
    return moved


@kernel
def _peel_tree(assign, moves, nx, dx, dy, diagonal, cross, src, dst, start, wanted, limit, key, is_start,
               depth, parent, nchild, order, touch, pos, heap_k, heap_v, head, sib, tsize):  # fmt: skip
    """One round of tree peeling: leaves of src's tree that touch dst, most dst-like first, and
    when none is left a whole subtree that touches dst, as near what is owed as can be (no more
    than ``limit``). Returns (cells moved, cells in the tree). Subtree sizes and the cells that
    touch dst are kept up to date as cells leave, so each choice costs the border, not the tree
    (``touch``: found by the tree's search, and marked beside each cell that leaves)."""
    moved = 0
    count = _build_tree(assign, moves, nx, dx, dy, diagonal, src, dst, start, key, depth, parent, nchild, order,
                        head, sib, touch)  # fmt: skip
    for i in range(count):
        pos[order[i]] = i
    size = 0
    for i in range(1, count):
        v = order[i]
        if nchild[v] == 0 and not is_start[v] and touch[v]:
            size = heap_push(
                heap_k, heap_v, size, _shape_key(assign, moves, nx, dx, dy, v, src, dst, key[v]), v
            )
    sizes_ready = False
    cand = np.empty(0, dtype=np.int64)
    n_cand = 0
    while moved < wanted:
        if size == 0:
            if not sizes_ready:  # subtree sizes of what is left of src, and the cells that touch dst
                sizes_ready = True
                for i in range(count):
                    tsize[i] = 0
                for i in range(count - 1, -1, -1):  # children come after their parents
                    v = order[i]
                    if assign[v] != src:
                        continue
                    tsize[i] += 1
                    if i > 0:
                        tsize[pos[parent[v]]] += tsize[i]
                cand = np.empty(9 * count + 16, dtype=np.int64)
                for i in range(1, count):
                    v = order[i]
                    if assign[v] == src and touch[v]:
                        cand[n_cand] = v
                        n_cand += 1
            sub = _best_subtree(assign, moves, nx, dx, dy, cross, src, dst, wanted - moved, limit - moved, key,
                                is_start, pos, tsize, cand, n_cand)  # fmt: skip
            if sub < 0:
                break
            got = _move_subtree(assign, moves, nx, dx, dy, cross, src, dst, sub, head, sib)
            if got == 0:
                break
            moved += got
            _shrink_ancestors(parent, pos, tsize, sub, got)
            n_cand = _add_border(assign, moves, nx, dx, dy, src, cand, n_cand, sub, head, sib, True)
            p = parent[sub]
            nchild[p] -= 1
            if nchild[p] == 0 and not is_start[p]:
                size = heap_push(
                    heap_k, heap_v, size, _shape_key(assign, moves, nx, dx, dy, p, src, dst, key[p]), p
                )
            continue
        _k, x, size = heap_pop(heap_k, heap_v, size)
        if assign[x] != src or nchild[x] != 0 or is_start[x]:
            continue
        if not _touches(assign, moves, nx, dx, dy, x, dst):
            continue
        if _creates_crossing(assign, moves, nx, dx, dy, cross, x, dst):
            continue
        assign[x] = dst
        moved += 1
        if sizes_ready:
            _shrink_ancestors(parent, pos, tsize, x, 1)
            n_cand = _add_border(assign, moves, nx, dx, dy, src, cand, n_cand, x, head, sib, False)
        p = parent[x]
        nchild[p] -= 1
        if nchild[p] == 0 and not is_start[p]:
            size = heap_push(
                heap_k, heap_v, size, _shape_key(assign, moves, nx, dx, dy, p, src, dst, key[p]), p
            )
        m = moves[x]
        # the cells beside x now touch dst (legal moves are symmetric), and the leaves among them go on the heap
        for k in range(8):
            if (m >> k) & 1:
                t = x + dy[k] * nx + dx[k]
                if assign[t] == src and depth[t] >= 0:
                    touch[t] = True
                    if nchild[t] == 0 and not is_start[t] and depth[t] > 0:
                        size = heap_push(
                            heap_k,
                            heap_v,
                            size,
                            _shape_key(assign, moves, nx, dx, dy, t, src, dst, key[t]),
                            t,
                        )
    for i in range(count):
        depth[order[i]] = -1
        touch[order[i]] = False
    return moved, count


@kernel
def _shrink_ancestors(parent, pos, tsize, v, by):
    """``by`` cells below v left the tree: the subtree sizes of v's ancestors shrink."""
    p = parent[v]
    while p >= 0:
        tsize[pos[p]] -= by
        p = parent[p]


@kernel
def _add_border(assign, moves, nx, dx, dy, src, cand, n_cand, v, head, sib, whole):
    """Cells of src beside cell v (or, ``whole``, beside any cell of v's subtree) now touch dst:
    add them to the candidate roots."""
    todo = [v]
    while len(todo) > 0:
        u = todo.pop()
        m = moves[u]
        for k in range(8):
            if (m >> k) & 1:
                t = u + dy[k] * nx + dx[k]
                if assign[t] == src and n_cand < cand.shape[0]:
                    cand[n_cand] = t
                    n_cand += 1
        if whole:
            c = head[u]
            while c >= 0:
                todo.append(c)
                c = sib[c]
    return n_cand


@kernel
def _best_subtree(assign, moves, nx, dx, dy, cross, src, dst, remaining, limit, key, is_start, pos, tsize, cand,
                  n_cand):  # fmt: skip
    """Among the candidate cells (those of src that touch dst), the root of a subtree with no
    start and at most ``limit`` cells whose size is nearest ``remaining`` (then the smallest key,
    then the lowest index); -1 if none."""
    best = -1
    best_gap = 1 << 62
    best_key = np.inf
    for i in range(n_cand):
        v = cand[i]
        if assign[v] != src or is_start[v]:
            continue
        sz = tsize[pos[v]]
        if sz > limit or sz == 0:
            continue
        gap = abs(sz - remaining)
        better = gap < best_gap or (
            gap == best_gap and (key[v] < best_key or (key[v] == best_key and v < best))
        )
        if (
            better
            and _touches(assign, moves, nx, dx, dy, v, dst)
            and not _creates_crossing(assign, moves, nx, dx, dy, cross, v, dst)
        ):
            best_gap = gap
            best_key = key[v]
            best = v
    return best


@kernel
def _move_subtree(assign, moves, nx, dx, dy, cross, src, dst, root, head, sib):
    """Give the subtree of ``root`` (cells still in src) to dst if that creates no crossing
    square; returns the number of cells moved (0 if refused)."""
    members = [root]
    i = 0
    while i < len(members):
        c = head[members[i]]
        while c >= 0:
            if assign[c] == src:
                members.append(c)
            c = sib[c]
        i += 1
    n = len(members)
    for j in range(n):
        assign[members[j]] = dst
    ok = True
    for j in range(n):
        if _has_crossing_square(assign, moves, nx, dx, dy, cross, members[j]):
            ok = False
            break
    if not ok:
        for j in range(n):
            assign[members[j]] = src
    return n if ok else 0


@kernel
def _can_give(assign, moves, nx, dx, dy, src, dst, is_start):
    """Does some cell of src other than a start touch dst? Both peelings move only such cells, so
    without one a transfer moves nothing (a region that meets another only at its start cell)."""
    for v in range(assign.shape[0]):
        if assign[v] == src and not is_start[v] and _touches(assign, moves, nx, dx, dy, v, dst):
            return True
    return False


@kernel
def _transfer(assign, moves, nx, dx, dy, diagonal, cross, step, src, dst, start, wanted, limit, key, is_start,
              depth, parent, nchild, order, touch, pos, heap_k, heap_v, radius, head, sib, tsize):  # fmt: skip
    """Move about ``wanted`` cells (at most ``limit``) of region src to its neighbour dst, keeping
    both connected (see the module docstring): tree peeling, then local peeling, in turns while
    either moves cells. ``key`` orders the cells (smallest first: the most dst-like). Returns the
    number moved. Work arrays are left as they were found (depth -1, touch False)."""
    if not _can_give(assign, moves, nx, dx, dy, src, dst, is_start):
        return 0  # (a scan of the map costs far less than the tree of a large region)
    moved = 0
    for _round in range(ROUNDS):
        if moved >= wanted:
            break
        got, count = _peel_tree(assign, moves, nx, dx, dy, diagonal, cross, src, dst, start, wanted - moved,
                                limit - moved, key, is_start, depth, parent, nchild, order, touch, pos, heap_k,
                                heap_v, head, sib, tsize)  # fmt: skip
        moved += got
        if moved >= wanted:
            break
        # the tree's search order lists src's cells (those that just left are skipped)
        got2 = _peel_simple(assign, moves, nx, dx, dy, cross, step, src, dst, wanted - moved, key, is_start,
                            heap_k, heap_v, radius, order, count)  # fmt: skip
        moved += got2
        if got + got2 == 0:
            break
    return moved


@kernel
def _has_crossing_square(assign, moves, nx, dx, dy, cross, x):
    """Is x in a 2 x 2 square of two crossing region diagonals?"""
    m = moves[x]
    ax = assign[x]
    for k in range(4, 8):
        if not (m >> k) & 1:
            continue
        q = x + dy[k] * nx + dx[k]
        if assign[q] != ax:
            continue
        h = x + dx[k]
        v = x + dy[k] * nx
        r = assign[h]
        if r >= 0 and r != ax and assign[v] == r and (moves[h] >> cross[k]) & 1:
            return True
    return False


@kernel
def _recombine(assign, moves, nx, dx, dy, diagonal, src, dst, s_src, s_dst, want_dst, seed, tries):
    """ReCom-style split of the union of regions src and dst: a random spanning tree of the
    union (random move weights, Prim; moves along the axes only when they suffice, so no
    crossing square can cut a part), then the cut of the tree path from s_src to s_dst whose dst
    side is nearest ``want_dst`` cells. The best cut of ``tries`` trees is applied. Returns the
    new size of dst (the assignment is unchanged when no tree separates the starts)."""
    n = assign.shape[0]
    cells = np.flatnonzero((assign == src) | (assign == dst))
    count = cells.shape[0]
    np.random.seed(seed)
    in_tree = np.zeros(n, dtype=np.bool_)
    parent = np.full(n, -1, dtype=np.int64)
    order = np.empty(count, dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    cap = 8 * count + 2
    hd = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    hp = np.empty(cap, dtype=np.int64)
    best_gap = 1 << 62
    best_cut = -1
    best_parent = np.full(n, -1, dtype=np.int64)
    axes_only = True
    for _attempt in range(tries):
        for i in range(count):
            in_tree[cells[i]] = False
            parent[cells[i]] = -1
            size[cells[i]] = 0
        # Prim from s_src with random weights (a heap of (weight, cell) with the parent beside)
        hsize = 0
        hd[0] = 0.0
        hv[0] = s_src
        hp[0] = -1
        hsize = 1
        m = 0
        while hsize > 0:
            v = hv[0]  # pop the smallest weight
            pv = hp[0]
            hsize -= 1
            hd[0] = hd[hsize]
            hv[0] = hv[hsize]
            hp[0] = hp[hsize]
            i = 0
            while True:
                left = 2 * i + 1
                if left >= hsize:
                    break
                c = left
                if left + 1 < hsize and hd[left + 1] < hd[left]:
                    c = left + 1
                if hd[c] >= hd[i]:
                    break
                hd[i], hd[c] = hd[c], hd[i]
                hv[i], hv[c] = hv[c], hv[i]
                hp[i], hp[c] = hp[c], hp[i]
                i = c
            if in_tree[v]:
                continue
            in_tree[v] = True
            parent[v] = pv
            order[m] = v
            m += 1
            mv = moves[v]
            for k in range(8):
                if not (mv >> k) & 1:
                    continue
                if axes_only and diagonal[k]:
                    continue
                t = v + dy[k] * nx + dx[k]
                if in_tree[t] or (assign[t] != src and assign[t] != dst):
                    continue
                # push with a random weight
                j = hsize
                hd[j] = np.random.random()
                hv[j] = t
                hp[j] = v
                hsize += 1
                while j > 0:
                    q = (j - 1) >> 1
                    if hd[q] <= hd[j]:
                        break
                    hd[j], hd[q] = hd[q], hd[j]
                    hv[j], hv[q] = hv[q], hv[j]
                    hp[j], hp[q] = hp[q], hp[j]
                    j = q
        if m < count:
            if axes_only:
                axes_only = False  # the union needs its diagonals
                continue
            return -1
        for i in range(m - 1, 0, -1):
            v = order[i]
            size[v] += 1
            size[parent[v]] += size[v]
        size[s_src] += 1
        # walk from s_dst up to s_src: cutting above u gives dst the subtree of u
        u = s_dst
        while u != s_src:
            gap = abs(size[u] - want_dst)
            if gap < best_gap:
                best_gap = gap
                best_cut = u
                for i in range(count):
                    best_parent[cells[i]] = parent[cells[i]]
            u = parent[u]
        if best_gap == 0:
            break
    if best_cut < 0:
        return -1
    # apply: the subtree of best_cut in the best tree goes to dst, the rest to src
    mark = np.zeros(n, dtype=np.int8)  # 1: in the subtree, 2: not
    mark[s_src] = 2
    mark[best_cut] = 1
    for i in range(count):
        u = cells[i]
        while mark[u] == 0:
            u = best_parent[u]
        res = mark[u]
        u = cells[i]
        while mark[u] == 0:
            mark[u] = res
            u = best_parent[u]
    got = 0
    for i in range(count):
        v = cells[i]
        if mark[v] == 1:
            assign[v] = dst
            got += 1
        else:
            assign[v] = src
    return got


@kernel
def region_adjacency(assign, moves, nx, dx, dy, n_robots):
    """Number of legal moves from region i into region j, for every pair (n_robots x n_robots)."""
    adj = np.zeros((n_robots, n_robots), dtype=np.int64)
    for v in range(moves.shape[0]):
        r = assign[v]
        if r < 0:
            continue
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1:
                o = assign[v + dy[k] * nx + dx[k]]
                if o >= 0 and o != r:
                    adj[r, o] += 1
    return adj


@kernel
def _join_strays(assign, moves, nx, dx, dy, diagonal, starts, usable):
    """Give every usable cell that is not joined to its own robot's start (or has no robot) to a
    neighbouring region it is joined to; repeat while that changes something. Returns True when
    every usable cell is joined."""
    for _round in range(64):
        reached = kernels.reached_from_starts(assign, moves, nx, dx, dy, diagonal, starts)
        changed = False
        stray = False
        for v in range(assign.shape[0]):
            if not usable[v] or reached[v]:
                continue
            stray = True
            m = moves[v]
            for k in range(8):
                if (m >> k) & 1:
                    t = v + dy[k] * nx + dx[k]
                    if reached[t] and assign[t] != assign[v]:
                        assign[v] = assign[t]
                        changed = True
                        break
        if not stray:
            return True
        if not changed:
            return False
    return False


def join_strays(assignment, moves, nx, starts, usable=None) -> np.ndarray | None:
    """A copy of the assignment in which usable cells cut off from their robot's start (under
    the crossing rule), or without a robot, have joined a neighbouring region; None if that does
    not settle. ``usable`` defaults to the assigned cells."""
    a = np.ascontiguousarray(assignment, dtype=np.int64).copy()
    if usable is None:
        usable = a >= 0
    ok = _join_strays(a, np.ascontiguousarray(moves, dtype=np.uint8), nx, _DX, _DY, _DIAGONAL,
                      np.asarray(starts, dtype=np.int64), np.ascontiguousarray(usable, dtype=np.bool_))  # fmt: skip
    return a if ok else None


# ------------------------------------------------------------------------------------ driver


class _Workspace:
    """Work arrays of the transfer kernels, allocated once per balance."""

    def __init__(self, n: int):
        self.depth = np.full(n, -1, dtype=np.int64)
        self.parent = np.full(n, -1, dtype=np.int64)
        self.nchild = np.zeros(n, dtype=np.int64)
        self.order = np.empty(n, dtype=np.int64)
        self.touch = np.zeros(n, dtype=np.bool_)
        self.pos = np.zeros(n, dtype=np.int64)
        self.head = np.full(n, -1, dtype=np.int64)
        self.sib = np.full(n, -1, dtype=np.int64)
        self.tsize = np.zeros(n, dtype=np.int64)
        self.heap_k = np.empty(8 * n + 8)
        self.heap_v = np.empty(8 * n + 8, dtype=np.int64)
        self.backup = np.empty(n, dtype=np.int64)


def _amount(dev_d: float, dev_t: float) -> int:
    """Cells to send from a region ``dev_d`` cells above its target to one ``dev_t`` above it:
    half the gap, which leaves the two as close as a transfer between them can."""
    return max(1, int(np.floor((dev_d - dev_t) / 2.0 + 1e-9)))


def _chain(adj: np.ndarray, donor: int, taker: int, closed: set) -> list[int] | None:
    """Shortest chain of adjacent regions from donor to taker avoiding the closed links."""
    n = adj.shape[0]
    prev = {donor: -1}
    queue = deque([donor])
    while queue:
        r = queue.popleft()
        for s in range(n):
            if adj[r, s] > 0 and s not in prev and (r, s) not in closed:
                prev[s] = r
                if s == taker:
                    chain = [s]
                    while prev[chain[-1]] != -1:
                        chain.append(prev[chain[-1]])
                    return chain[::-1]
                queue.append(s)
    return None


def balance(assignment, moves, nx, starts, targets, e0, allowed, max_work=None) -> BalanceResult:
    """Move cells between adjacent regions until the size spread is at most ``allowed``, no
    transfer can lower it, or the work bound is spent. ``assignment`` (flat, -1 = not to cover),
    ``moves`` (flat move masks) and the start cells describe connected regions; so does the
    result. ``e0`` are the evaluation matrices' distances (one row per robot) that order the cells.
    """
    a = np.ascontiguousarray(assignment, dtype=np.int64).copy()
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    starts = np.asarray(starts, dtype=np.int64)
    targets = np.asarray(targets, dtype=float)
    n_robots = len(starts)
    is_start = np.zeros(a.size, dtype=np.bool_)
    is_start[starts] = True
    ws = _Workspace(a.size)
    sizes = np.bincount(a[a >= 0], minlength=n_robots).astype(float)
    budget = int((MAX_WORK if max_work is None else max_work) * max(int(sizes.sum()), 1))
    allowance = budget
    finite = np.where(np.isfinite(e0), e0, 1e300)
    moved_total = 0
    transfers = 0
    rounds = 0
    while True:
        dev = sizes - targets
        if dev.max() - dev.min() <= allowed + 1e-9 or budget <= 0:
            break
        adj = region_adjacency(a, moves, nx, _DX, _DY, n_robots)
        pairs = sorted(
            (
                (dev[d] - dev[t], d, t)
                for d in range(n_robots)
                for t in range(n_robots)
                if dev[d] - dev[t] > 1 + 1e-9
            ),
            key=lambda p: (-p[0], p[1], p[2]),
        )
        progressed = False
        closed: set = set()
        for _gap, donor, taker in pairs:
            while budget > 0:
                chain = _chain(adj, donor, taker, closed)
                if chain is None:
                    break
                want = _amount(dev[donor], dev[taker])
                limit = max(want, int(np.ceil(dev[donor] - dev[taker] - 1e-9)) - 1)
                np.copyto(ws.backup, a)
                failed = _send(a, moves, nx, chain, want, limit, starts, finite, is_start, ws)
                budget -= int(sizes[chain].sum())
                new_sizes = np.bincount(a[a >= 0], minlength=n_robots).astype(float)
                # keep only what makes the division fairer (the sum of squared deviations falls),
                # so the loop ends; a link that gives nothing is closed for this round
                if np.sum((new_sizes - targets) ** 2) < np.sum(dev**2) - 1e-9:
                    moved_total += int(np.count_nonzero(a != ws.backup))
                    transfers += len(chain) - 1
                    sizes = new_sizes
                    progressed = True
                    if failed is not None:
                        closed.add(failed)
                    break
                np.copyto(a, ws.backup)
                closed.add(failed if failed is not None else (chain[0], chain[1]))
            if progressed or budget <= 0:
                break
        if not progressed and budget > 0:
            # no chain of transfers helps: re-split pairs of regions from scratch
            rounds += 1
            before = a.copy()
            if _recombination_round(a, moves, nx, starts, targets, sizes, ws, adj, rounds):
                moved_total += int(np.count_nonzero(a != before))
                transfers += 1
                sizes = np.bincount(a[a >= 0], minlength=n_robots).astype(float)
                budget -= int(sizes.sum())
                progressed = True
        if not progressed:
            break
    dev = sizes - targets
    return BalanceResult(a, moved_total, transfers, float(dev.max() - dev.min()), allowance - max(budget, 0))


def _recombination_round(a, moves, nx, starts, targets, sizes, ws, adj, salt) -> bool:
    """Re-split adjacent pairs of regions (the most unequal first) with random spanning trees;
    keep the first that makes the division fairer and leaves every region connected."""
    n_robots = len(starts)
    dev = sizes - targets
    pairs = sorted(
        ((abs(dev[i] - dev[j]), i, j) for i in range(n_robots) for j in range(n_robots)
         if i < j and adj[i, j] + adj[j, i] > 0 and abs(dev[i] - dev[j]) > 1 + 1e-9),
        key=lambda p: (-p[0], p[1], p[2]),
    )  # fmt: skip
    before = float(np.sum(dev**2))
    for _gap, i, j in pairs:
        src, dst = (i, j) if dev[i] > dev[j] else (j, i)
        want = int(round((sizes[src] + sizes[dst] + targets[dst] - targets[src]) / 2.0))
        np.copyto(ws.backup, a)
        got = _recombine(a, moves, nx, _DX, _DY, _DIAGONAL, src, dst, int(starts[src]), int(starts[dst]), want,
                         1000003 * salt + 7919 * src + dst, TREES)  # fmt: skip
        if got >= 0:
            new_sizes = np.bincount(a[a >= 0], minlength=n_robots).astype(float)
            reached = kernels.reached_from_starts(a, moves, nx, _DX, _DY, _DIAGONAL, starts)
            if (np.count_nonzero(reached) == np.count_nonzero(a >= 0)
                    and float(np.sum((new_sizes - targets) ** 2)) < before - 1e-9):  # fmt: skip
                return True
        np.copyto(a, ws.backup)
    return False


def _send(a, moves, nx, chain, want, limit, starts, e0, is_start, ws):
    """Send ``want`` cells along the chain, first link first (each middle region grows before it
    gives, so its border with the next one is still there); a link that gives fewer caps the
    links after it, one that gives more (a whole pocket, up to ``limit``) passes the surplus on.
    Returns None, or the first link that gave nothing."""
    amount = want
    for src, dst in zip(chain[:-1], chain[1:]):
        # the cells src holds most weakly against dst first; in a tie (a pocket), those nearest dst's start
        key = e0[dst] - e0[src] + 1e-3 * e0[dst]
        got = _transfer(a, moves, nx, _DX, _DY, _DIAGONAL, kernels._CROSS, STEP, src, dst, int(starts[src]),
                        amount, max(amount, limit), key, is_start, ws.depth, ws.parent, ws.nchild, ws.order,
                        ws.touch, ws.pos, ws.heap_k, ws.heap_v, RADIUS, ws.head, ws.sib, ws.tsize)  # fmt: skip
        if got == 0:
            return (src, dst)
        amount = got
    return None
