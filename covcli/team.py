"""Time-balanced team missions (issue 15; the report's future work, section 6.1.2).

The division balances cell counts, the report's goal. But the team waits for its slowest robot,
and a region with a long corridor or many dead ends costs more path and more turning per cell than
a compact one. :func:`balance_times` balances the robots' mission times instead (the trajectory
stage's robot model: path length at ``speed``, turning in place at ``turn_rate``; a trajectory
without a turn rate jumps its heading at corners, and then a time is the length at ``speed``),
in two steps:

1. Shares (global). Divide with the current shares (equal, or the user's), plan every region and
   scale each robot's share by (mean time / its time): a robot slower than the mean gets fewer
   cells, a quicker one more. A robot whose region stayed smaller than its share asked (its start
   fenced in by other starts or walls) keeps the cells it got and the others are balanced among
   themselves. Up to ``rounds`` rounds; a round slower than the best so far halves the step. The
   round with the smallest makespan is kept (the first, cell-balanced one when no later round
   beats it), so the result is never slower than the cell-balanced division; a round that leaves
   a robot fewer than :data:`MIN_SHARE` of an equal share of cells (and fewer than it had) is not
   kept - that robot would stand at its start all mission long, in the way of the others.
2. Handovers (local). The slowest robot hands the cells of its region nearest to a quicker
   neighbour's region over to it - a subtree of its region's breadth-first tree from its start,
   about as many cells as half their time gap is worth, fewer if that fails - and both regions
   (and any region whose moves the change touches) are planned again. A handover is kept only
   when every replanned robot is then quicker than the slowest of them was and every region
   stays connected: the robots' times sorted slowest first fall (leximax), so the makespan never
   grows. When no neighbour of the slowest robot can take cells (its neighbours are nearly as
   slow), the next slowest robot tries, and so on down: a robot boxed in by slow neighbours gets
   cells away once they have handed some on. It stops when no robot can hand over or after
   ``evaluations`` candidates that needed a plan (a region's time depends on its cells and moves
   only, so each is planned once). Plans are exact, not estimated: a region's time depends on its
   shape, not only on its size.

Last, the result is planned and driven in full beside the cell-balanced division, waits that keep
the robots apart included (:func:`balance_with_planner`'s trajectory model), and the quicker
mission wins: the balancing estimates robot by robot, and a balanced division can need more
waits. The state where the slowest robot had no handover left (before the first handover of
another robot) is driven too, and the quicker of the two kept: the handovers further down lower
the estimates but can bring robots into each other's way. When the balanced one still loses, the
states before its last :data:`UNDO` handovers are driven too, the latest first, and the first
that beats the cell-balanced division is kept (``handovers_undone`` says how many were taken
back): often only the last handover brought the robots into each other's way.

The division that comes out carries the record (``time_balance``: every round, the handovers,
the mission times, whether it fell back) and, when cells were handed over, a ``time-balance``
step in its metrics with each robot's share set to the cells it now has.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from covcli import CovcliError
from covcli._arrays import unique
from covcli.artefacts import DivisionStep, DivisionV1, MovemapV1, TimeBalance, TimeBalanceRound
from covcli.grid import MOVE_DX, MOVE_DY

#: Stop when the makespan is at most this times the robots' mean mission time.
TOLERANCE = 1.02
#: Rounds of shares at most (each is one division and one plan of every region).
ROUNDS = 6
#: Candidate handovers planned at most (each plans two regions, sometimes a few more).
EVALUATIONS = 80
#: Single border cells tried per neighbour when no subtree of the region helps.
SINGLES = 6
#: No robot's share goes below this fraction of an equal share.
MIN_SHARE = 0.2
#: When the final check finds the balanced division slower than the cell-balanced one (its
#: robots need waits the estimates know nothing of), the states before the last UNDO handovers
#: are driven too, the latest first, and the first that beats the cell-balanced one is kept.
UNDO = 3

#: region_times(division, assignment, region moves, robots) -> {robot: seconds}
RegionTimes = Callable[[DivisionV1, np.ndarray, np.ndarray, Sequence[int]], dict]


def balance_times(
    movemap: MovemapV1,
    divide: Callable[[list[float]], DivisionV1],
    region_times: RegionTimes,
    speed: float,
    turn_rate: float,
    planner: str,
    shares: Sequence[float] | None = None,
    rounds: int = ROUNDS,
    evaluations: int = EVALUATIONS,
    progress: Callable[[str], None] | None = None,
    final_makespan: Callable[[DivisionV1], float] | None = None,
    turns_in_place: bool = True,
) -> DivisionV1:
    """The time-balanced division (see the module docstring). ``divide(shares)`` is the division
    stage as the caller runs it; ``region_times`` plans regions (covcli.plan.region_mission_times).
    ``final_makespan(division)``, when given, is the team's makespan as the later stages will make
    it (the plan stage's planner, the trajectory with the waits that keep the robots apart): the
    result is then judged by it beside the cell-balanced division, and the quicker of the two is
    returned (``fell_back`` says which). ``turns_in_place`` is what the record says of the times
    (``region_times`` computes them): False when they leave out turning."""
    say = progress or (lambda _msg: None)
    history: list[TimeBalanceRound] = []
    floor_cells: dict[int, float] = {}  # per robot: fewest cells a kept division may give it
    best = None  # (makespan, round, division, times)
    step = 1.0
    current = None if shares is None else [float(s) / sum(shares) for s in shares]
    first_division = None
    for round_index in range(rounds):
        division = divide(current)
        first_division = first_division or division
        robots = [r.index for r in division.robots]
        current = current or [r.share for r in division.robots]
        a = np.array(division.assignment, dtype=np.int64)
        times = region_times(division, a, np.array(division.moves, dtype=np.uint8), robots)
        t = [times[i] for i in robots]
        makespan, mean = max(t), sum(t) / len(t)
        history.append(TimeBalanceRound(shares=[round(s, 9) for s in current], cells=[r.cells for r in division.robots],
                                        mission_times=[round(v, 6) for v in t], makespan=round(makespan, 6),
                                        mean=round(mean, 6), connected=division.metrics.connected))  # fmt: skip
        say(
            f"time balance, shares round {round_index + 1}: makespan {makespan:.1f} s = {makespan / mean:.3f} x the mean"
        )
        # a region shrunk far below an equal share is not kept: a robot with next to nothing to do
        # stands at its start for the whole mission, in the way of robots that must pass it
        total = sum(r.cells for r in division.robots)
        floor_cells = floor_cells or {
            r.index: min(MIN_SHARE * total / len(robots), r.cells) for r in division.robots
        }
        shrunk = any(r.cells < floor_cells[r.index] for r in division.robots)
        if not shrunk and (best is None or makespan < best[0] - 1e-9):
            best = (makespan, round_index, division, times)
        else:
            step /= 2  # slower than the best round: smaller steps from the best
        if makespan <= TOLERANCE * mean:
            break
        nxt = _next_shares(history[best[1]], step, MIN_SHARE / len(robots))
        if max(abs(x - y) for x, y in zip(nxt, current)) < 1e-6:
            break
        current = nxt
    _, kept, base, times = best
    assignment, times, handed, moved, tried, before, boxed = _hand_over(movemap, base, times, region_times,
                                                                        evaluations, say, floor_cells)  # fmt: skip

    def after(assignment, times, handed, moved):
        """The division after ``handed`` handovers from the kept round's, and its record."""
        t = [times[r.index] for r in base.robots]
        record = TimeBalance(planner=planner, speed=speed, turn_rate=turn_rate, turns_in_place=turns_in_place,
                             rounds=history, kept=kept, handovers=handed, cells_moved=moved, evaluations=tried,
                             mission_times=[round(v, 6) for v in t], makespan=round(max(t), 6),
                             mean=round(sum(t) / len(t), 6))  # fmt: skip
        if not handed:
            return base, record
        from covcli.divide import with_assignment

        return with_assignment(base, movemap, assignment, DivisionStep(
            name="time-balance", start=f"shares of round {kept + 1}", iterations=handed, cells_moved=moved,
            cell_difference=0.0)), record  # fmt: skip

    division, record = after(assignment, times, handed, moved)
    # judged as the later stages will drive it, beside the cell-balanced division
    if final_makespan is not None and (handed or kept):
        driven: dict = {}  # id -> (division, makespan): each division planned and driven once

        def drive(d):
            if id(d) not in driven:
                driven[id(d)] = (d, final_makespan(d))
            return driven[id(d)][1]

        final = drive(division)
        if boxed is not None:
            # the state where the slowest robot had no handover left: the handovers after it lower
            # the estimates, but they can bring robots into each other's way (waits)
            d, rec = after(*boxed)
            at_boxed = drive(d)
            if at_boxed < final - 1e-9:
                division, final = d, at_boxed
                record = rec.model_copy(update={"handovers_undone": handed - boxed[2]})
                say(f"time balance: planned and driven in full, the last {record.handovers_undone} handover(s) "
                    "made the mission slower (waits); taken back")  # fmt: skip
        cell_balanced = drive(first_division)
        if final > cell_balanced + 1e-9:
            # the waits the estimates did not know of: the states before the last handovers, the
            # latest first (the last is the kept round's division itself, unless that is round 1's)
            undone = None
            for count, state in enumerate(reversed(before), start=1):
                if state[2] == 0 and kept == 0:
                    break
                d, rec = after(*state)
                if drive(d) < cell_balanced - 1e-9:
                    undone = (d, rec.model_copy(update={"handovers_undone": count}))
                    break
            if undone is not None:
                division, record = undone
                say(f"time balance: planned and driven in full, the last {record.handovers_undone} handover(s) "
                    "made the mission slower (waits); taken back")  # fmt: skip
            else:
                say(
                    "time balance: planned and driven in full, the cell-balanced division is quicker; it is kept"
                )
                first = history[0]
                record = record.model_copy(update={"kept": 0, "handovers": 0, "cells_moved": 0, "fell_back": True,
                                                   "mission_times": first.mission_times, "makespan": first.makespan,
                                                   "mean": first.mean})  # fmt: skip
                division = first_division
    # the parameters say what was asked (the user's shares, balanced by time); the rounds say which
    # shares each division was made with
    params = {**division.params, "shares": None if shares is None else list(shares), "balance": "time"}
    return division.model_copy(update={"time_balance": record, "params": params})


def balance_with_planner(
    movemap: MovemapV1,
    divide: Callable[[list[float] | None], DivisionV1],
    planner: str,
    speed: float,
    turn_rate: float,
    heuristics: Sequence[str] | None = None,
    weights: Sequence[float] | None = None,
    shares: Sequence[float] | None = None,
    progress: Callable[[str], None] | None = None,
    trajectory_model: dict | None = None,
    time_limit: float | None = None,
) -> DivisionV1:
    """:func:`balance_times` with the times of a covcli planner (covcli.plan.region_mission_times):
    greedy's own, or the improved planner's, kicks included. (Until session 9 the improved
    planner was meant to be estimated without its kicks, but a bug ran them anyway; with the bug
    fixed, the estimates without kicks gave slower missions on 5 of the 7 arena experiments
    whose result changed, e.g. cs2 206.0 -> 212.0 s, and a quicker one on 1, so the kicks stay.)
    STC is balanced with greedy's times.

    The final check: with ``trajectory_model`` (covcli.trajectory.trajectory's keywords: speed,
    dt, max_turn_rate, smooth, clearance), the balanced and the cell-balanced divisions are
    planned with ``planner`` (and ``time_limit``, as the plan stage will) and driven, waits
    included, and the quicker mission is kept (the balancing itself knows nothing of the waits: a
    balanced division can need more of them); without it, the improved planner's full plans are
    compared.

    The times count turning only when the trajectory does: a trajectory model without a
    ``max_turn_rate`` jumps the heading at corners, so its missions take their length at
    ``speed``, and balancing times with turning in them would balance something the final check
    does not measure (the arena's `good` start at 0.2 m: balanced with turning, the result was
    slower than the cell-balanced division when driven, 219.1 s kept; by length, 217.5 s). The
    paths are planned with ``turn_rate`` either way, as the plan stage plans them."""
    from covcli.plan import region_mission_times

    timing = planner if planner in ("greedy", "improved") else "greedy"
    turns = trajectory_model is None or trajectory_model.get("max_turn_rate") is not None

    def region_times(division, assignment, moves, robots):
        return region_mission_times(division, assignment, moves, robots, planner=timing, heuristics=heuristics,
                                    weights=weights, speed=speed, turn_rate=turn_rate,
                                    turns_in_place=turns)  # fmt: skip

    final = None
    if trajectory_model is not None:

        def final(d):
            from covcli.plan import plan
            from covcli.trajectory import trajectory

            extra = (
                {"speed": speed, "turn_rate": turn_rate, "time_limit": time_limit}
                if planner == "improved"
                else {}
            )
            p = plan(d, planner=planner, heuristics=heuristics, weights=weights, **extra)
            try:
                return trajectory(p, **trajectory_model).makespan
            except CovcliError:  # robots this division cannot keep apart: not a mission to keep
                return math.inf

    elif timing == "improved":

        def final(d):
            a = np.array(d.assignment, dtype=np.int64)
            return max(
                region_times(d, a, np.array(d.moves, dtype=np.uint8), [r.index for r in d.robots]).values()
            )

    return balance_times(movemap, divide, region_times, speed, turn_rate, timing, shares=shares, progress=progress,
                         final_makespan=final, turns_in_place=turns)  # fmt: skip


def _next_shares(base: TimeBalanceRound, step: float, floor: float) -> list[float]:
    """Shares scaled by (mean time / time) ** step; fenced-in robots keep the cells they got."""
    total = sum(base.cells)
    n = len(base.cells)
    fenced = [c < s * total - 1.5 for s, c in zip(base.shares, base.cells)]
    if all(fenced):
        fenced = [False] * n
    free = [i for i in range(n) if not fenced[i]]
    free_mean = sum(base.mission_times[i] for i in free) / len(free)
    scaled = [
        base.cells[i] / total if fenced[i]
        else max(base.shares[i] * (free_mean / base.mission_times[i]) ** step if base.mission_times[i] > 0
                 else base.shares[i], floor)
        for i in range(n)
    ]  # fmt: skip
    fenced_total = sum(v for v, f in zip(scaled, fenced) if f)
    free_total = sum(v for v, f in zip(scaled, fenced) if not f)
    return [v if f else v * (1 - fenced_total) / free_total for v, f in zip(scaled, fenced)]


def _neighbours(owner: np.ndarray, full: np.ndarray, nx: int, robot: int) -> set[int]:
    out = set()
    for v in np.flatnonzero(owner == robot):
        x, y = int(v % nx), int(v // nx)
        for k in range(8):
            if (full[v] >> k) & 1:
                w = owner[(y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])]
                if w >= 0 and w != robot:
                    out.add(int(w))
    return out


def _subtree(
    owner: np.ndarray,
    moves: np.ndarray,
    full: np.ndarray,
    nx: int,
    giver: int,
    taker: int,
    m: int,
    start: int,
) -> list[int]:
    """About m cells of the giver's region that it can give the taker and stay connected: a subtree
    of the region's breadth-first tree from its start (what is left is the rest of the tree, still
    joined) that holds a cell next to the taker's region (so the taker's region stays joined). The
    subtree whose size is nearest to m, the deeper one on a tie."""
    order, parent, depth = [start], {start: -1}, {start: 0}
    i = 0
    while i < len(order):
        v = order[i]
        i += 1
        x, y = v % nx, v // nx
        for k in range(8):
            if (moves[v] >> k) & 1:
                w = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                if owner[w] == giver and w not in parent:
                    parent[w], depth[w] = v, depth[v] + 1
                    order.append(w)
    size = dict.fromkeys(order, 1)
    touches = {}
    for v in order:
        x, y = v % nx, v // nx
        touches[v] = any(
            (full[v] >> k) & 1 and owner[(y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])] == taker
            for k in range(8)
        )
    for v in reversed(order[1:]):
        size[parent[v]] += size[v]
        touches[parent[v]] = touches[parent[v]] or touches[v]
    options = [v for v in order[1:] if touches[v]]
    if not options:
        return []
    root = min(options, key=lambda v: (abs(size[v] - m), -depth[v], v))
    inside = {root}
    for v in order:
        if parent[v] in inside:
            inside.add(v)
    return sorted(inside)


