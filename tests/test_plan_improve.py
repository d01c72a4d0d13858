"""covcli.plan.improve: the kernels against plain references, and the improved planner's invariants."""

from __future__ import annotations

import heapq
import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from covcli import _jit
from covcli._jit import kernel
from covcli.artefacts import parse_artefact, to_text
from covcli.divide import divide
from covcli.grid import MOVE_DX, MOVE_DY
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.plan import improve as I
from covcli.plan import plan
from covcli.plan.greedy import plan_path
from covcli.plan.heuristics import heuristic_field
from covcli.plan.metrics import path_metrics

from .conftest import ARENA


def _grid_moves(free: np.ndarray) -> np.ndarray:
    """The 8-moves of a square grid of free cells (no move cuts a blocked corner), n x n."""
    n = free.shape[0]
    moves = np.zeros((n, n), dtype=np.uint8)
    for y in range(n):
        for x in range(n):
            if not free[y, x]:
                continue
            for k in range(8):
                tx, ty = x + MOVE_DX[k], y + MOVE_DY[k]
                if 0 <= tx < n and 0 <= ty < n and free[ty, tx] and free[y, tx] and free[ty, x]:
                    moves[y, x] |= 1 << k
    return moves


def _region(seed: int, n: int = 9, p: float = 0.25):
    """(region, moves, n, start): the largest connected part of a random n x n grid with 8-moves
    (no move cuts a blocked corner), and its lowest cell."""
    rng = np.random.default_rng(seed)
    free = rng.random((n, n)) > p
    moves = _grid_moves(free)
    flat = moves.ravel().copy()
    best: set = set()
    for source in np.flatnonzero(free.ravel()):
        if any(int(source) in part for part in (best,)):
            continue
        seen, stack = {int(source)}, [int(source)]
        while stack:
            v = stack.pop()
            for k in range(8):
                if (flat[v] >> k) & 1:
                    u = v + MOVE_DY[k] * n + MOVE_DX[k]
                    if u not in seen:
                        seen.add(u)
                        stack.append(u)
        if len(seen) > len(best):
            best = seen
    region = np.zeros(n * n, dtype=bool)
    region[list(best)] = True
    flat[~region] = 0
    return region, flat, n, int(min(best))


