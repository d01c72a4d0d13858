"""Improving a coverage path: its order of first visits, by 2-opt and Or-opt on exact distances.

What a coverage path costs is fixed by the order in which it first reaches each cell: between two
consecutive first visits it can always take a shortest path through the region (that is what the
greedy planner's dead-end escapes do, less well). So a path is improved by improving that order,
an open travelling-salesman path from the start cell under the region's shortest-path metric
(moves of length 1 and sqrt 2 over the region's own legal moves):

1. :func:`_region_distances` - the exact distance between every two cells of the region
   (Dijkstra from each cell, numba; an N x N float32 matrix, hence :data:`MAX_CELLS`);
2. :func:`_improve_order` - 2-opt (reverse a stretch of the order) and Or-opt (move a run of 1-3
   cells elsewhere, also reversed), trying for each cell only its :data:`NEIGHBOURS` nearest
   cells as new neighbours, first improvement, until no move shortens the order or the work
   bound is spent;
3. :func:`_expand` - consecutive cells joined again by a shortest path (Dijkstra).

:func:`improve_paths` keeps a result only if it is no longer than the greedy path and quicker
for the trajectory stage's robot (length at its speed plus turning at its turn rate), so the
greedy path is never made slower, with or without turning time.
"""

from __future__ import annotations

import math

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY
from covcli.plan.metrics import mission_time

#: Largest region improved (its distance matrix takes 4 N^2 bytes: 100 MB at 5,000 cells).
MAX_CELLS = 5000
#: New neighbours tried per cell in 2-opt and Or-opt.
NEIGHBOURS = 10
#: Passes over the order at most (each pass tries every cell once).
MAX_PASSES = 60
#: Kicks of the iterated local search on the kept order: KICKS, fewer on large regions (at most
#: KICK_WORK / cells), a count and not a time so that the same inputs give the same plan.
KICKS = 200
KICK_WORK = 200_000

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_LEN = np.where(DIAGONAL, math.sqrt(2.0), 1.0)

# The distance matrix is float32. Where its values meet a Python float (eps, a sum) the kernels
# convert them with float(): numba compares and sums them as doubles anyway, and numpy, running the
# same kernel interpreted (covcli._jit), would otherwise round the Python float to float32.


def _region_distances(cells, local, moves, nx, dx, dy, length):
    """dist[i, j]: shortest path length from cells[i] to cells[j] over the moves (inf if none)."""
    return _subset_distances(np.arange(cells.shape[0], dtype=np.int64), cells, local, moves, nx, dx, dy, length,
                             np.inf)  # fmt: skip


@kernel(nogil=True)
def _nearest(dist, k):
    """For each cell the k others nearest to it (ties: lower index), as an (n, k) array."""
    n = dist.shape[0]
    k = min(k, n - 1)
    out = np.empty((n, max(k, 0)), dtype=np.int64)
    for i in range(n):
        bd = np.full(k, np.inf)
        bi = np.full(k, -1, dtype=np.int64)
        for j in range(n):
            if j == i:
                continue
            d = dist[i, j]
            if d < bd[k - 1]:
                p = k - 1
                while p > 0 and bd[p - 1] > d:
                    bd[p] = bd[p - 1]
                    bi[p] = bi[p - 1]
                    p -= 1
                bd[p] = d
                bi[p] = j
        out[i, :] = bi
    return out


@kernel
def _cost(order, dist):
    c = 0.0
    for t in range(order.shape[0] - 1):
        c += float(dist[order[t], order[t + 1]])  # float(): a double sum, compiled or not
    return c


@kernel
def _reverse(order, pos, i, j):
    while i < j:
        a, b = order[i], order[j]
        order[i], order[j] = b, a
        pos[b], pos[a] = i, j
        i += 1
        j -= 1