def _batches(owner, moves, full, nx, giver, taker, m: int, start: int):
    """Candidate handovers from giver to taker, best guess first: subtrees (:func:`_subtree`) of
    about m, m / 2, ... cells, then single cells next to the taker, farthest from the giver's start
    first (a cell inside a two-lane corridor is no leaf of the tree but can often go alone)."""
    seen = set()
    size = m
    while size >= 1:
        batch = _subtree(owner, moves, full, nx, giver, taker, size, start)
        if batch and len(batch) <= 2 * size + 2 and tuple(batch) not in seen:
            seen.add(tuple(batch))
            yield batch
        size //= 2
    border = []
    for v in np.flatnonzero(owner == giver):
        v = int(v)
        x, y = v % nx, v // nx
        if v != start and any((full[v] >> k) & 1 and owner[(y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])] == taker
                              for k in range(8)):  # fmt: skip
            border.append(v)
    sx, sy = start % nx, start // nx
    border.sort(key=lambda v: (-((v % nx - sx) ** 2 + (v // nx - sy) ** 2), v))
    for v in border[:SINGLES]:
        if (v,) not in seen:
            yield [v]


def _connected(owner: np.ndarray, moves: np.ndarray, nx: int, robot: int, start: int) -> bool:
    """Every cell of the robot's region reachable from its start over the region's moves."""
    size = int(np.count_nonzero(owner == robot))
    if owner[start] != robot:
        return False
    seen = {start}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        x, y = v % nx, v // nx
        for k in range(8):
            if (moves[v] >> k) & 1:
                w = (y + int(MOVE_DY[k])) * nx + x + int(MOVE_DX[k])
                if owner[w] == robot and w not in seen:
                    seen.add(w)
                    queue.append(w)
    return len(seen) == size


def _hand_over(movemap, division, times, region_times, budget, say, floor_cells):
    """Step 2 of the module docstring: (assignment, times, handovers, cells moved, evaluations,
    the states before the last :data:`UNDO` accepted handovers, oldest first, and the state
    before the first handover from a robot other than the slowest, or None: (assignment, times,
    handovers, cells moved) each)."""
    from covcli.divide import division_moves, region_moves

    a = np.array(division.assignment, dtype=np.int64)
    ny, nx = a.shape
    full = division_moves(division, movemap)
    flat_full = full.ravel()
    owner = a.ravel().copy()
    moves = np.array(division.moves, dtype=np.uint8).ravel()
    starts = {r.index: r.cell[1] * nx + r.cell[0] for r in division.robots}
    times = dict(times)
    handed = moved = tried = 0
    before: deque = deque(maxlen=UNDO)
    planned: dict = {}  # (robot, its cells, their moves) -> seconds
    boxed = None  # the state before the first handover that was not the slowest robot's

    def hand_over_from(giver: int) -> bool:
        """One handover from ``giver`` to a quicker neighbour, kept when every replanned robot is
        then quicker than the slowest of them was: the sorted times fall (leximax), so the
        makespan never grows and the search ends."""
        nonlocal owner, moves, handed, moved, tried
        for taker in sorted(_neighbours(owner, flat_full, nx, giver), key=lambda i: (times[i], i)):
            gap = times[giver] - times[taker]
            if gap <= 0:
                continue
            left = int(np.count_nonzero(owner == giver))
            per_cell = times[giver] / max(left, 1)
            # at most half the gap's worth of cells, and never below the giver's floor
            m = max(1, min(round(gap / 2 / per_cell), int(left - floor_cells[giver])))
            for batch in _batches(owner, moves, flat_full, nx, giver, taker, m, starts[giver]):
                if tried >= budget:
                    return False
                if left - len(batch) < floor_cells[giver]:
                    continue
                trial = owner.copy()
                trial[batch] = taker
                trial_moves = region_moves(trial.reshape(ny, nx), full).ravel()
                touched = {giver, taker} | {int(r) for r in unique(trial[trial_moves != moves]) if r >= 0}
                if not all(_connected(trial, trial_moves, nx, r, starts[r]) for r in touched):
                    continue
                keys = {}
                for r in touched:
                    cells = np.flatnonzero(trial == r)
                    keys[r] = (r, cells.tobytes(), trial_moves[cells].tobytes())
                new = {r: planned.get(key) for r, key in keys.items()}
                unknown = sorted(r for r, t in new.items() if t is None)
                if unknown:  # a region's time depends on its cells and moves only: plan each once
                    tried += 1
                    for r, t in region_times(
                        division, trial.reshape(ny, nx), trial_moves.reshape(ny, nx), unknown
                    ).items():
                        planned[keys[r]] = new[r] = t
                if max(new.values()) < max(times[r] for r in touched) - 1e-9:
                    before.append((owner.reshape(ny, nx), dict(times), handed, moved))
                    owner, moves = trial, trial_moves
                    times.update(new)
                    handed += 1
                    moved += len(batch)
                    say(f"time balance, handover {handed}: {len(batch)} cells from robot {giver} to "
                        f"robot {taker}, makespan {max(times.values()):.1f} s")  # fmt: skip
                    return True
        return False

    while tried < budget and handed < 4 * budget:  # each handover lowers the sorted times
        done = False
        # the slowest robot first; when none of its neighbours can take cells, the next slowest:
        # a robot boxed in by slow neighbours gets cells away only after they have handed some on
        for rank, giver in enumerate(sorted(times, key=lambda i: (-times[i], i))):
            if boxed is None and rank > 0:
                state = (owner.reshape(ny, nx), dict(times), handed, moved)
                done = hand_over_from(giver)
                if done:
                    boxed = state
            else:
                done = hand_over_from(giver)
            if done or tried >= budget:
                break
        if not done:
            break
    if handed and not all(np.count_nonzero(owner == r) for r in starts):
        raise CovcliError("time balancing emptied a region")  # cannot happen: starts are never handed over
    return owner.reshape(ny, nx), times, handed, moved, tried, list(before), boxed
