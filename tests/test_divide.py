"""Area division: kernels against plain-Python references, invariants on generated maps, the arena."""

from __future__ import annotations

import heapq
import json
import math
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.artefacts import to_text
from covcli.divide import divide, kernels, parse_starts
from covcli.divide.darp import DarpParams, _DarpUpdate, _Problem, move_weights
from covcli.divide.metrics import gini
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, OPPOSITE
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import movement_map

from .conftest import ARENA

DX, DY = MOVE_DX.astype(np.int64), MOVE_DY.astype(np.int64)

# ------------------------------------------------------------------------------ references


def ref_dijkstra(moves2d, weights, sources, passable):
    ny, nx = moves2d.shape
    dist = {s: 0.0 for s in sources if passable[s]}
    heap = [(0.0, s) for s in dist]
    heapq.heapify(heap)
    done = set()
    while heap:
        d, v = heapq.heappop(heap)
        if v in done:
            continue
        done.add(v)
        y, x = divmod(v, nx)
        for k in range(8):
            if (moves2d[y, x] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                if passable[t] and d + weights[v, k] < dist.get(t, math.inf):
                    dist[t] = d + weights[v, k]
                    heapq.heappush(heap, (dist[t], t))
    out = np.full(ny * nx, math.inf)
    for v, d in dist.items():
        out[v] = d
    return out


def ref_crossing(a, moves2d, nx, v, k):
    """Report 3.2.2, written out: the square's other two cells are one other region, joined diagonally."""
    y, x = divmod(v, nx)
    b = (y, x + MOVE_DX[k])
    c = (y + MOVE_DY[k], x)
    ra = a[v]
    rb, rc = a[b[0] * nx + b[1]], a[c[0] * nx + c[1]]
    if rb < 0 or rb != rc or rb == ra:
        return False
    j = [i for i in range(8) if MOVE_DX[i] == -MOVE_DX[k] and MOVE_DY[i] == MOVE_DY[k]][0]
    return bool((moves2d[b] >> j) & 1)


def ref_region_reached(a, moves2d, robot, start):
    ny, nx = moves2d.shape
    seen = {start} if a[start] == robot else set()
    queue = deque(seen)
    while queue:
        v = queue.popleft()
        y, x = divmod(v, nx)
        for k in range(8):
            if not (moves2d[y, x] >> k) & 1:
                continue
            t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
            if t in seen or a[t] != robot:
                continue
            if DIAGONAL[k] and ref_crossing(a, moves2d, nx, v, k):
                continue
            seen.add(t)
            queue.append(t)
    mask = np.zeros(ny * nx, bool)
    mask[list(seen)] = True
    return mask


# ------------------------------------------------------------------------------ generated maps


def raster_movemap(seed: int, ny: int, nx: int, density: float):
    rng = np.random.default_rng(seed)
    blocked = rng.random((ny, nx)) < density
    model = MapModel(name="gen", format="movingai", bounds=(0, 0, nx, ny),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    return movement_map(model, cell_size=1.0, robot_radius=0.25)


maps = st.tuples(st.integers(0, 2**31), st.integers(3, 16), st.integers(3, 16), st.floats(0.0, 0.35))


@settings(max_examples=60, deadline=None)
@given(maps, st.integers(1, 4), st.floats(0.0, 0.2))
def test_geodesic_distances_match_plain_dijkstra(case, n_sources, closed):
    mm = raster_movemap(*case)
    moves2d = np.array(mm.moves, np.uint8)
    free = np.array(mm.free, bool).ravel()
    rng = np.random.default_rng(case[0])
    passable = free & (rng.random(free.size) >= closed)
    cells = np.flatnonzero(free)
    if cells.size == 0:
        return
    sources = rng.choice(cells, min(n_sources, cells.size), replace=False).astype(np.int64)
    weights = move_weights(moves2d, 0.01, case[0])
    got = kernels.geodesic_distances(
        moves2d.ravel().copy(), moves2d.shape[1], DX, DY, weights, sources, passable
    )
    want = ref_dijkstra(moves2d, weights, sources.tolist(), passable)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    assert np.allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=0, atol=1e-9)


def test_move_weights_are_symmetric():
    mm = raster_movemap(3, 12, 14, 0.1)
    moves2d = np.array(mm.moves, np.uint8)
    w = move_weights(moves2d, 0.01, 5)
    ny, nx = moves2d.shape
    for v in range(ny * nx):
        y, x = divmod(v, nx)
        for k in range(8):
            t = (y + MOVE_DY[k], x + MOVE_DX[k])
            if 0 <= t[0] < ny and 0 <= t[1] < nx:
                assert w[v, k] == w[t[0] * nx + t[1], OPPOSITE[k]]
    assert np.all(np.abs(w / np.hypot(MOVE_DX, MOVE_DY) - 1) <= 0.01)


def random_division(case, n_robots, rng):
    """(2-D moves, flat moves, nx, free cells, assignment, starts) of a random map whose free
    cells get random robots (regions in pieces, as early in the loop); None when too few cells."""
    mm = raster_movemap(*case)
    moves2d = np.array(mm.moves, np.uint8)
    free = np.array(mm.free, bool).ravel()
    cells = np.flatnonzero(free)
    if cells.size < n_robots:
        return None
    a = np.where(free, rng.integers(0, n_robots, free.size), -1).astype(np.int64)
    starts = rng.choice(cells, n_robots, replace=False).astype(np.int64)
    a[starts] = np.arange(n_robots)
    return moves2d, moves2d.ravel().copy(), moves2d.shape[1], cells, a, starts


@settings(max_examples=60, deadline=None)
@given(maps, st.integers(1, 5))
def test_region_search_matches_plain_bfs(case, n_robots):
    division = random_division(case, n_robots, np.random.default_rng(case[0] + 1))
    if division is None:
        return
    moves2d, flat, nx, _cells, a, starts = division
    together = kernels.reached_from_starts(a, flat, nx, DX, DY, DIAGONAL, starts)
    want_all = np.zeros_like(together)
    for r, s in enumerate(starts):
        want = ref_region_reached(a, moves2d, r, int(s))
        got = kernels.region_reached(a, flat, nx, DX, DY, DIAGONAL, r, s)
        assert np.array_equal(got, want)
        want_all |= want
    assert np.array_equal(together, want_all)
    # the loop's one-pass survey: the same cells, each region's cells, and its cells with a legal
    # move into another region (counted plainly here)
    seen, sizes, borders, _flag = kernels.survey_regions(a, flat, nx, DX, DY, DIAGONAL, starts)
    assert np.array_equal(seen, want_all)
    assert np.array_equal(sizes, np.bincount(a[a >= 0], minlength=n_robots))
    ny = moves2d.shape[0]
    want_borders = np.zeros(n_robots)
    for v in np.flatnonzero(a >= 0):
        y, x = divmod(int(v), nx)
        others = {
            int(a[(y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])])
            for k in range(8)
            if (int(moves2d[y, x]) >> k) & 1 and 0 <= y + MOVE_DY[k] < ny and 0 <= x + MOVE_DX[k] < nx
        }
        if any(o >= 0 and o != a[v] for o in others):
            want_borders[a[v]] += 1
    assert np.array_equal(borders, want_borders)


