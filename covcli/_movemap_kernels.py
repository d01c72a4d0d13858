"""Numba kernels of the movement map for raster maps (private; see covcli.movemap).

Pixels are axis-aligned squares: pixel (j, i) covers x in [ox + i*res, ox + (i+1)*res] and
y in [oy + j*res, oy + (j+1)*res]. A query (a disk or a widened segment) is blocked when some
blocked pixel lies within ``reach`` of the centre or segment. A summed-area table ``sat`` of the
blocked pixels answers "any blocked pixel in this window?" in O(1), so only queries near an
obstacle look at pixels one by one.
"""

from __future__ import annotations

import math

import numpy as np

from covcli._jit import kernel


@kernel
def _point_box_dist2(px, py, x0, y0, x1, y1):
    dx = max(x0 - px, 0.0, px - x1)
    dy = max(y0 - py, 0.0, py - y1)
    return dx * dx + dy * dy


@kernel
def _point_segment_dist2(px, py, ax, ay, bx, by):
    vx = bx - ax
    vy = by - ay
    length2 = vx * vx + vy * vy
    t = 0.0
    if length2 > 0.0:
        t = ((px - ax) * vx + (py - ay) * vy) / length2
        t = min(1.0, max(0.0, t))
    qx = ax + t * vx - px
    qy = ay + t * vy - py
    return qx * qx + qy * qy


@kernel
def _segment_hits_box(ax, ay, bx, by, x0, y0, x1, y1):
    """Liang-Barsky: does the closed segment meet the closed box?"""
    t0 = 0.0
    t1 = 1.0
    dx = bx - ax
    dy = by - ay
    for side in range(4):
        if side == 0:
            p, q = -dx, ax - x0
        elif side == 1:
            p, q = dx, x1 - ax
        elif side == 2:
            p, q = -dy, ay - y0
        else:
            p, q = dy, y1 - ay
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                if r > t1:
                    return False
                if r > t0:
                    t0 = r
            else:
                if r < t0:
                    return False
                if r < t1:
                    t1 = r
    return True


@kernel
def _segment_box_dist2(ax, ay, bx, by, x0, y0, x1, y1):
    """Squared distance between a segment and a box: 0 if they meet, else the closest pair
    involves a vertex of one of the two convex shapes."""
    if _segment_hits_box(ax, ay, bx, by, x0, y0, x1, y1):
        return 0.0
    d = min(_point_box_dist2(ax, ay, x0, y0, x1, y1), _point_box_dist2(bx, by, x0, y0, x1, y1))
    d = min(d, _point_segment_dist2(x0, y0, ax, ay, bx, by))
    d = min(d, _point_segment_dist2(x1, y0, ax, ay, bx, by))
    d = min(d, _point_segment_dist2(x0, y1, ax, ay, bx, by))
    d = min(d, _point_segment_dist2(x1, y1, ax, ay, bx, by))
    return d


@kernel
def _window(lo, hi, origin, res, n):
    """Inclusive pixel index range covering [lo, hi] along one axis, clipped; empty if i0 > i1."""
    i0 = int(math.floor((lo - origin) / res))
    i1 = int(math.floor((hi - origin) / res))
    return max(i0, 0), min(i1, n - 1)


@kernel
def _window_count(sat, i0, i1, j0, j1):
    return sat[j1 + 1, i1 + 1] - sat[j0, i1 + 1] - sat[j1 + 1, i0] + sat[j0, i0]


@kernel
def raster_free(blocked, sat, res, ox, oy, xs, ys, reach):
    """True where no blocked pixel lies within ``reach`` of point (xs[n], ys[n])."""
    height, width = blocked.shape
    out = np.ones(xs.shape[0], dtype=np.bool_)
    reach2 = reach * reach
    for n in range(xs.shape[0]):
        px = xs[n]
        py = ys[n]
        i0, i1 = _window(px - reach, px + reach, ox, res, width)
        j0, j1 = _window(py - reach, py + reach, oy, res, height)
        if i0 > i1 or j0 > j1 or _window_count(sat, i0, i1, j0, j1) == 0:
            continue
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                if blocked[j, i]:
                    x0 = ox + i * res
                    y0 = oy + j * res
                    if _point_box_dist2(px, py, x0, y0, x0 + res, y0 + res) <= reach2:
                        out[n] = False
                        break
            if not out[n]:
                break
    return out


@kernel
def raster_segments_clear(blocked, sat, res, ox, oy, ax, ay, bx, by, reach):
    """True where no blocked pixel lies within ``reach`` of segment (ax, ay)-(bx, by)."""
    height, width = blocked.shape
    out = np.ones(ax.shape[0], dtype=np.bool_)
    reach2 = reach * reach
    for n in range(ax.shape[0]):
        i0, i1 = _window(min(ax[n], bx[n]) - reach, max(ax[n], bx[n]) + reach, ox, res, width)
        j0, j1 = _window(min(ay[n], by[n]) - reach, max(ay[n], by[n]) + reach, oy, res, height)
        if i0 > i1 or j0 > j1 or _window_count(sat, i0, i1, j0, j1) == 0:
            continue
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                if blocked[j, i]:
                    x0 = ox + i * res
                    y0 = oy + j * res
                    if _segment_box_dist2(ax[n], ay[n], bx[n], by[n], x0, y0, x0 + res, y0 + res) <= reach2:
                        out[n] = False
                        break
            if not out[n]:
                break
    return out
