"""How fair can any connected division be? A lower bound on the size spread, with its reasons.

Every region is connected and holds its robot's start, and no region may pass through another
robot's start cell. Two facts follow, and each gives a bound that no division can beat:

1. **Pockets sealed by start cells.** Take away the start cells; the free cells fall into
   components. A cell of component C can only belong to a robot whose start is next to C (its
   region reaches the cell without crossing another start). So the sizes must be a feasible
   transport of the components to their neighbouring robots, each robot also holding its start.
   The best spread of such a transport is computed exactly: the smallest largest deviation
   ``hi`` for which a maximum flow places every cell under per-robot caps, and the largest
   smallest deviation ``lo`` for which one meets per-robot minimums. (For a base polyhedron of
   this kind the box of sizes ``[f + lo, f + hi]`` is feasible exactly when both are: Frank's
   discrete sandwich / polymatroid intersection theorem, so ``hi - lo`` is the best spread.)
2. **Pockets behind one cell.** If removing cell v of the map cuts off cells that hold no
   start, whoever owns v owns all of them (any other robot would have to pass through v), and
   also a path from its start to v. That robot has at least that many cells.

Both ignore the crossing rule and the shape of the regions, so the bound can be lower than what
is reachable, never higher. Tests compare it with an exhaustive search on tiny maps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numba import njit


@dataclass
class SpreadBound:
    spread: float  # no connected division has a smaller size spread (cells)
    reasons: list[str] = field(default_factory=list)  # why, when it is above the trivial bound
    robots: list[int] = field(default_factory=list)  # robots the reasons name
    max_cells: list[int] = field(default_factory=list)  # per robot: most cells any division gives it
    min_cells: list[int] = field(default_factory=list)  # per robot: fewest cells any division gives it


# ----------------------------------------------------------------------------------- kernels


@njit(cache=True)
def _label(moves, nx, dx, dy, passable):
    """Component label of every passable cell over the legal moves (-1 elsewhere)."""
    n = moves.shape[0]
    label = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    count = 0
    for s in range(n):
        if not passable[s] or label[s] >= 0:
            continue
        label[s] = count
        queue[0] = s
        head, tail = 0, 1
        while head < tail:
            v = queue[head]
            head += 1
            m = moves[v]
            x = v % nx
            y = v // nx
            for k in range(8):
                if (m >> k) & 1:
                    t = (y + dy[k]) * nx + (x + dx[k])
                    if passable[t] and label[t] < 0:
                        label[t] = count
                        queue[tail] = t
                        tail += 1
        count += 1
    return label, count


@njit(cache=True)
def _cut_pockets(moves, nx, dx, dy, usable, is_start, roots):
    """For every cell v: the number of cells that removing v cuts off from all starts (the cells
    of the components of the graph without v that hold no start). Iterative Tarjan searches from
    the roots (one per component) over the usable cells."""
    n = moves.shape[0]
    disc = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    sub = np.zeros(n, dtype=np.int64)  # cells in the search subtree
    sub_starts = np.zeros(n, dtype=np.int64)
    pocket = np.zeros(n, dtype=np.int64)  # start-free cells cut off below v (children side)
    cut_starts = np.zeros(n, dtype=np.int64)  # starts in separated child subtrees
    cut_cells = np.zeros(n, dtype=np.int64)  # cells in separated child subtrees
    parent = np.full(n, -1, dtype=np.int64)
    comp_root = np.full(n, -1, dtype=np.int64)
    next_k = np.zeros(n, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    t = 0
    for root in roots:
        if disc[root] >= 0:
            continue
        top = 0
        disc[root] = t
        low[root] = t
        comp_root[root] = root
        t += 1
        stack[top] = root
        top += 1
        while top > 0:
            v = stack[top - 1]
            k = next_k[v]
            if k < 8:
                next_k[v] = k + 1
                if (moves[v] >> k) & 1:
                    w = (v // nx + dy[k]) * nx + (v % nx + dx[k])
                    if not usable[w]:
                        continue
                    if disc[w] < 0:
                        parent[w] = v
                        comp_root[w] = root
                        disc[w] = t
                        low[w] = t
                        t += 1
                        stack[top] = w
                        top += 1
                    elif w != parent[v] and disc[w] < low[v]:
                        low[v] = disc[w]
                continue
            top -= 1  # v is finished
            sub[v] += 1
            if is_start[v]:
                sub_starts[v] += 1
            p = parent[v]
            if p >= 0:
                sub[p] += sub[v]
                sub_starts[p] += sub_starts[v]
                if low[v] < low[p]:
                    low[p] = low[v]
                if low[v] >= disc[p]:  # v's subtree is cut off when p goes
                    cut_cells[p] += sub[v]
                    cut_starts[p] += sub_starts[v]
                    if sub_starts[v] == 0:
                        pocket[p] += sub[v]
    for v in range(n):
        if disc[v] < 0 or comp_root[v] == v:
            continue
        r = comp_root[v]
        # the rest of the component (the side of v's parent) is one more piece when v is a cut cell
        rest = sub[r] - 1 - cut_cells[v]
        rest_starts = sub_starts[r] - cut_starts[v] - (1 if is_start[v] else 0)
        if cut_cells[v] > 0 and rest > 0 and rest_starts == 0:
            pocket[v] += rest
    return pocket


# ------------------------------------------------------------------------------------ max flow


class _Flow:
    """Dinic's maximum flow on a small graph (component groups and robots)."""

    def __init__(self, n: int):
        self.n = n
        self.head: list[list[int]] = [[] for _ in range(n)]
        self.to: list[int] = []
        self.cap: list[float] = []

    def edge(self, u: int, v: int, c: float) -> None:
        self.head[u].append(len(self.to))
        self.to.append(v)
        self.cap.append(c)
        self.head[v].append(len(self.to))
        self.to.append(u)
        self.cap.append(0.0)

    def run(self, s: int, t: int) -> float:
        flow = 0.0
        while True:
            level = self._levels(s)
            if level[t] < 0:
                return flow
            it = [0] * self.n
            while True:
                f = self._push(s, t, math.inf, level, it)
                if f <= 0:
                    break
                flow += f

    def _levels(self, s: int) -> list[int]:
        level = [-1] * self.n
        level[s] = 0
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for e in self.head[u]:
                if self.cap[e] > 1e-9 and level[self.to[e]] < 0:
                    level[self.to[e]] = level[u] + 1
                    queue.append(self.to[e])
        return level

    def _push(self, u: int, t: int, f: float, level: list[int], it: list[int]) -> float:
        # recursion depth is the path length: source, group, robot, sink
        if u == t:
            return f
        while it[u] < len(self.head[u]):
            e = self.head[u][it[u]]
            v = self.to[e]
            if self.cap[e] > 1e-9 and level[v] == level[u] + 1:
                got = self._push(v, t, min(f, self.cap[e]), level, it)
                if got > 0:
                    self.cap[e] -= got
                    self.cap[e ^ 1] += got
                    return got
            it[u] += 1
        return 0.0