def _dijkstra(region, moves, nx, source):
    dist = {source: 0.0}
    heap = [(0.0, source)]
    while heap:
        d, v = heapq.heappop(heap)
        if d > dist[v]:
            continue
        for k in range(8):
            if (moves[v] >> k) & 1:
                u = v + MOVE_DY[k] * nx + MOVE_DX[k]
                nd = d + math.hypot(MOVE_DX[k], MOVE_DY[k])
                if region[u] and nd < dist.get(u, math.inf) - 1e-12:
                    dist[u] = nd
                    heapq.heappush(heap, (nd, u))
    return dist


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_region_distances_match_plain_dijkstra(seed):
    region, moves, n, _start = _region(seed)
    cells = np.flatnonzero(region).astype(np.int64)
    local = np.full(region.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    dist = I._region_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    for i in range(0, len(cells), max(1, len(cells) // 5)):
        ref = _dijkstra(region, moves, n, int(cells[i]))
        for j, c in enumerate(cells):
            assert math.isclose(dist[i, j], ref[int(c)], rel_tol=1e-6, abs_tol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_bucket_distances_equal_the_heap_search(seed):
    """The bucket-queue matrix (_bucket_distances, what _region_distances uses) is the heap
    search's (_heap_distances) to the bit."""
    region, moves, n, _start = _region(seed, n=13)
    cells = np.flatnonzero(region).astype(np.int64)
    local = np.full(region.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    heap = I._heap_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    bucket = I._bucket_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    assert bucket.dtype == heap.dtype and np.array_equal(bucket, heap)


def test_bucket_distances_are_inf_between_parts():
    """Two blocks with no move between them: inf across, the heap search's values within."""
    n = 7
    free = np.zeros((n, n), dtype=bool)
    free[1:3, 1:3] = free[4:6, 3:7] = True
    moves = _grid_moves(free)
    cells = np.flatnonzero(free).astype(np.int64)
    local = np.full(free.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    flat = moves.ravel()
    bucket = I._bucket_distances(cells, local, flat, n, I._DX, I._DY, I._LEN)
    heap = I._heap_distances(cells, local, flat, n, I._DX, I._DY, I._LEN)
    assert np.array_equal(bucket, heap)
    assert np.isinf(bucket[0, -1]) and bucket[0, 3] == np.float32(math.sqrt(2)) and bucket[4, 5] == 1.0


def _greedy(region, moves, n, start, weight=0.5):
    field = heuristic_field("vertical", (n, n), (start % n, start // n)).ravel()
    return plan_path(moves, n, region, start, 0.0, field, weight)


def _legal(path, region, moves, n):
    for a, b in zip(path[:-1], path[1:]):
        ddx, ddy = b % n - a % n, b // n - a // n
        k = next(k for k in range(8) if MOVE_DX[k] == ddx and MOVE_DY[k] == ddy)
        assert (moves[a] >> k) & 1 and region[a] and region[b]


def _assert_covers_legally_never_worse(path, greedy, region, moves, n):
    """The improved path covers the region by legal moves, no longer and no slower than greedy's."""
    assert set(path.tolist()) == set(np.flatnonzero(region).tolist())
    _legal(path.tolist(), region, moves, n)
    before, after = path_metrics(greedy, n, 1.0, 0.0), path_metrics(path, n, 1.0, 0.0)
    assert after["length_m"] <= before["length_m"] + 1e-9
    assert I.mission_time(after, 0.1, 90.0) <= I.mission_time(before, 0.1, 90.0) + 1e-9


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.1, 0.5, 1.5]))
def test_improved_paths_cover_the_same_cells_legally_and_are_never_worse(seed, weight):
    region, moves, n, start = _region(seed)
    assume(region.sum() >= 10)  # a few seeds leave only small parts
    greedy = _greedy(region, moves, n, start, weight=weight)
    index, path, record = I.improve_paths([greedy], moves, n, region, 0.0)
    assert index == 0 and path[0] == greedy[0]
    assert set(path.tolist()) == set(np.flatnonzero(region).tolist())
    _legal(path.tolist(), region, moves, n)
    before, after = path_metrics(greedy, n, 1.0, 0.0), path_metrics(path, n, 1.0, 0.0)
    t_before, t_after = I.mission_time(before, 0.1, 90.0), I.mission_time(after, 0.1, 90.0)
    assert t_after <= t_before + 1e-9
    assert after["length_m"] <= before["length_m"] + 1e-9
    assert record["kept"] == (t_after < t_before - 1e-9)


def plain_order_cost(order, dist, xy, heading, tw):
    """Length of an order of cells plus tw per radian of turning between its straight legs,
    the first measured from the heading (radians)."""
    order = [int(v) for v in order]
    length = sum(float(dist[a, b]) for a, b in zip(order[:-1], order[1:]))
    turning, before = 0.0, (math.cos(heading), math.sin(heading))
    for a, b in zip(order[:-1], order[1:]):
        leg = (xy[b][0] - xy[a][0], xy[b][1] - xy[a][1])
        cross, dot = before[0] * leg[1] - before[1] * leg[0], before[0] * leg[0] + before[1] * leg[1]
        turning += abs(math.atan2(cross, dot))
        before = leg
    return length + tw * turning


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.1, 0.5, 2.0]), st.booleans())
def test_the_improved_order_is_no_dearer_than_the_greedy_and_no_cheaper_than_the_optimum(seed, tw, quiet):
    """Brute force on regions of at most 7 cells: optimum <= improved order <= greedy's order,
    in length (tw = 0) and in length plus turning (the robot's time in cell lengths)."""
    region, moves, n, start = _region(seed, n=4, p=0.45)
    cells = np.flatnonzero(region).astype(np.int64)
    assume(3 <= len(cells) <= 7)
    local = np.full(region.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    dist = I._region_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    greedy = _greedy(region, moves, n, start)
    first = local[np.array(list(dict.fromkeys(int(v) for v in greedy)), dtype=np.int64)]
    xy = np.stack([cells % n, cells // n], axis=1).astype(float)
    h0 = np.array([1.0, 0.0])
    before = plain_order_cost(first, dist, xy, 0.0, tw)
    oracle, table, search = I._dense_oracle()
    assert I._cost(first, dist, oracle, table, search, xy, h0, tw) == pytest.approx(before)
    order = first.copy()
    I._improve_order(
        order,
        dist,
        oracle,
        table,
        search,
        I._nearest(dist, I.NEIGHBOURS),
        I.MAX_PASSES,
        xy,
        h0,
        tw,
        np.ones(len(order), bool),
        quiet,  # (don't-look bits, as after a kick)
    )
    assert sorted(order.tolist()) == list(range(len(cells))) and order[0] == first[0]
    after = plain_order_cost(order, dist, xy, 0.0, tw)
    rest = [v for v in range(len(cells)) if v != first[0]]
    optimum = min(plain_order_cost([first[0], *p], dist, xy, 0.0, tw) for p in itertools.permutations(rest))
    assert optimum - 1e-6 <= after <= before + 1e-6


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.integers(4, 12), st.data())
def test_turn_deltas_of_the_moves_match_a_plain_recount(seed, m, data):
    """The turning a 2-opt reversal or an Or-opt move adds, as the kernels count it from the cells
    whose neighbours change, equals the whole order's turning after minus before."""
    rng = np.random.default_rng(seed)
    if data.draw(st.booleans()):
        xy = rng.integers(0, 6, size=(m, 2)).astype(float)
        xy[:, 0] += np.arange(m) * 7  # distinct cells, long legs
    else:  # distinct cells of a 4 x 4 box: many legs are single moves (the kernels' table of turns)
        box = rng.choice(16, size=m, replace=False)
        xy = np.stack([box % 4, box // 4], axis=1).astype(float)
    heading = float(rng.uniform(-math.pi, math.pi))
    h0 = np.array([math.cos(heading), math.sin(heading)])
    zero = np.zeros((m, m), dtype=np.float32)
    order = rng.permutation(m).astype(np.int64)
    pos = np.empty(m, dtype=np.int64)
    pos[order] = np.arange(m)

    def turning(o):
        return plain_order_cost(o, zero, xy, heading, 1.0)

    lo = data.draw(st.integers(1, m - 2))
    hi = data.draw(st.integers(lo + 1, m - 1))
    reversed_ = np.concatenate([order[:lo], order[lo : hi + 1][::-1], order[hi + 1 :]])
    assert I._reversal_turns(order, lo, hi, xy, h0) == pytest.approx(
        turning(reversed_) - turning(order), abs=1e-9
    )
    length = data.draw(st.integers(1, min(3, m - 2)))
    i = data.draw(st.integers(1, m - length))
    outside = [t for t in range(m) if not (i - 1 <= t < i + length)]
    t = data.draw(st.sampled_from(outside))
    rev = data.draw(st.booleans())
    run = list(order[i : i + length])[::-1] if rev else list(order[i : i + length])
    rest = [int(v) for q, v in enumerate(order) if not (i <= q < i + length)]
    at = rest.index(int(order[t]))
    moved = rest[: at + 1] + [int(v) for v in run] + rest[at + 1 :]
    assert I._or_turns(order, pos, i, length, t, rev, xy, h0) == pytest.approx(
        turning(moved) - turning(order), abs=1e-9
    )
    if t not in (i - 2, i + length):  # the Or-opt's quick count: removal, then insertion
        tv = np.zeros(m)
        for x in range(m):
            I._turn_here(order, pos, tv, xy, h0, x)
        quick = I._removal_turns(order, tv, i, length, xy, h0) + I._insert_turns(
            order, tv, i, length, t, rev, xy, h0, np.inf
        )
        assert quick == pytest.approx(turning(moved) - turning(order), abs=1e-9)


def test_the_improved_planner_on_the_arena_beats_greedy_and_its_artefact_reads():
    mm = movement_map(load_map(ARENA), cell_size=0.2)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    greedy, improved = plan(d, planner="greedy"), plan(d, planner="improved")
    again = parse_artefact(to_text(improved), "improved plan")
    assert again.planner == "improved"
    for g, i in zip(greedy.robots, improved.robots):
        assert i.improvement is not None and i.improvement.tried >= 1
        time_g = I.mission_time(g.metrics.model_dump(), 0.1, 90.0)
        assert I.mission_time(i.metrics.model_dump(), 0.1, 90.0) <= time_g + 1e-9
        assert i.metrics.length_m <= g.metrics.length_m + 1e-9
        assert {tuple(w) for w in i.waypoints} == {tuple(w) for w in g.waypoints}
        assert i.waypoints[0] == g.waypoints[0]
    assert improved.team.length_m < greedy.team.length_m


def _region_arrays(seed: int, n: int, p: float = 0.25):
    region, moves, nx, start = _region(seed, n=n, p=p)
    cells = np.flatnonzero(region).astype(np.int64)
    local = np.full(region.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    return region, moves, nx, start, cells, local


@kernel
def _every_pair(dist, oracle, table, search, m):
    """(distance, lower bound) of every pair of a region's oracle, as the local search asks."""
    out = np.empty((m, m), dtype=np.float32)
    low = np.empty((m, m), dtype=np.float32)
    for a in range(m):
        for b in range(m):
            out[a, b] = I._d(dist, oracle, table, search, a, b)
            low[a, b] = I._lb(dist, oracle, a, b)
    return out, low


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([(13, 0.25), (16, 0.35), (12, 0.1), (9, 0.25)]))
def test_distances_on_demand_equal_the_full_matrix(seed, shape):
    """A large region's distances (the box around each cell, else A* guided by landmarks, kept in
    a hash table): every pair's equals the full matrix's to the bit, the lower bound the local
    search prices moves with first never exceeds it, and the nearest cells are those _nearest
    finds in the full matrix. Small regions run interpreted, as a process does before its work
    is worth numba."""
    region, moves, n, _start, cells, local = _region_arrays(seed, *shape)
    m = len(cells)
    assume(m > I.NEIGHBOURS)
    matrix = I._region_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    with _jit.mode("interpreted" if n < 10 else "compiled"):
        dist, oracle, table, search, near = I._sparse_oracle(cells, local, moves, n)
        got, low = _every_pair(dist, oracle, table, search, m)
        again, _ = _every_pair(dist, oracle, table, search, m)  # now from the table
    assert np.array_equal(got, matrix) and np.array_equal(again, matrix)
    assert np.all(low <= matrix)
    assert np.array_equal(near, I._nearest(matrix, I.NEIGHBOURS))


def test_a_pair_outside_the_box_is_searched_once_and_kept():
    """A wall with a gap at the top: cells side by side across it are 24 moves apart, outside the
    box; the first lookup searches it and keeps it, the other direction reads it back."""
    n = 12
    free = np.ones((n, n), dtype=bool)
    free[1:, 6] = False
    moves = _grid_moves(free)
    flat = moves.ravel()
    cells = np.flatnonzero(free).astype(np.int64)
    local = np.full(free.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    with _jit.mode("compiled"):
        dist, oracle, table, search, _near = I._sparse_oracle(cells, local, flat, n)
        a, b = local[(n - 1) * n + 5], local[(n - 1) * n + 7]
        kept = table[-1]
        ref = _dijkstra(free.ravel(), flat, n, int(cells[a]))[int(cells[b])]
        assert ref == 24.0 and I._d(dist, oracle, table, search, a, b) == np.float32(ref)  # up, across, down
        assert table[-1] == kept + 1
        assert I._d(dist, oracle, table, search, b, a) == np.float32(ref) and table[-1] == kept + 1
        assert I._lb(dist, oracle, a, b) <= ref


def _local_search_case(seed: int):
    """(moves, n, cells, local, matrix, first, xy, h0) of a 14 x 14 region: its greedy order of
    first visits, the full matrix and the turning inputs of the local search."""
    region, moves, n, start, cells, local = _region_arrays(seed, 14)
    assume(len(cells) >= 20)
    matrix = I._region_distances(cells, local, moves, n, I._DX, I._DY, I._LEN)
    greedy = _greedy(region, moves, n, start)
    first = local[np.array(list(dict.fromkeys(int(v) for v in greedy)), dtype=np.int64)]
    xy = np.stack([cells % n, cells // n], axis=1).astype(float)
    return moves, n, cells, local, matrix, first, xy, np.array([1.0, 0.0])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.5]), st.booleans(), st.sampled_from([1.5, 5.0, 9.0]))
def test_the_local_search_makes_the_same_moves_on_distances_on_demand(seed, tw, quiet, radius):
    """The local search on a large region's distances on demand makes the moves it makes on the
    full matrix: the same order, passes and moves (full passes, or don't-look bits), whatever
    part of the pairs its squares hold (BOX_RADIUS) and the rest is bounded first, then searched."""
    moves, n, cells, local, matrix, first, xy, h0 = _local_search_case(seed)
    old = I.BOX_RADIUS
    I.BOX_RADIUS = radius
    try:
        with _jit.mode("compiled"):
            dist, oracle, table, search, near = I._sparse_oracle(cells, local, moves, n)
    finally:
        I.BOX_RADIUS = old
    with _jit.mode("compiled"):
        dense, sparse = first.copy(), first.copy()
        on_matrix = I._improve_order(dense, matrix, *I._dense_oracle(), I._nearest(matrix, I.NEIGHBOURS), I.MAX_PASSES,
                                     xy, h0, tw, np.ones(len(cells), bool), quiet)  # fmt: skip
        on_demand = I._improve_order(sparse, dist, oracle, table, search, near, I.MAX_PASSES, xy, h0, tw,
                                     np.ones(len(cells), bool), quiet)  # fmt: skip
    assert on_matrix == on_demand and np.array_equal(dense, sparse)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.5]))
def test_the_rounds_of_a_large_region_end_where_no_move_pays(seed, tw):
    """A large region's local search (rounds of don't-look bits), run until a round moves
    nothing, ends at an order in which a full pass on the full matrix finds no move."""
    moves, n, cells, local, matrix, first, xy, h0 = _local_search_case(seed)
    dense = I._dense_oracle()
    with _jit.mode("compiled"):
        dist, oracle, table, search, near = I._sparse_oracle(cells, local, moves, n)
        order = first.copy()
        old = I.ROUND_STOP
        I.ROUND_STOP = 0.0
        try:
            I._rounds(order, dist, oracle, table, search, near, xy, h0, tw, lambda: False)
        finally:
            I.ROUND_STOP = old
        _passes, applied = I._improve_order(order.copy(), matrix, *dense, I._nearest(matrix, I.NEIGHBOURS), 1, xy, h0,
                                            tw, np.ones(len(cells), bool), False)  # fmt: skip
        assert applied == 0
        assert I._cost(order, matrix, *dense, xy, h0, tw) <= I._cost(first, matrix, *dense, xy, h0, tw) + 1e-9


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.5]), st.sampled_from([1, 2, 4]))
def test_rounds_in_chunks_make_the_same_moves(seed, tw, chunk):
    """Under a time limit a round runs a few passes per call (the time is looked at between
    them); with time to spare it makes the same moves, in the same rounds, as in one call."""
    moves, n, cells, local, _matrix, first, xy, h0 = _local_search_case(seed)
    with _jit.mode("compiled"):
        dist, oracle, table, search, near = I._sparse_oracle(cells, local, moves, n)
        whole, chunked = first.copy(), first.copy()
        _p1, m1, r1 = I._rounds(whole, dist, oracle, table, search, near, xy, h0, tw, lambda: False)
        _p2, m2, r2 = I._rounds(
            chunked, dist, oracle, table, search, near, xy, h0, tw, lambda: False, None, chunk
        )
    assert (m1, r1) == (m2, r2) and np.array_equal(whole, chunked)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.1, 0.5, 1.5]))
