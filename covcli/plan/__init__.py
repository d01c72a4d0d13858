"""Stage 3: coverage paths (report chapter 4), one per robot, inside its own region.

:func:`plan` validates a division, runs the chosen planner for every robot and returns a
``covcli.plan`` artefact. Planners: ``greedy.py`` (the report's epsilon*-based planner, with the
55 heuristic/weight candidates of ``heuristics.py``) and ``stc.py`` (spanning-tree coverage, the
baseline the report argues against). ``metrics.py`` measures paths independently of both.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from covcli import CovcliError, _jit
from covcli.artefacts import (
    PRODUCER,
    Candidate,
    DivisionV1,
    Improvement,
    PathMetrics,
    PlanV1,
    RobotPath,
    TeamMetrics,
    content_hash,
)
from covcli.grid import MOVE_DX, MOVE_DY

#: Bumped whenever the plan of the same inputs changes (part of the `run` cache key).
# 2: least-turning escapes; 3: lower bounds in metres in the team metrics; 4: STC sub-cells may
# touch obstacles; 5: regions above 5,000 cells improved in windows; 6: the local search prices
# turning (robot time), with don't-look bits; 7: regions of 5,000-120,000 cells improved as a whole
# on distances on demand (no windows); 8: larger regions too, in one round (no windows at all);
# 9: boustrophedon sweeps improved beside the greedy candidates
STAGE_VERSION = 9

#: The planners: the report's greedy one, greedy + 2-opt/Or-opt improvement, spanning-tree coverage.
PLANNERS = ("greedy", "improved", "stc")

__all__ = ["plan", "STAGE_VERSION", "PLANNERS"]


def _check_connected(division: DivisionV1, a: np.ndarray, moves: np.ndarray) -> None:
    """Every region must be reachable from its start over its allowed moves."""
    ny, nx = a.shape
    for robot in division.robots:
        ix, iy = robot.cell
        seen = np.zeros(a.shape, bool)
        seen[iy, ix] = True
        queue = deque([(iy, ix)])
        while queue:
            y, x = queue.popleft()
            m = moves[y, x]
            for k in range(8):
                if (m >> k) & 1:
                    t = (y + MOVE_DY[k], x + MOVE_DX[k])
                    if not seen[t]:
                        seen[t] = True
                        queue.append(t)
        missing = int(np.count_nonzero((a == robot.index) & ~seen))
        if missing:
            raise CovcliError(
                f"region of robot {robot.index} is not connected: {missing} of its cells cannot be reached from its start"
            )


#: Interpreted kernel work per region cell (covcli._jit's units, measured on the arena): of one
#: greedy candidate, and of one kick of the improvement's iterated local search.
WORK_PER_CANDIDATE_CELL = 5
WORK_PER_KICK_CELL = 80


def expected_work(free_cells: int, planner: str = "improved", candidates: int = 55) -> int:
    """What planning ``free_cells`` cells is expected to cost in covcli._jit's units."""
    from covcli.plan.improve import KICKS

    if planner == "stc":
        return 0
    work = candidates * free_cells * WORK_PER_CANDIDATE_CELL
    return work + (KICKS * free_cells * WORK_PER_KICK_CELL if planner == "improved" else 0)