@kernel
def _two_opt(order, pos, dist, near, eps):
    """One pass of 2-opt moves; returns how many were applied."""
    n = order.shape[0]
    applied = 0
    for i in range(n - 1):
        a = order[i]
        b = order[i + 1]
        dab = dist[a, b]
        for q in range(near.shape[1]):
            c = near[a, q]
            dac = dist[a, c]
            if float(dac) >= float(dab) - eps:  # float(): compared as doubles, compiled or not
                break  # neighbours come nearest first: no later one can help
            j = pos[c]
            if j > i + 1:  # new edges (a, c) and (b, after c): reverse order[i+1 .. j]
                delta = dac - dab
                if j + 1 < n:
                    e = order[j + 1]
                    delta += dist[b, e] - dist[c, e]
                if float(delta) < -eps:
                    _reverse(order, pos, i + 1, j)
                    applied += 1
                    break
            elif j < i and j >= 0:  # new edges (c, a) and (after c, b): reverse order[j+1 .. i]
                f = order[j + 1]
                delta = dac + dist[f, b] - dist[c, f] - dab
                if float(delta) < -eps:
                    _reverse(order, pos, j + 1, i)
                    applied += 1
                    break
    return applied


@kernel
def _or_opt(order, pos, dist, near, eps, scratch):
    """One pass of Or-opt moves (runs of 1-3 cells, never the start); returns how many were applied."""
    n = order.shape[0]
    applied = 0
    for length in range(1, 4):
        i = 1
        while i + length <= n:
            s0 = order[i]
            s1 = order[i + length - 1]
            p = order[i - 1]
            gain = dist[p, s0]
            if i + length < n:
                nxt = order[i + length]
                gain += dist[s1, nxt] - dist[p, nxt]
            best = -eps
            where = -1
            flip = False
            for end in range(2):
                anchor = s0 if end == 0 else s1
                for q in range(near.shape[1]):
                    c = near[anchor, q]
                    t = pos[c]
                    if i - 1 <= t < i + length:  # inside the run, or where it already is
                        continue
                    # insert between order[t] and order[t+1] (or after the last cell); t + 1 is
                    # never in the run, since t != i - 1
                    d_next = order[t + 1] if t + 1 < n else -1
                    for rev in range(2):
                        first = s0 if rev == 0 else s1
                        last = s1 if rev == 0 else s0
                        add = dist[c, first]
                        if d_next >= 0:
                            add += dist[last, d_next] - dist[c, d_next]
                        if float(add - gain) < best:
                            best = float(add - gain)
                            where = t
                            flip = rev == 1
            if where >= 0:
                # rebuild: order without the run, the run inserted after position `where`
                m = 0
                for t in range(n):
                    if i <= t < i + length:
                        continue
                    scratch[m] = order[t]
                    m += 1
                    if t == where:
                        for r in range(length):
                            scratch[m] = order[i + length - 1 - r] if flip else order[i + r]
                            m += 1
                for t in range(n):
                    order[t] = scratch[t]
                    pos[order[t]] = t
                applied += 1
            i += 1
    return applied


@kernel(nogil=True)
def _improve_order(order, dist, near, max_passes):
    """2-opt and Or-opt passes until neither shortens the order; returns (passes, moves applied)."""
    n = order.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for t in range(n):
        pos[order[t]] = t
    scratch = np.empty(n, dtype=np.int64)
    eps = 1e-6
    moves = 0
    passes = 0
    while passes < max_passes:
        passes += 1
        got = _two_opt(order, pos, dist, near, eps) + _or_opt(order, pos, dist, near, eps, scratch)
        moves += got
        if got == 0:
            break
    return passes, moves


