"""Coverage planning: the greedy kernel against a plain-Python planner, invariants, the report's arena."""

from __future__ import annotations

import heapq
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.artefacts import to_text
from covcli.divide import divide
from covcli.divide.darp import DarpParams
from covcli.grid import MOVE_DX, MOVE_DY, MOVES, OPPOSITE
from covcli.maps import MapModel, load_map
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.plan.greedy import candidate_stats, plan_path
from covcli.plan.heuristics import HEURISTICS, WEIGHTS, candidates, heuristic_field
from covcli.plan.metrics import path_metrics

from .conftest import ARENA, PROJECT_MAPS
from .test_divide import divide_or_give_up, division_cases

SQRT2 = math.sqrt(2)

# ------------------------------------------------------------------------------ the reference planner


def ref_turn(heading, angle):
    d = (angle - heading) % (2 * math.pi)
    return 2 * math.pi - d if d > math.pi else d


def ref_escape(moves, nx, cur, heading, covered):
    """The dead-end escape, written plainly: (cells after ``cur`` up to the target, heading there)."""
    angles = [math.atan2(MOVE_DY[k], MOVE_DX[k]) for k in range(8)]
    lengths = [math.hypot(MOVE_DX[k], MOVE_DY[k]) for k in range(8)]
    # Dijkstra with (distance, cell) keys until the first uncovered cell is taken ...
    # ... and every other uncovered cell as near (uncovered cells end a path)
    dist, done, taken = {cur: 0.0}, set(), []
    heap = [(0.0, cur)]
    nearest = math.inf
    while heap:
        d, v = heapq.heappop(heap)
        if d > nearest * (1 + 1e-9):
            break
        if v in done:
            continue
        done.add(v)
        taken.append(v)
        if v not in covered:
            nearest = min(nearest, d)
            continue
        vy, vx = divmod(v, nx)
        for k in range(8):
            if (moves[v] >> k) & 1:
                t = (vy + MOVE_DY[k]) * nx + vx + MOVE_DX[k]
                if t not in done and d + lengths[k] < dist.get(t, math.inf):
                    dist[t] = d + lengths[k]
                    heapq.heappush(heap, (dist[t], t))
    assert nearest < math.inf
    # ... then the least turning over the shortest paths, per (cell, arriving move)
    units = lambda h, k: ref_turn(h, angles[k]) / (math.pi / 4)  # noqa: E731
    best = {}  # (cell, k) -> (turning, previous k or None)
    for v in taken[1:]:
        vy, vx = divmod(v, nx)
        for k in range(8):
            u = (vy - MOVE_DY[k]) * nx + vx - MOVE_DX[k]
            if not (0 <= vx - MOVE_DX[k] < nx) or u not in dist or u not in done:
                continue
            if (
                u not in covered
                or not (moves[u] >> k) & 1
                or abs(dist[u] + lengths[k] - dist[v]) > 1e-9 * dist[v]
            ):
                continue
            if u == cur:
                best[v, k] = (units(heading, k), None)
                continue
            options = [(best[u, h][0] + units(angles[h], k), h) for h in range(8) if (u, h) in best]
            if options:
                best[v, k] = min(options, key=lambda o: o[0])  # min keeps the first of ties
    # the target: the least turning of the nearest uncovered cells, ties to the first taken
    ends = [(best[v, k][0], v, k) for v in taken[1:] if v not in covered for k in range(8) if (v, k) in best]
    _, target, k = min(ends, key=lambda e: e[0])
    heading = angles[k]
    steps, v = [], target
    while v != cur:
        steps.append(v)
        k_prev = best[v, k][1]
        v = v - MOVE_DY[k] * nx - MOVE_DX[k]
        k = k_prev
    steps.reverse()
    return steps, heading


