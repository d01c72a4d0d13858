"""covcli's steps after DARP's iterations (balance, bound, growth, power division, portfolio):
kernels against plain references, the bound against an exhaustive search, invariants on
generated maps, and the hard cases of issue 12 (robots side by side, sealed robots)."""

from __future__ import annotations

import hashlib
import heapq
import itertools
import math
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli.divide import divide, kernels, portfolio, unfair_warning
from covcli.divide.balance import (
    STEP,
    _build_tree,
    _creates_crossing,
    _keeps_region_joined,
    balance,
    join_strays,
    region_adjacency,
)
from covcli.divide.bound import (
    _cut_pockets,
    _first_drops,
    _label,
    _narrow_part,
    _neck_value,
    _ways_out,
    spread_bound,
)
from covcli.divide.darp import DarpParams, _Problem
from covcli.divide.growth import balanced_growth
from covcli.divide.lanes import lane_division
from covcli.divide.metrics import size_spread
from covcli.divide.power import _AXES, _fast_marching, power_division, travel_times
from covcli.divide.resplit import resplit_pair, resplit_rounds
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, MOVE_NAMES, OPPOSITE
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import movement_map

from .test_divide import ref_crossing, ref_dijkstra, ref_region_reached

DX, DY = MOVE_DX.astype(np.int64), MOVE_DY.astype(np.int64)
CROSS = kernels._CROSS