def test_large_regions_improve_legally_and_never_worse(seed, weight):
    """Regions above MAX_CELLS (here a small limit on small regions): distances on demand, the
    local search in rounds; the path covers the region by legal moves, never longer or slower."""
    region, moves, n, start = _region(seed, n=12)
    assume(region.sum() >= 10)
    greedy = _greedy(region, moves, n, start, weight=weight)
    old = I.MAX_CELLS
    I.MAX_CELLS = 5
    try:
        index, path, record = I.improve_paths([greedy, greedy[::-1]], moves, n, region, 0.0)
    finally:
        I.MAX_CELLS = old
    assert index == 0 and path[0] == greedy[0] and record["method"].endswith("distances on demand")
    assert record["tried"] == 1  # the first candidate only
    _assert_covers_legally_never_worse(path, greedy, region, moves, n)
    assert record["kept"] == (not np.array_equal(path, greedy))


@pytest.mark.parametrize("limits", [{"MAX_CELLS": 20}, {"MAX_CELLS": 20, "ONE_ROUND_CELLS": 20}])
def test_a_time_limit_ends_a_large_region_early(limits, monkeypatch):
    """Distances on demand stop after the first round, with or without more rounds to come; the
    path is legal, covers the region and is no longer than the unlimited one's."""
    region, moves, n, start = _region(7, n=30, p=0.1)
    greedy = _greedy(region, moves, n, start)
    for name, value in limits.items():
        monkeypatch.setattr(I, name, value)
    _, path, record = I.improve_paths([greedy], moves, n, region, 0.0, time_limit=1e-9)
    _, unlimited, _ = I.improve_paths([greedy], moves, n, region, 0.0)
    assert record["stopped"] == "time limit" and record.get("kicks", 0) == 0
    assert record["rounds"] == 1 and record["kept"]
    assert set(path.tolist()) == set(np.flatnonzero(region).tolist())
    _legal(path.tolist(), region, moves, n)
    assert len(unlimited) <= len(path) <= len(greedy)