def ref_greedy(moves, nx, region, start, heading_deg, field, weight, escape=None):
    """The planner of section 4.2, written plainly: greedy step, and at a dead end ``escape``
    (default :func:`ref_escape`, covcli's least-turning shortest escape)."""
    escape = escape or ref_escape
    angles = [math.atan2(MOVE_DY[k], MOVE_DX[k]) for k in range(8)]
    lengths = [math.hypot(MOVE_DX[k], MOVE_DY[k]) for k in range(8)]
    covered = {v for v in range(len(region)) if not region[v]}
    covered.add(start)
    todo = sum(1 for v in range(len(region)) if v not in covered)
    heading = math.radians(heading_deg)
    path, cur = [start], start
    while todo:
        y, x = divmod(cur, nx)
        best, best_k = math.inf, -1
        for k in range(8):
            if (moves[cur] >> k) & 1:
                t = (y + MOVE_DY[k]) * nx + x + MOVE_DX[k]
                if t in covered:
                    continue
                cost = weight * (lengths[k] + ref_turn(heading, angles[k]) / (math.pi / 4)) + field[t]
                if cost < best:
                    best, best_k = cost, k
        if best_k >= 0:
            cur = (y + MOVE_DY[best_k]) * nx + x + MOVE_DX[best_k]
            heading = angles[best_k]
            steps = [cur]
        else:
            steps, heading = escape(moves, nx, cur, heading, covered)
            cur = steps[-1]
        for v in steps:
            path.append(v)
            if v not in covered:
                covered.add(v)
                todo -= 1
    return path


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases(), st.sampled_from(HEURISTICS), st.sampled_from(WEIGHTS), st.floats(-180, 180))
def test_greedy_kernel_matches_the_plain_planner(case, heuristic, weight, heading):
    if case is None:
        return
    mm, poses, _ = case
    division = divide(
        mm, poses, params=DarpParams(max_iter=100, second_run_iter=50, final_iter=50, patience=30)
    )
    a = np.array(division.assignment)
    moves = np.array(division.moves, np.uint8).ravel()
    nx = a.shape[1]
    for robot in division.robots:
        region = (a == robot.index).ravel()
        start = robot.cell[1] * nx + robot.cell[0]
        field = heuristic_field(heuristic, a.shape, tuple(robot.cell)).ravel()
        got = plan_path(moves, nx, region, start, heading, field, weight).tolist()
        want = ref_greedy(moves.tolist(), nx, region.tolist(), start, heading, field.tolist(), weight)
        assert got == want
        # the fast statistics agree with the plain metrics
        n, revisits, length, action, turns, turning = candidate_stats(np.array(got), nx, heading)
        m = path_metrics(got, nx, 1.0, heading)
        assert (n, revisits, turns) == (m["waypoints"], m["revisits"], m["turns"])
        assert math.isclose(length, m["length_m"]) and math.isclose(action, m["action_cost"])
        assert math.isclose(math.degrees(turning), m["turning_deg"], abs_tol=1e-6)


def test_escape_takes_the_least_turning_of_the_shortest_paths():
    # open 5 x 5 grid, everything covered but (3, 1); from (0, 2) facing east the shortest paths
    # are two straight moves and one diagonal in any order; only "straight, straight, diagonal"
    # turns once (45 degrees) -- a plain shortest-path search may take a zig-zag one
    from covcli.plan.greedy import _DX, _DY, _LEN, MOVE_ANGLE, _turn, nearest_uncovered

    nx = ny = 5
    mm = movement_map(
        MapModel(name="open", format="covcli-yaml", bounds=(0, 0, nx, ny)), cell_size=1.0, robot_radius=0.3
    )
    moves = np.array(mm.moves, np.uint8).ravel()
    n = nx * ny
    covered = np.ones(n, dtype=np.bool_)
    covered[1 * nx + 3] = False
    units = np.array([[_turn(a, b) / (math.pi / 4) for b in MOVE_ANGLE] for a in MOVE_ANGLE])
    back = np.empty(n, dtype=np.int64)
    target, steps, heading = nearest_uncovered(
        moves, nx, _DX, _DY, _LEN, MOVE_ANGLE, units, 2 * nx + 0, 0.0, covered,
        np.full(n, np.inf), np.zeros(n, np.bool_), np.empty(n, np.int64), np.full(n, -1, np.int64),
        np.empty(n, np.int64), np.empty(8 * n), np.empty(8 * n, np.int64), np.empty(8 * n), np.empty(8 * n, np.int64), back,
    )  # fmt: skip
    path = [2 * nx] + back[:steps][::-1].tolist()
    assert target == 1 * nx + 3 and path == [10, 11, 12, 8]
    assert math.isclose(path_metrics(path, nx, 1.0, 0.0)["turning_deg"], 45.0)
    assert math.isclose(heading, -math.pi / 4)