@settings(max_examples=60, deadline=None)
@given(maps, st.integers(1, 5), st.integers(0, 2**31))
def test_survey_of_the_changes_matches_a_survey_from_scratch(case, n_robots, seed):
    """The loop's incremental survey (only regions near changed cells searched again), over a
    sequence of assignments that change a few cells, many or none, equals a survey from scratch
    of each assignment: joined cells, sizes, boundary counts and flags."""
    rng = np.random.default_rng(seed)
    division = random_division(case, n_robots, rng)
    if division is None:
        return
    _moves2d, flat, nx, cells, a, starts = division
    seen, sizes, borders, flag = kernels.survey_regions(a, flat, nx, DX, DY, DIAGONAL, starts)
    prev, mark = a.copy(), np.zeros(a.size, dtype=np.bool_)
    for _ in range(6):
        b = a.copy()
        k = int(rng.choice([0, 1, 3, cells.size]))
        change = rng.choice(cells, min(k, cells.size), replace=False)
        b[change] = rng.integers(0, n_robots, change.size)
        b[starts] = np.arange(n_robots)
        changed = kernels.survey_changes(
            b, prev, seen, flag, sizes, borders, flat, nx, DX, DY, DIAGONAL, starts, mark
        )
        want = kernels.survey_regions(b, flat, nx, DX, DY, DIAGONAL, starts)
        assert changed == np.count_nonzero(b != a)
        assert np.array_equal(prev, b) and not mark.any()
        for got, expected in zip((seen, sizes, borders, flag), want):
            assert np.array_equal(got, expected)
        a = b