def test_large_regions_run_one_weight_per_heuristic_under_the_improved_planner(monkeypatch):
    """The arena at 0.2 m: with the size limit below its regions, the improved
    planner tries the 10 heuristics at the lowest weight, the greedy planner still all 55."""
    from covcli.plan import improve

    mm = movement_map(load_map(ARENA), cell_size=0.2)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    monkeypatch.setattr(improve, "MAX_CELLS", 50)
    improved = plan(d, planner="improved")
    for r in improved.robots:
        assert len(r.candidates) == 10 and {c.weight for c in r.candidates} == {0.1}
        assert r.improvement.method.endswith("distances on demand") and r.improvement.kept
    greedy = plan(d, planner="greedy")
    assert all(len(r.candidates) == 55 for r in greedy.robots)


def test_a_large_region_is_improved_about_as_much_as_with_its_matrix():
    """1,300 cells improved as a large region (MAX_CELLS below it): much shorter than greedy,
    and within 2 % of the length the full matrix's local search reaches from the same path."""
    region, moves, n, start = _region(11, n=40, p=0.15)
    greedy = _greedy(region, moves, n, start)
    _, with_matrix, _ = I.improve_paths([greedy], moves, n, region, 0.0)
    old = I.MAX_CELLS
    I.MAX_CELLS = 200
    try:
        _, path, record = I.improve_paths([greedy], moves, n, region, 0.0)
    finally:
        I.MAX_CELLS = old
    length = path_metrics(path, n, 1.0, 0.0)["length_m"]
    assert record["kept"] and length < 0.95 * path_metrics(greedy, n, 1.0, 0.0)["length_m"]
    assert length <= 1.02 * path_metrics(with_matrix, n, 1.0, 0.0)["length_m"]


