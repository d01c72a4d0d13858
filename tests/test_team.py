"""Time-balanced divisions (issue 15 point 1, covcli.team): never slower than the cell-balanced
division, regions still a valid division, the record true to a real plan, and `run --balance time`."""

from __future__ import annotations

import json
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli.divide import divide, region_moves
from covcli.divide.darp import DarpParams
from covcli.grid import MOVE_DX, MOVE_DY
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import movement_map
from covcli.plan import plan, region_mission_times
from covcli.plan.metrics import mission_time
from covcli.team import _subtree, balance_times

from .conftest import ARENA
from .test_divide import division_cases


def _times(p, speed=0.1, turn_rate=90.0):
    return [mission_time(r.metrics.model_dump(), speed, turn_rate) for r in p.robots]


def _balanced(mm, starts, planner="greedy", params=None):
    def cells_balanced(shares):
        return divide(mm, starts, shares=shares, params=params)

    def region_times(d, a, m, robots):
        return region_mission_times(d, a, m, robots, planner=planner)

    return balance_times(mm, cells_balanced, region_times, 0.1, 90.0, planner)


@pytest.mark.parametrize(("cell", "start_set"), [(0.3, "good"), (0.4, "good"), (0.2, "seven-spread")])
def test_time_balance_beats_the_cell_balanced_arena(cell, start_set):
    mm = movement_map(load_map(ARENA), cell_size=cell)
    starts = mm.start_sets[start_set]
    cells = plan(divide(mm, starts), planner="greedy")
    d = _balanced(mm, starts)
    p = plan(d, planner="greedy")
    before, after = _times(cells), _times(p)
    tb = d.time_balance
    # the record is what a plan of the result gives, and its first round is the cell-balanced one
    assert tb.mission_times == pytest.approx(after, abs=1e-5)
    assert tb.rounds[0].makespan == pytest.approx(max(before), abs=1e-5)
    # measured on these three: 1.07-1.12 x the mean before, 1.003-1.018 after
    assert max(before) / (sum(before) / len(before)) > 1.05
    assert max(after) < max(before) - 1.0 and max(after) <= 1.05 * sum(after) / len(after)
    assert d.params["balance"] == "time" and d.params["shares"] is None
    assert sum(r.cells for r in d.robots) == sum(r.region_cells for r in cells.robots)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_time_balance_is_never_slower_and_stays_a_division(case):
    if case is None:
        return
    mm, poses, variant = case
    if (
        len(poses) < 2
        or variant.get("update", "offset") != "offset"
        or variant.get("distance", "geodesic") != "geodesic"
    ):
        return
    params = DarpParams(**variant, max_iter=100, second_run_iter=50, final_iter=50)
    first = divide(mm, poses, params=params)
    d = _balanced(mm, poses, params=params)  # the artefact's validator checks the regions (connected,
    # starts inside, moves their own) on construction
    a, a0 = np.array(d.assignment), np.array(first.assignment)
    assert ((a >= 0) == (a0 >= 0)).all(), "the same cells are divided"
    assert max(_times(plan(d, planner="greedy"))) <= max(_times(plan(first, planner="greedy"))) + 1e-6
    assert [r.cells for r in d.robots] == [int((a == r.index).sum()) for r in d.robots]