def test_action_cost_uses_the_true_heading():
    # a straight diagonal step costs sqrt 2 and no turn; a right angle costs 2 extra
    nx = 3
    path = [0, 4, 8]  # (0,0) -> (1,1) -> (2,2)
    m = path_metrics(path, nx, 1.0, 45.0)
    assert math.isclose(m["action_cost"], 2 * SQRT2) and m["turns"] == 0
    m = path_metrics([0, 1, 4], nx, 1.0, 0.0)  # right, then up: one 90-degree turn
    assert math.isclose(m["action_cost"], 1 + 1 + 2) and m["turns"] == 1 and m["turning_deg"] == 90.0


def test_heuristic_fields_are_real_valued():
    f = heuristic_field("euclidean", (3, 3), (0, 0))
    assert f.dtype == np.float64 and math.isclose(f[1, 1], SQRT2)
    assert heuristic_field("null", (2, 2), (0, 0)).sum() == 0
    assert heuristic_field("vertical", (2, 3), (1, 0)).tolist() == [[1, 0, 1], [1, 0, 1]]


def test_fifty_five_candidates_null_once():
    pairs = candidates()
    assert len(pairs) == 55 and sum(h == "null" for h, _ in pairs) == 1
    assert len(candidates(["vertical", "null"], [0.5, 1.0])) == 3
    with pytest.raises(CovcliError, match="unknown heuristic 'zigzag'"):
        candidates(["zigzag"])
    for bad in ([0.0], [-1.0], []):
        with pytest.raises(CovcliError, match="weights"):
            candidates(None, bad)


# ------------------------------------------------------------------------------ invariants


def ref_farthest(moves, a, robot, start) -> float:
    """Plain Dijkstra over the robot's own cells: the largest distance (cells) from its start."""
    ny, nx = a.shape
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if d > dist[(x, y)]:
            continue
        for k in range(8):
            if (moves[y, x] >> k) & 1:
                w = (x + int(MOVE_DX[k]), y + int(MOVE_DY[k]))
                nd = d + (math.sqrt(2) if MOVE_DX[k] and MOVE_DY[k] else 1.0)
                if a[w[1], w[0]] == robot and nd < dist.get(w, math.inf):
                    dist[w] = nd
                    heapq.heappush(heap, (nd, w))
    return max(dist.values())


