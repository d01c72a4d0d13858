"""Size repair: move boundary cells from regions that are too large to regions that are too small.

DARP-style iterations get the regions connected and nearly fair, but the last few cells can take
thousands of iterations, or never come, because one step of the update moves several cells at once.
This repair finishes the job directly: it finds a chain of adjacent regions from one with too many
cells to one with too few (breadth-first over the region adjacency graph) and shifts one cell
across each link of the chain, each time a boundary cell whose move keeps both regions connected
(under the same crossing-diagonal rule as the division) and that is nobody's start cell.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from covcli.divide import kernels

#: Connectivity checks one repair may spend (each is one search over a region): bounds its time,
#: deterministically, when the division is far from fair or the map leaves few ways to trade.
MAX_CHECKS = 100_000
#: ... and work units that all the repairs of one division share (a ``RepairBudget``): a check
#: scans the grid (one unit per cell) and searches a region (ten units per cell reached). On
#: large grids each check is dearer and a division that stalls far from fair tries a repair after
#: every new best; with the check bound alone a 256 x 256 map with 4 robots spent many minutes
#: there. On small grids the check bound binds first, as before this bound existed.
MAX_VISITS = 2_000_000_000


class RepairBudget:
    """Work units left for the repairs of one division (see MAX_VISITS)."""

    def __init__(self, units: int = MAX_VISITS):
        self.visits = units


class _Work:
    def __init__(self, checks: int, budget: RepairBudget):
        self.left = checks
        self.budget = budget

    @property
    def visits(self) -> int:
        return self.budget.visits

    @visits.setter
    def visits(self, value: int) -> None:
        self.budget.visits = value


def repair_sizes(
    assignment, problem, allowed: float, max_transfers: int, budget: RepairBudget | None = None
) -> tuple[np.ndarray, int, bool]:
    """Move cells until the size spread is at most ``allowed`` (or no chain is left, or
    ``max_transfers`` cells have moved). Returns (assignment, cells moved, spread reached?).

    Each completed chain lowers the largest surplus or the largest deficit by one cell, so the
    result is never less fair than the input; regions stay connected throughout."""
    a = assignment.copy()
    n_robots = problem.n_robots
    targets = problem.targets
    sizes = np.bincount(a[a >= 0], minlength=n_robots).astype(float)
    is_start = np.zeros(problem.n, dtype=bool)
    is_start[problem.starts] = True
    moved = 0
    work = _Work(MAX_CHECKS, budget if budget is not None else RepairBudget())
    while True:
        dev = sizes - targets
        if dev.max() - dev.min() <= allowed + 1e-9:
            return a, moved, True
        if moved >= max_transfers:
            return a, moved, False
        # Try (donor, taker) pairs, the most unequal first; any transfer between two regions whose
        # deviations differ by more than one cell lowers the sum of squared deviations, so this ends.
        pairs = sorted(
            (
                (dev[d] - dev[t], d, t)
                for d in range(n_robots)
                for t in range(n_robots)
                if dev[d] - dev[t] > 1 + 1e-9
            ),
            key=lambda p: (-p[0], p[1], p[2]),
        )
        for _, donor, taker in pairs:
            trial = _shift_along_chain(a, problem, int(donor), int(taker), is_start, work)
            if trial is not None:
                a, steps = trial
                moved += steps
                sizes[donor] -= 1
                sizes[taker] += 1
                break
        else:
            return a, moved, False


def _shift_along_chain(a, problem, donor: int, taker: int, is_start, work) -> tuple[np.ndarray, int] | None:
    """Move one cell's worth of area from donor to taker through a chain of adjacent regions:
    the middle regions give one cell and take one, so only the donor shrinks and the taker grows."""
    trial = a.copy()
    chain = _chain(trial, problem, donor, taker, is_start, work)
    if chain is None:
        return None
    steps = 0
    for src, dst in reversed(list(zip(chain[:-1], chain[1:]))):
        cell = _transferable_cell(trial, problem, src, dst, is_start, work)
        if cell is None:
            return None
        trial[cell] = dst
        steps += 1
    return trial, steps


def _adjacency(a, problem) -> dict[int, set[int]]:
    """Region adjacency over the legal moves."""
    adj: dict[int, set[int]] = {r: set() for r in range(problem.n_robots)}
    moves = problem.moves
    for k in range(8):
        has = np.nonzero(((moves >> k) & 1).astype(bool) & (a >= 0))[0]
        x = has % problem.nx + problem.dx[k]
        y = has // problem.nx + problem.dy[k]
        t = y * problem.nx + x
        ra, rb = a[has], a[t]
        sel = (rb >= 0) & (ra != rb)
        for u, v in set(zip(ra[sel].tolist(), rb[sel].tolist())):
            adj[u].add(v)
    return adj


def _chain(a, problem, donor: int, taker: int, is_start, work) -> list[int] | None:
    """Shortest chain of regions from donor to taker in which each region can hand a cell to the
    next one without disconnecting anybody (checked on the current assignment)."""
    adj = _adjacency(a, problem)
    prev = {donor: -1}
    queue = deque([donor])
    while queue:
        r = queue.popleft()
        for s in sorted(adj[r]):
            if s in prev or _transferable_cell(a, problem, r, s, is_start, work) is None:
                continue
            prev[s] = r
            if s == taker:
                chain = [s]
                while prev[chain[-1]] != -1:
                    chain.append(prev[chain[-1]])
                return chain[::-1]
            queue.append(s)
    return None


def _transferable_cell(a, problem, src: int, dst: int, is_start, work) -> int | None:
    """A cell of region src, next to region dst, whose move to dst keeps both regions connected.
    Cells far from src's start go first, since they are the least likely to cut src in two."""
    moves = problem.moves
    cand = set()
    for k in range(8):
        has = np.nonzero(((moves >> k) & 1).astype(bool) & (a == src) & ~is_start)[0]
        t = (has // problem.nx + problem.dy[k]) * problem.nx + (has % problem.nx + problem.dx[k])
        cand.update(has[a[t] == dst].tolist())
    if not cand:
        return None
    start_src = int(problem.starts[src])
    sy, sx = divmod(start_src, problem.nx)
    ordered = sorted(cand, key=lambda c: (-((c // problem.nx - sy) ** 2 + (c % problem.nx - sx) ** 2), c))
    for cell in ordered:
        a[cell] = dst
        if work.left <= 0 or work.visits <= 0:
            return None
        affected = _affected(a, problem, cell, src, dst)
        work.left -= len(affected)
        ok = all(_connected(a, problem, r, work) for r in affected)
        a[cell] = src
        if ok:
            return cell
    return None


def _affected(a, problem, cell: int, src: int, dst: int) -> set[int]:
    """Regions whose connectivity a change of ``cell`` can break: the two that trade, and every
    region around the cell, since the change can turn one of their diagonals into a crossing one."""
    y, x = divmod(cell, problem.nx)
    out = {src, dst}
    for k in range(8):
        ty, tx = y + int(problem.dy[k]), x + int(problem.dx[k])
        if 0 <= ty < problem.ny and 0 <= tx < problem.nx:
            r = int(a[ty * problem.nx + tx])
            if r >= 0:
                out.add(r)
    return out


def _connected(a, problem, r: int, work) -> bool:
    mask = kernels.region_reached(a, problem.moves, problem.nx, problem.dx, problem.dy, problem.diagonal, r,
                                  int(problem.starts[r]))  # fmt: skip
    reached = int(np.count_nonzero(mask))
    work.visits -= problem.n + 10 * reached
    return reached == int(np.count_nonzero(a == r))
