"""A binary min-heap of (distance, cell) pairs for numba kernels (private).

Pairs are ordered by distance, then by cell index, so the order in which equal distances come
out is defined, and a plain-Python search with ``heapq`` on the same tuples pops them alike.
Used by the Dijkstra searches of the division (covcli.divide.kernels) and of the planner's
dead-end escape (covcli.plan.greedy).
"""

from __future__ import annotations

from covcli._jit import kernel


@kernel
def _less(d1, v1, d2, v2):
    return d1 < d2 or (d1 == d2 and v1 < v2)


@kernel
def heap_push(hd, hv, size, d, v):
    """Add (d, v) to the heap in hd/hv[:size]; returns the new size."""
    i = size
    hd[i] = d
    hv[i] = v
    while i > 0:
        p = (i - 1) >> 1
        if not _less(hd[i], hv[i], hd[p], hv[p]):
            break
        hd[i], hd[p] = hd[p], hd[i]
        hv[i], hv[p] = hv[p], hv[i]
        i = p
    return size + 1


@kernel
def heap_pop(hd, hv, size):
    """Remove the smallest pair; returns (d, v, new size)."""
    d = hd[0]
    v = hv[0]
    size -= 1
    hd[0] = hd[size]
    hv[0] = hv[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        c = left
        if left + 1 < size and _less(hd[left + 1], hv[left + 1], hd[left], hv[left]):
            c = left + 1
        if not _less(hd[c], hv[c], hd[i], hv[i]):
            break
        hd[i], hd[c] = hd[c], hd[i]
        hv[i], hv[c] = hv[c], hv[i]
        i = c
    return d, v, size
