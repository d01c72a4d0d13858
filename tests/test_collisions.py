"""Robots kept apart (issue 15): the exact closest approach against a slow reference, waits that
resolve conflicts on generated traffic, and the team trajectories of the arena with their waits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.divide import divide
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.trajectory import collisions, trajectory

from .conftest import ARENA


def _position(knots, t):
    """Plain interpolation of one robot's position at t (held after the last knot)."""
    if t >= knots[-1][0]:
        return knots[-1][1], knots[-1][2]
    for a, b in zip(knots, knots[1:]):
        if a[0] <= t <= b[0]:
            f = 0.0 if b[0] == a[0] else (t - a[0]) / (b[0] - a[0])
            return a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])
    return knots[0][1], knots[0][2]


def _reference_closest(a, b) -> float:
    """Slow and plain: between consecutive instants of either robot's knots the distance is convex
    in t (the norm of a linear function), so a ternary search finds its minimum there."""
    times = sorted({k[0] for k in a} | {k[0] for k in b})
    times.append(times[-1] + 1.0)  # both standing still after their last knots

    def dist(t):
        (xa, ya), (xb, yb) = _position(a, t), _position(b, t)
        return math.hypot(xa - xb, ya - yb)

    best = math.inf
    for lo, hi in zip(times, times[1:]):
        for _ in range(100):
            m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
            if dist(m1) < dist(m2):
                hi = m2
            else:
                lo = m1
        best = min(best, dist(lo), dist(hi))
    return best


@st.composite
def motions(draw, n_knots=8):
    """Random piecewise-linear motions: knots at non-decreasing times; a repeated time is a turn in
    place (the heading changes, the position cannot jump)."""
    n = draw(st.integers(1, n_knots))
    t, rows = 0.0, []
    x, y = draw(st.floats(-3, 3)), draw(st.floats(-3, 3))
    for _ in range(n):
        rows.append((t, x, y, float(len(rows))))
        step = draw(st.sampled_from([0.0, 0.3, 1.0, 2.5]))
        t += step
        if step:
            x += draw(st.floats(-2, 2))
            y += draw(st.floats(-2, 2))
    return np.array(rows)


@settings(max_examples=150, deadline=None)
@given(motions(), motions())
def test_closest_approach_is_exact_between_knots(a, b):
    got, when = collisions.closest_approach(a, b)
    ref = _reference_closest(a.tolist(), b.tolist())
    assert got == pytest.approx(ref, abs=1e-6)
    pa, pb = collisions.positions(a, np.array([when])), collisions.positions(b, np.array([when]))
    assert float(np.hypot(*(pa - pb)[0])) == pytest.approx(got, abs=1e-9)


def test_a_near_miss_between_samples_is_seen():
    # two robots pass each other on crossing lines within one 0.5 s sample step: sampled at
    # t = 0, 0.5, 1.0 they are 1.41, 0.35, 1.41 m apart; in continuous time they meet at t = 0.55
    a = np.array([[0.0, -1.1, 0.0, 0.0], [2.0, 0.9, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, -1.1, 0.0], [2.0, 0.0, 0.9, 0.0]])
    d, t = collisions.closest_approach(a, b)
    assert d == pytest.approx(0.0, abs=1e-12) and t == pytest.approx(1.1)