def test_report_update_step_matches_the_per_robot_formula():
    """The report's update (eqs. 3.4 and 3.6) as the report writes it, robot by robot, each with
    its own draw of noise: covcli's one draw for all robots gives the same evaluation matrices,
    bit for bit, with and without connectivity matrices."""
    mm = raster_movemap(7, 12, 14, 0.15)
    free = np.array(mm.free, bool)
    moves = np.array(mm.moves, np.uint8)
    cells = np.flatnonzero(free.ravel())
    rng = np.random.default_rng(3)
    starts = rng.choice(cells, 3, replace=False)
    params = DarpParams(update="darp")
    p = _Problem(free, moves, starts, np.full(3, cells.size / 3), params)
    e0 = p.distance_matrices()
    update = _DarpUpdate(p, e0.copy(), np.random.default_rng([5, 1]))
    want = np.where(np.isfinite(e0), e0, np.inf)
    reference_rng = np.random.default_rng([5, 1])
    for sizes, conn in (
        (np.array([10.0, 40.0, 25.0]), [None, None, None]),
        (np.array([30.0, 20.0, 25.0]), [None, 1.0 + 0.1 * rng.random(p.n), None]),
    ):
        update.step(sizes, conn)
        for r in range(3):
            m = max(1.0 + params.c * (sizes[r] - p.targets[r]) / max(p.targets[r], 1.0), 1e-3)
            noise = 1.0 + params.random_level * reference_rng.uniform(-1.0, 1.0, size=p.n)
            want[r] = want[r] * (m * noise if conn[r] is None else conn[r] * m * noise)
        assert np.array_equal(update.evaluation, want)


def test_crossing_rule_on_a_square():
    # 2 x 2 free cells, all moves legal: red on one diagonal, blue on the other
    moves2d = np.array([[0b11000110, 0b01010101 & 0xFF], [0b10100110, 0b00011001]], dtype=np.uint8)
    # recompute honestly: every in-grid move is legal
    ny = nx = 2
    moves2d = np.zeros((2, 2), np.uint8)
    for y in range(ny):
        for x in range(nx):
            for k in range(8):
                if 0 <= x + MOVE_DX[k] < nx and 0 <= y + MOVE_DY[k] < ny:
                    moves2d[y, x] |= 1 << k
    a = np.array([0, 1, 1, 0], dtype=np.int64)  # (0,0) and (1,1) red; (1,0) and (0,1) blue
    reached = kernels.region_reached(a, moves2d.ravel().copy(), nx, DX, DY, DIAGONAL, 0, 0)
    assert reached.tolist() == [True, False, False, False]  # the red diagonal does not count
    a2 = np.array([0, 1, 2, 0], dtype=np.int64)  # the other two cells are two different regions
    reached2 = kernels.region_reached(a2, moves2d.ravel().copy(), nx, DX, DY, DIAGONAL, 0, 0)
    assert reached2.tolist() == [True, False, False, True]


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.integers(1, 30), st.floats(0.0, 0.6), st.integers(0, 2**31))
def test_euclidean_distance_transform_matches_brute_force(ny, nx, p, seed):
    mask = np.random.default_rng(seed).random((ny, nx)) < p
    got = kernels.euclidean_distance_to_set(mask)
    if not mask.any():
        assert np.isinf(got).all()
        return
    ys, xs = np.nonzero(mask)
    gy, gx = np.mgrid[0:ny, 0:nx]
    want = np.sqrt(((gy[..., None] - ys) ** 2 + (gx[..., None] - xs) ** 2).min(axis=-1))
    assert np.allclose(got, want)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.integers(1, 200), st.integers(0, 2**31), st.booleans())