def check_plan(p, division):
    a = np.array(division.assignment)
    allowed = np.array(division.moves, np.uint8)
    assert p.team.uncovered_cells == 0
    for robot, region in zip(p.robots, division.robots):
        cells = [tuple(c) for c in robot.waypoints]
        assert cells[0] == tuple(region.cell), "the path does not start at the start cell"
        assert {(int(x), int(y)) for y, x in np.argwhere(a == robot.index)} == set(cells), (
            "region not covered"
        )
        for (x1, y1), (x2, y2) in zip(cells[:-1], cells[1:]):
            assert a[y2, x2] == robot.index, "the path leaves its region"
            k = [k for k in range(8) if MOVE_DX[k] == x2 - x1 and MOVE_DY[k] == y2 - y1]
            assert k and (allowed[y1, x1] >> k[0]) & 1, "a step is not an allowed move"
        nx = a.shape[1]
        m = path_metrics([y * nx + x for x, y in cells], nx, p.grid.cell_size, robot.pose[2])
        for key, value in m.items():
            assert math.isclose(getattr(robot.metrics, key), value, rel_tol=1e-9, abs_tol=1e-9), key
        best = min(robot.candidates, key=lambda c: (c.overlap, c.action_cost))
        assert best.overlap == robot.metrics.overlap
        assert math.isclose(best.action_cost, robot.metrics.action_cost, rel_tol=1e-12)
    # the lower bounds in metres: against plain Dijkstra, and below the longest path
    step = p.grid.cell_size
    far = [
        ref_farthest(allowed, a, r.index, tuple(region.cell)) * step
        for r, region in zip(p.robots, division.robots)
    ]
    sizes = [int(np.count_nonzero(a == r.index)) for r in p.robots]
    assert math.isclose(
        p.team.bound_any_division_m, (sum(sizes) - len(sizes)) * step / len(sizes), abs_tol=1e-6
    )
    this = max(max((n - 1) * step, f) for n, f in zip(sizes, far))
    assert math.isclose(p.team.bound_this_division_m, this, abs_tol=1e-6)
    assert p.team.makespan_m >= max(p.team.bound_any_division_m, p.team.bound_this_division_m) - 1e-6
    longest = max(r.metrics.waypoints for r in p.robots)
    assert p.team.makespan_waypoints == longest
    assert math.isclose(
        p.team.makespan_ratio, longest / (np.count_nonzero(a >= 0) / len(p.robots)), rel_tol=1e-6
    )


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_plan_invariants_on_generated_maps(case):
    if case is None:
        return
    mm, poses, variant = case
    division = divide_or_give_up(
        mm, poses, DarpParams(**variant, max_iter=100, second_run_iter=50, final_iter=50, patience=30)
    )
    if division is None:
        return
    check_plan(
        plan(
            division,
            planner="greedy",
            heuristics=["vertical", "horizontal", "null", "euclidean"],
            weights=[0.25, 1.0],
        ),
        division,
    )


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_plan_invariants_many_maps(case):
    if case is None:
        return
    mm, poses, variant = case
    division = divide_or_give_up(
        mm, poses, DarpParams(**variant, max_iter=200, second_run_iter=100, final_iter=100)
    )
    if division is not None:
        check_plan(plan(division, planner="greedy"), division)


# ------------------------------------------------------------------------------ the report's arena


@pytest.fixture(scope="module")
def arena_single():
    mm = movement_map(load_map(ARENA), cell_size=0.2)
    division = divide(mm, [mm.start_sets["good"][0]])
    return division, plan(division, planner="greedy")


def test_section_4_5_behaviour_on_the_arena(arena_single):
    division, p = arena_single
    robot = p.robots[0]
    check_plan(p, division)
    table = {(c.heuristic, c.weight): c for c in robot.candidates}
    assert len(table) == 55
    directional = [c for c in robot.candidates if c.heuristic != "null"]
    null = table[("null", 0.1)]
    # the Null heuristic: more overlap than the best directional heuristic ...
    assert null.overlap > min(c.overlap for c in directional)
    # ... and, at the report's weight 0.1 (Table 4.4), the lowest action cost of all heuristics
    assert null.action_cost < min(c.action_cost for c in directional if c.weight == 0.1)
    # a higher action-cost weight lowers the number of turns (on average over the heuristics)
    turns = {w: np.mean([c.turns for c in directional if c.weight == w]) for w in WEIGHTS}
    assert turns[1.5] < turns[0.75] < turns[0.1]
    # the chosen path is the one with the least overlap
    assert robot.metrics.overlap == min(c.overlap for c in robot.candidates)


def test_result_does_not_depend_on_the_number_of_threads(arena_single):
    division, p = arena_single
    assert (
        to_text(plan(division, planner="greedy", jobs=1))
        == to_text(p)
        == to_text(plan(division, planner="greedy", jobs=2))
    )