def raster(blocked):
    ny, nx = blocked.shape
    model = MapModel(name="gen", format="movingai", bounds=(0, 0, nx, ny),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    return movement_map(model, cell_size=1.0, robot_radius=0.25)


def random_map(seed, ny, nx, density):
    return raster(np.random.default_rng(seed).random((ny, nx)) < density)


def largest_component(mm):
    """(usable flat mask, flat moves restricted to it) of the largest joined set of free cells."""
    free = np.array(mm.free, bool).ravel()
    moves = np.array(mm.moves, np.uint8).ravel()
    nx = mm.grid.nx
    label = -np.ones(free.size, int)
    best = []
    for s in np.flatnonzero(free):
        if label[s] >= 0:
            continue
        comp, queue = [s], deque([s])
        label[s] = s
        while queue:
            v = queue.popleft()
            y, x = divmod(v, nx)
            for k in range(8):
                if (moves[v] >> k) & 1:
                    t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                    if label[t] < 0:
                        label[t] = s
                        comp.append(t)
                        queue.append(t)
        if len(comp) > len(best):
            best = comp
    usable = np.zeros(free.size, bool)
    usable[best] = True
    return usable, np.where(usable, moves, 0).astype(np.uint8)


def plain_components(usable, moves, nx, removed=()):
    """Components of the usable cells without ``removed`` over the legal moves (lists of cells)."""
    removed = set(removed)
    seen, comps = set(), []
    for s in np.flatnonzero(usable):
        s = int(s)
        if s in seen or s in removed:
            continue
        comp, queue = [s], deque([s])
        seen.add(s)
        while queue:
            v = queue.popleft()
            y, x = divmod(v, nx)
            for k in range(8):
                if (int(moves[v]) >> k) & 1:
                    t = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                    if usable[t] and t not in seen and t not in removed:
                        seen.add(t)
                        comp.append(t)
                        queue.append(t)
        comps.append(comp)
    return comps


def all_connected(a, moves, nx, starts):
    moves2d = moves.reshape(-1, nx)
    for r, s in enumerate(starts):
        if ref_region_reached(a, moves2d, r, int(s)).sum() != np.count_nonzero(a == r):
            return False
    return True


small_maps = st.tuples(st.integers(0, 2**31), st.integers(3, 14), st.integers(3, 14), st.floats(0.0, 0.3))


def case_with_starts(case, n_robots):
    mm = random_map(*case)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size < 2 * n_robots:
        return None
    rng = np.random.default_rng(case[0] % 1000 + 3)
    starts = np.sort(rng.choice(cells, n_robots, replace=False)).astype(np.int64)
    return mm, usable, moves, starts


# ------------------------------------------------------------------------------ kernels


@settings(max_examples=60, deadline=None)
@given(small_maps, st.integers(2, 5), st.integers(0, 2**31))
def test_crossing_check_matches_the_rule(case, n_robots, seed):
    """_creates_crossing(x, dst) is true exactly when giving x to dst makes a diagonal of some
    region in one of x's squares stop counting (report 3.2.2, as the plain reference reads it)."""
    mm = random_map(*case)
    moves = np.array(mm.moves, np.uint8).ravel()
    free = np.array(mm.free, bool).ravel()
    nx = mm.grid.nx
    rng = np.random.default_rng(seed)
    a = np.where(free, rng.integers(0, n_robots, free.size), -1).astype(np.int64)
    moves2d = moves.reshape(-1, nx)
    for x in np.flatnonzero(free)[:40]:
        x = int(x)
        dst = int(rng.integers(0, n_robots))
        if a[x] == dst:
            continue
        b = a.copy()
        b[x] = dst
        y0, x0 = divmod(x, nx)
        want = False
        for k in np.flatnonzero(DIAGONAL):  # x's diagonal joined to a cell of dst, crossed by another region
            if (moves[x] >> k) & 1 and b[(y0 + MOVE_DY[k]) * nx + x0 + MOVE_DX[k]] == dst:
                want |= ref_crossing(b, moves2d, nx, x, int(k))
        assert _creates_crossing(a, moves, nx, DX, DY, CROSS, x, dst) == want


@settings(max_examples=60, deadline=None)
@given(small_maps, st.integers(0, 2**31))
def test_local_test_never_lets_a_region_fall_apart(case, seed):
    """Whenever the windowed test allows a cell to leave a connected region, the region is
    still connected without it (plain search)."""
    mm = random_map(*case)
    usable, moves = largest_component(mm)
    nx = mm.grid.nx
    cells = np.flatnonzero(usable)
    if cells.size < 3:
        return
    rng = np.random.default_rng(seed)
    start = int(rng.choice(cells))
    a = np.where(usable, 0, -1).astype(np.int64)  # one region over the whole component
    for x in rng.permutation(cells)[:30]:
        x = int(x)
        if x == start or a[x] != 0:
            continue
        a[x] = 1
        for radius in (1, 2, 3):
            if _keeps_region_joined(a, moves, nx, DX, DY, STEP, x, 0, radius):
                assert ref_region_reached(a, moves.reshape(-1, nx), 0, start).sum() == np.count_nonzero(
                    a == 0
                )
        if ref_region_reached(a, moves.reshape(-1, nx), 0, start).sum() != np.count_nonzero(a == 0):
            a[x] = 0  # keep the region connected for the next cells


def random_regions(case, n_robots, rng):
    """(flat moves, flat free mask, nx, a random robot for every free cell) of a generated map:
    regions in pieces, for kernels that must cope with any assignment."""
    mm = random_map(*case)
    free = np.array(mm.free, bool).ravel()
    a = np.where(free, rng.integers(0, n_robots, free.size), -1).astype(np.int64)
    return np.array(mm.moves, np.uint8).ravel(), free, mm.grid.nx, a


@settings(max_examples=40, deadline=None)
@given(small_maps, st.integers(2, 5), st.integers(0, 2**31))
def test_region_adjacency_counts_the_moves_between_regions(case, n_robots, seed):
    moves, free, nx, a = random_regions(case, n_robots, np.random.default_rng(seed))
    want = np.zeros((n_robots, n_robots), int)
    for v in np.flatnonzero(free):
        y, x = divmod(int(v), nx)
        for k in range(8):
            if (moves[v] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                if a[t] != a[v]:
                    want[a[v], a[t]] += 1
    assert np.array_equal(region_adjacency(a, moves, nx, DX, DY, n_robots), want)


def ref_region_tree(a, moves, nx, src, start, key):
    """The balance's search tree, written out: breadth-first depths from the start inside the
    region (diagonals under the crossing rule); then each cell's parent is, of its neighbours one
    step nearer the start, the one with the largest key (ties: the lowest cell)."""
    moves2d = moves.reshape(-1, nx)

    def joined(v):  # the region's cells one legal move from v
        y, x = divmod(v, nx)
        for k in range(8):
            if (int(moves[v]) >> k) & 1:
                t = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                if a[t] == src and not (DIAGONAL[k] and ref_crossing(a, moves2d, nx, v, k)):
                    yield t

    depth, order, queue = {start: 0}, [start], deque([start])
    while queue:
        v = queue.popleft()
        for t in joined(v):
            if t not in depth:
                depth[t] = depth[v] + 1
                order.append(t)
                queue.append(t)
    parent = {start: -1}
    for v in order[1:]:
        nearer = [u for u in joined(v) if depth.get(u) == depth[v] - 1]
        parent[v] = max(nearer, key=lambda u: (key[u], -u))
    return order, parent


@settings(max_examples=60, deadline=None)
@given(small_maps, st.integers(2, 4), st.integers(0, 2**31))
def test_region_tree_matches_plain_search(case, n_robots, seed):
    # the kernel finds each parent in its one search pass; the reference looks back from each cell
    rng = np.random.default_rng(seed)
    moves, free, nx, a = random_regions(case, n_robots, rng)
    key = rng.integers(0, 3, free.size).astype(float)  # few values: many ties between parents
    n = free.size
    for start in np.flatnonzero(a == 0)[:3]:
        depth, parent, nchild = np.full(n, -1), np.full(n, -7), np.full(n, -7)
        order, head, sib = np.zeros(n, np.int64), np.full(n, -7), np.full(n, -7)
        touch = np.zeros(n, bool)
        count = _build_tree(a, moves, nx, DX, DY, DIAGONAL, 0, 1, int(start), key, depth, parent, nchild, order,
                            head, sib, touch)  # fmt: skip
        want_order, want_parent = ref_region_tree(a, moves, nx, 0, int(start), key)
        assert order[:count].tolist() == want_order
        assert {int(v): int(parent[v]) for v in order[:count]} == want_parent
        beside_1 = {v for v in want_order for k in range(8) if (int(moves[v]) >> k) & 1
                    and a[v + int(MOVE_DY[k]) * nx + int(MOVE_DX[k])] == 1}  # fmt: skip
        assert set(np.flatnonzero(touch).tolist()) == beside_1  # (and False off the tree)
        for v in want_order:  # the children lists hold exactly the cells whose parent v is
            children, c = [], head[v]
            while c >= 0:
                children.append(int(c))
                c = sib[c]
            assert sorted(children) == sorted(u for u, p in want_parent.items() if p == v)
            assert nchild[v] == len(children)


@settings(max_examples=40, deadline=None)
@given(small_maps, st.integers(1, 4))
def test_cut_pockets_match_removing_each_cell(case, n_robots):
    """For every cell v, the start-free cells cut off by removing v (brute force: remove v,
    search the components)."""
    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    is_start = np.zeros(usable.size, bool)
    is_start[starts] = True
    got = _cut_pockets(moves, nx, DX, DY, usable, is_start, starts)
    for v in np.flatnonzero(usable):
        comps = plain_components(usable, moves, nx, removed=[int(v)])
        want = sum(len(c) for c in comps if not any(is_start[c]))
        assert got[v] == want, (int(v), got[v], want)


@settings(max_examples=30, deadline=None)
@given(small_maps)
def test_component_labels_match_plain_search(case):
    mm = random_map(*case)
    free = np.array(mm.free, bool).ravel()
    moves = np.array(mm.moves, np.uint8).ravel()
    label, count = _label(moves, mm.grid.nx, DX, DY, free)
    comps = plain_components(free, moves, mm.grid.nx)
    assert count == len(comps)
    for comp in comps:
        assert len({int(label[c]) for c in comp}) == 1


def ref_fast_marching(moves, nx, source, passable):
    """The fast marching update of covcli.divide.power, written with heapq."""
    axes = [MOVE_NAMES.index(n) for n in ("left", "right", "down", "up")]
    t = {source: 0.0}
    done = set()
    heap = [(0.0, source)]
    while heap:
        d, v = heapq.heappop(heap)
        if v in done:
            continue
        done.add(v)
        y, x = divmod(v, nx)
        for k in axes:
            if not (moves[v] >> k) & 1:
                continue
            u = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
            if u in done or not passable[u]:
                continue
            uy, ux = divmod(u, nx)
            along = {0: math.inf, 1: math.inf}
            for i, kb in enumerate(axes):
                if (moves[u] >> kb) & 1:
                    w = (uy + MOVE_DY[kb]) * nx + ux + MOVE_DX[kb]
                    if w in done:
                        along[i // 2] = min(along[i // 2], t[w])
            lo, hi = min(along.values()), max(along.values())
            cand = (
                0.5 * (along[0] + along[1] + math.sqrt(2 - (along[0] - along[1]) ** 2))
                if hi - lo < 1
                else lo + 1
            )
            if cand < t.get(u, math.inf):
                t[u] = cand
                heapq.heappush(heap, (cand, u))
    out = np.full(len(passable), math.inf)
    for v, d in t.items():
        out[v] = d
    return out


@settings(max_examples=40, deadline=None)
@given(small_maps, st.integers(0, 2**31))
def test_fast_marching_matches_plain_version(case, seed):
    mm = random_map(*case)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size == 0:
        return
    s = int(np.random.default_rng(seed).choice(cells))
    got = _fast_marching(moves, mm.grid.nx, DX, DY, _AXES, s, usable)
    want = ref_fast_marching(moves, mm.grid.nx, s, usable)
    assert np.allclose(got, want, rtol=0, atol=1e-9, equal_nan=False) or np.array_equal(got, want)


def test_fast_marching_is_close_to_straight_lines_in_the_open():
    mm = raster(np.zeros((41, 41), bool))
    usable, moves = largest_component(mm)
    t = travel_times(usable, moves, 41, [20 * 41 + 20])[0].reshape(41, 41)
    iy, ix = np.mgrid[0:41, 0:41]
    euclid = np.hypot(ix - 20, iy - 20)
    # first-order fast marching overestimates diagonals by about 20 % near the source, less far away
    assert np.all(t >= euclid - 1e-9) and np.all(t <= 1.25 * euclid + 1e-9)
    assert t[20, 40] == pytest.approx(20.0) and t[40, 40] < 1.1 * euclid[40, 40]


# ------------------------------------------------------------------------------ the bound


def exhaustive_best_spread(usable, moves, nx, starts, targets):
    """The smallest spread of any division into connected regions holding their starts (crossing
    rule included), by trying every assignment; None when there is none."""
    cells = [int(c) for c in np.flatnonzero(usable) if c not in set(starts.tolist())]
    best = None
    a = np.full(usable.size, -1, dtype=np.int64)
    a[starts] = np.arange(len(starts))
    for choice in itertools.product(range(len(starts)), repeat=len(cells)):
        a[cells] = choice
        sizes = np.bincount(a[a >= 0], minlength=len(starts))
        spread = size_spread(sizes, targets)
        if best is not None and spread >= best - 1e-9:
            continue
        if all_connected(a, moves, nx, starts):
            best = spread
    return best


tiny_cases = (st.integers(0, 2**31), st.integers(1, 4), st.integers(2, 5), st.floats(0.0, 0.4), st.integers(2, 4),
              st.booleans())  # fmt: skip


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(*tiny_cases)
def test_no_connected_division_beats_the_bound(seed, ny, nx, density, n_robots, side_by_side):
    check_bound_exhaustively(seed, ny, nx, density, n_robots, side_by_side)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(*tiny_cases)
def test_no_connected_division_beats_the_bound_many_maps(seed, ny, nx, density, n_robots, side_by_side):
    check_bound_exhaustively(seed, ny, nx, density, n_robots, side_by_side)


def check_bound_exhaustively(seed, ny, nx, density, n_robots, side_by_side):
    """The bound's promise, checked exhaustively on tiny maps: every connected division has a
    spread of at least the bound. (And when the bound says more than whole cells force, it names
    a reason.) Half the cases put the robots on neighbouring cells, where sealed robots and
    pockets are common."""
    mm = random_map(seed, ny, nx, density)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size < n_robots or cells.size - n_robots > (7 if n_robots == 4 else 9):
        return
    rng = np.random.default_rng(seed % 977)
    if side_by_side:  # the first cells of a breadth-first search from a random cell
        order = plain_bfs_order(usable, moves, nx, int(rng.choice(cells)))
        starts = np.array(sorted(order[:n_robots]), dtype=np.int64)
    else:
        starts = np.sort(rng.choice(cells, n_robots, replace=False)).astype(np.int64)
    n = int(usable.sum())
    for targets in (np.full(n_robots, n / n_robots), rng.dirichlet(np.ones(n_robots)) * n):
        b = spread_bound(usable, moves, nx, DX, DY, starts, targets)
        best = exhaustive_best_spread(usable, moves, nx, starts, targets)
        assert best is not None  # one region per start always exists on a joined map (a search tree)
        assert b.spread <= best + 1e-9, (b.spread, best, b.reasons)
        if b.spread > _whole_cells_spread(targets) + 1e-9:
            assert b.reasons


docked_maps = st.tuples(st.integers(0, 2**31), st.integers(8, 24), st.integers(8, 24), st.floats(0.15, 0.4))


@settings(max_examples=60, deadline=None)
@given(docked_maps, st.integers(3, 8), st.booleans())
def test_first_drops_of_the_ways_out_find_the_best_distance(case, n_robots, equal):
    # the search doubles and bisects the distance; the reference tries every distance (on these
    # maps most docks are boxed in somewhere: a bound above one cell in 5 of 6, often far out)
    mm = random_map(*case)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size < 3 * n_robots:
        return
    nx = mm.grid.nx
    rng = np.random.default_rng(case[0] % 991)
    order = plain_bfs_order(usable, moves, nx, int(rng.choice(cells)))  # robots side by side
    starts = np.array(sorted(order[:n_robots]), dtype=np.int64)
    total = int(usable.sum())
    targets = np.full(n_robots, total / n_robots) if equal else rng.dirichlet(np.ones(n_robots)) * total
    is_start = np.zeros(usable.size, bool)
    is_start[starts] = True
    dist = kernels.bfs_hops(moves, nx, DX, DY, starts, usable)
    reach = usable & np.isfinite(dist)
    within = np.cumsum(np.bincount(dist[reach].astype(np.int64)))
    low = sorted(targets)
    steps, opp = np.arange(8, dtype=np.int64), OPPOSITE.astype(np.int64)
    want = -math.inf
    for d in range(2, len(within)):
        out = _ways_out(
            moves, nx, DX, DY, steps, opp, reach & (dist <= d), is_start, starts, reach & (dist == d)
        )
        if out < n_robots:
            inside = int(within[d - 1])
            want = max(want, _neck_value(inside, out, d, low, n_robots, total, equal, int(inside < total)))
    got = _first_drops(moves, nx, DX, DY, steps, opp, reach, dist, within, is_start, starts,
                       tuple(range(n_robots)), low, n_robots, total, equal, (-math.inf, None))[0]  # fmt: skip
    if want > 1.0 + 1e-9:  # (the search looks only for bounds above one cell)
        assert got == pytest.approx(want)
    else:
        assert got == -math.inf


def _whole_cells_spread(targets) -> float:
    """The spread whole cells alone force (the bound on an unconstrained map): brute force."""
    n = int(round(sum(targets)))
    best = math.inf
    for sizes in itertools.product(range(n + 1), repeat=len(targets)):
        if sum(sizes) == n and min(sizes) >= 1:
            best = min(best, size_spread(sizes, targets))
    return best


def plain_bfs_order(usable, moves, nx, source, blocked=()):
    """The cells a breadth-first search from ``source`` (a cell, or several) reaches over the
    legal moves, in the order it reaches them, never entering a ``blocked`` cell."""
    sources = [source] if isinstance(source, int) else [int(c) for c in source]
    order, seen, queue = list(sources), set(sources), deque(sources)
    while queue:
        v = queue.popleft()
        y, x = divmod(v, nx)
        for k in range(8):
            if (int(moves[v]) >> k) & 1:
                t = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                if usable[t] and t not in seen and t not in blocked:
                    seen.add(t)
                    order.append(t)
                    queue.append(t)
    return order


def test_bound_of_a_sealed_robot_and_of_a_pocket():
    # a corridor: robot 1 sits between robot 0 (left end) and robot 2, sealed on 1 cell
    blocked = np.ones((3, 12), bool)
    blocked[1, :] = False
    mm = raster(blocked)
    usable, moves = largest_component(mm)
    row = 12
    starts = np.array([row + 0, row + 1, row + 2], dtype=np.int64)
    b = spread_bound(usable, moves, 12, DX, DY, starts, np.full(3, 4.0))
    # robot 0 holds 1 cell, robot 1 holds 1 cell, robot 2 the other 10: nothing else is possible
    assert b.spread == pytest.approx(9.0)
    assert b.max_cells[:2] == [1, 1] and set(b.robots) >= {0, 1}
    assert any("robot 0 can reach at most 1" in r for r in b.reasons)
    # two robots at one end of a dead-end corridor of 10 cells: whoever owns the cell before the
    # corridor owns all of it
    starts = np.array([row + 0, row + 1], dtype=np.int64)
    b = spread_bound(usable, moves, 12, DX, DY, starts, np.full(2, 6.0))
    assert b.spread == pytest.approx(10.0)


def test_a_robot_coming_in_from_outside_brings_its_way_in():
    """A part behind one cell (right of cell (1, 1)) holds robot 3; robots 0, 1 and 2 start
    outside. Only one robot can come in past that cell, and the nearest needs 2 cells of its
    own to get there: the bound counts them (3 cells, was 2 without), and no connected division
    does better (exhaustive)."""
    usable2d = np.array([[1, 1, 1, 1, 1], [0, 1, 0, 0, 0], [0, 1, 1, 1, 1]], bool)
    usable, moves = largest_component(raster(~usable2d))
    starts = np.array([0, 2, 3, 13], dtype=np.int64)
    targets = np.full(4, 2.5)
    b = spread_bound(usable, moves, 5, DX, DY, starts, targets)
    assert b.spread == pytest.approx(3.0)
    assert exhaustive_best_spread(usable, moves, 5, starts, targets) == pytest.approx(3.0)
    assert any("from outside" in r and "at least 2 cells" in r for r in b.reasons), b.reasons


def _reached_from_starts(usable, moves, nx, starts, removed):
    """Cells a search from the starts reaches without entering another start or a removed cell
    (a region never passes through another robot's start)."""
    return set(plain_bfs_order(usable, moves, nx, starts, blocked=set(removed)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.integers(2, 5), st.integers(3, 6), st.floats(0.0, 0.35), st.integers(1, 3))
def test_the_narrow_cut_search_finds_the_smallest_cut_and_the_part_behind_it(seed, ny, nx, density, n_starts):
    """_narrow_part (fact 6's flow) against a brute force: the fewest cells whose removal keeps
    the goal from every start (none when a start touches it), capped at 3; and the part it
    returns holds the goal and no start, and every way out of it passes the cut it returns."""
    usable, moves = largest_component(random_map(seed, ny, nx, density))
    cells = np.flatnonzero(usable)
    if cells.size < n_starts + 2:
        return
    rng = np.random.default_rng(seed % 1013)
    pick = rng.choice(cells, n_starts + 1, replace=False)
    starts, goal = np.sort(pick[:-1]).astype(np.int64), int(pick[-1])
    is_start = np.zeros(usable.size, bool)
    is_start[starts] = True
    cap = 3
    others = [int(c) for c in cells if not is_start[c] and c != goal]
    smallest = cap + 1
    for size in range(0, cap + 1):
        if any(goal not in _reached_from_starts(usable, moves, nx, starts, set(cut))
               for cut in itertools.combinations(others, size)):  # fmt: skip
            smallest = size
            break
    is_goal = np.zeros(usable.size, bool)
    is_goal[goal] = True
    seen = np.zeros(2 * usable.size, bool)
    got = _narrow_part(moves, nx, DX, DY, OPPOSITE.astype(np.int64), usable, is_start, is_goal, cap, seen)
    assert got == smallest
    if got > cap:
        return
    part = usable & ~is_start & ~seen[0::2]
    cut = set(np.flatnonzero(usable & seen[0::2] & ~seen[1::2]).tolist())
    assert part[goal] and not (part & is_start).any() and len(cut) == got
    reached = _reached_from_starts(usable, moves, nx, starts, cut)
    assert not any(part[v] for v in reached)  # the cut keeps every start out of the part


def two_wide_maze(m, seed):
    """Blocked cells of a perfect maze of m x m rooms of 2 x 2 cells, walls one cell thick
    (a depth-first search knocks a two-cell door into the wall between neighbouring rooms)."""
    n = 3 * m + 1
    blocked = np.ones((n, n), bool)
    for i in range(m):
        for j in range(m):
            blocked[3 * i + 1 : 3 * i + 3, 3 * j + 1 : 3 * j + 3] = False
    rng = np.random.default_rng(seed)
    seen = np.zeros((m, m), bool)
    seen[0, 0] = True
    stack = [(0, 0)]
    while stack:
        i, j = stack[-1]
        nxt = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
               if 0 <= i + di < m and 0 <= j + dj < m and not seen[i + di, j + dj]]  # fmt: skip
        if not nxt:
            stack.pop()
            continue
        a, b = nxt[rng.integers(len(nxt))]
        if a != i:
            blocked[3 * max(a, i), 3 * j + 1 : 3 * j + 3] = False
        else:
            blocked[3 * i + 1 : 3 * i + 3, 3 * max(b, j)] = False
        seen[a, b] = True
        stack.append((a, b))
    return blocked


def test_a_part_of_a_maze_behind_a_corridor_is_covered_by_two_robots_at_most():
    """A maze with corridors two cells wide and three robots. 252 of its 382 cells hold no
    start and lie behind two cells of a corridor: at most two robots can come in, one through
    each, each with its way in (9 and 19 cells for the nearest two), so those two hold at least
    280 cells, one of them 140, and the third at most 102 (fact 6): a spread of 38 at least
    (1 without fact 6: no other fact sees it)."""
    blocked = two_wide_maze(8, 0)
    usable, moves = largest_component(raster(blocked))
    nx = blocked.shape[1]
    cells = np.flatnonzero(usable)
    starts = np.sort(np.random.default_rng(1).choice(cells, 3, replace=False)).astype(np.int64)
    targets = np.full(3, cells.size / 3)
    b = spread_bound(usable, moves, nx, DX, DY, starts, targets)
    assert cells.size == 382 and b.spread == pytest.approx(38.0)
    assert b.reasons == [
        "252 cells that hold no start lie behind the 2 cells (14, 13), (14, 14): at most 2 robots can come "
        "in, one through each, each bringing its way in from its start (cells: robot 2 9, robot 0 19), and "
        "the others share what is left"
    ]
    assert set(b.robots) == {0, 2}
    d = divide(
        raster(blocked), [((s % nx) + 0.5, (s // nx) + 0.5, 0.0) for s in starts], ignore_unreachable=True
    )
    assert d.metrics.bound.cell_difference == pytest.approx(38.0)
    assert d.metrics.cell_difference >= 38.0


def test_robots_side_by_side_in_a_corridor_leave_its_far_side_to_two_of_them():
    """A corridor two cells wide, closed at the left, with robots 0, 1 and 2 side by side on its
    lower lane and robot 3 above robot 1. Without robot 2's start, the four cells at the closed
    end (robots 0, 1, 3) are left only through cell (2, 1); whoever of them owns it is the only
    one to get out, so the other two share at most 3 cells, and that one and robot 2 cover the
    other 9 of the 12: one of them has at least 5 cells, one of the two at most 1. The bound says
    4, the exhaustive optimum (3 before it counted where the others' cells must go)."""
    usable, moves = largest_component(raster(np.zeros((2, 6), bool)))
    starts = np.array([0, 1, 2, 7], dtype=np.int64)  # (0, 0), (1, 0), (2, 0), (1, 1)
    targets = np.full(4, 3.0)
    b = spread_bound(usable, moves, 6, DX, DY, starts, targets)
    assert b.spread == pytest.approx(4.0)
    assert exhaustive_best_spread(usable, moves, 6, starts, targets) == pytest.approx(4.0)
    assert any(
        "can leave or past robot 2's start; the others stay in at most 3 cells of it, so the robot that "
        "gets out and robot 2 cover the other 9" in r
        for r in b.reasons
    ), b.reasons


def test_a_door_to_the_half_with_one_robot_bounds_room_32_32_8(shared_maps):
    """Moving AI's room-32-32-8, 4 robots at the division grid's random starts: the right half of
    the map (400 cells, robot 2) is joined to the left (robots 0, 1, 3) by one door cell, and
    whoever comes in needs 8 cells of its own to reach it. Before, the bound said 0 and the anneal
    searched in vain for a fair division; now it proves there is none."""
    mm = movement_map(
        load_map(shared_maps / "movingai" / "room-32-32-8.map"), cell_size=1.0, robot_radius=0.25
    )
    d = divide(mm, [(3.5, 24.5, -45.0), (9.5, 16.5, 45.0), (22.5, 29.5, 90.0), (9.5, 14.5, -90.0)])
    bound = d.metrics.bound
    assert bound.cell_difference == 6.0 and bound.robots == [2]
    assert any("cell (17, 8)" in r and "at least 8 cells" in r for r in bound.reasons), bound.reasons
    assert d.metrics.connected and d.metrics.cell_difference >= bound.cell_difference
    assert all(s.name != "anneal" for s in d.metrics.steps)  # proven unfair: no search for a fair one


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.integers(2, 10), st.integers(2, 10), st.floats(0.0, 0.45), st.integers(2, 6))
def test_the_robots_of_every_part_behind_a_cut_cell_match_a_plain_search(seed, ny, nx, density, n_robots):
    """bound._piece_members (from the cut search's discovery times) against labelling the map
    without the cut cell; and every robot's fewest moves to the cut cell against a plain search."""
    from covcli.divide.bound import _cut_pieces, _hops_at, _piece_members

    usable, moves = largest_component(random_map(seed, ny, nx, density))
    cells = np.flatnonzero(usable)
    if cells.size < n_robots + 1:
        return
    rng = np.random.default_rng(seed % 1013)
    starts = np.sort(rng.choice(cells, n_robots, replace=False)).astype(np.int64)
    is_start = np.zeros(usable.size, bool)
    is_start[starts] = True
    target = np.zeros(usable.size)
    _pocket, pv, _cells, pstarts, _t, pcell, disc, sub, root, n_sub = _cut_pieces(
        moves, nx, DX, DY, usable, is_start, target, starts
    )
    members = _piece_members(pv, pcell, n_sub, disc, sub, root, starts)
    hops = _hops_at(moves, nx, DX, DY, usable, starts, is_start, pv)
    unit = np.ones((usable.size, 8))
    for r, s in enumerate(starts):  # fewest moves past no other start: a plain search per robot
        passable = usable & ~is_start
        passable[s] = True
        want_hops = ref_dijkstra(moves.reshape(-1, nx), unit, [int(s)], passable)
        assert np.array_equal(hops[:, r], want_hops[pv])
    for i, v in enumerate(pv):
        open_cells = usable.copy()
        open_cells[v] = False
        label, _count = _label(moves, nx, DX, DY, open_cells)
        want = np.array([s != v and label[s] == label[pcell[i]] for s in starts])
        assert np.array_equal(members[i], want) and members[i].sum() == pstarts[i]


# ------------------------------------------------------------------------------ balance, growth, power


def voronoi_start(mm, usable, moves, starts, seed=0):
    problem = _Problem(usable.reshape(mm.grid.ny, mm.grid.nx), moves.reshape(mm.grid.ny, mm.grid.nx),
                       list(starts), np.ones(len(starts)), DarpParams(seed=seed))  # fmt: skip
    e0 = problem.distance_matrices()
    a = kernels.assign_offsets(e0, np.zeros(len(starts)), np.ones((1, 1)), False, usable)
    a[starts] = np.arange(len(starts))
    return join_strays(a, moves, mm.grid.nx, starts), e0


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(2, 6))
def test_balance_keeps_every_invariant_and_never_makes_it_worse(case, n_robots):
    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    a, e0 = voronoi_start(mm, usable, moves, starts)
    if a is None:
        return
    targets = np.full(n_robots, usable.sum() / n_robots)
    before = np.bincount(a[a >= 0], minlength=n_robots)
    result = balance(a, moves, nx, starts, targets, e0, 0.0)
    b = result.assignment
    assert np.array_equal(b >= 0, usable), "cells appeared or vanished"
    assert np.array_equal(b[starts], np.arange(n_robots)), "a start changed hands"
    assert all_connected(b, moves, nx, starts)
    after = np.bincount(b[b >= 0], minlength=n_robots)
    assert np.sum((after - targets) ** 2) <= np.sum((before - targets) ** 2) + 1e-9
    assert result.spread == pytest.approx(size_spread(after, targets))
    assert result.moved == np.count_nonzero(a != b) or result.moved >= np.count_nonzero(a != b)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(1, 6))
def test_starting_divisions_cover_every_cell_and_are_connected(case, n_robots):
    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    targets = np.full(n_robots, usable.sum() / n_robots)
    _a, e0 = voronoi_start(mm, usable, moves, starts)
    grown = balanced_growth(usable, moves, nx, starts, targets, e0)
    if grown is not None:
        assert np.array_equal(grown >= 0, usable) and np.array_equal(grown[starts], np.arange(n_robots))
        assert all_connected(grown, moves, nx, starts)
    for centred in (False, True):
        laned = lane_division(usable, moves, nx, starts, targets, centred=centred)
        if laned is not None:
            assert np.array_equal(laned >= 0, usable) and np.array_equal(laned[starts], np.arange(n_robots))
            assert all_connected(laned, moves, nx, starts)
    times = travel_times(usable, moves, nx, starts)
    powered, _steps = power_division(times, usable, starts, targets)
    assert np.array_equal(powered >= 0, usable) and np.array_equal(powered[starts], np.arange(n_robots))
    joined = join_strays(powered, moves, nx, starts)
    if joined is not None:
        assert np.array_equal(joined >= 0, usable) and all_connected(joined, moves, nx, starts)


def test_robots_side_by_side_get_fair_regions():
    """Issue 12's dock: 8 robots in a row on a 100 x 100 map with 10 % random obstacles."""
    rng = np.random.default_rng(5)
    blocked = rng.random((100, 100)) < 0.10
    blocked[50, 40:48] = False
    mm = raster(blocked)
    starts = [(40.5 + i, 50.5, 90.0) for i in range(8)]
    division = divide(mm, starts, ignore_unreachable=True)
    m = division.metrics
    assert m.fair and m.cell_difference <= 1 and m.connected
    assert m.strategy != "darp" and m.steps[0].name == "darp" and m.steps[-1].name == "balance"
    sizes = [r.cells for r in division.robots]
    assert max(sizes) - min(sizes) <= 1


def test_a_sealed_robot_is_reported_with_its_reason(run_cli, tmp_path):
    """A robot closed in by the others' start cells: the artefact and the one stderr line say the
    map (the starts) make the division unfair, and covcli meets the bound."""
    blocked = np.zeros((12, 12), bool)
    mm = raster(blocked)
    # robot 0 at (5, 5), the 8 cells around it hold robots 1 .. 8
    ring = [(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dx, dy) != (0, 0)]
    starts = [(5.5, 5.5, 0.0)] + [(5.5 + dx, 5.5 + dy, 0.0) for dx, dy in ring]
    division = divide(mm, starts)
    m = division.metrics
    assert not m.fair and m.bound.cell_difference > 1
    assert m.cell_difference == pytest.approx(m.bound.cell_difference)  # covcli meets the bound
    assert 0 in m.bound.robots and any("robot 0 can reach at most 1" in r for r in m.bound.reasons)
    line = unfair_warning(division)
    assert "not fair" in line and "no connected division can do better:" in line and "robot 0" in line
    from covcli.artefacts import save_artefact

    save_artefact(mm, tmp_path / "mm.json")
    text = ";".join(f"{x},{y},{h}" for x, y, h in starts)
    result = run_cli("divide", str(tmp_path / "mm.json"), "--starts", text, "-o", str(tmp_path / "d.json"))
    assert result.exit_code == 0
    lines = [line for line in result.stderr.splitlines() if "warning" in line]
    assert len(lines) == 1 and "not fair" in lines[0] and "robot 0" in lines[0]


def test_no_repair_is_the_reports_loop():
    """--no-repair: only DARP's iterations run (one step, no bound-driven hand-over)."""
    mm = random_map(3, 20, 20, 0.1)
    usable, _moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    nx = mm.grid.nx
    starts = [((c % nx) + 0.5, (c // nx) + 0.5, 0.0) for c in cells[[0, len(cells) // 2, -1]]]
    d = divide(mm, starts, params=DarpParams(update="darp", repair=False, max_iter=50, second_run_iter=20,
                                             final_iter=20), ignore_unreachable=True)  # fmt: skip
    assert d.metrics.strategy == "darp" and [s.name for s in d.metrics.steps] == ["darp"]
    assert d.metrics.repaired_cells == 0


@settings(max_examples=40, deadline=None)
@given(small_maps, st.integers(1, 5), st.integers(0, 2**31))
def test_region_moves_kernel_matches_the_rule(case, n_robots, seed):
    """The planner's moves of a division: legal, inside the cell's region, and no diagonal that
    the crossing rule voids (plain reference)."""
    from covcli.divide import region_moves

    mm = random_map(*case)
    moves2d = np.array(mm.moves, np.uint8)
    free = np.array(mm.free, bool)
    nx = mm.grid.nx
    a = np.where(free, np.random.default_rng(seed).integers(0, n_robots, free.shape), -1)
    got = region_moves(a, moves2d)
    flat = a.ravel()
    for v in range(flat.size):
        y, x = divmod(v, nx)
        want = 0
        for k in range(8):
            if flat[v] >= 0 and (moves2d[y, x] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                if flat[t] == flat[v] and not (DIAGONAL[k] and ref_crossing(flat, moves2d, nx, v, k)):
                    want |= 1 << k
        assert got[y, x] == want


def plain_min_cost_lanes(usable, moves, nx, starts, goals):
    """(lanes, total moves) of the fewest-moves vertex-disjoint axis paths from the starts to
    distinct goals, by successive shortest paths with Bellman-Ford on an explicit graph."""
    axes = [k for k in range(8) if not DIAGONAL[k]]
    is_start = set(int(s) for s in starts)
    n = len(usable)
    cap, cost, adj = {}, {}, {}

    def edge(u, v, c, w):
        for a, b, cc, ww in ((u, v, c, w), (v, u, 0, -w)):
            if (a, b) not in cap:
                cap[(a, b)] = 0
                cost[(a, b)] = ww
                adj.setdefault(a, []).append(b)
            cap[(a, b)] += cc

    src, snk = "S", "T"
    for v in np.flatnonzero(usable):
        v = int(v)
        if v not in is_start:
            edge(("in", v), ("out", v), 1, 0)
        y, x = divmod(v, nx)
        for k in axes:
            if (int(moves[v]) >> k) & 1:
                w = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                if usable[w] and w not in is_start:
                    edge(("out", v), ("in", w), 1, 1)
    for s in is_start:
        edge(src, ("out", s), 1, 0)
    for g in goals:
        edge(("out", int(g)), snk, 1, 0)
    lanes = total = 0
    while True:
        dist, prev = {src: 0}, {}
        for _ in range(2 * n + 4):
            changed = False
            for (a, b), c in cap.items():
                if c > 0 and a in dist and dist[a] + cost[(a, b)] < dist.get(b, math.inf):
                    dist[b] = dist[a] + cost[(a, b)]
                    prev[b] = a
                    changed = True
            if not changed:
                break
        if snk not in dist:
            return lanes, total
        b = snk
        while b != src:
            a = prev[b]
            cap[(a, b)] -= 1
            cap[(b, a)] += 1
            b = a
        lanes += 1
        total += dist[snk]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.integers(3, 7), st.integers(3, 7), st.floats(0.0, 0.3), st.integers(2, 4))
def test_lanes_are_disjoint_and_as_many_and_short_as_possible(seed, ny, nx, density, n_robots):
    from covcli.divide.lanes import _AXES, _OPP, _lanes

    mm = random_map(seed, ny, nx, density)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size < 2 * n_robots + 1:
        return
    rng = np.random.default_rng(seed % 991)
    picked = rng.choice(cells, 2 * n_robots, replace=False)
    starts, goals = np.sort(picked[:n_robots]).astype(np.int64), picked[n_robots:]
    is_start = np.zeros(usable.size, bool)
    is_start[starts] = True
    is_goal = np.zeros(usable.size, bool)
    is_goal[goals] = True
    nxt, found = _lanes(moves, nx, DX, DY, _AXES, _OPP, usable, is_start, starts, is_goal)
    want_lanes, want_total = plain_min_cost_lanes(usable, moves, nx, starts, goals)
    assert found == want_lanes
    seen, total, ends = set(), 0, set()
    for s in starts:
        v = int(s)
        if nxt[v] < 0:
            continue
        path = [v]
        while nxt[v] >= 0:
            w = int(nxt[v])
            dy_, dx_ = divmod(w, nx)[0] - divmod(v, nx)[0], w % nx - v % nx
            assert abs(dx_) + abs(dy_) == 1 and usable[w] and not is_start[w]
            v = w
            path.append(v)
        assert is_goal[v] and v not in ends
        ends.add(v)
        assert not (set(path) & seen), "two lanes share a cell"
        seen |= set(path)
        total += len(path) - 1
    assert len(ends) == found and total == want_total


def plain_hops(usable, moves, nx, sources):
    """Moves from each source to every usable cell (one row per source; inf where unreached)."""
    out = np.full((len(sources), usable.size), np.inf)
    for i, s in enumerate(sources):
        hops = out[i]
        hops[s] = 0
        queue = deque([int(s)])
        while queue:
            v = queue.popleft()
            y, x = divmod(v, nx)
            for k in range(8):
                if (int(moves[v]) >> k) & 1:
                    t = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                    if usable[t] and hops[t] == np.inf:
                        hops[t] = hops[v] + 1
                        queue.append(t)
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(1, 5))
def test_lloyd_kernels_match_plain_versions(case, k):
    from covcli.divide.lanes import _AXES, _edge_cells, _nearest_source, centred_territories

    mm = random_map(*case)
    usable, moves = largest_component(mm)
    nx = mm.grid.nx
    cells = np.flatnonzero(usable)
    if cells.size < k + 1:
        return
    sources = np.random.default_rng(case[0] % 997).choice(cells, k, replace=False).astype(np.int64)
    label = _nearest_source(moves, nx, DX, DY, sources, usable)
    hops = plain_hops(usable, moves, nx, sources)
    nearest = hops.min(axis=0)
    # the fewest moves agree; on a tie the kernel's wave may come from any of the nearest sources
    assert np.array_equal(label >= 0, np.isfinite(nearest))
    for v in np.flatnonzero(label >= 0):
        assert hops[label[v], v] == nearest[v]
    edge = _edge_cells(moves, nx, DX, DY, _AXES, label, usable)
    for v in np.flatnonzero(usable):
        y, x = divmod(int(v), nx)
        expect = False
        for kk in _AXES:
            t = (y + int(MOVE_DY[kk])) * nx + x + int(MOVE_DX[kk])
            if not (int(moves[v]) >> kk) & 1 or not usable[t] or label[t] != label[v]:
                expect = True
        assert edge[v] == expect
    starts = cells[:1].astype(np.int64)
    centres = centred_territories(usable, moves, nx, starts, k)
    assert len(set(centres.tolist())) == len(centres) <= k and usable[centres].all()


def test_lanes_to_centres_make_a_dock_of_eight_fair(shared_maps):
    """den520d with 8 robots side by side (bench_divide_maps.py's dock, seed 1): the lanes to the
    farthest cells end 89 cells apart; to the centres of equal regions, fair."""
    mm = movement_map(load_map(shared_maps / "movingai" / "den520d.map"), cell_size=1.0, robot_radius=0.25)
    starts = [(226.5 + i, 158.5, 90.0) for i in range(8)]
    division = divide(mm, starts, ignore_unreachable=True)
    m = division.metrics
    assert m.fair and m.cell_difference <= 1 and m.strategy == "lanes to centres + balance"


def test_unfair_warning_tells_the_map_from_the_algorithm():
    """The three cases of the one stderr line: fair possible but not found; the map forces the
    unfairness and covcli meets the bound; the map forces some, covcli is above the bound."""
    from covcli.artefacts import DivisionBound

    mm = random_map(11, 12, 12, 0.0)
    d = divide(mm, [(1.5, 1.5, 0.0), (10.5, 10.5, 0.0)])
    assert d.metrics.fair and unfair_warning(d) is None

    def variant(spread, bound, reasons=()):
        m = d.metrics.model_copy(update={"fair": False, "cell_difference": float(spread),
                                         "bound": DivisionBound(cell_difference=float(bound), reasons=list(reasons), robots=[0])})  # fmt: skip
        return d.model_copy(update={"metrics": m})

    assert "a fair connected division may exist" in unfair_warning(variant(20, 1))
    line = unfair_warning(variant(20, 20, ["robot 0 can reach at most 3 cells"]))
    assert "no connected division can do better: robot 0 can reach at most 3 cells" in line
    line = unfair_warning(variant(20, 12, ["robot 0 can reach at most 3 cells"]))
    assert "better than 12 (robot 0 can reach at most 3 cells); covcli's is 8 cells above that" in line


def test_fenced_robots_and_whole_start_cells_tighten_the_bound():
    """Review findings: two robots whose only way out is one cell between two other starts (one
    of them keeps its start cell alone: the bound is the optimum 38 and covcli meets it), and a
    robot whose target is under one cell still holds its start cell."""
    blocked = np.zeros((12, 10), bool)
    for x, y in [(1, 5), (2, 5), (2, 6), (2, 7)]:
        blocked[y, x] = True
    mm = raster(blocked)
    starts = [(0.5, 5.5, 0.0), (0.5, 6.5, 0.0), (1.5, 6.5, 0.0), (0.5, 7.5, 0.0)]
    d = divide(mm, starts)
    m = d.metrics
    assert m.bound.cell_difference == 38.0 and m.cell_difference == 38.0 and set(m.bound.robots) == {1, 2}
    assert "no connected division can do better: robots 1, 2 can only leave" in unfair_warning(d)
    usable, moves = largest_component(raster(np.zeros((2, 5), bool)))
    b = spread_bound(usable, moves, 5, DX, DY, np.array([0, 9]), np.array([9.7, 0.3]))
    assert b.spread == pytest.approx(1.4)  # sizes 9 and 1: deviations -0.7 and +0.7


def test_bound_names_the_robots_of_the_right_part():
    """Two parts of the same size behind one cell: the reason names only the robots of the part
    it means (review finding: the part was once picked by its size)."""
    from covcli.divide.bound import _label

    seed = 916
    rng = np.random.default_rng(seed)
    ny, nx = int(rng.integers(3, 12)), int(rng.integers(3, 12))
    mm = random_map(seed, ny, nx, float(rng.uniform(0.1, 0.45)))
    usable, moves = largest_component(mm)
    n = int(rng.integers(3, 8))
    starts = np.sort(rng.choice(np.flatnonzero(usable), n, replace=False)).astype(np.int64)
    b = spread_bound(usable, moves, nx, DX, DY, starts, np.full(n, usable.sum() / n))
    assert b.robots, b.reasons
    text = next(r for r in b.reasons if " in a part of " in r)
    x, y = (int(v) for v in text.split("cell (")[1].split(")")[0].split(", "))
    open_cells = usable.copy()
    open_cells[y * nx + x] = False
    label, _count = _label(moves, nx, DX, DY, open_cells)
    assert len({int(label[starts[r]]) for r in b.robots}) == 1  # one part


def test_bottleneck_bound_on_a_room_with_a_narrow_door():
    """A room of 3 x 4 cells with a door of two cells into a corridor: of the four robots in the
    room at most two can have cells outside it, so the other two share what is left of the room.
    The bound says so (the exhaustive tests above check its validity on tiny maps): the two that
    leave hold 3 cells of the room each, so the two that stay share at most 6 (one has at most 3)
    and the two that leave at least the other 22 of the 28 (one has at least 11): 8 cells apart
    at best (6 before the leavers' share of the rest was counted). covcli's division, which is
    connected, is no fairer than the bound."""
    blocked = np.ones((5, 14), bool)
    blocked[1:4, 1:5] = False  # the room, 3 x 4 cells
    blocked[1:3, 5:13] = False  # a door two cells wide, and the corridor behind it
    mm = raster(blocked)
    usable, moves = largest_component(mm)
    nx = 14
    corners = [(1, 1), (2, 1), (1, 3), (2, 3)]
    starts = np.array(sorted(y * nx + x for x, y in corners), dtype=np.int64)
    n = int(usable.sum())
    b = spread_bound(usable, moves, nx, DX, DY, starts, np.full(4, n / 4))
    assert b.spread == pytest.approx(8.0) and any("2 disjoint ways out" in r for r in b.reasons), b.reasons
    d = divide(mm, [(x + 0.5, y + 0.5, 0.0) for x, y in corners])
    assert d.metrics.bound.cell_difference == pytest.approx(b.spread)
    assert d.metrics.cell_difference >= b.spread - 1e-9


def test_a_group_of_starts_in_a_room_bounds_the_arenas_mb1():
    """The report's mb1 experiment (arena at 0.2 m, six-middle-down): robots 0, 1 and 2 start in
    the room at the bottom, whose two doors let two of them out, and each that leaves holds its
    way out of the room; the third keeps at most 26 cells where a fair share is 51. The bound of
    the whole team saw nothing (0); the group's says 30, and covcli's division is 3 above it."""
    from .conftest import ARENA

    mm = movement_map(load_map(ARENA), cell_size=0.2)
    d = divide(mm, load_map(ARENA).start_sets["six-middle-down"])
    bound = d.metrics.bound
    assert bound.cell_difference == 30.0 and bound.robots == [0, 1, 2]
    assert any("starts of robots 0, 1, 2" in r and "2 disjoint ways out" in r for r in bound.reasons)
    assert d.metrics.cell_difference >= bound.cell_difference
    assert "no connected division can do better than 30" in unfair_warning(d)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.integers(2, 12), st.integers(2, 12), st.floats(0.0, 0.4), st.integers(1, 4),
       st.integers(0, 60))  # fmt: skip
def test_ball_hops_are_whole_layers_of_a_plain_search(seed, ny, nx, density, n_sources, limit):
    """The bound's limited breadth-first search: every layer it labels is the plain search's
    whole layer, it goes on until more than ``limit`` cells are done, and nothing beyond."""
    mm = random_map(seed, ny, nx, density)
    usable, moves = largest_component(mm)
    cells = np.flatnonzero(usable)
    if cells.size == 0:
        return
    rng = np.random.default_rng(seed % 991)
    sources = np.sort(rng.choice(cells, min(n_sources, cells.size), replace=False)).astype(np.int64)
    got = kernels.bfs_hops_within(moves, nx, DX, DY, sources, usable, limit)
    want = np.full(usable.size, np.inf)
    for s in sources:
        order = plain_bfs_order(usable, moves, nx, int(s))
        hops = {int(s): 0}
        for v in order[1:]:
            y, x = divmod(v, nx)
            hops[v] = 1 + min(hops[t] for k in range(8) if (int(moves[v]) >> k) & 1
                              for t in [(y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])] if t in hops)  # fmt: skip
        for v, h in hops.items():
            want[v] = min(want[v], h)
    labelled = np.isfinite(got)
    assert np.array_equal(got[labelled], want[labelled])
    last = got[labelled].max()
    assert np.array_equal(labelled, want <= last)  # whole layers, none beyond the last
    if last < want[np.isfinite(want)].max():  # it stopped: more than `limit` cells were done
        assert np.count_nonzero(want < last) > limit
    if last >= 1:  # ... and not a layer earlier
        assert np.count_nonzero(want < last - 1) <= limit


def test_ways_out_on_the_balls_box_equal_the_flow_on_the_whole_map():
    """The bound's flow runs on the ball's bounding box: the same count as on the whole map."""
    from covcli.divide.bound import _ways_out
    from covcli.divide.lanes import _lanes
    from covcli.grid import OPPOSITE

    steps, opposite = np.arange(8, dtype=np.int64), OPPOSITE.astype(np.int64)
    for seed in range(40):
        rng = np.random.default_rng(seed)
        ny, nx = int(rng.integers(4, 16)), int(rng.integers(4, 16))
        mm = random_map(seed, ny, nx, float(rng.uniform(0.0, 0.35)))
        usable, moves = largest_component(mm)
        cells = np.flatnonzero(usable)
        if cells.size < 6:
            continue
        sources = np.sort(rng.choice(cells, 3, replace=False)).astype(np.int64)
        is_start = np.zeros(usable.size, bool)
        is_start[sources] = True
        dist = kernels.bfs_hops(moves, nx, DX, DY, sources, usable)
        d = int(rng.integers(1, 4))
        ball, goal = usable & (dist <= d), usable & (dist == d)
        if not goal.any():
            continue
        _nxt, whole = _lanes(moves, nx, DX, DY, steps, opposite, ball, is_start, sources, goal)
        assert _ways_out(moves, nx, DX, DY, steps, opposite, ball, is_start, sources, goal) == whole


# ------------------------------------------------------------------------------ re-split


def _joined(cells, moves, nx):
    """Are the cells joined by legal moves among themselves (no crossing rule)?"""
    mask = np.zeros(moves.size, bool)
    mask[list(cells)] = True
    return len(cells) > 0 and len(plain_components(mask, moves, nx)) == 1


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.integers(2, 5), st.integers(2, 6), st.floats(0.0, 0.35))
def test_resplit_gives_joined_parts_and_any_size_of_a_two_connected_union(seed, ny, nx, density):
    """Both parts of a re-split are joined and hold their own start, for every size asked for;
    where the union stays joined without any one of its cells (checked by removing each), every
    size from 1 to n - 1 comes out exactly (Gyori-Lovasz for two parts)."""
    mm = random_map(seed, ny, nx, density)
    usable, moves = largest_component(mm)
    cells = [int(c) for c in np.flatnonzero(usable)]
    if len(cells) < 3:
        return
    rng = np.random.default_rng(seed)
    s, t = (int(c) for c in rng.choice(cells, 2, replace=False))
    a = np.where(usable, 0, -1).astype(np.int64)
    a[t] = 1
    two_connected = all(len(plain_components(usable, moves, nx, removed=(v,))) == 1 for v in cells)
    for want in range(1, len(cells)):
        b, got = resplit_pair(a, moves, nx, np.array([s, t]), 0, 1, want)
        part = [c for c in cells if b[c] == 0]
        other = [c for c in cells if b[c] == 1]
        assert len(part) == got and len(part) + len(other) == len(cells)
        assert b[s] == 0 and b[t] == 1 and np.array_equal(b < 0, ~usable)
        assert _joined(part, moves, nx) and _joined(other, moves, nx)
        if two_connected:
            assert got == want


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(2, 6))
def test_resplit_rounds_keep_every_invariant_and_make_it_fairer(case, n_robots):
    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    a, _e0 = voronoi_start(mm, usable, moves, starts)
    if a is None:
        return
    targets = np.full(n_robots, usable.sum() / n_robots)
    before = np.bincount(a[a >= 0], minlength=n_robots)
    b, kept, moved, work = resplit_rounds(a, moves, nx, starts, targets, 0.0)
    assert work >= 0
    assert np.array_equal(b >= 0, usable), "cells appeared or vanished"
    assert np.array_equal(b[starts], np.arange(n_robots)), "a start changed hands"
    assert all_connected(b, moves, nx, starts)
    after = np.bincount(b[b >= 0], minlength=n_robots)
    if kept:
        assert np.sum((after - targets) ** 2) < np.sum((before - targets) ** 2) - 1e-9
    else:
        assert np.array_equal(a, b)
    assert moved == np.count_nonzero(a != b) or moved >= np.count_nonzero(a != b)


def test_resplit_makes_a_dock_of_sixteen_nearly_fair(shared_maps):
    """LS-MCPP terrain_small with 16 robots in a row (bench_divide_maps.py's dock, seed 1): the
    balances end 7 cells apart; re-splitting pairs of regions and balancing again, 2."""
    mm = movement_map(
        load_map(shared_maps / "ls-mcpp" / "terrain_small.map"), cell_size=1.0, robot_radius=0.25
    )
    starts = [(2.5 + i, 10.5, 90.0) for i in range(16)]
    m = divide(mm, starts, ignore_unreachable=True).metrics
    assert m.cell_difference <= 2 and m.strategy.endswith(" + re-split + balance")
    names = [step.name for step in m.steps]
    assert "re-split" in names and names[-1] == "balance"
    assert (
        divide(mm, starts, params=DarpParams(repair=False), ignore_unreachable=True).metrics.steps[-1].name
        == "darp"
    )


@settings(max_examples=40, deadline=None)
@given(small_maps, st.integers(1, 5), st.integers(0, 2**31))
def test_regions_beside_match_a_plain_look_around(case, n_robots, seed):
    from covcli.divide.resplit import _regions_beside

    mm = random_map(*case)
    usable = np.array(mm.free, bool).ravel()
    nx, ny = mm.grid.nx, mm.grid.ny
    rng = np.random.default_rng(seed)
    a = np.where(usable, rng.integers(0, n_robots, usable.size), -1).astype(np.int64)
    cells = np.flatnonzero(rng.random(usable.size) < 0.2).astype(np.int64)
    plain = np.zeros(n_robots, bool)
    for v in cells:
        y, x = divmod(int(v), nx)
        for ty in range(max(y - 1, 0), min(y + 2, ny)):
            for tx in range(max(x - 1, 0), min(x + 2, nx)):
                if a[ty * nx + tx] >= 0:
                    plain[a[ty * nx + tx]] = True
    assert np.array_equal(_regions_beside(a, nx, cells, n_robots), plain)


# ------------------------------------------------------------------------------ anneal


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(2, 5), st.integers(0, 2**31))
def test_anneals_contiguity_test_matches_a_plain_search(case, n_robots, seed):
    """_stays_joined (x's neighbours still joined inside their region once x has left it) against
    a plain search of the whole region under the crossing rule, for every border cell."""
    from covcli.divide.anneal import _joins, _stays_joined

    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    a, _e0 = voronoi_start(mm, usable, moves, starts)
    if a is None:
        return
    moves2d = moves.reshape(-1, nx)
    mark = np.zeros(a.size, np.int64)
    queue = np.empty(a.size, np.int64)
    rng = np.random.default_rng(seed)
    stamp = 0
    checked = 0
    for x in rng.permutation(np.flatnonzero(usable)):
        x = int(x)
        if x in set(starts.tolist()):
            continue
        y, cx = divmod(x, nx)
        others = {
            int(a[(y + MOVE_DY[k]) * nx + cx + MOVE_DX[k]]) for k in range(8) if (int(moves[x]) >> k) & 1
        }
        others.discard(int(a[x]))
        others.discard(-1)
        for b in sorted(others):
            own = int(a[x])
            trial = a.copy()
            trial[x] = b
            stamp += 1
            got = _stays_joined(trial, moves, nx, DX, DY, x, own, stamp, mark, queue, a.size)
            plain = ref_region_reached(trial, moves2d, own, int(starts[own])).sum() == np.count_nonzero(
                trial == own
            )
            assert got == plain, (x, own, b)
            joins = _joins(trial, moves, nx, DX, DY, x, b)
            assert joins == any(
                (int(moves[x]) >> k) & 1
                and trial[(y + MOVE_DY[k]) * nx + cx + MOVE_DX[k]] == b
                and not ref_crossing(trial, moves2d, nx, x, k)
                for k in range(8)
            )
            checked += 1
        if checked > 40:
            break


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps, st.integers(2, 6), st.integers(0, 100))
def test_anneal_keeps_every_invariant_and_never_makes_it_worse(case, n_robots, seed):
    from covcli.divide.anneal import anneal

    found = case_with_starts(case, n_robots)
    if found is None:
        return
    mm, usable, moves, starts = found
    nx = mm.grid.nx
    a, _e0 = voronoi_start(mm, usable, moves, starts)
    if a is None:
        return
    targets = np.full(n_robots, usable.sum() / n_robots)
    before = np.bincount(a[a >= 0], minlength=n_robots)
    b, taken = anneal(a, moves, nx, starts, targets, proposals=20 * int(usable.sum()), seed=seed)
    assert taken >= 0
    assert np.array_equal(b >= 0, usable), "cells appeared or vanished"
    assert np.array_equal(b[starts], np.arange(n_robots)), "a start changed hands"
    assert all_connected(b, moves, nx, starts)
    after = np.bincount(b[b >= 0], minlength=n_robots)
    assert size_spread(after, targets) <= size_spread(before, targets) + 1e-9