def test_assignment_kernel_matches_numpy_argmin(n_robots, n, seed, use_product):
    rng = np.random.default_rng(seed)
    e0 = rng.random((n_robots, n)) * 10
    e0[rng.random((n_robots, n)) < 0.1] = np.inf
    offsets = rng.normal(size=n_robots)
    product = rng.uniform(0.9, 1.1, (n_robots, n))
    candidates = rng.random(n) < 0.9
    got = kernels.assign_offsets(e0, offsets, product, use_product, candidates)
    values = (e0 + offsets[:, None]) * (product if use_product else 1.0)
    want = np.where(candidates, np.argmin(values, axis=0), -1)
    want[candidates & np.isinf(values).all(axis=0)] = -1
    assert np.array_equal(got, want)


# ------------------------------------------------------------------------------ invariants


def check_division(division, movemap):
    """The invariants of DESIGN.md, recomputed from the artefact in plain Python."""
    a = np.array(division.assignment)
    free = np.array(movemap.free, bool)
    moves2d = np.array(movemap.moves, np.uint8)
    n = len(division.robots)
    assert ((a >= 0) <= free).all(), "a blocked cell was assigned"
    # every free cell is assigned (the generated cases have no unreachable cells)
    assert ((a >= 0) == free).all() or division.unreachable_cells > 0
    sizes = np.bincount(a[a >= 0], minlength=n)
    for r, robot in enumerate(division.robots):
        ix, iy = robot.cell
        assert a[iy, ix] == r, "a region lost its start cell"
        assert robot.cells == sizes[r]
        reached = ref_region_reached(a.ravel(), moves2d, r, iy * a.shape[1] + ix)
        assert reached.sum() == sizes[r], f"region {r} is not connected"
    targets = np.array([r.target for r in division.robots])
    spread = (sizes - targets).max() - (sizes - targets).min()
    m = division.metrics
    assert m.connected and abs(m.cell_difference - spread) < 1e-6
    if m.ending.allowed_cell_difference is not None:
        assert spread <= m.ending.allowed_cell_difference + 1e-9
    assert abs(m.average - sizes.mean()) < 1e-9 and abs(m.std - sizes.std()) < 1e-9
    assert abs(m.gini - gini(sizes / targets)) < 1e-9
    # the planner's moves: legal, inside the region, no crossing diagonal
    rm = np.array(division.moves, np.uint8)
    assert (rm & ~moves2d == 0).all()
    for k in range(8):
        iy, ix = np.nonzero((rm >> k) & 1)
        assert (a[iy + MOVE_DY[k], ix + MOVE_DX[k]] == a[iy, ix]).all()
    return sizes


