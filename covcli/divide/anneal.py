"""Anneal: single boundary cells flipped between regions, uphill steps allowed (covcli's step).

The balance (balance.py) and the re-split (resplit.py) only ever make the division fairer, and
both stop at a local optimum that is common on maze-like maps: two robots whose regions run
side by side down the same corridors as one-cell lanes, so that every cell of both is a cut
cell of its region, wall off a third robot that needs cells from them. No transfer that keeps
both connected helps the third one at once, although a fair division may exist.

This step is a flip chain with simulated annealing, as used for districting with contiguity:

1. **Proposal.** A random cell x (never a start) on a border between regions (A, its own)
   and a random move from it; when the move is legal and leads into another region B, x
   would join B.
2. **Acceptance** on an energy: the sum of squared deviations of the sizes from the targets
   plus ``COMPACTNESS`` x the border length (moves along the axes between two regions; without
   it the regions come out ragged). A move that lowers the energy is taken, one that raises it
   by d with probability exp(-d / T). The temperature T
   falls geometrically from ``T_START`` to ``T_END``: at the start, moves that leave two
   regions one cell further apart (d = 2 or 4) come often, so the shapes of the regions change
   at an equal size (a lane gives a cell, takes another back elsewhere); at the end only moves
   that make the division fairer.
3. **Contiguity, under the division's own rule** (report 3.2.2). No move may make a 2 x 2
   square of two crossing region diagonals (balance._creates_crossing); x must join B through a
   move that counts (kernels.crossing_blocked); and A without x must stay connected: a search
   inside A from one of x's neighbours in A must reach all the others (usually within a few
   cells; at worst the region). So every region stays joined to its start after every move.

The fairest division seen (size spread, then the energy) is returned. Everything is
deterministic for a given seed.
"""

from __future__ import annotations

import numpy as np

from covcli import _jit
from covcli._jit import kernel
from covcli.divide import kernels
from covcli.divide.balance import _creates_crossing
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_DIAGONAL = DIAGONAL.astype(np.bool_)

#: Temperatures of the schedule (units of the sum of squared deviations; a one-cell move
#: between two regions of equal size raises it by 2).
T_START = 3.0
T_END = 0.05
#: Weight of the border length (moves along the axes between two regions) in the energy, beside
#: the sum of squared deviations: without it the regions come out ragged, and ragged regions
#: cost their robots turns (bench_team's cell-balanced missions were slower on all 6 cases the
#: anneal changed). 1.0 left random-64-10 %'s dock of 32 unfair (4 cells apart); 0.5 keeps it
#: fair and makes rooms-32's dock of 8 a quicker mission than before the anneal.
COMPACTNESS = 0.5
#: Cells the contiguity test of one move may search before it refuses the move.
SEARCH = 256
#: Proposals per free cell, by default.
PROPOSALS = 200


@kernel
def _joins(assign, moves, nx, dx, dy, x, region):
    """Does cell x (already labelled ``region``) touch that region through a move that counts?"""
    m = moves[x]
    for k in range(8):
        if (m >> k) & 1:
            t = x + dy[k] * nx + dx[k]
            if assign[t] == region:
                if k >= 4 and kernels.crossing_blocked(assign, moves, nx, dx, dy, x, k):
                    continue
                return True
    return False


@kernel
def _stays_joined(assign, moves, nx, dx, dy, x, region, stamp, mark, queue, limit):
    """With x already relabelled, are x's former neighbours in ``region`` still joined to each
    other inside it? (Then the region without x is connected, as it was with x.) A search from
    one of them, stopped once it has met all of them; after ``limit`` cells it answers no (a
    move may be refused that was safe, never the other way round)."""
    need = 0
    first = -1
    m = moves[x]
    for k in range(8):
        if (m >> k) & 1:
            t = x + dy[k] * nx + dx[k]
            if assign[t] == region and mark[t] != -stamp:
                mark[t] = -stamp  # "a neighbour still to meet"
                need += 1
                if first < 0:
                    first = t
    if need <= 1:
        return True
    head = 0
    tail = 1
    queue[0] = first
    mark[first] = stamp
    need -= 1
    while head < tail:
        v = queue[head]
        head += 1
        mv = moves[v]
        for k in range(8):
            if (mv >> k) & 1:
                t = v + dy[k] * nx + dx[k]
                if assign[t] != region or mark[t] == stamp:
                    continue
                if k >= 4 and kernels.crossing_blocked(assign, moves, nx, dx, dy, v, k):
                    continue
                if mark[t] == -stamp:
                    need -= 1
                    if need == 0:
                        return True
                mark[t] = stamp
                queue[tail] = t
                tail += 1
                if tail > limit:
                    return False
    return False