def test_regions_above_one_round_cells_get_one_round_and_most_of_the_gain():
    """1,300 cells as a large region: above ONE_ROUND_CELLS a single round (the record says
    so), legal, and within 1 % of the length that rounds until ROUND_STOP reach."""
    region, moves, n, start = _region(11, n=40, p=0.15)
    greedy = _greedy(region, moves, n, start)
    old = (I.MAX_CELLS, I.ONE_ROUND_CELLS)
    I.MAX_CELLS = 200
    try:
        _, rounds, many = I.improve_paths([greedy], moves, n, region, 0.0)
        I.ONE_ROUND_CELLS = 200
        _, path, record = I.improve_paths([greedy], moves, n, region, 0.0)
    finally:
        I.MAX_CELLS, I.ONE_ROUND_CELLS = old
    assert record["rounds"] == 1 and many["rounds"] > 1 and record["kept"]
    _assert_covers_legally_never_worse(path, greedy, region, moves, n)
    length = path_metrics(path, n, 1.0, 0.0)["length_m"]
    assert length < 0.95 * path_metrics(greedy, n, 1.0, 0.0)["length_m"]
    assert length <= 1.01 * path_metrics(rounds, n, 1.0, 0.0)["length_m"]


def test_improved_plans_are_byte_identical_reruns_and_old_ones_with_seconds_still_read():
    mm = movement_map(load_map(ARENA), cell_size=0.4)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    text = to_text(plan(d, planner="improved"))
    assert to_text(plan(d, planner="improved")) == text and '"seconds"' not in text
    old = json.loads(text)
    for r in old["robots"]:
        r["improvement"]["seconds"] = 0.02  # what plans of the previous version held
    again = parse_artefact(json.dumps(old), "old improved plan")
    assert to_text(again) == text