@st.composite
def division_cases(draw):
    seed = draw(st.integers(0, 2**31))
    mm = raster_movemap(seed, draw(st.integers(4, 18)), draw(st.integers(4, 18)), draw(st.floats(0, 0.25)))
    free = np.array(mm.free, bool)
    # keep the largest component so that every free cell is reachable
    labels = -np.ones(free.shape, int)
    comps = []
    moves2d = np.array(mm.moves, np.uint8)
    for s in zip(*np.nonzero(free)):
        if labels[s] >= 0:
            continue
        lab = len(comps)
        labels[s] = lab
        queue, cells = deque([s]), [s]
        while queue:
            y, x = queue.popleft()
            for k in range(8):
                if (moves2d[y, x] >> k) & 1:
                    t = (y + MOVE_DY[k], x + MOVE_DX[k])
                    if labels[t] < 0:
                        labels[t] = lab
                        queue.append(t)
                        cells.append(t)
        comps.append(cells)
    if not comps:
        return None
    big = max(comps, key=len)
    n = draw(st.integers(1, min(6, len(big))))
    idx = draw(st.lists(st.integers(0, len(big) - 1), min_size=n, max_size=n, unique=True))
    poses = [(x + 0.5, y + 0.5, 0.0) for y, x in (big[i] for i in idx)]
    keep = labels == comps.index(big)
    mm.free = np.where(keep, mm.free, 0).tolist()
    mm.moves = np.where(keep, mm.moves, 0).tolist()
    variant = {
        "update": draw(st.sampled_from(["offset", "offset", "darp"])),
        "distance": draw(st.sampled_from(["geodesic", "geodesic", "euclidean"])),
        "connectivity": draw(st.sampled_from(["bfs", "bfs", "euclidean"])),
        "repair": draw(st.booleans()),
    }
    return mm, poses, variant


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_division_invariants_on_generated_maps(case):
    if case is None:
        return
    mm, poses, variant = case
    params = DarpParams(**variant, max_iter=100, second_run_iter=100, final_iter=100, patience=50)
    division = divide_or_give_up(mm, poses, params)
    if division is not None:
        check_division(division, mm)


def divide_or_give_up(mm, poses, params):
    """covcli's default (geodesic distances, offset update) keeps regions connected by
    construction and must always succeed. The report's update and straight-line distances carry
    no such guarantee: with few iterations they may end without connected regions, and must then
    say so (None here)."""
    try:
        return divide(mm, poses, params=params)
    except CovcliError as exc:
        assert not (params.distance == "geodesic" and params.update == "offset"), f"the default failed: {exc}"
        assert "no division with connected regions" in str(exc)
        return None


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_division_invariants_many_maps(case):
    if case is None:
        return
    mm, poses, variant = case
    division = divide_or_give_up(
        mm, poses, DarpParams(**variant, max_iter=500, second_run_iter=300, final_iter=500)
    )
    if division is not None:
        check_division(division, mm)


# ------------------------------------------------------------------------------ the report's arena


@pytest.fixture(scope="module")
def arena():
    return load_map(ARENA)


@pytest.mark.parametrize("cell", [0.2, 0.3, 0.4, 0.5, 0.6])
def test_arena_good_starts_differ_by_at_most_one_cell(arena, cell):
    mm = movement_map(arena, cell_size=cell)
    division = divide(mm, mm.start_sets["good"])
    sizes = check_division(division, mm)
    assert sizes.max() - sizes.min() <= 1
    assert division.metrics.ending.row == 1
    if cell == 0.6:
        assert sizes.tolist() == [13, 13, 13]  # the report's ip1


@pytest.mark.parametrize(
    ("set_name", "cell"),
    [("bad", 0.3), ("bad", 0.5), ("bad", 0.6), ("all-right", 0.4), ("all-right", 0.6),
     ("six-middle-down", 0.4), ("six-middle-down", 0.6), ("seven-spread", 0.4)],
)  # fmt: skip
def test_arena_blocking_starts_still_end_connected(arena, set_name, cell):
    mm = movement_map(arena, cell_size=cell)
    division = divide(mm, mm.start_sets[set_name])
    check_division(division, mm)
    ending = division.metrics.ending
    assert 1 <= ending.row <= 6 and ending.description


