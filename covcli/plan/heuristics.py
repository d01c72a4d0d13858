"""The ten heuristics of the greedy coverage planner (report section 4.2.2, Figure 4.3).

Each heuristic is a real-valued field over the grid, in cells, measured from the robot's start
cell ``(x0, y0)``: the planner prefers uncovered neighbours with a low value, so a heuristic that
is constant along a direction makes the robot sweep along that direction. Values are floats (an
integer grid would silently truncate the Euclidean one).

=====================  ===============================  ===============================
name                   value at (x, y), dx = x - x0     sweeps along
=====================  ===============================  ===============================
vertical               abs(dx)                          columns (up and down)
horizontal             abs(dy)                          rows (left and right)
chebyshev              max(abs(dx), abs(dy))            square rings around the start
manhattan              abs(dx) + abs(dy)                diamond rings
euclidean              hypot(dx, dy)                    round rings
diagonal-right         abs(dx - dy)                     the up-right diagonal
diagonal-left          abs(dx + dy)                     the up-left diagonal
diagonal-both          min(abs(dx - dy), abs(dx + dy))  both diagonals
horizontal-vertical    min(abs(dx), abs(dy))            the start's row and column
null                   0                                nothing: only the action cost counts
=====================  ===============================  ===============================
"""

from __future__ import annotations

import numpy as np

from covcli import CovcliError

HEURISTICS: tuple[str, ...] = (
    "vertical",
    "horizontal",
    "chebyshev",
    "manhattan",
    "euclidean",
    "diagonal-right",
    "diagonal-left",
    "diagonal-both",
    "horizontal-vertical",
    "null",
)
#: The action-cost weights of the report (section 4.2.2); the null heuristic uses only the first.
WEIGHTS: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 1.0, 1.5)


def heuristic_field(name: str, shape: tuple[int, int], start: tuple[int, int]) -> np.ndarray:
    """Float field ``(ny, nx)`` of heuristic ``name`` for a robot starting at cell ``start = (ix, iy)``."""
    ny, nx = shape
    iy, ix = np.mgrid[0:ny, 0:nx]
    dx = (ix - start[0]).astype(float)
    dy = (iy - start[1]).astype(float)
    if name == "vertical":
        return np.abs(dx)
    if name == "horizontal":
        return np.abs(dy)
    if name == "chebyshev":
        return np.maximum(np.abs(dx), np.abs(dy))
    if name == "manhattan":
        return np.abs(dx) + np.abs(dy)
    if name == "euclidean":
        return np.hypot(dx, dy)
    if name == "diagonal-right":
        return np.abs(dx - dy)
    if name == "diagonal-left":
        return np.abs(dx + dy)
    if name == "diagonal-both":
        return np.minimum(np.abs(dx - dy), np.abs(dx + dy))
    if name == "horizontal-vertical":
        return np.minimum(np.abs(dx), np.abs(dy))
    if name == "null":
        return np.zeros(shape)
    raise CovcliError(f"unknown heuristic {name!r} (known: {', '.join(HEURISTICS)})")


def candidates(heuristics=None, weights=None) -> list[tuple[str, float]]:
    """The (heuristic, weight) pairs to try: every heuristic with every weight, the null
    heuristic once (its weight changes nothing) -- 55 with the defaults."""
    heuristics = list(HEURISTICS if heuristics is None else heuristics)
    weights = list(WEIGHTS if weights is None else weights)
    for h in heuristics:
        if h not in HEURISTICS:
            raise CovcliError(f"unknown heuristic {h!r} (known: {', '.join(HEURISTICS)})")
    if not heuristics:
        raise CovcliError("no heuristics to try")
    if not weights or any(not (w > 0 and np.isfinite(w)) for w in weights):
        raise CovcliError("weights must be positive numbers")
    out = []
    for h in dict.fromkeys(heuristics):
        if h == "null":
            out.append((h, float(weights[0])))
        else:
            out.extend((h, float(w)) for w in dict.fromkeys(weights))
    return out