def _placeable(groups, n_robots: int, caps) -> float:
    """Most cells of the groups that robots can take with at most ``caps[i]`` cells each."""
    g = len(groups)
    flow = _Flow(g + n_robots + 2)
    s, t = g + n_robots, g + n_robots + 1
    for j, (robots, size) in enumerate(groups):
        flow.edge(s, j, float(size))
        for r in robots:
            flow.edge(j, g + r, math.inf)
    for r in range(n_robots):
        flow.edge(g + r, t, float(max(caps[r], 0)))
    return flow.run(s, t)


# -------------------------------------------------------------------------------------- bound


def _best_spread(groups, targets, cells: int) -> tuple[float, float]:
    """(hi, lo): the smallest largest and the largest smallest deviation from the targets over all
    transports of the groups' cells to their robots (each robot also holding its start)."""
    n_robots = len(targets)

    def fits_below(h: float) -> bool:  # every cell placed with k_i <= f_i + h
        caps = [math.floor(targets[r] + h + 1e-9) - 1 for r in range(n_robots)]
        return _placeable(groups, n_robots, caps) >= cells - 1e-6

    def meets_above(lo: float) -> bool:  # every robot can get k_i >= f_i + lo
        need = [max(0, math.ceil(targets[r] + lo - 1e-9) - 1) for r in range(n_robots)]
        return _placeable(groups, n_robots, need) >= sum(need) - 1e-6

    hi = _search(fits_below, -1.0, float(cells + 1), up=True)
    lo = _search(meets_above, -float(max(targets)) - 1.0, 1.0, up=False)
    # the deviations those thresholds allow in whole cells
    hi_dev = max(math.floor(targets[r] + hi + 1e-9) - targets[r] for r in range(n_robots))
    lo_dev = min(math.ceil(targets[r] + lo - 1e-9) - targets[r] for r in range(n_robots))
    return hi_dev, lo_dev