def test_report_darp_update_on_the_arena(arena):
    mm = movement_map(arena, cell_size=0.5)
    for distance, connectivity in (("geodesic", "bfs"), ("euclidean", "euclidean")):
        params = DarpParams(update="darp", distance=distance, connectivity=connectivity, repair=False)
        division = divide(mm, mm.start_sets["good"], params=params)
        check_division(division, mm)


def test_unequal_shares(arena):
    mm = movement_map(arena, cell_size=0.3)
    division = divide(mm, mm.start_sets["good"], shares=[0.5, 0.3, 0.2])
    sizes = check_division(division, mm)
    targets = np.array([0.5, 0.3, 0.2]) * 173
    assert np.all(np.abs(sizes - targets) <= 1.0)


def test_same_seed_same_bytes_other_seed_still_valid(arena):
    mm = movement_map(arena, cell_size=0.4)
    a = to_text(divide(mm, mm.start_sets["bad"], params=DarpParams(seed=3)))
    b = to_text(divide(mm, mm.start_sets["bad"], params=DarpParams(seed=3)))
    assert a == b
    check_division(divide(mm, mm.start_sets["bad"], params=DarpParams(seed=4)), mm)


def test_many_robots_on_a_large_map():
    mm = raster_movemap(11, 60, 60, 0.1)
    free = np.array(mm.free, bool)
    rng = np.random.default_rng(2)
    cells = np.argwhere(free)
    # largest component only
    from covcli.movemap import count_components

    assert count_components(free, np.array(mm.moves, np.uint8)) >= 1
    starts = [(x + 0.5, y + 0.5, 0.0) for y, x in cells[rng.choice(len(cells), 16, replace=False)]]
    division = divide(mm, starts, ignore_unreachable=True)
    sizes = check_division(division, mm)
    assert sizes.max() - sizes.min() <= 3


# ------------------------------------------------------------------------------ bad input


def test_bad_starts_are_clear_errors(arena):
    mm = movement_map(arena, cell_size=0.5)
    good = mm.start_sets["good"]
    iy, ix = np.argwhere(np.array(mm.free) == 0)[0]
    blocked = (mm.grid.xmin + (ix + 0.5) * 0.5, mm.grid.ymin + (iy + 0.5) * 0.5, 0.0)
    cases = [
        ([], "no robots"),
        ([(10.0, 0.0, 0.0)], "outside the map"),
        ([good[0], (good[0][0] + 0.01, good[0][1], 0.0)], "same cell"),
        ([blocked], "blocked cell"),
    ]
    for starts, message in cases:
        with pytest.raises(CovcliError, match=message):
            divide(mm, starts)
    with pytest.raises(CovcliError, match="sum to 1"):
        divide(mm, good, shares=[0.5, 0.3, 0.3])
    with pytest.raises(CovcliError, match="2 shares for 3 robots"):
        divide(mm, good, shares=[0.5, 0.5])
    with pytest.raises(CovcliError, match="positive"):
        divide(mm, good, shares=[1.2, -0.1, -0.1])