def check_time_limit(value, name: str = "time limit") -> None:
    """Refuse a time limit that is not None or a positive number of seconds."""
    if value is not None and (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise CovcliError(f"{name} must be a positive number of seconds, got {value!r}")


def plan(
    division: DivisionV1,
    planner: str = "improved",
    heuristics: Sequence[str] | None = None,
    weights: Sequence[float] | None = None,
    jobs: int | None = None,
    speed: float = 0.1,
    turn_rate: float = 90.0,
    progress=None,
    time_limit: float | None = None,
) -> PlanV1:
    """Plan one coverage path per robot of a division.

    ``planner``: "improved" (the default: the report's greedy candidates and two boustrophedon
    sweeps of the region, then 2-opt/Or-opt and an iterated local search on the best of them,
    never longer or slower than the greedy path), "greedy" (the report's
    method, section 4) or "stc" (the spanning-tree baseline).

    ``heuristics``/``weights`` narrow the greedy planner's candidates (default: all 55);
    ``jobs`` is the number of threads (the result does not depend on it). ``speed`` (m/s) and
    ``turn_rate`` (degrees/s) are the robot the improved planner makes quick (the trajectory
    stage's ``speed`` and ``max_turn_rate``). ``progress(step, done, total)``, if given, hears
    of each greedy candidate finished (step "candidates") and each robot's path improved
    ("improving"); it does not change the result. ``time_limit`` (seconds per robot, improved
    planner) bounds the greedy candidates (once it has passed, only each robot's first one still
    starts; the plan lists those that ran) and ends each robot's improvement early, keeping the
    best path found so far; a plan made with it depends on the machine's speed (its robots'
    records say where it stopped).
    """
    from covcli.plan.heuristics import candidates

    if planner not in PLANNERS:
        raise CovcliError(
            f"planner must be {', '.join(map(repr, PLANNERS[:-1]))} or {PLANNERS[-1]!r}, not {planner!r}"
        )
    a = np.array(division.assignment, dtype=np.int64)
    moves = np.array(division.moves, dtype=np.uint8)
    if planner == "stc":
        _check_connected(division, a, moves)
        from covcli.plan.stc import plan_stc

        return plan_stc(division, a, moves)
    pairs = candidates(heuristics, weights)
    if jobs is not None and jobs < 1:
        raise CovcliError("jobs must be >= 1")
    _jit.expect(expected_work(int((a >= 0).sum()), planner, len(pairs)))
    tried = _candidates_per_robot(division, a, pairs, planner)
    # a time limit bounds the greedy candidates too: after it only each robot's first one starts
    deadline = None if planner != "improved" or time_limit is None else time.perf_counter() + time_limit
    if planner == "improved":
        check_time_limit(time_limit)
    paths = _greedy_all(division, a, moves, tried, jobs or os.cpu_count() or 1, progress, deadline)
    if deadline is not None:  # the candidates a robot ran, in their order
        tried = {r: [c for c, run in zip(tried[r], paths[r]) if run is not None] for r in tried}
        paths = {r: [run for run in paths[r] if run is not None] for r in paths}
    params = {
        "heuristics": list(dict.fromkeys(h for h, _ in pairs)),
        "weights": sorted({w for _, w in pairs}),
    }
    improved = None
    if planner == "improved":
        for name, value in (("speed", speed), ("turn rate", turn_rate)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise CovcliError(f"{name} must be a positive number, got {value!r}")
        improved = _improve_all(division, a, moves, paths, float(speed), float(turn_rate), progress=progress,
                                time_limit=time_limit, jobs=jobs or os.cpu_count() or 1)  # fmt: skip
        params = {**params, "speed": float(speed), "turn_rate": float(turn_rate)}
        if time_limit is not None:  # recorded only when given: plans without one keep their bytes
            params["time_limit"] = float(time_limit)
    return _artefact(division, a, planner, paths, tried, params, improved=improved)


def region_mission_times(
    division: DivisionV1,
    assignment: np.ndarray,
    moves: np.ndarray,
    robots: Sequence[int],
    planner: str = "greedy",
    heuristics: Sequence[str] | None = None,
    weights: Sequence[float] | None = None,
    speed: float = 0.1,
    turn_rate: float = 90.0,
    kicks: int | None = None,
    turns_in_place: bool = True,
) -> dict[int, float]:
    """Mission times (s: length at ``speed``, turning at ``turn_rate``) of the paths :func:`plan`
    would give some robots of ``division`` if its cells were handed out as ``assignment`` with
    region moves ``moves``: what a time-balancing search (covcli.team) asks of each candidate
    division without building a plan of the whole team. Greedy or improved planner; ``kicks``
    bounds the improved planner's iterated local search (0: a quicker estimate, see plan.improve).
    ``turns_in_place=False`` is a trajectory without a turn rate, whose heading jumps at corners:
    the paths are still planned with ``turn_rate`` (as the plan stage plans them), but their
    times are their lengths at ``speed``."""
    from types import SimpleNamespace

    from covcli.plan.greedy import candidate_stats
    from covcli.plan.heuristics import candidates
    from covcli.plan.metrics import mission_time

    if planner not in ("greedy", "improved"):
        raise CovcliError(f"mission times of regions need the greedy or improved planner, not {planner!r}")
    a = np.asarray(assignment, dtype=np.int64)
    m = np.asarray(moves, dtype=np.uint8)
    wanted = set(robots)
    subset = SimpleNamespace(robots=[r for r in division.robots if r.index in wanted], grid=division.grid)
    pairs = candidates(heuristics, weights)
    paths = _greedy_all(subset, a, m, _candidates_per_robot(subset, a, pairs, planner), os.cpu_count() or 1)
    nx = a.shape[1]
    step = division.grid.cell_size
    out = {}
    improved = (
        _improve_all(subset, a, m, paths, float(speed), float(turn_rate), kicks=kicks)
        if planner == "improved"
        else None
    )
    for r in subset.robots:
        runs = paths[r.index]
        if improved is not None:
            stats = candidate_stats(improved[r.index][1], nx, r.pose[2])
        else:
            stats = runs[min(range(len(runs)), key=lambda i: (runs[i][1][1], runs[i][1][3], i))][1]
        length, turning = stats[2] * step, math.degrees(stats[5]) if turns_in_place else 0.0
        out[r.index] = mission_time({"length_m": length, "turning_deg": turning}, speed, turn_rate)
    return out


#: Greedy candidates (best first by the report's rule) that the improved planner starts from.
IMPROVE_FROM = 5
#: Robots improved at once at most (threads): each may hold a distance matrix of 4 N^2 bytes, up
#: to 100 MB (covcli.plan.improve.MAX_CELLS), or a large region's distances on demand (about 600
#: bytes a cell, 1 KB while they are set up: 240 MB at 236,000 cells).
IMPROVE_THREADS = 4


def _improve_all(
    division,
    a,
    moves,
    per_robot,
    speed: float,
    turn_rate: float,
    kicks: int | None = None,
    progress=None,
    time_limit: float | None = None,
    jobs: int | None = None,
) -> dict:
    """robot -> (candidate index, path, record): 2-opt/Or-opt on the best greedy candidates."""
    from covcli.plan.improve import improve_paths

    nx = a.shape[1]
    flat_moves = moves.ravel()
    out = {}

    def improve(robot):
        runs = per_robot[robot.index]
        ranked = sorted(range(len(runs)), key=lambda i: (runs[i][1][1], runs[i][1][3], i))[:IMPROVE_FROM]
        region = (a == robot.index).ravel()
        extra = {} if kicks is None else {"kicks": kicks}
        if time_limit is not None:
            extra["time_limit"] = float(time_limit)
        index, path, record = improve_paths([runs[i][0] for i in ranked], flat_moves, nx, region, robot.pose[2],
                                            division.grid.cell_size, speed, turn_rate, **extra)  # fmt: skip
        record["from_candidate"] = ranked[index]  # (a sweep: the report's choice, ranked[0])
        return robot.index, (ranked[index], path, record)

    def done(index, result) -> None:
        out[index] = result
        if progress is not None:
            progress("improving", len(out), len(division.robots))

    if jobs is None or jobs == 1 or len(division.robots) == 1 or not _jit.compiled():
        for robot in division.robots:  # (interpreted kernels gain nothing from threads)
            done(*improve(robot))
    else:
        # robots in threads: the kernels release the GIL, and each path depends on its robot alone;
        # at most IMPROVE_THREADS, each may hold a distance matrix of up to 100 MB
        from concurrent.futures import as_completed

        with ThreadPoolExecutor(max_workers=min(jobs, IMPROVE_THREADS)) as pool:
            for future in as_completed([pool.submit(improve, robot) for robot in division.robots]):
                done(*future.result())
    return {r.index: out[r.index] for r in division.robots}


def _candidates_per_robot(division, a, pairs, planner: str) -> dict[int, list]:
    """robot -> the (heuristic, weight) candidates its greedy planner runs: all of them, except
    that the improved planner, on a region above covcli.plan.improve.MAX_CELLS cells, runs one
    weight per heuristic, the lowest asked for (on large regions the sweeps of the heuristic
    decide, and the lowest weights have won there): it improves only the best of them there (on
    distances on demand), and 55 greedy paths over
    250,000 cells take most of a minute."""
    from covcli.plan.improve import MAX_CELLS

    weights = [w for h, w in pairs if h != "null"]
    lowest = min(weights) if weights else None
    few = [(h, w) for h, w in pairs if h == "null" or w == lowest]
    sizes = np.bincount(a[a >= 0].ravel(), minlength=max(r.index for r in division.robots) + 1)
    big = planner == "improved" and len(few) < len(pairs)
    return {r.index: few if big and sizes[r.index] > MAX_CELLS else pairs for r in division.robots}


def _greedy_all(division, a, moves, pairs, jobs, progress=None, deadline=None):
    """Run every candidate of each robot (``pairs``: robot -> its candidates; in threads: the
    kernel releases the GIL); robot -> [(path, stats)] in the order of its candidates. After the
    ``deadline`` (time.perf_counter()), only each robot's first candidate still runs; the others
    that had not started are None."""
    from covcli.plan.greedy import candidate_stats, plan_path
    from covcli.plan.heuristics import heuristic_field

    ny, nx = a.shape
    flat_moves = moves.ravel()
    tasks = []
    for robot in division.robots:
        region = (a == robot.index).ravel()
        start = robot.cell[1] * nx + robot.cell[0]
        mine = pairs[robot.index]
        fields = {
            h: heuristic_field(h, a.shape, tuple(robot.cell)).ravel()
            for h in dict.fromkeys(h for h, _ in mine)
        }
        for order, (h, w) in enumerate(mine):
            tasks.append((robot.index, order, region, start, robot.pose[2], fields[h], w))

    def run(task):
        index, order, region, start, heading, field, w = task
        if deadline is not None and order > 0 and time.perf_counter() > deadline:
            return index, order, None, None
        path = plan_path(flat_moves, nx, region, start, heading, field, w)
        return index, order, path, candidate_stats(path, nx, heading)

    if jobs == 1 or not _jit.compiled():
        # interpreted kernels gain nothing from threads, and in order the switch to compiled ones
        # (covcli._jit) falls at the same candidate on every run
        results = []
        for task in tasks:
            results.append(run(task))
            if progress is not None:
                progress("candidates", len(results), len(tasks))
    else:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            if progress is None:
                results = list(pool.map(run, tasks))
            else:
                from concurrent.futures import as_completed

                results = []
                for future in as_completed([pool.submit(run, task) for task in tasks]):
                    results.append(future.result())  # stored by (robot, order) below: order does not matter
                    progress("candidates", len(results), len(tasks))
    per_robot: dict[int, list] = {r.index: [None] * len(pairs[r.index]) for r in division.robots}
    for index, order, path, stats in results:
        per_robot[index][order] = None if path is None else (path, stats)
    return per_robot


def _bounds(division, a, subdivision: int, uncovered: list[int]) -> tuple[float, float]:
    """metrics.lower_bounds_m of this division for the cells the paths cover, on the planner's grid
    (sub-cells for STC, whose farthest cell is reached half a cell sooner than its centre; a robot
    that leaves cells uncovered gets no farthest-cell bound, the farthest may be one of those)."""
    from covcli.plan.metrics import farthest_distances, lower_bounds_m

    cell = division.grid.cell_size
    starts = [r.cell for r in division.robots]
    far = farthest_distances(np.array(division.moves), a, starts)
    far_m = [
        0.0 if u else max(f * cell - (cell / 2 if subdivision > 1 else 0.0), 0.0)
        for f, u in zip(far, uncovered)
    ]
    cells = [
        (int(np.count_nonzero(a == r.index)) - u) * subdivision**2 for r, u in zip(division.robots, uncovered)
    ]
    return lower_bounds_m(cells, far_m, cell / subdivision)


def _artefact(division, a, planner, per_robot, pairs, params, subdivision: int = 1, improved=None) -> PlanV1:
    """The plan artefact from every robot's candidate paths (flat indices on the grid subdivided
    ``subdivision`` times): the best candidate per robot (or its improvement), its metrics, the team's."""
    from covcli.plan.greedy import candidate_stats
    from covcli.plan.metrics import team_metrics

    nx = a.shape[1] * subdivision
    step = division.grid.cell_size / subdivision
    robots = []
    metrics_list = []
    for robot in division.robots:
        runs = per_robot[robot.index]
        mine = pairs[robot.index] if isinstance(pairs, dict) else pairs  # robot -> candidates, or one list
        region_cells = int(np.count_nonzero(a == robot.index))
        table = []
        for (h, w), (_path, stats) in zip(mine, runs):
            n, revisits, _length, action, turns, _turning = stats
            table.append(Candidate(heuristic=h, weight=w, waypoints=int(n), overlap=float(revisits / n),
                                   action_cost=float(action), turns=int(turns)))  # fmt: skip
        if planner == "stc":  # every tree shape covers the same cells once: keep the fewest turns
            best = min(range(len(runs)), key=lambda i: (runs[i][1][4], runs[i][1][3], i))
        else:  # the report's rule: least overlap, then lowest action cost (then the first tried)
            best = min(range(len(runs)), key=lambda i: (runs[i][1][1], runs[i][1][3], i))
        path, stats, improvement = runs[best][0], runs[best][1], None
        if improved is not None:
            best, path, record = improved[robot.index]
            stats = candidate_stats(path, nx, robot.pose[2])
            improvement = Improvement(**record)
        covered = {(int(v % nx) // subdivision, int(v // nx) // subdivision) for v in path}
        region = np.argwhere(a == robot.index)
        uncovered = [(int(ix), int(iy)) for iy, ix in region if (int(ix), int(iy)) not in covered]
        if uncovered and planner != "stc":  # the greedy (and improved) planner reaches every cell it can
            raise CovcliError(
                f"region of robot {robot.index} is not connected: {len(uncovered)} of its cells cannot be "
                "reached from its start"
            )
        n, revisits, length, action, turns, turning = stats
        m = {
            "waypoints": int(n),
            "revisits": int(revisits),
            "overlap": float(revisits / n),
            "length_m": float(length * step),
            "action_cost": float(action),
            "turns": int(turns),
            "turning_deg": float(math.degrees(turning)),
        }
        metrics_list.append(m)
        robots.append(
            RobotPath(
                index=robot.index,
                pose=robot.pose,
                region_cells=region_cells,
                heuristic=mine[best][0],
                weight=mine[best][1],
                metrics=PathMetrics(**m),
                uncovered=uncovered,
                waypoints=[(int(v % nx), int(v // nx)) for v in path],
                candidates=table,
                improvement=improvement,
            )
        )
    # the lower bound counts waypoints on the planner's grid: subdivision^2 per cell
    team = team_metrics(
        metrics_list,
        int(np.count_nonzero(a >= 0)) * subdivision**2,
        _bounds(division, a, subdivision, [len(r.uncovered) for r in robots]),
    )
    return PlanV1(
        producer=PRODUCER,
        inputs={"division": content_hash(division)},
        params={"planner": planner, **params},
        planner=planner,
        subdivision=subdivision,
        map=division.map,
        grid=division.grid,
        robot_radius=division.robot_radius,
        obstacles=division.obstacles,
        assignment=division.assignment,
        team=TeamMetrics(**team, uncovered_cells=sum(len(r.uncovered) for r in robots)),
        robots=robots,
    )