def _lane(axis: int, offset: float, speed: float, delay: float, length: float = 6.0):
    """A robot driving a straight lane across the origin's square: along x (axis 0) at y = offset
    or along y at x = offset, from -length/2 to +length/2, after standing ``delay`` seconds."""
    start, end = [-length / 2, offset], [length / 2, offset]
    if axis == 1:
        start, end = start[::-1], end[::-1]
    rows = [(0.0, *start, 0.0)]
    if delay:
        rows.append((delay, *start, 0.0))
    rows.append((delay + length / speed, *end, 0.0))
    return np.array(rows)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 1), st.sampled_from([-1.5, -0.5, 0.5, 1.5]), st.floats(0.3, 2.0), st.floats(0, 3)
        ),
        min_size=2,
        max_size=5,
        unique_by=lambda r: (r[0], r[1]),
    )
)
def test_waits_resolve_crossing_traffic(lanes):
    # lanes along x and along y cross inside the square; every start and end lies outside it, more
    # than the limit from every other lane, so a robot can always wait at its start for the others
    limit = 0.45
    knots = [_lane(*lane) for lane in lanes]
    new, waits, order = collisions.resolve(knots, limit, quantum=0.05)
    assert sorted(order) == list(range(len(knots)))
    for i in range(len(new)):
        for j in range(i + 1, len(new)):
            assert _reference_closest(new[i].tolist(), new[j].tolist()) >= limit - 1e-6
    for i, (old, now) in enumerate(zip(knots, new)):
        mine = [w for w in waits if w.robot == i]
        # the same path: waits only hold a pose for a while, and add exactly their time
        assert now[-1, 0] == pytest.approx(old[-1, 0] + sum(w.duration for w in mine))
        assert np.allclose(np.unique(now[:, 1:3], axis=0), np.unique(old[:, 1:3], axis=0))
        for w in mine:
            assert w.duration > 0 and w.duration / 0.05 == pytest.approx(round(w.duration / 0.05))
            during = collisions.positions(now, np.linspace(w.time, w.time + w.duration, 7))
            assert np.allclose(during, [w.x, w.y])
    # the longest mission has the right of way: it never waits
    longest = max(range(len(knots)), key=lambda i: (knots[i][-1, 0], -i))
    assert order[0] == longest and not [w for w in waits if w.robot == longest]


def test_head_on_in_a_corridor_cannot_be_resolved():
    a = np.array([[0.0, 0.0, 0.0, 0.0], [4.0, 4.0, 0.0, 0.0]])
    b = np.array([[0.0, 4.0, 0.0, 180.0], [4.0, 0.0, 0.0, 180.0]])
    with pytest.raises(collisions.Unresolved) as info:
        collisions.resolve([a, b], 0.5, quantum=0.1)
    c = info.value.conflict
    assert {c.robot, c.other} == {0, 1} and c.distance < 0.5


@pytest.fixture(scope="module")
def mg1_plan():
    # the report's mg1: seven robots at 0.2 m; before issue 15 the trajectory was refused
    # (robots 3 and 4 within 0.154 m at t = 24.8 s)
    mm = movement_map(load_map(ARENA), cell_size=0.2)
    return plan(divide(mm, mm.start_sets["seven-spread"]), planner="greedy")


def test_mg1_gets_a_trajectory_with_waits(mg1_plan):
    from covcli.trajectory import setpoints

    t = trajectory(mg1_plan)
    sampled = setpoints(t)
    assert t.waits and t.min_robot_distance >= 2 * t.robot_radius - 1e-6
    assert t.priority is not None and sorted(t.priority) == list(range(7))
    assert t.makespan >= t.makespan_without_waits
    for w in t.waits:
        assert w.robot != w.gives_way_to and "would come within" in w.reason
        r = sampled.robots[w.robot]
        times = np.array(r.t)
        held = (times > w.time + 1e-6) & (times < w.time + w.duration - 1e-6)
        assert held.any()  # every wait is longer than a setpoint step here
        assert np.allclose(np.array(r.x)[held], w.x, atol=1e-6) and np.allclose(
            np.array(r.y)[held], w.y, atol=1e-6
        )
        assert np.allclose(np.array(r.heading)[held], w.heading, atol=1e-3)
    # the stored knots checked again by the slow reference, on the pair that had to wait
    w = t.waits[0]
    knots = t.robot_knots()
    ka, kb = knots[w.robot], knots[w.gives_way_to]
    assert collisions.closest_approach(ka, kb)[0] >= 2 * t.robot_radius - 1e-5  # knots: rounded to 1e-6