def test_a_time_limit_ends_the_improvement_early_and_says_so():
    """Anytime: with a time limit the kicks stop (at once here), the path kept is still a valid
    improvement of the greedy one, and the plan records the limit and where it stopped; without
    one nothing of it appears in the plan."""
    import pytest

    from covcli import CovcliError

    region, moves, n, start = _region(5)
    greedy = _greedy(region, moves, n, start)
    _, path, record = I.improve_paths([greedy, greedy], moves, n, region, 0.0, time_limit=1e-9)
    assert record["stopped"] == "time limit" and record.get("kicks", 0) == 0 and record["tried"] == 1
    assert set(path.tolist()) == set(greedy.tolist()) and len(path) <= len(greedy)
    _, _, full = I.improve_paths([greedy], moves, n, region, 0.0)
    assert "stopped" not in full

    mm = movement_map(load_map(ARENA), cell_size=0.4)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    limited = plan(d, planner="improved", time_limit=1e-9)
    assert limited.params["time_limit"] == 1e-9
    assert all(r.improvement.stopped == "time limit" and r.improvement.kicks == 0 for r in limited.robots)
    # the greedy candidates are bounded too: each robot ran its first one only, and says so
    full_plan = plan(d, planner="improved")
    assert all(len(r.candidates) == 1 for r in limited.robots) and len(full_plan.robots[0].candidates) == 55
    assert [r.candidates[0] for r in limited.robots] == [r.candidates[0] for r in full_plan.robots]
    text = to_text(plan(d, planner="improved"))
    assert "time_limit" not in text and '"stopped"' not in text
    assert parse_artefact(to_text(limited), "limited plan").robots[0].improvement.stopped == "time limit"
    for bad in (0, -1.0, float("nan")):
        with pytest.raises(CovcliError, match="time limit must be a positive number"):
            plan(d, planner="improved", time_limit=bad)