def spread_bound(usable, moves, nx, dx, dy, starts, targets) -> SpreadBound:
    """The lower bound of the module docstring for these usable cells (flat bool; every one
    reachable from some start), legal moves, start cells (flat indices) and targets (cells per
    robot, summing to the usable cells)."""
    usable = np.ascontiguousarray(usable, dtype=np.bool_)
    starts = np.asarray(starts, dtype=np.int64)
    targets = [float(t) for t in targets]
    n_robots = len(starts)
    total = int(usable.sum())
    is_start = np.zeros(usable.size, dtype=np.bool_)
    is_start[starts] = True

    # 1. components without the start cells, grouped by the robots next to them
    label, count = _label(moves, nx, dx, dy, usable & ~is_start)
    sizes = np.bincount(label[label >= 0], minlength=count)
    touching: list[set[int]] = [set() for _ in range(count)]
    for r, s in enumerate(starts):
        y, x = divmod(int(s), nx)
        for k in range(8):
            if (int(moves[s]) >> k) & 1:
                lab = label[(y + int(dy[k])) * nx + x + int(dx[k])]
                if lab >= 0:
                    touching[lab].add(r)
    merged: dict[tuple[int, ...], int] = {}
    for c in range(count):
        key = tuple(sorted(touching[c]))
        merged[key] = merged.get(key, 0) + int(sizes[c])
    groups = [(robots, size) for robots, size in merged.items() if robots]
    cells = sum(size for _, size in groups)
    hi_dev, lo_dev = _best_spread(groups, targets, cells)
    free_hi, free_lo = _best_spread([(tuple(range(n_robots)), cells)], targets, cells)
    trivial = free_hi - free_lo  # what whole cells alone force
    max_cells = [1 + sum(size for robots, size in groups if r in robots) for r in range(n_robots)]
    min_cells = [1 + sum(size for robots, size in groups if robots == (r,)) for r in range(n_robots)]

    # 2. pockets behind one cell
    pocket = _cut_pockets(moves, nx, dx, dy, usable, is_start, starts)
    hops = _hops_from(moves, nx, dx, dy, usable, starts)
    owner_min = np.where(usable & (pocket > 0), pocket + 1 + hops, 0)
    v_big = int(np.argmax(owner_min))
    big = int(owner_min[v_big])
    spread_relax = hi_dev - lo_dev
    spread_cut = -math.inf
    if big > 0 and n_robots > 1:
        # v_big's owner is one robot with at least `big` cells; the others share the rest
        f_max = max(targets)
        top_dev = big - f_max
        if f_max - min(targets) < 1e-9:  # equal shares: whole cells
            bottom_dev = math.floor((total - big) / (n_robots - 1) + 1e-9) - targets[0]
        else:
            bottom_dev = (f_max - big) / (n_robots - 1)
        spread_cut = max(top_dev, hi_dev) - min(bottom_dev, lo_dev)
    spread = max(spread_relax, spread_cut, trivial)

    reasons: list[str] = []
    named: set[int] = set()
    if spread > trivial + 1e-9:
        for r in range(n_robots):
            if max_cells[r] < targets[r] - 1e-9:
                reasons.append(
                    f"robot {r} can reach at most {max_cells[r]} cells without passing another robot's start "
                    f"(its share is {targets[r]:g})"
                )
                named.add(r)
            if min_cells[r] > targets[r] + 1e-9:
                reasons.append(
                    f"robot {r} must cover at least {min_cells[r]} cells that only it can reach "
                    f"(its share is {targets[r]:g})"
                )
                named.add(r)
        if spread_relax > trivial + 1e-9 and not reasons:
            sealed = sorted({r for robots, _size in groups for r in robots if len(robots) < n_robots})
            reasons.append(
                "the start cells split the free cells into pockets that only some robots can reach "
                f"(robots {', '.join(map(str, sealed))})"
            )
            named.update(sealed)
        if spread_cut > spread_relax + 1e-9:
            y, x = divmod(v_big, nx)
            reasons.append(
                f"{int(pocket[v_big])} cells lie behind cell ({x}, {y}): only the robot that owns it can "
                f"cover them, so one robot has at least {big} cells"
            )
    return SpreadBound(
        spread=float(round(spread, 9)), reasons=reasons, robots=sorted(named),
        max_cells=max_cells, min_cells=min_cells,
    )  # fmt: skip


def _search(ok, lo: float, hi: float, up: bool) -> float:
    """Bisection for the threshold of a monotone predicate: the smallest h with ok(h) (up) or the
    largest (not up), to 1e-7 cells."""
    if up:
        if not ok(hi):
            return hi
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                hi = mid
            else:
                lo = mid
            if hi - lo < 1e-7:
                break
        return hi
    if not ok(lo):
        return lo
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-7:
            break
    return lo


def _hops_from(moves, nx, dx, dy, usable, starts) -> np.ndarray:
    from covcli.divide import kernels

    d = kernels.bfs_hops(moves, nx, dx, dy, np.asarray(starts, dtype=np.int64), usable)
    return np.where(np.isfinite(d), d, 0).astype(np.int64)