def test_clearance_keeps_robots_further_apart(mg1_plan):
    # seven robots at 0.3 m cells: no conflict at two radii (0.2 m), one wait at 0.2 + 0.15 m
    mm = movement_map(load_map(ARENA), cell_size=0.3)
    p = plan(divide(mm, mm.start_sets["seven-spread"]), planner="greedy")
    plain = trajectory(p, dt=0.1)
    wider = trajectory(p, dt=0.1, clearance=0.15)
    assert not plain.waits and wider.waits and wider.params["clearance"] == 0.15
    assert plain.min_robot_distance < 0.35 <= wider.min_robot_distance + 1e-9
    assert wider.makespan >= plain.makespan
    with pytest.raises(CovcliError, match="clearance"):
        trajectory(p, clearance=-0.1)
    # neighbouring cells 0.2 m apart can never be 0.25 m apart: refused, naming robots, time and place
    with pytest.raises(
        CovcliError, match=r"robots \d and \d come within .* at t = .* near \(.*\), less than 0.250 m"
    ):
        trajectory(mg1_plan, clearance=0.05)


def test_trajectory_command_reports_the_waits(run_cli, tmp_path, mg1_plan):
    from covcli.artefacts import save_artefact

    save_artefact(mg1_plan, tmp_path / "plan.json")
    result = run_cli("trajectory", tmp_path / "plan.json", "-o", tmp_path / "t.json", "--dt", "0.1")
    assert result.exit_code == 0, result.stderr
    assert "wait" in result.stderr and "makespan +" in result.stderr
    report = run_cli("report", tmp_path / "t.json", "--json")
    assert report.exit_code == 0 and '"waits"' in report.stdout and "wait_cost_s" in report.stdout
    bad = run_cli("trajectory", tmp_path / "plan.json", "-o", tmp_path / "u.json", "--clearance", "-1")
    assert (
        bad.exit_code == 1 and bad.stderr.startswith("covcli: error:") and not (tmp_path / "u.json").exists()
    )