def test_greedy_covers_one_cell_passages_where_stc_cannot():
    mm = movement_map(load_map(PROJECT_MAPS / "office.yaml"))
    division = divide(mm, mm.start_sets["three"])
    greedy = plan(division, planner="greedy")
    check_plan(greedy, division)
    stc = plan(division, planner="stc")
    assert stc.subdivision == 2 and stc.team.uncovered_cells > 0
    for robot in stc.robots:
        # STC visits each sub-cell once and stays on usable cells of its own region
        assert robot.metrics.revisits == 0
        a = np.array(division.assignment)
        assert all(a[sy // 2, sx // 2] == robot.index for sx, sy in robot.waypoints)
        covered = {(sx // 2, sy // 2) for sx, sy in robot.waypoints}
        assert covered.isdisjoint({tuple(c) for c in robot.uncovered})
        assert len(covered) + len(robot.uncovered) == robot.region_cells


def test_stc_covers_an_open_room_completely():
    from covcli.maps import MapModel

    model = MapModel(name="room", format="covcli-yaml", bounds=(0, 0, 4, 3), boundary_is_wall=False)
    mm = movement_map(model, cell_size=0.5, robot_radius=0.1)
    division = divide(mm, [(0.25, 0.25, 0.0), (3.75, 2.75, 180.0)])
    stc = plan(division, planner="stc")
    assert stc.team.uncovered_cells == 0 and stc.team.overlap == 0
    assert stc.team.waypoints == 4 * 48


# ------------------------------------------------------------------------------ bad input and CLI


def test_plan_cli(run_cli, tmp_path):
    mm, d, p, png = (tmp_path / n for n in ("mm.json", "d.json", "p.json", "p.png"))
    assert run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.4", "-q").exit_code == 0
    assert run_cli("divide", mm, "--start-set", "good", "-o", d, "-q").exit_code == 0
    result = run_cli("plan", d, "-o", p, "--heuristics", "vertical,null", "--weights", "0.25,1")
    assert result.exit_code == 0 and "overlap" in result.stderr
    data = json.loads(p.read_text())
    assert data["kind"] == "covcli.plan" and all(len(r["candidates"]) == 3 for r in data["robots"])
    assert run_cli("render", p, "-o", png).exit_code == 0 and png.stat().st_size > 1000
    report = run_cli("report", p)
    assert report.exit_code == 0 and "makespan_ratio" in report.stdout and "heuristic" in report.stdout
    as_json = json.loads(run_cli("report", p, "--json", "--candidates").stdout)
    assert as_json["kind"] == "covcli.plan" and len(as_json["candidates"]) == 9


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--heuristics", "zigzag"], "unknown heuristic 'zigzag'"),
        (["--weights", "0"], "weights must be positive"),
        (["--weights", "a,b"], "--weights must be numbers"),
        (["--planner", "boustrophedon"], "'boustrophedon' is not one of 'improved', 'greedy', 'stc'"),
    ],
)
def test_plan_cli_errors(run_cli, tmp_path, extra, message):
    mm, d, p = (tmp_path / n for n in ("mm.json", "d.json", "p.json"))
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    run_cli("divide", mm, "--start-set", "good", "-o", d, "-q")
    result = run_cli("plan", d, "-o", p, *extra)
    assert result.exit_code == (2 if "is not one of" in message else 1) and message in result.stderr, (
        result.stderr
    )
    assert len(result.stderr.strip().splitlines()) == 1 and not p.exists()


def test_plan_refuses_wrong_kind_and_disconnected_regions(run_cli, tmp_path):
    mm, d, p = (tmp_path / n for n in ("mm.json", "d.json", "p.json"))
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    result = run_cli("plan", mm, "-o", p)
    assert result.exit_code == 1 and "a covcli.division artefact is needed" in result.stderr
    run_cli("divide", mm, "--start-set", "good", "-o", d, "-q")
    data = json.loads(d.read_text())
    # cut robot 0's region in two: cells far from its start handed to robot 0 elsewhere
    a = data["assignment"]
    iy, ix = next((y, x) for y, row in enumerate(a) for x, v in enumerate(row) if v == 2)
    a[iy][ix] = 0
    data["moves"][iy][ix] = 0
    for k, (_, dx, dy) in enumerate(MOVES):  # and the moves into it: a consistent artefact, cut in two
        ny_, nx_ = iy + dy, ix + dx
        if 0 <= ny_ < len(a) and 0 <= nx_ < len(a[0]):
            data["moves"][ny_][nx_] &= ~(1 << int(OPPOSITE[k]))
    data["robots"][0]["cells"] += 1
    data["robots"][2]["cells"] -= 1
    d.write_text(json.dumps(data))
    result = run_cli("plan", d, "-o", p)
    assert result.exit_code == 1 and "region of robot 0 is not connected" in result.stderr
    data["version"] = 5
    d.write_text(json.dumps(data))
    assert "version 5 is not supported" in run_cli("plan", d, "-o", p).stderr


def test_progress_is_reported_and_changes_nothing():
    mm = movement_map(load_map(ARENA), cell_size=0.4)
    division = divide(mm, mm.start_sets["good"])
    heard = []
    with_progress = plan(
        division, jobs=2, progress=lambda step, done, total: heard.append((step, done, total))
    )
    assert to_text(with_progress) == to_text(plan(division, jobs=2))
    candidates_heard = [h for h in heard if h[0] == "candidates"]
    assert [d for _, d, _ in candidates_heard] == list(range(1, 3 * 55 + 1))
    assert {t for _, _, t in candidates_heard} == {3 * 55}
    assert [h for h in heard if h[0] == "improving"] == [("improving", k, 3) for k in (1, 2, 3)]


def _loop_path_metrics(path, nx, cell_size, heading_deg):
    """path_metrics as a plain loop over the moves: the reference its numpy form must equal to the bit."""
    path = [int(v) for v in path]
    heading = math.radians(heading_deg)
    length = action = turning = 0.0
    turns = 0
    for a, b in zip(path[:-1], path[1:]):
        ddx, ddy = b % nx - a % nx, b // nx - a // nx
        k = next(i for i in range(8) if MOVE_DX[i] == ddx and MOVE_DY[i] == ddy)
        step = math.hypot(MOVE_DX[k], MOVE_DY[k])
        angle = math.atan2(MOVE_DY[k], MOVE_DX[k])
        d = (angle - heading) % (2 * math.pi)
        d = min(d, 2 * math.pi - d)
        length += step
        action += step + d / (math.pi / 4)
        if d > 1e-9:
            turns += 1
            turning += math.degrees(d)
        heading = angle
    n = len(path)
    return {"waypoints": n, "revisits": n - len(set(path)), "overlap": (n - len(set(path))) / n if n else 0.0,
            "length_m": length * cell_size, "action_cost": action, "turns": turns, "turning_deg": turning}  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(0, 7), max_size=300),
    st.integers(0, 300),
    st.floats(-720.0, 720.0, allow_nan=False),
    st.sampled_from([1.0, 0.2, 0.05]),
)
def test_path_metrics_equal_a_plain_loop_to_the_bit(steps, start, heading, cell):
    nx = 1000
    path = [500 * nx + 350 + start]  # 300 moves from the middle of a 1000 x 1000 grid stay inside
    for k in steps:
        path.append(path[-1] + MOVE_DY[k] * nx + MOVE_DX[k])
    assert path_metrics(path, nx, cell, heading) == _loop_path_metrics(path, nx, cell, heading)
    assert path_metrics(np.array(path), nx, cell, heading) == _loop_path_metrics(path, nx, cell, heading)


def test_path_metrics_refuse_a_jump():
    with pytest.raises(ValueError, match="cells 0 and 2 are not neighbours"):
        path_metrics([0, 1, 0, 2], 10, 1.0, 0.0)
    with pytest.raises(ValueError, match="not neighbours"):
        path_metrics([5, 5], 10, 1.0, 0.0)