@kernel(nogil=True)
def _shortest_path(cells, local, moves, nx, dx, dy, length, a, b):
    """The cells (local indices) of one shortest path from a to b, both included (none when b
    cannot be reached)."""
    n = cells.shape[0]
    best = np.full(n, np.inf)
    prev = np.full(n, -1, dtype=np.int64)
    hd = np.empty(8 * n + 8, dtype=np.float64)
    hv = np.empty(8 * n + 8, dtype=np.int64)
    best[a] = 0.0
    size = heap_push(hd, hv, 0, 0.0, a)
    while size > 0:
        d, i, size = heap_pop(hd, hv, size)
        if i == b:
            break
        if d > best[i]:
            continue
        v = cells[i]
        for k in range(8):
            if (moves[v] >> k) & 1:
                j = local[v + dy[k] * nx + dx[k]]
                if j >= 0 and d + length[k] < best[j] - 1e-12:
                    best[j] = d + length[k]
                    prev[j] = i
                    size = heap_push(hd, hv, size, best[j], j)
    if best[b] == np.inf:
        return np.empty(0, dtype=np.int64)  # b cannot be reached through these cells
    steps = 0
    at = b
    while at != a:
        steps += 1
        at = prev[at]
    out = np.empty(steps + 1, dtype=np.int64)
    at = b
    for t in range(steps, -1, -1):
        out[t] = at
        at = prev[at]
    return out


def _expand(order, cells, local, moves, nx, dist=None):
    """Flat cells of the path that visits ``order`` (local indices) joined by shortest paths
    through ``cells``; ``dist`` (their distances, optional) spares the move test of far pairs."""
    out = [int(cells[order[0]])]
    for a, b in zip(order[:-1], order[1:]):
        near = dist is None or dist[a, b] <= math.sqrt(2.0) + 1e-6
        if near and _is_move(cells[a], cells[b], moves, nx):
            out.append(int(cells[b]))
            continue
        leg = _shortest_path(cells, local, moves, nx, _DX, _DY, _LEN, int(a), int(b))
        if not len(leg):
            raise ValueError(f"no path from cell {int(cells[a])} to cell {int(cells[b])} in the region")
        out.extend(int(cells[v]) for v in leg[1:])
    return np.array(out, dtype=np.int64)


def _is_move(a: int, b: int, moves: np.ndarray, nx: int) -> bool:
    ddx, ddy = b % nx - a % nx, b // nx - a // nx
    for k in range(8):
        if MOVE_DX[k] == ddx and MOVE_DY[k] == ddy:
            return bool((moves[a] >> k) & 1)
    return False


