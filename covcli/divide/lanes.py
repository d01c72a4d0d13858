"""Lanes: a starting division for robots that start side by side (covcli's step).

A Voronoi division of robots in a row gives the inner ones a strip each, cut short by the first
obstacle; region growing from the starts does the same. What such a team needs is a way out for
every robot: its own lane from the dock to a part of the map nobody else needs to cross.

1. **Territories**: k cells spread over the free space by farthest-point sampling (each the cell
   furthest, in moves, from the starts and the cells chosen before). The portfolio also tries
   ``centred`` territories: those cells moved by a few rounds of Lloyd's method to the centres
   of k regions of about equal size, so each robot grows into a region of about its share
   instead of into a corner (on den520d with a dock of 8 robots that is the difference between
   89 cells apart and fair).
2. **Lanes**: paths from the starts to the territory cells that share no cell, use moves along
   the axes only (so no crossing diagonal can cut one) and pass no other robot's start, as many
   as the map allows (a narrow door lets few through) and with the fewest moves in all: a
   minimum-cost flow (successive shortest paths with potentials) in which every cell carries at
   most one lane. The flow decides which robot gets which territory.
3. **Growth** from the lanes: as in covcli.divide.growth, the robot furthest below its target
   takes the next cell, here the free cell next to its region that is nearest its territory
   cell, so each robot fills the space around the end of its lane.

Used as one of the starting divisions of covcli.divide.portfolio; the balance does the rest.
"""

from __future__ import annotations

import numpy as np

from covcli._arrays import unique
from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.divide import kernels
from covcli.divide.balance import _creates_crossing, join_strays
from covcli.divide.growth import _pop, _push, empty_heaps
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, OPPOSITE

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_AXES = np.flatnonzero(~DIAGONAL).astype(np.int64)
_OPP = OPPOSITE.astype(np.int64)

#: Lanes are tried while robots x cells stays below this (each lane is one shortest-path search).
LANE_WORK = 12_000_000
#: Rounds of Lloyd's method that move the territory cells to the centres of their regions.
CENTRE_ROUNDS = 6


def territory_cells(usable, moves, nx, starts, k: int) -> np.ndarray:
    """k cells spread over the usable cells: each the furthest (in moves) from the starts and the
    cells chosen before it."""
    dist = kernels.bfs_hops(moves, nx, _DX, _DY, np.asarray(starts, dtype=np.int64), usable)
    chosen = []
    for _ in range(k):
        d = np.where(usable & np.isfinite(dist), dist, -1.0)
        v = int(np.argmax(d))
        if d[v] <= 0:
            break
        chosen.append(v)
        dist = np.minimum(dist, kernels.bfs_hops(moves, nx, _DX, _DY, np.array([v], dtype=np.int64), usable))
    return np.asarray(chosen, dtype=np.int64)


@kernel
def _nearest_source(moves, nx, dx, dy, sources, usable):
    """Breadth-first labels: each usable cell the index of the source it is fewest moves from
    (ties: the source whose wave got there first), -1 where none reaches."""
    n = moves.shape[0]
    label = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for i in range(sources.shape[0]):
        s = sources[i]
        if usable[s] and label[s] < 0:
            label[s] = i
            queue[tail] = s
            tail += 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        m = moves[v]
        x = v % nx
        y = v // nx
        for k in range(8):
            if (m >> k) & 1:
                t = (y + dy[k]) * nx + (x + dx[k])
                if usable[t] and label[t] < 0:
                    label[t] = label[v]
                    queue[tail] = t
                    tail += 1
    return label


@kernel
def _edge_cells(moves, nx, dx, dy, axes, label, usable):
    """Usable cells next to another label, an obstacle or the map's edge (a move along an axis
    missing or leading elsewhere)."""
    n = moves.shape[0]
    edge = np.zeros(n, dtype=np.bool_)
    for v in range(n):
        if not usable[v]:
            continue
        m = moves[v]
        x = v % nx
        y = v // nx
        for k in axes:
            if not (m >> k) & 1:
                edge[v] = True
                break
            t = (y + dy[k]) * nx + (x + dx[k])
            if not usable[t] or label[t] != label[v]:
                edge[v] = True
                break
    return edge


def centred_territories(usable, moves, nx, starts, k: int, rounds: int = CENTRE_ROUNDS) -> np.ndarray:
    """k territory cells that are the centres of k regions of about equal size: farthest-point
    cells (territory_cells), then ``rounds`` of Lloyd's method on the moves: each cell to the
    nearest territory, then each territory to the cell of its region furthest from the region's
    edge (its border with other regions and with obstacles)."""
    cells = territory_cells(usable, moves, nx, starts, k)
    if len(cells) < k:
        return cells
    for _ in range(rounds):
        label = _nearest_source(moves, nx, _DX, _DY, cells, usable)
        edge = _edge_cells(moves, nx, _DX, _DY, _AXES, label, usable)
        depth = kernels.bfs_hops(moves, nx, _DX, _DY, np.flatnonzero(edge), usable)
        depth = np.where(usable & np.isfinite(depth), depth, -1.0)
        moved = cells.copy()
        for i in range(k):
            members = np.flatnonzero(label == i)
            if members.size:
                moved[i] = members[np.argmax(depth[members])]  # ties: the lowest cell index
        if np.array_equal(moved, cells) or len(unique(moved)) < k:
            break
        cells = moved
    return cells