@kernel
def _set_border(assign, moves, nx, dx, dy, x, border, where, count):
    """Keep x in the border set (``border[:count]``, ``where[x]`` its place or -1) or out of it,
    as it now is; returns the new count."""
    on = kernels.on_border(assign, moves, nx, dx, dy, x)
    if on and where[x] < 0:
        border[count] = x
        where[x] = count
        return count + 1
    if not on and where[x] >= 0:
        i = where[x]
        last = border[count - 1]
        border[i] = last
        where[last] = i
        where[x] = -1
        return count - 1
    return count


@kernel
def _anneal(assign, moves, nx, dx, dy, cross, is_start, cells, targets, sizes, proposals, t_start, t_end, seed,
            compactness, best, mark, queue, border, where, limit):  # fmt: skip
    """The loop of the module docstring on ``assign`` (flat, changed in place); the fairest
    division seen goes to ``best``. Proposals come from the cells on a border between regions
    (kept as a set). Returns (its spread, its sum of squares, moves taken)."""
    np.random.seed(seed)
    n_robots = sizes.shape[0]
    dev = sizes - targets
    score = 0.0
    for r in range(n_robots):
        score += dev[r] * dev[r]
    best_spread = dev.max() - dev.min()
    energy = 0.0  # compactness x the change of the border length so far
    best_score = score
    best[:] = assign
    count = 0
    for c in range(cells.shape[0]):
        count = _set_border(assign, moves, nx, dx, dy, cells[c], border, where, count)
    ratio = t_end / t_start
    taken = 0
    stamp = 0
    for it in range(proposals):
        if count == 0:
            break
        x = border[np.random.randint(count)]
        k = np.random.randint(8)
        if is_start[x] or not (moves[x] >> k) & 1:
            continue
        a = assign[x]
        b = assign[x + dy[k] * nx + dx[k]]
        if b < 0 or b == a:
            continue
        delta_sq = 2.0 * (dev[b] - dev[a]) + 2.0
        # border length: x's axis neighbours in a stop being a border, those in b become one
        same_a = 0
        same_b = 0
        for j in range(4):
            if (moves[x] >> j) & 1:
                r = assign[x + dy[j] * nx + dx[j]]
                if r == a:
                    same_a += 1
                elif r == b:
                    same_b += 1
        delta_cut = float(same_a - same_b)
        delta = delta_sq + compactness * delta_cut
        if delta > 0.0:
            temp = t_start * ratio ** (it / proposals)
            if np.random.random() >= np.exp(-delta / temp):
                continue
        if _creates_crossing(assign, moves, nx, dx, dy, cross, x, b):
            continue
        assign[x] = b
        stamp += 1
        if not _joins(assign, moves, nx, dx, dy, x, b) or not _stays_joined(
            assign, moves, nx, dx, dy, x, a, stamp, mark, queue, limit
        ):
            assign[x] = a
            continue
        taken += 1
        dev[a] -= 1.0
        dev[b] += 1.0
        score += delta_sq
        energy += compactness * delta_cut
        count = _set_border(assign, moves, nx, dx, dy, x, border, where, count)
        m = moves[x]
        for j in range(8):
            if (m >> j) & 1:
                count = _set_border(assign, moves, nx, dx, dy, x + dy[j] * nx + dx[j], border, where, count)
        spread = dev.max() - dev.min()
        if spread < best_spread - 1e-9 or (
            spread < best_spread + 1e-9 and score + energy < best_score - 1e-9
        ):
            best_spread = spread
            best_score = score + energy
            best[:] = assign
    return best_spread, best_score, taken


def anneal(assignment, moves, nx, starts, targets, proposals=None, seed=0):
    """The fairest division the flip chain of the module docstring finds from ``assignment``
    (flat; -1 = not to cover; connected regions), and the number of moves it took."""
    a = np.ascontiguousarray(assignment, dtype=np.int64).copy()
    moves = np.ascontiguousarray(moves, dtype=np.uint8)
    starts = np.asarray(starts, dtype=np.int64)
    targets = np.asarray(targets, dtype=float)
    is_start = np.zeros(a.size, dtype=np.bool_)
    is_start[starts] = True
    cells = np.flatnonzero(a >= 0).astype(np.int64)
    sizes = np.bincount(a[a >= 0], minlength=len(starts)).astype(float)
    n = int(PROPOSALS * len(cells)) if proposals is None else int(proposals)
    _jit.expect(n)  # one unit of work per proposal: worth compiling beyond tiny maps
    best = np.empty_like(a)
    mark = np.zeros(a.size, dtype=np.int64)
    queue = np.empty(a.size, dtype=np.int64)
    border = np.empty(a.size, dtype=np.int64)
    where = np.full(a.size, -1, dtype=np.int64)
    _spread, _score, taken = _anneal(a, moves, nx, _DX, _DY, kernels._CROSS, is_start, cells, targets, sizes, n,
                                     T_START, T_END, seed, COMPACTNESS, best, mark, queue, border, where, SEARCH)  # fmt: skip
    return best, int(taken)