def improve_paths(paths, moves: np.ndarray, nx: int, region: np.ndarray, heading_deg: float,
                  cell_size: float = 1.0, speed: float = 0.1, turn_rate: float = 90.0, kicks: int = KICKS,
                  time_limit: float | None = None):  # fmt: skip
    """(index, path, record): of the improvements of the given paths (greedy candidates over one
    region from one start, the one the report's rule chose first), the quickest for the robot
    (:func:`mission_time`) among those no longer than the first path - or the first path itself
    when none is quicker: never longer, never slower, with or without turning time. ``moves`` are
    the flat allowed moves, ``region`` the flat mask of the robot's cells. Regions above
    :data:`MAX_CELLS` cells have the first path improved a window at a time
    (:func:`_improve_in_windows`; the record says how many windows). ``kicks`` bounds the kicks of
    the iterated local search (fewer on large regions, see :data:`KICK_WORK`; 0 for a quick estimate).
    ``time_limit`` (seconds, optional) ends the improvement once that much time has passed, after
    the first candidate's local search at the least (anytime: the best path so far is kept, and
    the record says ``stopped``); without it the same inputs always give the same path."""
    import time

    from covcli.plan.metrics import path_metrics

    deadline = None if time_limit is None else time.perf_counter() + time_limit

    def out_of_time() -> bool:
        if deadline is not None and time.perf_counter() > deadline:
            record["stopped"] = "time limit"
            return True
        return False

    def measure(p):
        m = path_metrics(p, nx, cell_size, heading_deg)
        return m, mission_time(m, speed, turn_rate)

    paths = [np.ascontiguousarray(p, dtype=np.int64) for p in paths]
    base, base_time = measure(paths[0])
    record = {"method": "2-opt + or-opt", "tried": 0, "from_candidate": 0, "passes": 0, "moves": 0,
              "mission_time_before": base_time, "mission_time_after": base_time,
              "action_cost_before": base["action_cost"], "action_cost_after": base["action_cost"], "kept": False}  # fmt: skip
    best = 0
    cells = np.flatnonzero(region).astype(np.int64)
    if len(cells) < 3:
        record["skipped"] = "region too small"
        return best, paths[best], record
    if len(cells) > MAX_CELLS:
        # too large for one distance matrix: the first candidate, a window of its order at a time
        record["method"] = f"2-opt + or-opt in windows of {WINDOW} cells"

        from covcli.plan.greedy import candidate_stats

        def robot_time(stretch, before):
            lead = [] if before is None else [before]
            cells_ = np.concatenate([lead, stretch]).astype(np.int64)
            # entered from `before`: the turn at the stretch's first cell belongs to it; the move
            # into it (measured from heading 0 here) is the same for both stretches
            _n, _revisits, length, _action, _turns, turning = candidate_stats(
                cells_, int(nx), heading_deg if before is None else 0.0
            )
            return mission_time({"length_m": length * cell_size, "turning_deg": math.degrees(turning)}, speed,
                                turn_rate)  # fmt: skip

        new, stats = _improve_in_windows(paths[0], region, np.ascontiguousarray(moves, dtype=np.uint8), int(nx),
                                         kicks, out_of_time, robot_time)  # fmt: skip
        record.update(tried=1, **stats)
        m, t = measure(new)
        if m["length_m"] <= base["length_m"] + 1e-9 and t < base_time - 1e-9:
            record.update(kept=True, action_cost_after=m["action_cost"], mission_time_after=t)
            return 0, new, record
        return 0, paths[0], record
    local = np.full(region.shape[0], -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    flat_moves = np.ascontiguousarray(moves, dtype=np.uint8)
    dist = _region_distances(cells, local, flat_moves, int(nx), _DX, _DY, _LEN)
    near = _nearest(dist, NEIGHBOURS)
    winner, winner_time, winner_order = paths[0], base_time, None

    def consider(order, index, passes, applied) -> None:
        nonlocal winner, winner_time, winner_order
        new = _expand(order, cells, local, flat_moves, int(nx), dist)
        m, t = measure(new)
        # never longer than the first path (the mission time without turning time), and quicker
        # with the turning time
        if m["length_m"] <= base["length_m"] + 1e-9 and t < winner_time - 1e-9:
            winner, winner_time, winner_order = new, t, order.copy()
            record.update(from_candidate=index, passes=int(passes), moves=int(applied), kept=True,
                          action_cost_after=m["action_cost"], mission_time_after=t)  # fmt: skip

    for index, path in enumerate(paths):
        if index > 0 and out_of_time():
            break
        first = list(dict.fromkeys(int(v) for v in path))  # the order of first visits
        order = local[np.array(first, dtype=np.int64)]
        passes, applied = _improve_order(order, dist, near, MAX_PASSES)
        record["tried"] += 1
        consider(order, index, passes, applied)
    if winner_order is not None:
        # iterated local search from the kept order: a random segment swap, local search again;
        # the kicked order is kept when it is shorter (then judged by the robot's time as above)
        rng = np.random.default_rng(len(cells))
        best, best_cost = winner_order.copy(), _cost(winner_order, dist)
        budget, kicks = kicks, 0
        while kicks < min(budget, KICK_WORK // len(best)) and len(best) >= 8:
            if out_of_time():  # also when the candidates above ran out of it
                break
            kicks += 1
            a, b, c = np.sort(rng.choice(np.arange(1, len(best)), size=3, replace=False))
            trial = np.concatenate([best[:a], best[b:c], best[a:b], best[c:]])
            passes, applied = _improve_order(trial, dist, near, MAX_PASSES)
            cost = _cost(trial, dist)
            if cost < best_cost - 1e-6:
                best, best_cost = trial, cost
                consider(
                    trial, record["from_candidate"], record["passes"] + passes, record["moves"] + applied
                )
        record["kicks"] = kicks
    return int(record["from_candidate"]), winner, record


@kernel(nogil=True)
def _subset_distances(subset, cells, local, moves, nx, dx, dy, length, radius):
    """dist[i, j]: shortest path length from cells[subset[i]] to cells[subset[j]] over the moves
    through ``cells`` when it is at most ``radius``; otherwise a lower bound of it, the larger of
    ``radius`` and the octile distance (each search ends at ``radius``, which keeps the work
    near each cell). With ``radius`` inf: every distance exact, inf where there is no path."""
    m = subset.shape[0]
    n = cells.shape[0]
    dist = np.full((m, m), np.inf, dtype=np.float32)  # an infinite radius: exact, inf if none
    if radius < np.inf:
        sq = math.sqrt(2.0) - 1.0
        for i in range(m):
            xi = cells[subset[i]] % nx
            yi = cells[subset[i]] // nx
            for j in range(m):
                ddx = abs(cells[subset[j]] % nx - xi)
                ddy = abs(cells[subset[j]] // nx - yi)
                dist[i, j] = max(radius, max(ddx, ddy) + sq * min(ddx, ddy))
    best = np.full(n, np.inf)
    slot = np.full(n, -1, dtype=np.int64)
    for i in range(m):
        slot[subset[i]] = i
    seen = np.empty(n, dtype=np.int64)
    hd = np.empty(8 * n + 8, dtype=np.float64)
    hv = np.empty(8 * n + 8, dtype=np.int64)
    for s in range(m):
        n_seen = 0
        best[subset[s]] = 0.0
        seen[n_seen] = subset[s]
        n_seen += 1
        size = heap_push(hd, hv, 0, 0.0, subset[s])
        while size > 0:
            d, i, size = heap_pop(hd, hv, size)
            if d > best[i]:
                continue
            if d > radius:
                break
            if slot[i] >= 0:
                dist[s, slot[i]] = d
            v = cells[i]
            mv = moves[v]
            for k in range(8):
                if (mv >> k) & 1:
                    j = local[v + dy[k] * nx + dx[k]]
                    if j >= 0:
                        nd = d + length[k]
                        if nd < best[j] - 1e-12:
                            if best[j] == np.inf:
                                seen[n_seen] = j
                                n_seen += 1
                            best[j] = nd
                            size = heap_push(hd, hv, size, nd, j)
        for t in range(n_seen):
            best[seen[t]] = np.inf
    return dist


@kernel(nogil=True)
def _grow_mask(mask, region, moves, nx, dx, dy, rings):
    """``mask`` and the region's cells up to ``rings`` moves from it."""
    out = mask.copy()
    for _ in range(rings):
        nxt = out.copy()
        for v in range(out.shape[0]):
            if out[v]:
                mv = moves[v]
                for k in range(8):
                    if (mv >> k) & 1:
                        t = v + dy[k] * nx + dx[k]
                        if region[t]:
                            nxt[t] = True
        out = nxt
    return out


def _length(cells, nx: int) -> float:
    """Length (cells) of a path of flat cell indices joined by moves."""
    c = np.asarray(cells, dtype=np.int64)
    diagonal = (np.diff(c % nx) != 0) & (np.diff(c // nx) != 0)
    return float(np.count_nonzero(~diagonal) + math.sqrt(2.0) * np.count_nonzero(diagonal))


#: Consecutive first visits improved together when a region is above MAX_CELLS cells.
WINDOW = 3000
#: Exact distances between a window's cells up to this many cells apart; beyond, a lower bound.
WINDOW_RADIUS = 8.0
#: Rings of cells around a window that its shortest paths may also use.
WINDOW_RINGS = 1


def _improve_in_windows(path, region, moves, nx, kicks, out_of_time, robot_time):
    """The path with its order of first visits improved a window of :data:`WINDOW` consecutive
    cells at a time: each window an open path from its first cell to the next window's first
    cell (both kept), on distances through the window's cells, the cells the path walks between
    them and :data:`WINDOW_RINGS` rings around them (exact up to :data:`WINDOW_RADIUS`, a lower
    bound beyond); 2-opt, Or-opt and kicks as for a whole region. A window's new stretch replaces
    the path's own only when it is no longer and quicker: ``robot_time(cells, before)``, the
    seconds of a stretch entered from cell ``before`` (None at the start). Returns (path, stats):
    passes and moves of the kept windows, kicks of all."""
    first_at = {}
    for t, v in enumerate(path.tolist()):
        first_at.setdefault(v, t)
    first = np.fromiter(first_at.keys(), dtype=np.int64)
    at = np.fromiter(first_at.values(), dtype=np.int64)
    out = [int(first[0])]
    stats = {"passes": 0, "moves": 0, "kicks": 0, "windows": 0, "windows_kept": 0}
    n = len(first)
    lo = 0
    while lo < n - 1:
        hi = min(lo + WINDOW, n - 1)
        if stats["windows"] and out_of_time():
            # the rest as the path had it
            out.extend(int(v) for v in path[at[lo] + 1 :])
            break
        stats["windows"] += 1
        mask = np.zeros(region.shape[0], dtype=np.bool_)
        mask[first[lo : hi + 1]] = True
        mask[path[at[lo] : at[hi] + 1]] = True
        mask = _grow_mask(mask, region, moves, nx, _DX, _DY, WINDOW_RINGS)
        cells = np.flatnonzero(mask).astype(np.int64)
        local = np.full(region.shape[0], -1, dtype=np.int64)
        local[cells] = np.arange(len(cells))
        subset = local[first[lo : hi + 1]]
        dist = _subset_distances(subset, cells, local, moves, nx, _DX, _DY, _LEN, float(WINDOW_RADIUS))
        if hi < n - 1:
            # the window's last cell stays last: each path edge at it costs `big` more
            big = np.float32(4.0 * float(dist.max()) + 10.0)  # (every entry is finite: a bound at worst)
            dist[-1, :] += big
            dist[:, -1] += big
            dist[-1, -1] = 0.0
        near = _nearest(dist, NEIGHBOURS)
        order = np.arange(len(subset), dtype=np.int64)
        passes, applied = _improve_order(order, dist, near, MAX_PASSES)
        rng = np.random.default_rng(len(subset) + lo)
        best, best_cost = order.copy(), _cost(order, dist)
        budget = min(kicks, KICK_WORK // len(first))  # the whole region's budget, in each window
        done = 0
        while done < budget and len(best) >= 8 and not out_of_time():
            done += 1
            a, b, c = np.sort(rng.choice(np.arange(1, len(best) - 1), size=3, replace=False))
            trial = np.concatenate([best[:a], best[b:c], best[a:b], best[c:]])
            p2, a2 = _improve_order(trial, dist, near, MAX_PASSES)
            passes, applied = passes + p2, applied + a2
            cost = _cost(trial, dist)
            if cost < best_cost - 1e-6:
                best, best_cost = trial, cost
        # the window's new stretch, kept only when no longer than the path's own stretch and
        # quicker for the robot (arriving with the heading the path has so far)
        old = path[at[lo] : at[hi] + 1]
        stretch = _expand(
            subset[best], cells, local, moves, nx
        )  # (the cells join: they hold the path's walk)
        before = out[-2] if len(out) > 1 else None
        length_new, length_old = _length(stretch, nx), _length(old, nx)
        if length_new <= length_old + 1e-9 and robot_time(stretch, before) < robot_time(old, before) - 1e-9:
            out.extend(int(v) for v in stretch[1:])
            stats["windows_kept"] += 1
            stats["passes"] += int(passes)
            stats["moves"] += int(applied)
        else:
            out.extend(int(v) for v in old[1:])
        stats["kicks"] += done
        lo = hi
    return np.array(out, dtype=np.int64), stats


__all__ = ["improve_paths", "MAX_CELLS"]