def test_robots_improved_in_threads_give_the_same_plan():
    from covcli import _jit

    mm = movement_map(load_map(ARENA), cell_size=0.2)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    with _jit.mode("compiled"):
        one, two = (to_text(plan(d, planner="improved", jobs=j)) for j in (1, 2))
    assert one == two


def test_an_order_that_skips_cells_of_the_region_is_improved_within_its_arrays():
    """A greedy path that cannot reach a cell of its region (the plan refuses it afterwards) gives
    an order without that cell: the local search's per-cell arrays still span the whole region
    (they once had the order's length, and a compiled kernel wrote past them)."""
    rng = np.random.default_rng(3)
    xy = np.stack([np.arange(9) % 3, np.arange(9) // 3], axis=1).astype(float)
    dist = np.abs(xy[:, None, :] - xy[None, :, :]).sum(axis=2).astype(np.float32)
    order = np.concatenate(([0], rng.permutation(np.arange(1, 8)))).astype(np.int64)  # cell 8 left out
    near = I._nearest(dist, I.NEIGHBOURS)
    oracle, table, search = I._dense_oracle()
    before = I._cost(order, dist, oracle, table, search, xy, np.array([1.0, 0.0]), 0.5)
    I._improve_order(
        order,
        dist,
        oracle,
        table,
        search,
        near,
        I.MAX_PASSES,
        xy,
        np.array([1.0, 0.0]),
        0.5,
        np.ones(9, bool),
        True,
    )
    assert sorted(order.tolist()) == list(range(8)) and order[0] == 0
    assert I._cost(order, dist, oracle, table, search, xy, np.array([1.0, 0.0]), 0.5) <= before + 1e-9


def _expand_loop(order, cells, local, moves, n, dist=None):
    """_expand written pair by pair: the reference for its whole-order form."""
    out = [int(cells[order[0]])]
    for a, b in zip(order[:-1], order[1:]):
        ddx, ddy = cells[b] % n - cells[a] % n, cells[b] // n - cells[a] // n
        step = [k for k in range(8) if MOVE_DX[k] == ddx and MOVE_DY[k] == ddy]
        near = dist is None or dist[a, b] <= math.sqrt(2.0) + 1e-6
        if near and step and (moves[cells[a]] >> step[0]) & 1:
            out.append(int(cells[b]))
            continue
        leg = I._shortest_path(cells, local, moves, n, I._DX, I._DY, I._LEN, int(a), int(b))
        out.extend(int(cells[v]) for v in leg[1:])
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.booleans())
def test_expand_equals_joining_pair_by_pair(seed, with_dist):
    region, moves, n, _start = _region(seed, n=11)
    cells = np.flatnonzero(region).astype(np.int64)
    local = np.full(region.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    dist = I._region_distances(cells, local, moves, n, I._DX, I._DY, I._LEN) if with_dist else None
    rng = np.random.default_rng(seed)
    # a random order, then one of mostly single moves (a greedy path's order of first visits)
    orders = [rng.permutation(len(cells))]
    first = list(dict.fromkeys(int(v) for v in _greedy(region, moves, n, int(cells[0]))))
    orders.append(local[np.array(first, dtype=np.int64)])
    for order in orders:
        got = I._expand(order, cells, local, moves, n, dist)
        assert got.dtype == np.int64 and got.tolist() == _expand_loop(order, cells, local, moves, n, dist)


def _plain_sweep(cells, n, start, by_rows):
    """A boustrophedon written out: lines (rows or columns) from the start's nearer end of the
    map, each line walked the other way from the one before, the first away from the start's
    nearer end of its line; the start cell first."""
    pos = {int(c): (int(c) // n, int(c) % n) if by_rows else (int(c) % n, int(c) // n) for c in cells}
    majors = sorted({p[0] for p in pos.values()})
    lo, hi = majors[0], majors[-1]
    s_major, s_minor = pos[int(cells[start])]
    lines = majors if s_major - lo <= hi - s_major else majors[::-1]
    minors = [p[1] for p in pos.values()]
    forward = s_minor - min(minors) <= max(minors) - s_minor
    out = [start]
    for r, line in enumerate(lines):
        row = sorted(
            (i for i, c in enumerate(cells) if pos[int(c)][0] == line), key=lambda i: pos[int(cells[i])][1]
        )
        if (r % 2 == 0) != forward:
            row = row[::-1]
        out += [i for i in row if i != start]
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_sweeps_are_boustrophedons_of_every_cell_from_the_start(seed):
    region, moves, n, start = _region(seed)
    cells = np.flatnonzero(region)
    s = int(np.searchsorted(cells, start))
    sweeps = dict(I._sweeps(cells, n, s))
    assert sorted(sweeps) == ["columns", "rows"]
    for name, order in sweeps.items():
        assert order.tolist() == _plain_sweep(cells, n, s, name == "rows")


@pytest.mark.parametrize("large", [False, True])
def test_an_open_room_is_swept_in_long_straight_rows(large, monkeypatch):
    # 20 x 12 free cells, the robot in a corner facing along the long side: the best path is a
    # boustrophedon of 12 rows (cells - 1 moves, 22 turns). 2-opt and Or-opt from the greedy
    # path end with 39 turns; from the sweep by rows they keep it. ``large``: the same on
    # distances on demand, where only the less broken sweep runs (rows and columns: no jump).
    if large:
        monkeypatch.setattr(I, "MAX_CELLS", 100)
    n = 20
    free = np.zeros((n, n), dtype=bool)
    free[:12, :] = True
    moves, region = _grid_moves(free).ravel(), free.ravel()
    greedy = _greedy(region, moves, n, 0)
    _, path, record = I.improve_paths([greedy], moves, n, region, 0.0)
    _assert_covers_legally_never_worse(path, greedy, region, moves, n)
    after = path_metrics(path, n, 1.0, 0.0)
    assert after["length_m"] == pytest.approx(239.0) and after["turns"] == 22
    assert record["construction"] == "rows" and ("rounds" in record) == large
    monkeypatch.setattr(I, "SWEEPS", False)
    _, path, record = I.improve_paths([greedy], moves, n, region, 0.0)
    assert path_metrics(path, n, 1.0, 0.0)["turns"] > 22 and record["construction"] == "greedy"


def test_a_sweep_that_won_is_written_read_back_and_reported():
    from covcli.report import metrics_of

    mm = movement_map(load_map(ARENA), cell_size=0.5)
    d = divide(mm, [tuple(p) for p in mm.start_sets["good"]])
    improved = plan(d, planner="improved")
    assert all(r.improvement.construction in ("greedy", "rows", "columns") for r in improved.robots)
    robots = list(improved.robots)
    robots[0] = robots[0].model_copy(
        update={"improvement": robots[0].improvement.model_copy(update={"construction": "rows"})}
    )
    text = to_text(improved.model_copy(update={"robots": robots}))
    assert '"construction": "rows"' in text
    assert text.count('"construction"') == sum(r.improvement.construction != "greedy" for r in robots)
    again = parse_artefact(text, "plan")
    assert [r.improvement.construction for r in again.robots] == [r.improvement.construction for r in robots]
    assert [row["from"] for row in metrics_of(again)["per_robot"]] == [
        r.improvement.construction for r in robots
    ]
