"""How fair can any connected division be? A lower bound on the size spread, with its reasons.

Every region is connected and holds its robot's start, and no region may pass through another
robot's start cell. Six facts follow, and each gives a bound that no division can beat:

1. **Pockets sealed by start cells.** Take away the start cells; the free cells fall into
   components. A cell of component C can only belong to a robot whose start is next to C (its
   region reaches the cell without crossing another start). So the sizes must be a feasible
   transport of the components to their neighbouring robots, each robot also holding its start.
   The best spread of such a transport is computed exactly: the smallest largest deviation
   ``hi`` for which a maximum flow places every cell under per-robot caps, and the largest
   smallest deviation ``lo`` for which one meets per-robot minimums. (For a base polyhedron of
   this kind the box of sizes ``[f + lo, f + hi]`` is feasible exactly when both are, by the
   polymatroid intersection theorem, so ``hi - lo`` is the best spread.)
2. **Pockets behind one cell.** If removing cell v of the map cuts off cells that hold no
   start, whoever owns v owns all of them (any other robot would have to pass through v), and
   also a path from its start to v. That robot has at least that many cells.
3. **Parts behind one cell that hold starts.** If removing v cuts off a part P holding m of the
   n starts, then either v's owner is not one of those m robots, and they all stay inside P
   (their sizes sum to at most |P|) while the owner, the only robot that can come in, brings a
   way from its start to v (so the m robots and the owner cover at least |P| + 1 + that way's
   cells, the owner's fewest moves to v), or it is, and they cover P, v and the start-free
   pockets of v (at least |P| + 1 + pocket(v)) while the other m - 1 stay in P, without the
   owner's way to v, and leave the rest of the map to the owner and the n - m robots outside
   (robots side by side in a corridor: all but one of them share the few cells between their
   starts, and the one that gets out shares the corridor's far side with the robots there).
   Whichever holds, whole cells give a least spread (a map of rooms where one
   door leads to the half of the map with one robot: whoever comes in from the other half pays
   for the way to that door). The same is done once per robot with its start taken away, where
   a passage half blocked by that start is a single cell for everybody else (the report's
   "robot 5 blocks robots 1 to 3").

4. **Bottlenecks.** Of a group of robots, only as many can have cells further than D moves from
   the group's starts as there are vertex-disjoint paths from those starts to those cells that
   pass no other start (Menger; a maximum flow, covcli.divide.lanes's kernel with every legal
   move), and each of them holds at least D cells within the ball on its way out: a dock in a
   room whose doors are c cells wide lets c robots out, the others share what is left of the
   room, and the robots that got out (with the robots outside the group) everything beyond.
   The groups are the whole team and robots that start near each other (three robots in a room
   of the arena with two doors: one of them keeps part of the room). D is tried where the ring
   of cells D moves out is narrow and, for a dock (every start beside another), also where the
   number of ways out drops: it never grows with D, so doubling D and then bisecting finds it
   (a dock among obstacles whose robots' own ways fill the gaps: 6 ways out for 8 robots from
   14 moves out, where no ring is narrow).
5. **Robots fenced in by starts with one way out.** When the only free neighbour of several
   robots' start cells is the same cell, all but one of them keep just their start cell.

6. **Parts behind a narrow cut.** If removing c cells (fewer than the robots) cuts off cells that
   hold no start, at most c robots can have cells there: each must own one of the c cells to get
   in. Those robots cover the part, and each also holds its way in (its start, its fewest moves
   to the cut, a cell of the cut), the shortest ways at least; the others share the rest. The
   cuts are found by maximum flows (unit cell capacities, all starts one source) from the dead
   ends furthest from every start, each time the part nearest the starts behind the smallest
   cut, then, with that part and its cut as the goal, the next wider one: in a maze whose
   corridors are two cells wide, a dead-end branch of a quarter of the map with no start in it
   goes to two robots at most.

All six ignore the crossing rule and the shape of the regions, so the bound can be lower than
what is reachable, never higher. Tests compare it with an exhaustive search on tiny maps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from covcli._jit import kernel
from covcli.divide import kernels
from covcli.grid import OPPOSITE


@dataclass
class SpreadBound:
    spread: float  # no connected division has a smaller size spread (cells)
    reasons: list[str] = field(default_factory=list)  # why, when it is above the trivial bound
    robots: list[int] = field(default_factory=list)  # robots the reasons name
    max_cells: list[int] = field(default_factory=list)  # per robot: most cells any division gives it
    min_cells: list[int] = field(default_factory=list)  # per robot: fewest cells any division gives it


# ----------------------------------------------------------------------------------- kernels


@kernel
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


@kernel
def _cut_pieces(moves, nx, dx, dy, usable, is_start, target, roots):
    """Iterative Tarjan searches from the roots (one per component) over the usable cells.

    Returns ``pocket`` (for every cell v, the number of cells that removing v cuts off from all
    starts: the cells of the components of the graph without v that hold no start) and the
    pieces with starts: for each cut cell v and each component of the graph without v that
    holds at least one start, (v, cells, starts, sum of the starts' targets, a cell of it); then
    the search's discovery times, subtree sizes and component roots, and how many pieces come
    first that are a search subtree (the others are the side of v's parent), for
    :func:`_piece_members`."""
    n = moves.shape[0]
    disc = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    sub = np.zeros(n, dtype=np.int64)  # cells in the search subtree
    sub_starts = np.zeros(n, dtype=np.int64)
    sub_target = np.zeros(n)
    pocket = np.zeros(n, dtype=np.int64)  # start-free cells cut off by v
    cut_starts = np.zeros(n, dtype=np.int64)  # starts in separated child subtrees
    cut_cells = np.zeros(n, dtype=np.int64)  # cells in separated child subtrees
    cut_target = np.zeros(n)
    parent = np.full(n, -1, dtype=np.int64)
    comp_root = np.full(n, -1, dtype=np.int64)
    next_k = np.zeros(n, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    piece_v = np.empty(2 * n + 1, dtype=np.int64)
    piece_cells = np.empty(2 * n + 1, dtype=np.int64)
    piece_starts = np.empty(2 * n + 1, dtype=np.int64)
    piece_target = np.empty(2 * n + 1)
    piece_cell = np.empty(2 * n + 1, dtype=np.int64)  # a cell of the piece
    pieces = 0
    t = 0
    for root in roots:
        if disc[root] >= 0 or not usable[root]:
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
                sub_target[v] += target[v]
            p = parent[v]
            if p >= 0:
                sub[p] += sub[v]
                sub_starts[p] += sub_starts[v]
                sub_target[p] += sub_target[v]
                if low[v] < low[p]:
                    low[p] = low[v]
                if low[v] >= disc[p]:  # v's subtree is cut off when p goes
                    cut_cells[p] += sub[v]
                    cut_starts[p] += sub_starts[v]
                    cut_target[p] += sub_target[v]
                    if sub_starts[v] == 0:
                        pocket[p] += sub[v]
                    else:
                        piece_v[pieces] = p
                        piece_cells[pieces] = sub[v]
                        piece_starts[pieces] = sub_starts[v]
                        piece_target[pieces] = sub_target[v]
                        piece_cell[pieces] = v
                        pieces += 1
    n_subtree = pieces  # pieces from here on are the parent sides ("rest") of their cut cells
    for v in range(n):
        if disc[v] < 0 or comp_root[v] == v or cut_cells[v] == 0:
            continue
        r = comp_root[v]
        # the rest of the component (the side of v's parent) is one more piece
        rest = sub[r] - 1 - cut_cells[v]
        rest_starts = sub_starts[r] - cut_starts[v] - (1 if is_start[v] else 0)
        if rest <= 0:
            continue
        if rest_starts == 0:
            pocket[v] += rest
        else:
            piece_v[pieces] = v
            piece_cells[pieces] = rest
            piece_starts[pieces] = rest_starts
            piece_target[pieces] = sub_target[r] - cut_target[v] - (target[v] if is_start[v] else 0.0)
            piece_cell[pieces] = parent[v]
            pieces += 1
    return (pocket, piece_v[:pieces], piece_cells[:pieces], piece_starts[:pieces], piece_target[:pieces],
            piece_cell[:pieces], disc, sub, comp_root, n_subtree)  # fmt: skip


@kernel
def _narrow_part(moves, nx, dx, dy, opp, usable, is_start, is_goal, cap, seen):
    """Fact 6's search: the most vertex-disjoint paths from the starts (all of them one source,
    none a way through) to the ``is_goal`` cells (one sink), by augmenting paths on the cells
    split in an 'in' and an 'out' node (unit capacity), at most ``cap`` + 1 of them. Returns the
    number found; when it is at most ``cap``, ``seen[2 v]`` says whether v's in node is reached
    from the starts in the last (failed) search: the cells whose in node is not (starts aside)
    are the part on the goal's side of the cut nearest the starts, and the cut is the cells whose
    in node is reached and out node not. ``seen`` must hold 2 x cells entries."""
    n = moves.shape[0]
    node_used = np.zeros(n, dtype=np.bool_)
    step_used = np.zeros(n, dtype=np.uint8)  # bit k: one unit of flow goes from the cell by move k
    prev = np.empty(2 * n, dtype=np.int64)
    queue = np.empty(2 * n, dtype=np.int64)
    found = 0
    while found <= cap:
        for i in range(2 * n):
            seen[i] = False
        tail = 0
        for v in range(n):
            if is_start[v] and usable[v]:
                seen[2 * v + 1] = True
                prev[2 * v + 1] = -1
                queue[tail] = 2 * v + 1
                tail += 1
        head = 0
        end = -1
        while head < tail and end < 0:
            x = queue[head]
            head += 1
            v = x // 2
            if x % 2 == 1:  # v's out node: into a neighbour's in node, or back into v's in node
                m = moves[v]
                for k in range(8):
                    if (m >> k) & 1:
                        w = v + dy[k] * nx + dx[k]
                        if usable[w] and not is_start[w] and not seen[2 * w]:
                            seen[2 * w] = True
                            prev[2 * w] = x
                            queue[tail] = 2 * w
                            tail += 1
                            if is_goal[w]:
                                end = 2 * w
                                break
                if node_used[v] and not is_start[v] and not seen[2 * v]:
                    seen[2 * v] = True
                    prev[2 * v] = x
                    queue[tail] = 2 * v
                    tail += 1
            else:  # v's in node: on to its out node if free, or back along a step into v
                if not node_used[v] and not seen[2 * v + 1]:
                    seen[2 * v + 1] = True
                    prev[2 * v + 1] = x
                    queue[tail] = 2 * v + 1
                    tail += 1
                m = moves[v]
                for k in range(8):
                    if (m >> k) & 1:
                        u = v + dy[k] * nx + dx[k]
                        if usable[u] and (step_used[u] >> opp[k]) & 1 and not seen[2 * u + 1]:
                            seen[2 * u + 1] = True
                            prev[2 * u + 1] = x
                            queue[tail] = 2 * u + 1
                            tail += 1
        if end < 0:
            return found
        # augment from the goal's in node back to a start's out node
        y = end
        while prev[y] >= 0:
            x = prev[y]
            a = x // 2
            b = y // 2
            if a == b:
                node_used[a] = x % 2 == 0  # in -> out uses the cell, out -> in frees it
            elif x % 2 == 1:  # out(a) -> in(b): a step a -> b, or the undoing of b -> a
                for k in range(8):
                    if a + dy[k] * nx + dx[k] == b:
                        if (step_used[b] >> opp[k]) & 1:
                            step_used[b] &= np.uint8(~(1 << opp[k]) & 0xFF)
                        else:
                            step_used[a] |= np.uint8(1 << k)
            else:  # in(a) -> out(b): the undoing of the step b -> a
                for k in range(8):
                    if b + dy[k] * nx + dx[k] == a:
                        step_used[b] &= np.uint8(~(1 << k) & 0xFF)
            y = x
        found += 1
    return found


@kernel
def _cut_pockets(moves, nx, dx, dy, usable, is_start, roots):
    """The ``pocket`` count of :func:`_cut_pieces` alone."""
    target = np.zeros(moves.shape[0])
    return _cut_pieces(moves, nx, dx, dy, usable, is_start, target, roots)[0]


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
        if min(caps) < 0:
            return False  # every robot holds at least its start cell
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
    target_of = np.zeros(usable.size)
    target_of[starts] = targets
    pocket, pv, pcells, pstarts, ptarget, pcell, disc, sub, comp_root, n_subtree = _cut_pieces(
        moves, nx, dx, dy, usable, is_start, target_of, starts
    )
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
    # 3. parts behind one cell that hold starts (also with one robot's start taken away: a
    # passage half blocked by a start is a single cell for everybody else)
    equal = max(targets) - min(targets) < 1e-9
    paths = None
    if n_robots * total <= PIECE_WORK and len(pv):
        members = _piece_members(pv, pcell, n_subtree, disc, sub, comp_root, starts)
        paths = (members, _hops_at(moves, nx, dx, dy, usable, starts, is_start, pv))
    found = _pieces_bound(pv, pcells, pstarts, ptarget, pocket, is_start, total, targets, equal, True, paths)
    piece = (*found[:5], -1, int(pcell[found[4]]) if found[4] >= 0 else -1, *found[5:])
    if n_robots * total <= PIECE_WORK:
        for r, s_r in enumerate(starts):
            others = is_start.copy()
            others[s_r] = False
            open_cells = usable.copy()
            open_cells[s_r] = False
            _p, qv, qcells, qstarts, qtarget, qcell, *_search_tree = _cut_pieces(
                moves, nx, dx, dy, open_cells, others, target_of, np.delete(starts, r)
            )
            found = _pieces_bound(qv, qcells, qstarts, qtarget, _p, others, total, targets, equal, False)
            if found[0] > piece[0] + 1e-9:
                piece = (*found[:5], r, int(qcell[found[4]]), *found[5:])
    spread_piece = piece[0]
    # 4. robots whose only way out is one cell (their other neighbours are starts): all but one
    # of them keep their start cell alone
    exits: dict[int, list[int]] = {}
    for r, s in enumerate(starts):
        y, x = divmod(int(s), nx)
        out = {(y + int(dy[k])) * nx + x + int(dx[k]) for k in range(8) if (int(moves[s]) >> k) & 1}
        out = {c for c in out if usable[c] and not is_start[c]}
        if len(out) == 1:
            exits.setdefault(out.pop(), []).append(r)
    spread_fenced, fenced = -math.inf, []
    for cell, group in sorted(exits.items()):
        if len(group) < 2 or n_robots < 2:
            continue
        if equal:
            value = math.ceil((total - (len(group) - 1)) / (n_robots - len(group) + 1) - 1e-9) - 1.0
        else:
            second = sorted((targets[r] for r in group), reverse=True)[1]
            value = (second - 1.0) * n_robots / (n_robots - 1)
        if value > spread_fenced + 1e-9:
            spread_fenced, fenced = value, [cell, group]
    # 5. bottlenecks: of the robots inside a ball around the starts, only as many can have cells
    # outside it as there are disjoint ways out (a door of c cells lets c robots through)
    spread_neck, neck = _bottleneck_bound(usable, moves, nx, dx, dy, starts, targets, total, equal, is_start)
    # 6. parts without starts behind a cut of a few cells: at most that many robots come in
    spread_narrow, narrow = _narrow_bound(usable, moves, nx, dx, dy, starts, targets, total, equal, is_start,
                                          (hi_dev, lo_dev), hops)  # fmt: skip
    spread = max(spread_relax, spread_cut, trivial, spread_piece, spread_fenced, spread_neck, spread_narrow)

    reasons: list[str] = []
    named: set[int] = set()
    if spread > trivial + 1e-9:
        for r in range(n_robots):
            if max_cells[r] < targets[r] - 1e-9:
                reasons.append(
                    f"robot {r} can reach at most {max_cells[r]} cells without passing another robot's start "
                    f"(its target is {targets[r]:g} cells)"
                )
                named.add(r)
            if min_cells[r] > targets[r] + 1e-9:
                reasons.append(
                    f"robot {r} must cover at least {min_cells[r]} cells that only it can reach "
                    f"(its target is {targets[r]:g} cells)"
                )
                named.add(r)
        if spread_relax > trivial + 1e-9 and not reasons:
            sealed = sorted({r for robots, _size in groups for r in robots if len(robots) < n_robots})
            reasons.append(
                "the start cells split the free cells into pockets that only some robots can reach "
                f"(robots {', '.join(map(str, sealed))})"
            )
            named.update(sealed)
        if spread_piece > max(spread_relax, spread_cut) + 1e-9:
            y, x = divmod(piece[1], nx)
            size, without, member = piece[3], piece[5], piece[6]
            inside = _robots_in_part(usable, moves, nx, dx, dy, starts, piece[1], without, member)
            if inside:
                who = (
                    f"robot {inside[0]} starts"
                    if len(inside) == 1
                    else f"robots {', '.join(map(str, inside))} start"
                )
            else:
                who = f"{piece[2]} robots start"
            past = f" or past robot {without}'s start" if without >= 0 else ""
            entrant, path = piece[7], piece[8]
            if entrant:
                reasons.append(
                    f"{who} in a part of {size} cells behind cell ({x}, {y}); only one robot "
                    "from outside can come in, past that cell"
                    + (f" and with at least {path} cells of its own on the way" if path else " (its start)")
                    + ", so that robot and those of the part cannot all get their share"
                )
            elif piece[9] and len(inside) >= 2:
                rest = [r for r in range(n_robots) if r not in inside]
                if len(rest) == 1:
                    rest_text = f"robot {rest[0]}"
                elif len(rest) <= 3:
                    rest_text = f"robots {', '.join(map(str, rest))}"
                else:
                    rest_text = f"the {len(rest)} robots outside"
                reasons.append(
                    f"{who} in a part of {size} cells that only the robot owning cell ({x}, {y}) "
                    f"can leave{past}; the others stay in at most {piece[9]} cells of it, so the robot "
                    f"that gets out and {rest_text} cover the other {total - piece[9]}"
                )
            else:
                reasons.append(
                    f"{who} in a part of {size} cells that only the robot owning cell ({x}, {y}) "
                    f"can leave{past}, so {'it cannot get its' if len(inside) == 1 else 'they cannot all get their'} share"
                )
            named.update(inside)
        if spread_fenced > max(spread_relax, spread_cut, spread_piece) + 1e-9:
            y, x = divmod(fenced[0], nx)
            reasons.append(
                f"robots {', '.join(map(str, fenced[1]))} can only leave their start cells through cell "
                f"({x}, {y}), so all but one of them keep one cell"
            )
            named.update(fenced[1])
        if spread_neck > max(spread_relax, spread_cut, spread_piece, spread_fenced) + 1e-9:
            d, inside, out, group = neck
            whose = (
                "the starts"
                if len(group) == n_robots
                else f"the starts of robots {', '.join(map(str, group))}"
            )
            of = f"the {n_robots} robots" if len(group) == n_robots else f"these {len(group)} robots"
            ways = "way" if out == 1 else "ways"
            reasons.append(
                f"within {d} moves of {whose} there are {inside} cells (other robots' starts aside), and only {out} "
                f"of {of} can have cells further away ({out} disjoint {ways} out, each taking {d} of those cells), "
                "so the others share what is left"
            )
            if len(group) < n_robots:
                named.update(group)
        if spread_narrow > max(spread_relax, spread_cut, spread_piece, spread_fenced, spread_neck) + 1e-9:
            size, cut, ways = narrow
            where = ", ".join(f"({v % nx}, {v // nx})" for v in cut)
            who = ", ".join(f"robot {r} {w}" for r, w in ways)
            reasons.append(
                f"{size} cells that hold no start lie behind the {len(cut)} cells {where}: at most {len(cut)} robots "
                f"can come in, one through each, each bringing its way in from its start (cells: {who}), "
                "and the others share what is left"
            )
            named.update(r for r, _w in ways)
        if spread_cut > spread_relax + 1e-9 and spread_cut >= spread_piece - 1e-9:
            y, x = divmod(v_big, nx)
            reasons.append(
                f"{int(pocket[v_big])} cells lie behind cell ({x}, {y}): only the robot that owns it can "
                f"cover them, so one robot has at least {big} cells"
            )
    return SpreadBound(
        spread=float(round(spread, 9)), reasons=reasons, robots=sorted(named),
        max_cells=max_cells, min_cells=min_cells,
    )  # fmt: skip


#: The bottleneck search runs while robots x cells of the balls, summed over the distances tried,
#: stays below this (each distance is one maximum flow of up to one search of the ball per robot).
NECK_WORK = 20_000_000
#: ... and tries at most this many distances for the whole team, and for each group of robots.
NECK_TRIES = 8
NECK_GROUP_TRIES = 4
#: Groups of robots starting near each other: each robot with its nearest 1 .. NECK_GROUP - 1 others.
NECK_GROUP = 8
#: The whole team's search for where its ways out drop (_first_drops) runs while robots x cells
#: of the balls' bounding boxes it has tried stay below this many per robot (balls of a few
#: thousand cells). A dock boxed in among obstacles shows within it (random-512-30 %, a dock of
#: 8: 6 ways out at 14 moves, 268 cells); a flow over a whole large map would cost seconds.
DROP_WORK = 12_000


def side_by_side(starts, nx: int) -> bool:
    """Does every start cell touch another one (a dock, or a chain of robots)?"""
    ys, xs = np.divmod(np.asarray(starts, dtype=np.int64), nx)
    near = (np.abs(ys[:, None] - ys[None, :]) <= 1) & (np.abs(xs[:, None] - xs[None, :]) <= 1)
    np.fill_diagonal(near, False)
    return len(starts) > 1 and bool(near.any(axis=1).all())


def _start_groups(starts, nx: int, n_cells: int) -> list[tuple[int, ...]]:
    """The whole team, then groups of robots that start near each other (each robot with its
    nearest few), the most crowded first: the disc around a group holding fewer cells than its
    robots' shares is where some of them may be unable to get out."""
    n = len(starts)
    xy = np.stack([starts % nx, starts // nx], axis=1).astype(float)
    share = n_cells / n
    crowd: dict[tuple[int, ...], float] = {}
    for r in range(n):
        d2 = ((xy - xy[r]) ** 2).sum(axis=1)
        order = np.lexsort((np.arange(n), d2))
        for j in range(2, min(n, NECK_GROUP + 1)):
            group = tuple(sorted(int(i) for i in order[:j]))
            value = math.pi * float(d2[order[j - 1]]) / (j * share)
            crowd[group] = min(crowd.get(group, math.inf), value)
    return [tuple(range(n))] + sorted(crowd, key=lambda g: (crowd[g], len(g), g))


def _bottleneck_bound(usable, moves, nx, dx, dy, starts, targets, total, equal, is_start):
    """(spread bound, (D, cells within D, robots that can get further, the group's robots)) of
    fact 4 in the module docstring, for the whole team and for groups of robots that start near
    each other, at the distances D whose ring of cells is narrow, and for a docked team also
    where its ways out drop (:func:`_first_drops`).

    Within D moves of the group's starts, a robot of the group whose region reaches further holds
    at least D cells there (one at each distance 0 .. D - 1 on its way out), and the other robots'
    starts there are theirs; the robots that stay share what is left."""
    n = len(starts)
    best = (-math.inf, None)
    if n < 2:
        return best
    all_moves = np.arange(8, dtype=np.int64)
    opposite = OPPOSITE.astype(np.int64)
    work = 0
    biggest = max(targets)
    docked = side_by_side(starts, nx)
    for group in _start_groups(starts, nx, total):
        if work > NECK_WORK:
            break
        size = len(group)
        mine = np.asarray(group, dtype=np.int64)
        sources = starts[mine]
        others = np.ones(n, dtype=np.bool_)
        others[mine] = False
        low_targets = sorted(targets[i] for i in group)

        # the ball need only reach as far as the group's shares (a larger one bounds nothing)
        limit = int(math.ceil(size * biggest + 1))
        dist = kernels.bfs_hops_within(moves, nx, dx, dy, sources, usable, limit)
        reach = usable & np.isfinite(dist)
        work += int(np.count_nonzero(reach)) + usable.size // 16
        ring = np.bincount(dist[reach].astype(np.int64))
        within = np.cumsum(ring)
        others_at = dist[starts[others]]
        others_at = others_at[np.isfinite(others_at)].astype(np.int64)
        others_within = np.cumsum(np.bincount(others_at, minlength=len(ring))[: len(ring)])
        # the narrow rings, narrowest first: for the team, fewer than 4 cells per robot (a cut
        # inside the ball is narrower still) and the powers of two; for a smaller group, fewer than
        # 2 cells per robot (its balls are many, and on open ground wide)
        if size == n:
            wanted = {d for d in range(2, len(ring)) if ring[d] < 4 * size} | {
                2**i for i in range(1, 30) if 2**i < len(ring)
            }
        else:
            wanted = {d for d in range(2, len(ring)) if ring[d] < 2 * size}
        candidates = sorted((int(ring[d]), d) for d in wanted)
        tries = 0
        for _width, d in candidates:
            inside = int(within[d - 1] - others_within[d - 1])
            # someone owns the cells beyond the ball: for the whole team, one robot at least leaves
            least = 1 if size == n and within[d - 1] < total else 0
            if _neck_value(inside, least, d, low_targets, n, total, equal, least) <= max(best[0], 1.0) + 1e-9:
                continue  # even if no more robots got out the ball would not bound anything
            tries += 1
            work += size * int(within[d])
            if tries > (NECK_TRIES if size == n else NECK_GROUP_TRIES) or work > NECK_WORK:
                break
            # every way out crosses the ring at distance d: the flow need only look inside the ball
            ball = reach & (dist <= d)
            goal = reach & (dist == d)
            out = _ways_out(moves, nx, dx, dy, all_moves, opposite, ball, is_start, sources, goal)
            if out < size:
                value = _neck_value(inside, out, d, low_targets, n, total, equal, least)
                if value > best[0] + 1e-9:
                    best = (value, (d, inside, out, group))
        if size == n and docked:
            # a dock's way out may be blocked further out than any narrow ring, behind cells the
            # robots' own ways fill (a dock among obstacles): search for where the ways out drop
            # (robots spread over the map seldom share a bottleneck: they are not searched)
            best = _first_drops(moves, nx, dx, dy, all_moves, opposite, reach, dist, within, is_start, sources,
                                group, low_targets, n, total, equal, best)  # fmt: skip
    return best


def _first_drops(moves, nx, dx, dy, steps, opposite, reach, dist, within, is_start, sources, group, low_targets,
                 n, total, equal, best):  # fmt: skip
    """Fact 4 for the whole team at the distances D where the number of ways out first falls below
    each count. The ways out never grow with D (a way to the cells D + 1 moves from the starts
    passes those D moves away), so each such D is found by doubling D, then bisecting; only
    distances whose bound could beat ``best`` are searched (the robots that stay share more cells
    as D grows), within DROP_WORK per robot. Returns ``best`` as :func:`_bottleneck_bound` keeps it."""
    size = len(group)
    far = np.arange(2, len(within))  # the distances D
    inside_at = within[far - 1]
    least_at = (inside_at < total).astype(np.int64)  # someone owns the cells beyond the ball
    cache: dict[int, int] = {}
    work = 0

    def ways(d: int) -> int:
        # the flow costs the ball's bounding box (a maze's ball is long and thin)
        nonlocal work
        if d not in cache:
            ball = reach & (dist <= d)
            box = _ball_box(ball, nx)
            work += size * (box[1] - box[0]) * (box[3] - box[2])
            cache[d] = _ways_out(
                moves, nx, dx, dy, steps, opposite, ball, is_start, sources, reach & (dist == d), box
            )
        return cache[d]

    m = size - 1
    while m >= 0 and len(far):
        # the farthest D at which m ways out would still bound more than the best so far
        could = (
            _neck_value(inside_at, m, far, low_targets, n, total, equal, least_at) > max(best[0], 1.0) + 1e-9
        )
        if not could.any():
            m -= 1  # (fewer ways out bound more)
            continue
        last = int(far[np.flatnonzero(could)[-1]])
        lo, hi = 2, 2
        while True:  # double D until at most m ways are left (or no bound could come of it)
            if work > DROP_WORK * size:
                return best
            if ways(hi) <= m or hi == last:
                break
            lo, hi = hi + 1, min(2 * hi, last)
        if ways(hi) > m:
            m -= 1  # m ways out do not bound anything: fewer might, further out
            continue
        while lo < hi:  # then bisect: ways(hi) <= m < ways(lo - 1)
            mid = (lo + hi) // 2
            if work > DROP_WORK * size:
                return best
            if ways(mid) <= m:
                hi = mid
            else:
                lo = mid + 1
        out = ways(hi)
        inside = int(within[hi - 1])
        value = _neck_value(inside, out, hi, low_targets, n, total, equal, int(inside < total))
        if value > best[0] + 1e-9:
            best = (value, (hi, inside, out, group))
        m = out - 1
    return best


#: Fact 6 looks at cuts of at most this many cells (and fewer than the robots): a corridor two
#: or three cells wide, a double door.
NARROW_CAP = 4
#: ... from at most this many far cells (the dead ends furthest from every start first), ...
NARROW_SEEDS = 8
#: ... while the searches have made fewer passes over the map than this (a flow that finds c
#: paths makes c + 1 breadth-first searches; a part's ways in, one more).
NARROW_PASSES = 24


def _narrow_bound(usable, moves, nx, dx, dy, starts, targets, total, equal, is_start, devs, hops):
    """(spread bound, (part cells, cut cells, [(robot, cells on its way in)] of the robots that
    may come in)) of fact 6 in the module docstring: a part of the map that holds no start and
    lies behind a cut of c cells can be covered by at most c robots (each owns a cell of the cut),
    and each of them also holds its way in from its start; the other robots share what is left.
    ``devs`` (fact 1's largest and smallest deviation bounds) combine with it; ``hops`` are fact
    2's moves from the nearest start (every usable cell is reached)."""
    n = len(starts)
    best = (-math.inf, None)
    cap = min(n - 1, NARROW_CAP)
    if cap < 2:
        return best  # (a cut of one cell is fact 2)
    # dead ends of the distance: no neighbour further from the starts; the furthest first
    cells = np.flatnonzero(usable & ~is_start)
    further = np.zeros(len(cells), dtype=np.bool_)
    for k in range(8):
        has = ((moves[cells] >> k) & 1).astype(np.bool_)
        beside = np.where(has, cells + int(dy[k]) * nx + int(dx[k]), cells)
        further |= has & (~usable[beside] | (hops[beside] > hops[cells]))
    ends = cells[~further]
    ends = [int(v) for v in ends[np.lexsort((ends, -hops[ends]))]]
    opposite = OPPOSITE.astype(np.int64)
    covered = np.zeros(usable.size, dtype=np.bool_)
    seen = np.zeros(2 * usable.size, dtype=np.bool_)
    work = 0
    tries = 0
    for x in ends:
        if covered[x]:
            continue
        if tries >= NARROW_SEEDS or work > NARROW_PASSES * total:
            break
        tries += 1
        goal = np.zeros(usable.size, dtype=np.bool_)
        goal[x] = True
        # the parts around x behind ever wider cuts: each time the part and its cut become the goal
        while work <= NARROW_PASSES * total:
            c = int(_narrow_part(moves, nx, dx, dy, opposite, usable, is_start, goal, cap, seen))
            work += (c + 1) * total
            if c == 0 or c > cap:
                break
            part = usable & ~is_start & ~seen[0::2]
            cut = usable & seen[0::2] & ~seen[1::2]
            covered |= part
            goal = part | cut
            work += total
            found = _narrow_value(moves, nx, dx, dy, usable, starts, is_start, part, cut, c, targets, total,
                                  equal, devs)  # fmt: skip
            if found[0] > best[0] + 1e-9:
                best = found
    return best


def _narrow_value(moves, nx, dx, dy, usable, starts, is_start, part, cut, c, targets, total, equal, devs):
    """Fact 6 for one part and its cut of c cells: (spread bound, (part cells, cut cells, the c
    robots with the shortest ways in and their ways' cells))."""
    n = len(starts)
    size = int(np.count_nonzero(part))
    # each robot's way in: its start, its fewest moves to a cell of the cut outside the part and
    # past no other start, that cell
    d = kernels.bfs_hops(moves, nx, dx, dy, np.flatnonzero(cut).astype(np.int64), usable & ~part & ~is_start)
    ways = []
    for r, s in enumerate(starts):
        m = int(moves[s])
        near = [d[s + int(dy[k]) * nx + int(dx[k])] for k in range(8) if (m >> k) & 1]
        near = [h for h in near if np.isfinite(h)]
        if near:
            ways.append((int(min(near)) + 2, r))
    ways.sort()
    if not ways:
        return -math.inf, None
    hi_dev, lo_dev = devs
    high = sorted(targets, reverse=True)
    value = math.inf
    for j in range(1, min(c, len(ways)) + 1):
        # j robots come in: they hold the part and their ways in (at least the j shortest); the
        # n - j others share at most the rest
        held = size + sum(w for w, _r in ways[:j])
        if equal:
            top = math.ceil(held / j - 1e-9) - targets[0]
            bottom = math.floor((total - held) / (n - j) + 1e-9) - targets[0]
        else:
            top = (held - sum(high[:j])) / j
            bottom = (sum(high[:j]) - held) / (n - j)
        value = min(value, max(top, hi_dev) - min(bottom, lo_dev))
    return value, (size, [int(v) for v in np.flatnonzero(cut)], [(r, w) for w, r in ways[:c]])


def _neck_value(inside, out: int, d, low_targets: list[float], n: int, total: int, equal: bool, least):
    """Fact 4's bound when ``inside`` cells lie within d - 1 moves of a group's starts (the other
    robots' starts aside) and at least ``least``, at most ``out`` of its robots get further: the
    least over how many do. ``low_targets``: the group's targets, smallest first. ``inside``,
    ``d`` and ``least`` may be numpy arrays (one bound per distance; numpy's floor and ceil
    round as math's do); numbers take math's quicker path."""
    numbers = (
        not isinstance(inside, np.ndarray)
        and not isinstance(d, np.ndarray)
        and not isinstance(least, np.ndarray)
    )
    if numbers:
        floor, ceil, larger, smaller = math.floor, math.ceil, max, min
        value = math.inf
    else:
        floor, ceil, larger, smaller = np.floor, np.ceil, np.maximum, np.minimum
        inside, d, least = np.asarray(inside, dtype=float), np.asarray(d, dtype=float), np.asarray(least)
        value = np.full(np.broadcast(inside, d, least).shape, np.inf)
    size = len(low_targets)
    for leaving in range(0, min(out, size - 1) + 1):
        stay = size - leaving
        room = inside - leaving * d  # each robot that leaves holds d cells of the ball
        # the robots that stay share at most `room` cells, the n - stay others the rest at least
        if equal:
            q = floor(room / stay + 1e-9)  # the smallest staying region holds at most q
            v = ceil((total - q) / (n - 1) - 1e-9) - q
            if stay < n:
                v = larger(v, ceil((total - room) / (n - stay) - 1e-9) - q)
        else:
            short = (sum(low_targets[:stay]) - room) / stay  # their mean shortfall, at least
            v = short * n / (n - 1)
            if stay < n:
                v = larger(v, short * n / (n - stay))
        if numbers:
            value = smaller(value, v) if leaving >= least else value
        else:
            value = np.where(leaving >= least, smaller(value, v), value)
    return value


def _ways_out(moves, nx, dx, dy, steps, opposite, ball, is_start, sources, goal, box=None) -> int:
    """The number of vertex-disjoint paths from the sources to the goal cells inside the ball
    (lanes.py's flow), run on the ball's bounding box with a margin of one cell (``box``, from
    :func:`_ball_box` when not given), so that a small ball on a large map costs its own size."""
    from covcli.divide.lanes import _lanes

    ny = ball.size // nx
    y0, y1, x0, x1 = _ball_box(ball, nx) if box is None else box
    width = x1 - x0

    def crop(a):
        return np.ascontiguousarray(a.reshape(ny, nx)[y0:y1, x0:x1]).ravel()

    local = (sources // nx - y0) * width + (sources % nx - x0)
    _nxt, out = _lanes(
        crop(moves), width, dx, dy, steps, opposite, crop(ball), crop(is_start), local, crop(goal)
    )
    return int(out)


def _ball_box(ball, nx: int) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1): the rows and columns of the ball's cells, and one more on each side."""
    ny = ball.size // nx
    ys, xs = np.divmod(np.flatnonzero(ball), nx)
    return (
        max(int(ys.min()) - 1, 0),
        min(int(ys.max()) + 2, ny),
        max(int(xs.min()) - 1, 0),
        min(int(xs.max()) + 2, nx),
    )


def _robots_in_part(usable, moves, nx, dx, dy, starts, v, without, member) -> list[int]:
    """The robots whose starts lie in the part that holds cell ``member`` once cell v (and robot
    ``without``'s start, when that is not -1) is taken away."""
    open_cells = usable.copy()
    open_cells[v] = False
    if without >= 0:
        open_cells[starts[without]] = False
    label, _count = _label(moves, nx, dx, dy, open_cells)
    return [r for r, s in enumerate(starts) if r != without and label[s] >= 0 and label[s] == label[member]]


#: The bound repeats the cut search once per robot (without its start) while robots x cells stays
#: below this (a few tenths of a second here).
PIECE_WORK = 20_000_000


def _pieces_bound(pv, pcells, pstarts, ptarget, pocket, is_start, total, targets, equal, owner_may_enter,
                  paths=None):  # fmt: skip
    """(spread bound, cut cell, robots, cells, index of the piece, whether the entrant's path
    decided, that path's cells, the most cells the robots that stay hold when that decided, else
    0) of the best piece constraint. For a cut cell v and a part P of
    the map without v that holds m of the n starts:

    - if v's owner is not one of those m robots, they stay inside P (their sizes sum to at most
      |P|); and the owner's region holds a path from its start to v outside P, at least d_out
      cells besides v (d_out: the fewest moves from an outside start to v). Only the owner
      can join the m robots in P, so together those m + 1 cover P, v and that path: at least
      |P| + 1 + d_out cells, and the n - m - 1 others share what is left;
    - if it is, they cover P, v and the start-free parts cut off by v (at least
      |P| + 1 + pocket(v)), and the other m - 1 stay in P, without the owner's way from its start
      to v (at least d_in cells of P, the fewest moves from a start in P to v): they share at
      most |P| - d_in cells, and the owner and the n - m robots outside the rest.

    ``paths`` = (members, hops): which robots start in each piece, and every robot's fewest moves
    to each piece's cut cell (past no other start; inf where it cannot get there); without it
    d_in = 1 and the entrant's path is not counted. ``owner_may_enter`` is False when a robot
    outside (whose start was taken away) can also cover cells of P, which voids the lower sums."""
    n = len(targets)
    best = (-math.inf, -1, 0, 0, -1, False, 0, 0)
    f_max = max(targets)
    t_arr = np.asarray(targets, dtype=float)
    for i in range(len(pv)):
        v, size, m, big_f = int(pv[i]), int(pcells[i]), int(pstarts[i]), float(ptarget[i])
        if m >= n or m < 1:
            continue
        h = int(pocket[v])
        d_in, d_out, out_dev = 1, math.inf, math.inf
        owner_in, owner_out = True, True  # can v's owner be one of P's robots / one from outside?
        if paths is not None and owner_may_enter:
            inside, hops = paths[0][i], paths[1][i]
            h_in, h_out = hops[inside], hops[~inside]
            owner_in, owner_out = bool(np.isfinite(h_in).any()), bool(np.isfinite(h_out).any())
            if not (owner_in or owner_out):  # (never: every usable cell is some robot's to reach)
                owner_in = owner_out = True
            if owner_in:
                d_in = max(1, int(h_in.min()))  # a start in P is not v: at least one move
            if owner_out and n - m - 1 >= 1:
                d_out = float(h_out.min())
                out_dev = float((h_out - t_arr[~inside]).min())
        entrant = -math.inf
        if equal:
            confined = math.ceil((total - size) / (n - m) - 1e-9) - math.floor(size / m + 1e-9)
            if math.isfinite(d_out) and total - size - 1 - d_out >= 0:
                entrant = math.ceil((size + 1 + d_out) / (m + 1) - 1e-9) - math.floor(
                    (total - size - 1 - d_out) / (n - m - 1) + 1e-9
                )
            if m >= 2 and size >= m:
                # the m - 1 others share at most |P| - d_in cells; the smallest of them holds at
                # most q, and the n - m + 1 robots left (the owner among them) the rest at least
                q = math.floor((size - d_in) / (m - 1) + 1e-9)
                stayers = math.ceil((total - size + d_in) / (n - m + 1) - 1e-9) - q
                all_but_one = max(math.ceil((total - q) / (n - 1) - 1e-9) - q, stayers)
            else:
                all_but_one = stayers = -math.inf
            if owner_may_enter and total - size - 1 - h >= 0:
                covering = math.ceil((size + 1 + h) / m - 1e-9) - math.floor(
                    (total - size - 1 - h) / (n - m) + 1e-9
                )
            else:
                covering = -math.inf
        else:
            confined = (big_f - size) * (1.0 / m + 1.0 / (n - m))
            if math.isfinite(out_dev):
                # deviations of P's robots and the owner r sum to at least |P| + 1 + d_r - targets
                entrant = (size + 1 + out_dev - big_f) * (1.0 / (m + 1) + 1.0 / (n - m - 1))
            if m >= 2:
                # x: the mean shortfall of the m - 1 robots that stay in P, at least; their
                # deviations sum to -(m - 1) x or less, the n - m + 1 others' to (m - 1) x or more
                x = (big_f - f_max - size + d_in) / (m - 1)
                stayers = x * n / (n - m + 1)
                all_but_one = max(x * n / (n - 1), stayers)
            else:
                all_but_one = stayers = -math.inf
            covering = (size + 1 + h - big_f) * (1.0 / m + 1.0 / (n - m)) if owner_may_enter else -math.inf
        outside = max(confined, entrant)
        within = max(covering, all_but_one)
        # when v is a start its robot owns it and is not one of P's: P's robots stay in P
        if is_start[v] or not owner_in:
            value = outside
        elif not owner_out:
            value = within
        else:
            value = min(outside, within)
        if value > best[0] + 1e-9:
            # when the robots that stay in P decided the bound: the most cells they hold
            within_counts = owner_in and not is_start[v] and value >= within - 1e-9
            stay = size - d_in if within_counts and stayers >= max(covering, all_but_one) - 1e-9 else 0
            best = (value, v, m, size, i, entrant > confined + 1e-9 and value >= entrant - 1e-9,
                    int(d_out) if math.isfinite(d_out) else 0, stay)  # fmt: skip
    return best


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


def _piece_members(pv, pcell, n_subtree, disc, sub, comp_root, starts) -> np.ndarray:
    """Which robots start in each piece of :func:`_cut_pieces` (pieces x robots, bool). A
    subtree piece holds the starts discovered within its subtree; the parent side of a cut cell
    v holds the starts of v's component other than v's own and those of v's subtree pieces (v's
    other separated subtrees hold no start)."""
    pv = np.asarray(pv, dtype=np.int64)
    pcell = np.asarray(pcell, dtype=np.int64)
    starts = np.asarray(starts, dtype=np.int64)
    ds = disc[starts]
    lo = disc[pcell[:n_subtree]]
    members = np.zeros((len(pv), len(starts)), dtype=np.bool_)
    hi = lo + sub[pcell[:n_subtree]]
    members[:n_subtree] = (ds[None, :] >= lo[:, None]) & (ds[None, :] < hi[:, None])
    if n_subtree < len(pv):
        taken: dict[int, np.ndarray] = {}
        for i in range(n_subtree):
            v = int(pv[i])
            taken[v] = taken[v] | members[i] if v in taken else members[i].copy()
        none = np.zeros(len(starts), dtype=np.bool_)
        for i in range(n_subtree, len(pv)):
            v = int(pv[i])
            members[i] = (comp_root[starts] == comp_root[v]) & (starts != v) & ~taken.get(v, none)
    return members


def _hops_at(moves, nx, dx, dy, usable, starts, is_start, cells) -> np.ndarray:
    """(cells x robots): each robot's fewest moves from its start to each of ``cells``, past no
    other robot's start (inf where it cannot get there)."""
    cells = np.asarray(cells, dtype=np.int64)
    out = np.empty((len(cells), len(starts)))
    passable = usable & ~is_start
    for r, s in enumerate(starts):
        passable[s] = True
        out[:, r] = kernels.bfs_hops(moves, nx, dx, dy, np.array([s], dtype=np.int64), passable)[cells]
        passable[s] = False
    return out


def _hops_from(moves, nx, dx, dy, usable, starts) -> np.ndarray:
    d = kernels.bfs_hops(moves, nx, dx, dy, np.asarray(starts, dtype=np.int64), usable)
    return np.where(np.isfinite(d), d, 0).astype(np.int64)