def test_unreachable_cells_are_counted_and_can_be_left_out():
    blocked = np.zeros((6, 13), bool)
    blocked[:, 6] = True  # a wall splitting the map into two rooms of 6 x 6
    model = MapModel(name="two-rooms", format="movingai", bounds=(0, 0, 13, 6),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    starts = [(0.5, 0.5, 0.0), (5.5, 5.5, 0.0)]
    with pytest.raises(CovcliError, match="36 free cells cannot be reached"):
        divide(mm, starts)
    warnings = []
    division = divide(mm, starts, ignore_unreachable=True, warn=warnings.append)
    assert division.unreachable_cells == 36 and "36" in warnings[0]
    assert [r.cells for r in division.robots] == [18, 18]


def test_parse_starts():
    assert parse_starts("1,2,90; 3,4") == [(1.0, 2.0, 90.0), (3.0, 4.0, 0.0)]
    for bad in ("1", "1,2,3,4", "a,b", "1,nan"):
        with pytest.raises(CovcliError):
            parse_starts(bad)


# ------------------------------------------------------------------------------ command line


def test_divide_cli_round_trip(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    assert run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.4", "-q").exit_code == 0
    out1, out2 = tmp_path / "d1.json", tmp_path / "d2.json"
    r1 = run_cli("divide", mm, "--start-set", "good", "-o", out1)
    assert r1.exit_code == 0 and len(r1.stderr.strip().splitlines()) == 1 and "row 1" in r1.stderr
    starts = ";".join(",".join(str(v) for v in p) for p in json.loads(mm.read_text())["start_sets"]["good"])
    assert run_cli("divide", mm, "--starts", starts, "-o", out2, "-q").exit_code == 0
    assert out1.read_text() == out2.read_text()
    png = tmp_path / "d.png"
    assert run_cli("render", out1, "-o", png).exit_code == 0 and png.stat().st_size > 1000
    sfile = tmp_path / "starts.yaml"
    sfile.write_text("starts:\n" + "".join(f"  - [{p}]\n" for p in starts.split(";")))
    assert run_cli("divide", mm, "--starts-file", sfile, "-o", tmp_path / "d3.json", "-q").exit_code == 0
    assert (tmp_path / "d3.json").read_text() == out1.read_text()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--start-set", "nope"], "no start set 'nope'"),
        (["--starts", "-2.1,-1;-2.05,-1"], "same cell"),
        (["--starts", "100,0"], "outside"),
        (["--start-set", "good", "--shares", "0.5,0.5,0.5"], "sum to 1"),
        (
            ["--start-set", "good", "--distance", "manhattan"],
            "'manhattan' is not one of 'geodesic', 'euclidean'",
        ),
        ([], "exactly one of"),
        (["--start-set", "good", "--starts", "0,0"], "exactly one of"),
    ],
)
def test_divide_cli_errors(run_cli, tmp_path, extra, message):
    mm = tmp_path / "mm.json"
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.4", "-q")
    out = tmp_path / "d.json"
    result = run_cli("divide", mm, "-o", out, *extra)
    assert result.exit_code == (2 if "is not one of" in message else 1), result.stderr  # 2: a usage error
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert "Traceback" not in result.stderr and not out.exists()


def test_divide_refuses_a_division_as_input(run_cli, tmp_path):
    mm, d = tmp_path / "mm.json", tmp_path / "d.json"
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    run_cli("divide", mm, "--start-set", "good", "-o", d, "-q")
    result = run_cli("divide", d, "--start-set", "good", "-o", tmp_path / "x.json")
    assert (
        result.exit_code == 1
        and "is a covcli.division artefact, but a covcli.movemap artefact is needed" in result.stderr
    )


def test_progress_line_only_on_a_terminal(monkeypatch, capsys):
    from covcli.cli import _Progress
    from covcli.divide.darp import Stage

    stage = Stage(row=1, run=1, allowed=0.0, iterations=10)
    quiet = _Progress(enabled=True)  # pytest's stderr is not a terminal
    quiet(5, 3.0, True, stage)
    quiet.close()
    assert capsys.readouterr().err == ""
    monkeypatch.setattr("sys.stderr.isatty", lambda: True, raising=False)
    shown = _Progress(enabled=True)
    shown(7, 2.0, False, stage)
    shown.close()
    err = capsys.readouterr().err
    assert "iteration      7" in err and "cell difference" in err and "not connected" in err
    off = _Progress(enabled=False)  # --quiet
    off(8, 1.0, True, stage)
    assert capsys.readouterr().err == ""


def test_divide_refuses_an_unknown_movemap_version(run_cli, tmp_path):
    mm = tmp_path / "mm.json"
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    data = json.loads(mm.read_text())
    data["version"] = 2
    mm.write_text(json.dumps(data))
    result = run_cli("divide", mm, "--start-set", "good", "-o", tmp_path / "d.json")
    assert result.exit_code == 1 and "version 2 is not supported" in result.stderr


