"""Numba kernel of the plan's lower bound (private): the farthest cell of a region from its start."""

from __future__ import annotations

import math

import numpy as np

from covcli._heap import heap_pop, heap_push
from covcli._jit import kernel
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY

_DX = MOVE_DX.astype(np.int64)
_DY = MOVE_DY.astype(np.int64)
_LEN = np.where(DIAGONAL, math.sqrt(2.0), 1.0)


@kernel
def _farthest(moves, owner, nx, robot, start, dx, dy, length):
    n = moves.size
    dist = np.full(n, np.inf)
    hd = np.empty(8 * n + 1)
    hv = np.empty(8 * n + 1, dtype=np.int64)
    dist[start] = 0.0
    size = heap_push(hd, hv, 0, 0.0, start)
    far = 0.0
    while size > 0:
        d, v, size = heap_pop(hd, hv, size)
        if d > dist[v]:
            continue
        if d > far:
            far = d
        x, y = v % nx, v // nx
        for k in range(8):
            if (moves[v] >> k) & 1:
                w = (y + dy[k]) * nx + x + dx[k]
                if owner[w] == robot and d + length[k] < dist[w]:
                    dist[w] = d + length[k]
                    size = heap_push(hd, hv, size, dist[w], w)
    return far


def farthest_in_region(moves, owner, nx, robot, start):
    """Largest shortest-path distance (cells) from flat cell ``start`` to a cell owned by ``robot``."""
    return _farthest(moves, owner, nx, robot, start, _DX, _DY, _LEN)