@kernel
def _lanes(moves, nx, dx, dy, axes, opp, usable, is_start, starts, is_goal):
    """Vertex-disjoint paths along the axes from every start to distinct goal cells with the
    fewest moves in all (successive shortest paths with Johnson potentials on the cells split in
    an 'in' and an 'out' node). Returns (next cell of every lane cell, -1 elsewhere; number of
    lanes found)."""
    n = moves.shape[0]
    n_nodes = 2 * n + 2
    src_node = 2 * n
    sink_node = 2 * n + 1
    node_used = np.zeros(n, dtype=np.bool_)  # one lane passes through the cell (in -> out)
    step_used = np.zeros(n, dtype=np.uint8)  # bit k: a lane goes from the cell by move k
    start_used = np.zeros(n, dtype=np.bool_)
    goal_used = np.zeros(n, dtype=np.bool_)
    pot = np.zeros(n_nodes)
    dist = np.empty(n_nodes)
    prev = np.empty(n_nodes, dtype=np.int64)
    done = np.empty(n_nodes, dtype=np.bool_)
    cap = 16 * n + 16
    hd = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    found = 0
    for _lane in range(starts.shape[0]):
        dist[:] = np.inf
        done[:] = False
        prev[:] = -1
        dist[src_node] = 0.0
        size = heap_push(hd, hv, 0, 0.0, src_node)
        while size > 0:
            d, x, size = heap_pop(hd, hv, size)
            if done[x]:
                continue
            done[x] = True
            if x == sink_node:
                continue
            if x == src_node:
                for i in range(starts.shape[0]):
                    s = starts[i]
                    if not start_used[s]:
                        y = 2 * s + 1
                        nd = d + pot[x] - pot[y]
                        if nd < dist[y]:
                            dist[y] = nd
                            prev[y] = x
                            size = heap_push(hd, hv, size, nd, y)
                continue
            v = x // 2
            vx = v % nx
            vy = v // nx
            if x % 2 == 0:  # v's in node: on to v's out node, or back along a used step into v
                if not node_used[v]:
                    y = 2 * v + 1
                    nd = d + pot[x] - pot[y]
                    if nd < dist[y]:
                        dist[y] = nd
                        prev[y] = x
                        size = heap_push(hd, hv, size, nd, y)
                for a in range(axes.shape[0]):
                    k = axes[a]
                    if (moves[v] >> k) & 1:
                        u = (vy + dy[k]) * nx + (vx + dx[k])
                        if (step_used[u] >> opp[k]) & 1:  # a lane goes u -> v: undo it
                            y = 2 * u + 1
                            nd = d - 1.0 + pot[x] - pot[y]
                            if nd < dist[y]:
                                dist[y] = nd
                                prev[y] = x
                                size = heap_push(hd, hv, size, nd, y)
            else:  # v's out node: a step to a neighbour's in node, back to v's in node, or the sink
                if is_goal[v] and not goal_used[v]:
                    y = sink_node
                    nd = d + pot[x] - pot[y]
                    if nd < dist[y]:
                        dist[y] = nd
                        prev[y] = x
                        size = heap_push(hd, hv, size, nd, y)
                if node_used[v] and not is_start[v]:
                    y = 2 * v
                    nd = d + pot[x] - pot[y]
                    if nd < dist[y]:
                        dist[y] = nd
                        prev[y] = x
                        size = heap_push(hd, hv, size, nd, y)
                for a in range(axes.shape[0]):
                    k = axes[a]
                    if (moves[v] >> k) & 1:
                        w = (vy + dy[k]) * nx + (vx + dx[k])
                        if not usable[w] or is_start[w] or (step_used[v] >> k) & 1:
                            continue
                        y = 2 * w
                        nd = d + 1.0 + pot[x] - pot[y]
                        if nd < dist[y]:
                            dist[y] = nd
                            prev[y] = x
                            size = heap_push(hd, hv, size, nd, y)
        if not done[sink_node]:
            break
        for x in range(n_nodes):  # nodes not reached stay out of reach: their potential does not matter
            if done[x]:
                pot[x] += dist[x]
        # augment along the path from the sink back to the source
        y = sink_node
        while y != src_node:
            x = prev[y]
            if x == src_node:
                start_used[y // 2] = True
            elif y == sink_node:
                goal_used[x // 2] = True
            elif x // 2 == y // 2:  # in -> out (use the cell) or out -> in (free it)
                node_used[x // 2] = x % 2 == 0
            elif x % 2 == 1:  # out(v) -> in(w): a step v -> w
                v = x // 2
                w = y // 2
                for a in range(axes.shape[0]):
                    k = axes[a]
                    if (v // nx + dy[k]) * nx + (v % nx + dx[k]) == w:
                        step_used[v] |= np.uint8(1 << k)
            else:  # in(v) -> out(u): undo the step u -> v
                v = x // 2
                u = y // 2
                for a in range(axes.shape[0]):
                    k = axes[a]
                    if (u // nx + dy[k]) * nx + (u % nx + dx[k]) == v:
                        step_used[u] &= np.uint8(~(1 << k) & 0xFF)
            y = x
        found += 1
    nxt = np.full(n, -1, dtype=np.int64)
    for v in range(n):
        if step_used[v]:
            for a in range(axes.shape[0]):
                k = axes[a]
                if (step_used[v] >> k) & 1:
                    nxt[v] = (v // nx + dy[k]) * nx + (v % nx + dx[k])
    return nxt, found


@kernel
def _grow_from(assign, moves, nx, dx, dy, cross, usable, targets, key, keys, cells, sizes):
    """Balanced growth (covcli.divide.growth) from the regions already in ``assign``."""
    n = moves.shape[0]
    n_robots = targets.shape[0]
    count = np.zeros(n_robots)
    for v in range(n):
        r = assign[v]
        if r >= 0:
            count[r] += 1.0
    for v in range(n):
        r = assign[v]
        if r < 0:
            continue
        m = moves[v]
        for k in range(8):
            if (m >> k) & 1:
                t = (v // nx + dy[k]) * nx + (v % nx + dx[k])
                if usable[t] and assign[t] < 0:
                    keys, cells = _push(keys, cells, sizes, r, key[r, t], t)
    while True:
        r = -1
        best = np.inf
        for i in range(n_robots):
            if sizes[i] > 0 and count[i] - targets[i] < best:
                best = count[i] - targets[i]
                r = i
        if r < 0:
            break
        x = _pop(keys, cells, sizes, r)
        if assign[x] >= 0 or _creates_crossing(assign, moves, nx, dx, dy, cross, x, r):
            continue
        assign[x] = r
        count[r] += 1.0
        m = moves[x]
        for k in range(8):
            if (m >> k) & 1:
                t = (x // nx + dy[k]) * nx + (x % nx + dx[k])
                if usable[t] and assign[t] < 0:
                    keys, cells = _push(keys, cells, sizes, r, key[r, t], t)
    return assign


def lane_division(usable, moves, nx, starts, targets, centred=False) -> np.ndarray | None:
    """The division of the module docstring (flat robot index per cell, -1 where not usable), or
    None when no robot can get a lane. Where doors are too narrow for a lane per robot, the flow's
    maximum number of lanes is laid and the other robots grow from their start cells."""
    usable = np.ascontiguousarray(usable, dtype=np.bool_)
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    starts = np.asarray(starts, dtype=np.int64)
    n_robots = len(starts)
    if n_robots < 2 or n_robots * int(usable.sum()) > LANE_WORK:
        return None
    goals = (centred_territories if centred else territory_cells)(usable, moves, nx, starts, n_robots)
    if len(goals) < n_robots:
        return None
    is_start = np.zeros(usable.size, dtype=np.bool_)
    is_start[starts] = True
    is_goal = np.zeros(usable.size, dtype=np.bool_)
    is_goal[goals] = True
    nxt, found = _lanes(moves, nx, _DX, _DY, _AXES, _OPP, usable, is_start, starts, is_goal)
    if found == 0:
        return None  # (fewer lanes than robots: narrow doors; the others grow from their starts)
    assign = np.full(usable.size, -1, dtype=np.int64)
    ends = np.empty(n_robots, dtype=np.int64)
    for r, s in enumerate(starts):
        v = int(s)
        assign[v] = r
        while nxt[v] >= 0:
            v = int(nxt[v])
            assign[v] = r
        ends[r] = v
    # grow each robot around the end of its lane: the key is the distance from there
    key = np.empty((n_robots, usable.size))
    for r in range(n_robots):
        d = kernels.bfs_hops(moves, nx, _DX, _DY, np.array([ends[r]], dtype=np.int64), usable)
        key[r] = np.where(np.isfinite(d), d, 1e12)
    keys, cells, sizes = empty_heaps(n_robots)
    a = _grow_from(assign, moves, nx, _DX, _DY, kernels._CROSS, usable, np.asarray(targets, dtype=float), key,
                   keys, cells, sizes)  # fmt: skip
    return join_strays(a, moves, nx, starts, usable)