def test_no_diagonal_out_of_a_start_past_a_neighbouring_start():
    from covcli.divide import start_safe_moves
    from covcli.grid import MOVE_NAMES

    moves = np.full((5, 6), 0xFF, dtype=np.uint8)  # every move everywhere (the kernel needs no border)
    nx = 6
    starts = [2 * nx + 2, 2 * nx + 3]  # (2, 2) and (3, 2), side by side
    safe = start_safe_moves(moves, starts, radius=0.5, cell=1.0)
    removed = {(v % nx, v // nx, MOVE_NAMES[k]) for v in range(moves.size) for k in range(8)
               if (moves.ravel()[v] >> k) & 1 and not (safe.ravel()[v] >> k) & 1}  # fmt: skip
    assert removed == {
        (2, 2, "down-right"), (2, 2, "up-right"), (3, 3, "down-left"), (3, 1, "up-left"),  # past (3, 2)
        (3, 2, "down-left"), (3, 2, "up-left"), (2, 3, "down-right"), (2, 1, "up-right"),  # past (2, 2)
    }  # fmt: skip
    # robots small enough to pass a diagonal next to a standing robot keep every move
    assert (start_safe_moves(moves, starts, radius=0.35, cell=1.0) == moves).all()


def test_a_dock_of_sixteen_leaves_an_open_room(monkeypatch, shared_maps):
    # Moving AI's random-64-64-10: sixteen robots side by side along a row (radius 0.45 m on 1 m
    # cells: a robot on a diagonal step passes 0.71 m from a robot standing next to it). Without the
    # dock rule robots 2 and 3 take diagonals past each other's starts first, and neither can leave
    import covcli.divide as D
    from covcli.divide import portfolio

    map_file = shared_maps / "movingai" / "random-64-64-10.map"
    mm = movement_map(load_map(map_file), cell_size=1.0, robot_radius=0.45)
    starts = [(0.5 + i, 38.5, 90.0) for i in range(16)]
    t = trajectory(plan(divide(mm, starts, ignore_unreachable=True), planner="greedy"), speed=1.0, dt=0.05,
                   max_turn_rate=90.0)  # fmt: skip
    assert t.min_robot_distance >= 0.9 - 1e-6
    monkeypatch.setattr(D, "start_safe_moves", lambda moves, *args: moves)
    # the division covcli found before it had the lanes to centres and the re-split (without the
    # dock rule, that start's division happens to send robots 2 and 3 straight up)
    monkeypatch.setattr(portfolio, "side_by_side", lambda *args: False)
    monkeypatch.setattr(portfolio, "RESPLIT_PASSES", 0)
    before = plan(divide(mm, starts, ignore_unreachable=True), planner="greedy")
    with pytest.raises(CovcliError, match="robots 2 and 3 .* no waits resolve it"):
        trajectory(before, speed=1.0, dt=0.05, max_turn_rate=90.0)


def _grid_plan(assignment):
    """What covcli.trajectory._detour reads of a plan: 1 m cells from the origin, one robot per
    region number."""
    from types import SimpleNamespace

    a = np.array(assignment)[::-1]  # rows as drawn, top first
    grid = SimpleNamespace(xmin=0.0, ymin=0.0, cell_size=1.0, nx=a.shape[1], ny=a.shape[0])
    return SimpleNamespace(subdivision=1, assignment=a.tolist(), grid=grid)


def _unresolved(robot, other, t, robot_knots, other_knots):
    c = collisions.Conflict(robot, other, t, 0.0, 0.0, 0.5, 0.0)
    return collisions.Unresolved(c, np.array(robot_knots, float), np.array(other_knots, float))


def _always_clear(starts, ends):
    return np.ones(len(starts), dtype=bool)


def test_a_diagonal_step_becomes_two_straight_ones_through_a_corner_of_its_own_region():
    from covcli.trajectory import _detour

    # robot 0 drives (0, 0) -> (1, 1) at t = 0..1.41 past robot 1 standing at (1, 0); the corner
    # (0, 1) is robot 0's own cell, (1, 0) is robot 1's
    p = _grid_plan([[0, 0, 1],
                    [0, 1, 1]])  # fmt: skip
    cells = {0: [(0, 0), (1, 1), (0, 1)], 1: [(1, 0), (2, 0), (2, 1)]}
    exc = _unresolved(
        1, 0, 0.7, [[0, 1.5, 0.5, 0], [5, 2.5, 0.5, 0]], [[0, 0.5, 0.5, 45], [1.414, 1.5, 1.5, 45]]
    )
    assert _detour(p, cells, exc, _always_clear, set()) == (0, 0, [(0, 1)], "corner")


def test_a_robot_standing_at_its_start_steps_aside_and_back():
    from covcli.trajectory import _detour

    # robots 0 and 1 side by side, each leaving diagonally past the other's start, no corner of
    # their own: robot 1 (still at its start) steps to (2, 0), its own cell away from robot 0
    p = _grid_plan([[1, 0, 0],
                    [0, 1, 1]])  # fmt: skip
    cells = {0: [(0, 0), (1, 1), (2, 1)], 1: [(1, 0), (0, 1), (2, 0)]}
    robot0 = [[0, 0.5, 0.5, 45], [1.414, 1.5, 1.5, 45]]
    robot1 = [[0, 1.5, 0.5, 135], [3, 1.5, 0.5, 135], [4.414, 0.5, 1.5, 135]]
    made_way = set()
    exc = _unresolved(1, 0, 0.7, robot1, robot0)
    assert _detour(p, cells, exc, _always_clear, made_way) == (1, 0, [(2, 0), (1, 0)], "make-way")
    assert made_way == {1}
    # once only: a second time there is nothing left to try
    assert _detour(p, cells, exc, _always_clear, made_way) is None