def ref_bfs(moves2d, sources, passable):
    ny, nx = moves2d.shape
    dist = {s: 0 for s in sources if passable[s]}
    queue = deque(dist)
    while queue:
        v = queue.popleft()
        y, x = divmod(v, nx)
        for k in range(8):
            if (moves2d[y, x] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                if passable[t] and t not in dist:
                    dist[t] = dist[v] + 1
                    queue.append(t)
    return np.array([dist.get(v, math.inf) for v in range(ny * nx)])


@settings(max_examples=40, deadline=None)
@given(maps, st.integers(1, 4))
def test_bfs_hops_match_plain_bfs(case, n_sources):
    mm = raster_movemap(*case)
    moves2d = np.array(mm.moves, np.uint8)
    free = np.array(mm.free, bool).ravel()
    cells = np.flatnonzero(free)
    if cells.size == 0:
        return
    sources = np.random.default_rng(case[0]).choice(cells, min(n_sources, cells.size), replace=False)
    got = kernels.bfs_hops(moves2d.ravel().copy(), moves2d.shape[1], DX, DY, sources.astype(np.int64), free)
    assert np.array_equal(got, ref_bfs(moves2d, sources.tolist(), free))


def test_bad_numeric_parameters_are_refused(arena):
    mm = movement_map(arena, cell_size=0.5)
    good = mm.start_sets["good"]
    for kwargs, message in [
        ({"random_level": math.nan}, "random level"),
        ({"random_level": -0.1}, "random level"),
        ({"cc_variation": 1.0}, "cc variation"),
        ({"c": math.nan}, "c must be"),
        ({"seed": -1}, "seed"),
        ({"dcells": 10**12}, "dcells"),
        ({"max_iter": 0}, "max iter"),
    ]:
        with pytest.raises(CovcliError, match=message):
            divide(mm, good, params=DarpParams(**kwargs))
    with pytest.raises(CovcliError, match="outside the map"):
        divide(mm, [(1.7e308, 0.0, 0.0)])
    with pytest.raises(CovcliError, match="at least 1e-6"):
        divide(mm, good[:2], shares=[1e-320, 1.0])


def test_a_damaged_movemap_is_refused(arena):
    from covcli.artefacts import parse_artefact

    mm = movement_map(arena, cell_size=0.5)
    data = json.loads(to_text(mm))
    data["moves"][0][0] |= 1  # bit 0 = left, out of the grid from column 0
    with pytest.raises(CovcliError, match="damaged.*leave the grid"):
        parse_artefact(json.dumps(data), "mm.json")
    data = json.loads(to_text(mm))
    iy, ix = np.argwhere(np.array(mm.free) == 0)[0]
    data["moves"][int(iy)][int(ix)] = 2
    with pytest.raises(CovcliError, match="damaged.*blocked"):
        parse_artefact(json.dumps(data), "mm.json")
    data = json.loads(to_text(mm))
    data["version"] = True
    with pytest.raises(CovcliError, match="not supported"):
        parse_artefact(json.dumps(data), "mm.json")


def test_robots_in_a_row_end_connected_and_in_bounded_time():
    # the hard case of the original DARP: robots side by side in open space
    blocked = np.zeros((30, 30), bool)
    model = MapModel(name="open", format="movingai", bounds=(0, 0, 30, 30),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    starts = [(12.5 + i, 15.5, 0.0) for i in range(5)]
    division = divide(mm, starts, params=DarpParams(max_iter=400, second_run_iter=200, final_iter=400))
    sizes = check_division(division, mm)
    assert sizes.sum() == 900


def region_reached_count(a, problem, r):
    from covcli.divide import kernels

    mask = kernels.region_reached(a, problem.moves, problem.nx, problem.dx, problem.dy, problem.diagonal, r,
                                  int(problem.starts[r]))  # fmt: skip
    return int(np.count_nonzero(mask))