def test_anneal_makes_a_maze_dock_fair(shared_maps):
    """Moving AI maze-32-32-4 with 4 robots side by side (bench_divide_maps.py's dock, seed 1):
    every balance and the re-split end 9 cells apart; the anneal, then the balance, 1 (fair)."""
    mm = movement_map(
        load_map(shared_maps / "movingai" / "maze-32-32-4.map"), cell_size=1.0, robot_radius=0.25
    )
    starts = [(6.5 + i, 19.5, 90.0) for i in range(4)]
    m = divide(mm, starts).metrics
    assert m.fair and m.cell_difference <= 1
    assert m.strategy.endswith(" + anneal + balance")
    names = [step.name for step in m.steps]
    assert names[-2:] == ["anneal", "balance"]
    assert divide(mm, starts, params=DarpParams(repair=False)).metrics.steps[-1].name == "darp"


def test_a_starting_division_is_balanced_once(monkeypatch):
    """In a maze, the Voronoi divisions of the restarts' perturbed move lengths are mostly one
    division (one path between two places, whatever the lengths); each is balanced once (a maze
    of 512 x 512 cells with 4 robots spent 8 of its 20 s on seven balances of one division)."""
    mm = raster(two_wide_maze(12, 0))
    free = np.argwhere(np.array(mm.free))
    starts_seen, balanced = [], []
    real_starts, real_balance = portfolio.Finisher._starts, portfolio.balance

    def digest(a):
        return hashlib.sha1(np.ascontiguousarray(a, dtype=np.int64).tobytes()).hexdigest()

    def listed(self, candidate, params):
        for item in real_starts(self, candidate, params):
            joined = join_strays(item[1], self.p.moves, self.p.nx, self.p.starts)
            if joined is not None:
                starts_seen.append(digest(joined))
            yield item

    def recorded(assignment, *args, **kwargs):
        balanced.append(digest(assignment))
        return real_balance(assignment, *args, **kwargs)

    monkeypatch.setattr(portfolio.Finisher, "_starts", listed)
    monkeypatch.setattr(portfolio, "balance", recorded)
    rng = np.random.default_rng(3)
    rng.choice(len(free), 4, replace=False)  # (the first draw of these starts is fair at once)
    picks = free[rng.choice(len(free), 4, replace=False)]
    poses = [(float(x) + 0.5, float(y) + 0.5, 0.0) for y, x in picks]
    divide(mm, poses, ignore_unreachable=True)
    assert len(starts_seen) == 11 and len(set(starts_seen)) == 4, "the case no longer repeats a start"
    assert len(balanced) == len(set(balanced)) == 4


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 5), st.lists(st.tuples(st.booleans(), st.integers(0, 4), st.integers(0, 6)), max_size=300)
)
def test_growth_heaps_pop_like_heapq(n_robots, ops):
    """The region growers' heaps (one row of two arrays per robot, widened when a row fills) pop
    (key, cell) pairs in heapq's order, robot by robot."""
    from covcli.divide.growth import _pop, _push

    keys = np.empty((n_robots, 2))
    cells = np.empty((n_robots, 2), dtype=np.int64)
    sizes = np.zeros(n_robots, dtype=np.int64)
    plain = [[] for _ in range(n_robots)]
    for i, (push, robot, key) in enumerate(ops):
        r = robot % n_robots
        if push or not plain[r]:
            keys, cells = _push(keys, cells, sizes, r, float(key), i)
            heapq.heappush(plain[r], (float(key), i))
        else:
            assert _pop(keys, cells, sizes, r) == heapq.heappop(plain[r])[1]
        assert list(sizes) == [len(h) for h in plain]
    for r in range(n_robots):
        while plain[r]:
            assert _pop(keys, cells, sizes, r) == heapq.heappop(plain[r])[1]