def _reachable(owner, moves, nx, robot, start):
    seen, queue = {start}, deque([start])
    while queue:
        v = queue.popleft()
        for k in range(8):
            if (moves[v] >> k) & 1:
                w = (v // nx + int(MOVE_DY[k])) * nx + v % nx + int(MOVE_DX[k])
                if owner[w] == robot and w not in seen:
                    seen.add(w)
                    queue.append(w)
    return seen


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases(), st.integers(1, 30))
def test_a_handed_over_subtree_leaves_both_regions_joined(case, m):
    if case is None:
        return
    mm, poses, _variant = case
    if len(poses) < 2:
        return
    d = divide(mm, poses)
    full = np.array(mm.moves, dtype=np.uint8)
    a = np.array(d.assignment).ravel()
    nx = d.grid.nx
    moves = np.array(d.moves, dtype=np.uint8).ravel()
    start = d.robots[0].cell[1] * nx + d.robots[0].cell[0]
    for taker in range(1, len(d.robots)):
        batch = _subtree(a, moves, full.ravel(), nx, 0, taker, m, start)
        if not batch:
            continue
        assert start not in batch and all(a[v] == 0 for v in batch)
        trial = a.copy()
        trial[batch] = taker
        # joined over the plain legal moves (the diagonal rule between regions is checked separately)
        flat = full.ravel()
        assert _reachable(trial, flat, nx, 0, start) == set(np.flatnonzero(trial == 0))
        t_start = d.robots[taker].cell[1] * nx + d.robots[taker].cell[0]
        assert _reachable(trial, flat, nx, taker, t_start) == set(np.flatnonzero(trial == taker))
        region_moves(trial.reshape(a.size // nx, nx), full)  # the kernel takes the new regions


def test_run_balance_time_writes_and_reports_both_makespans(run_cli, tmp_path):
    out = tmp_path / "out"
    result = run_cli("run", ARENA, "--start-set", "good", "--cell-size", "0.3", "-o", out, "--balance", "time",
                     "--max-turn-rate", "90", "--no-pictures", "--no-cache")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert "time balance" in result.stderr
    division = json.loads((out / "division.json").read_text())
    assert division["params"]["balance"] == "time" and division["time_balance"]["rounds"]
    report = run_cli("report", out / "division.json", "--json")
    data = json.loads(report.stdout)
    assert data["makespan_s"] < data["cell_balanced_makespan_s"]
    assert {"cell_balanced_time_s", "mission_time_s"} <= set(data["per_robot"][0])
    plain = json.loads((out / "plan.json").read_text())
    assert plain["inputs"]["division"]  # the plan is made from the time-balanced division
    bad = run_cli(
        "run", ARENA, "--start-set", "good", "-o", tmp_path / "bad", "--balance", "speed", "--no-cache"
    )
    assert bad.exit_code == 2 and "'speed' is not one of 'cells', 'time'" in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_a_balance_the_full_planner_finds_slower_falls_back_to_the_cell_balanced_division():
    mm = movement_map(load_map(ARENA), cell_size=0.3)
    starts = mm.start_sets["good"]
    cells = divide(mm, starts)

    def estimate(d, a, m, robots):
        return region_mission_times(d, a, m, robots, planner="greedy")

    def full(d, a, m, robots):  # a planner for which every other division is twice as slow
        times = estimate(d, a, m, robots)
        same = np.array_equal(a, np.array(cells.assignment))
        return {r: t * (1 if same else 2) for r, t in times.items()}

    def final(d):
        a = np.array(d.assignment, dtype=np.int64)
        return max(full(d, a, np.array(d.moves, dtype=np.uint8), [r.index for r in d.robots]).values())

    d = balance_times(
        mm, lambda sh: divide(mm, starts, shares=sh), estimate, 0.1, 90.0, "greedy", final_makespan=final
    )
    assert d.time_balance.fell_back and d.time_balance.kept == 0
    assert d.assignment == cells.assignment
    assert d.time_balance.makespan == d.time_balance.rounds[0].makespan
    plain = balance_times(mm, lambda sh: divide(mm, starts, shares=sh), estimate, 0.1, 90.0, "greedy")
    assert not plain.time_balance.fell_back and plain.assignment != cells.assignment


def _good_at_03():
    """The arena's `good` starts at 0.3 m: (movemap, starts, cell-balanced division, its greedy
    paths, a trajectory model turning at 90 deg/s, and a time balance with the greedy planner
    that drives its result with that model)."""
    from covcli.team import balance_with_planner

    mm = movement_map(load_map(ARENA), cell_size=0.3)
    starts = mm.start_sets["good"]
    cells = divide(mm, starts)
    cell_paths = [r.waypoints for r in plan(cells, planner="greedy").robots]
    model = {"speed": 0.1, "dt": 0.02, "max_turn_rate": 90.0}

    def balanced():
        return balance_with_planner(mm, lambda sh: divide(mm, starts, shares=sh), "greedy", 0.1, 90.0,
                                    trajectory_model=model)  # fmt: skip

    return mm, starts, cells, cell_paths, model, balanced


def test_the_final_check_drives_both_divisions_and_counts_their_waits(monkeypatch):
    """balance_with_planner with a trajectory model plans both divisions and drives them: here a
    trajectory stage in which every mission but the cell-balanced one needs 1,000 s of waits, so
    the cell-balanced division is kept (and the record says so); without the waits the balanced
    one is kept, as its plan is quicker."""
    import covcli.trajectory as trajectory_stage

    _mm, _starts, cells, cell_paths, model, balanced = _good_at_03()
    real = trajectory_stage.trajectory

    def with_waits(p, **kw):
        t = real(p, **kw)
        if [r.waypoints for r in p.robots] != cell_paths:
            return t.model_copy(update={"makespan": t.makespan + 1000.0})
        return t

    quick = balanced()
    assert not quick.time_balance.fell_back and quick.assignment != cells.assignment
    monkeypatch.setattr(trajectory_stage, "trajectory", with_waits)
    slow = balanced()
    assert slow.time_balance.fell_back and slow.assignment == cells.assignment


def test_times_leave_turning_out_when_the_trajectory_turns_instantly():
    """A trajectory without a turn rate jumps its heading at corners, so its missions take their
    length at the robot's speed: the time balance then balances lengths (the record says so),
    still planning as the plan stage does (turning priced at 90 deg/s), and the mission the
    trajectory stage drives is never slower than the cell-balanced one's."""
    from covcli.team import balance_with_planner
    from covcli.trajectory import trajectory

    mm = movement_map(load_map(ARENA), cell_size=0.2)
    starts = mm.start_sets["good"]
    model = {"speed": 0.1, "dt": 0.02, "max_turn_rate": None}
    d = balance_with_planner(mm, lambda sh: divide(mm, starts, shares=sh), "improved", 0.1, 90.0,
                             trajectory_model=model)  # fmt: skip
    tb = d.time_balance
    assert tb.turns_in_place is False
    p = plan(d, planner="improved", speed=0.1, turn_rate=90.0)
    lengths = [r.metrics.length_m / 0.1 for r in p.robots]
    assert tb.mission_times == pytest.approx(lengths, abs=1e-5)
    assert max(tb.mission_times) == pytest.approx(tb.makespan)
    cells = plan(divide(mm, starts), planner="improved", speed=0.1, turn_rate=90.0)
    assert tb.rounds[0].mission_times == pytest.approx(
        [r.metrics.length_m / 0.1 for r in cells.robots], abs=1e-5
    )
    driven, driven_cells = trajectory(p, **model).makespan, trajectory(cells, **model).makespan
    assert driven <= driven_cells + 1e-9
    # measured: 217.5 s against 219.1 s (balanced with turning, the cell-balanced one was kept)
    assert not tb.fell_back and driven < driven_cells - 1.0
    # with a turn rate the times count turning (the default of balance_with_planner's callers)
    turned = balance_with_planner(mm, lambda sh: divide(mm, starts, shares=sh), "greedy", 0.1, 90.0,
                                  trajectory_model={**model, "max_turn_rate": 90.0})  # fmt: skip
    assert turned.time_balance.turns_in_place is True


def test_handovers_that_cost_waits_are_taken_back(monkeypatch):
    """When only the fully balanced division needs waits (here 1,000 s of them, put there by a
    stand-in trajectory stage), the final check drives the states before its last handovers,
    the latest first, and keeps the first that beats the cell-balanced division: the record
    says how many handovers were taken back, its times are that state's, and it is a valid,
    connected division that the cell-balanced one does not beat."""
    import covcli.trajectory as trajectory_stage
    from covcli.team import UNDO

    _mm, _starts, cells, cell_paths, model, balanced = _good_at_03()
    real = trajectory_stage.trajectory

    plain = balanced()
    assert plain.time_balance.handovers >= 1 and plain.time_balance.handovers_undone == 0
    full_paths = [r.waypoints for r in plan(plain, planner="greedy").robots]
    assert full_paths != cell_paths

    def waits_for_the_full_balance(p, **kw):
        t = real(p, **kw)
        if [r.waypoints for r in p.robots] == full_paths:
            return t.model_copy(update={"makespan": t.makespan + 1000.0})
        return t

    monkeypatch.setattr(trajectory_stage, "trajectory", waits_for_the_full_balance)
    d = balanced()
    tb = d.time_balance
    assert not tb.fell_back and 1 <= tb.handovers_undone <= UNDO
    assert tb.handovers == plain.time_balance.handovers - tb.handovers_undone
    p = plan(d, planner="greedy")
    assert [r.waypoints for r in p.robots] != full_paths
    assert tb.mission_times == pytest.approx(_times(p), abs=1e-5)
    driven, driven_cells = real(p, **model).makespan, real(plan(cells, planner="greedy"), **model).makespan
    assert driven < driven_cells
    assert d.metrics.connected and sum(r.cells for r in d.robots) == sum(r.cells for r in cells.robots)


def _corridor(seconds_per_cell):
    """A 1 x 30 corridor with robots 0, 1, 2 at its ends and middle (10 cells each), and region
    times of ``seconds_per_cell[robot]`` x cells: (movemap, cell-balanced division, region_times)."""
    blocked = np.zeros((1, 30), bool)
    model = MapModel(name="corridor", format="movingai", bounds=(0, 0, 30, 1),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    first = divide(mm, [(0.5, 0.5, 0.0), (15.5, 0.5, 0.0), (29.5, 0.5, 0.0)])
    assert [r.cells for r in first.robots] == [10, 10, 10]

    def region_times(d, a, m, robots):
        return {r: seconds_per_cell[r] * int((a == r).sum()) for r in robots}

    return mm, first, region_times


def _cells(d):
    a = np.array(d.assignment)
    return [int((a == r.index).sum()) for r in d.robots]


def test_a_slow_robot_boxed_in_by_a_slow_neighbour_hands_over_through_it():
    """Robots 0, 1, 2 along a corridor; 0 is the slowest and its only neighbour, 1, is nearly as
    slow, so no cell of 0's can go to 1 without making 1 the slower (the handovers stopped there,
    at 10 s, until session 20). Robot 1 first hands cells on to quick robot 2, then 0 to 1."""
    seconds_per_cell = {0: 1.0, 1: 0.95, 2: 0.5}
    mm, first, region_times = _corridor(seconds_per_cell)
    d = balance_times(mm, lambda shares: first, region_times, 1.0, 90.0, "greedy", rounds=1)
    times = [seconds_per_cell[r.index] * c for r, c in zip(d.robots, _cells(d))]
    assert d.time_balance.handovers >= 2 and d.time_balance.mission_times == pytest.approx(times)
    # the best connected split is 8 / 8 / 14 cells (8.0 s): robot 1's start, cell 15, must stay
    # its own (the old rule: 10 / 10 / 10, 10.0 s)
    assert max(times) <= 8.0 + 1e-9 and d.time_balance.makespan == pytest.approx(max(times))
    assert [r.cells for r in d.robots] == _cells(d)


def test_the_state_where_the_slowest_robot_was_boxed_in_is_driven_too():
    """Robot 0 hands one cell to robot 1 (9 / 11 / 10 cells, 9.0 s) and then has no handover
    left; the handovers after it, from robot 1 on, end at 7 / 9 / 14 (7.2 s estimated). When that
    division drives slower (a stand-in trajectory stage: its robots meet and wait 100 s), the
    boxed-in state is kept, and the record says how many handovers were taken back."""
    seconds_per_cell = {0: 1.0, 1: 0.8, 2: 0.5}
    mm, first, region_times = _corridor(seconds_per_cell)
    plain = balance_times(mm, lambda shares: first, region_times, 1.0, 90.0, "greedy", rounds=1)
    assert _cells(plain) == [7, 9, 14]

    def driven(d):
        cells = _cells(d)
        return max(seconds_per_cell[i] * c for i, c in enumerate(cells)) + (
            100.0 if cells == [7, 9, 14] else 0.0
        )

    d = balance_times(
        mm, lambda shares: first, region_times, 1.0, 90.0, "greedy", rounds=1, final_makespan=driven
    )
    tb = d.time_balance
    assert _cells(d) == [9, 11, 10] and tb.makespan == pytest.approx(9.0) and not tb.fell_back
    assert tb.handovers == 1 and tb.handovers_undone == plain.time_balance.handovers - 1
