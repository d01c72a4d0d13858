"""Generated test maps and start placements for the benchmarks (deterministic for a seed).

Maps are rasters with 1 m pixels (Moving AI style); :func:`movemap_of` turns one into a movement
map at 1 m cells and robot radius 0.25 m, as the benchmarks of the Moving AI maps do.

- :func:`random_obstacles`: each cell blocked with probability ``p``;
- :func:`rooms`: a grid of rooms with one-cell walls, each wall pierced by a door of 1 to 3 cells;
- :func:`maze`: a perfect maze (recursive backtracker) with corridors and walls ``width`` cells wide.

Starts: :func:`dock_starts` puts k robots side by side in a line of joined free cells, the way a
team leaves its charging dock; random joined cells come from :func:`covcli.divide.random_starts`.
"""

from __future__ import annotations

import numpy as np

from covcli.maps import MapModel, RasterObstacles


def random_obstacles(n: int, p: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng([seed, 1])
    return rng.random((n, n)) < p


def rooms(n: int, room: int, seed: int) -> np.ndarray:
    """Rooms of about ``room`` cells a side; every wall between two rooms has one door."""
    rng = np.random.default_rng([seed, 2])
    blocked = np.zeros((n, n), dtype=bool)
    lines = list(range(room, n - 1, room + 1))
    for c in lines:
        blocked[:, c] = True
        blocked[c, :] = True
    edges = [0, *[c + 1 for c in lines], n + 1]
    # one door through each wall segment between two neighbouring rooms
    for c in lines:
        for a, b in zip(edges[:-1], edges[1:]):
            lo, hi = a, b - 1  # the room's extent along the wall
            if hi - lo < 1:
                continue
            width = int(rng.integers(1, 4))
            at = int(rng.integers(lo, max(lo + 1, hi - width + 1)))
            blocked[at : at + width, c] = False
            at = int(rng.integers(lo, max(lo + 1, hi - width + 1)))
            blocked[c, at : at + width] = False
    return blocked


def maze(n: int, width: int, seed: int) -> np.ndarray:
    """A perfect maze (one path between any two places) with corridors ``width`` cells wide."""
    rng = np.random.default_rng([seed, 3])
    pitch = 2 * width
    cells = max(1, (n - width) // pitch)
    blocked = np.ones((n, n), dtype=bool)

    def open_block(cy, cx):
        y, x = width + cy * pitch, width + cx * pitch
        blocked[y : y + width, x : x + width] = False

    seen = np.zeros((cells, cells), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    open_block(0, 0)
    while stack:
        cy, cx = stack[-1]
        options = [(cy + dy, cx + dx) for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0))
                   if 0 <= cy + dy < cells and 0 <= cx + dx < cells and not seen[cy + dy, cx + dx]]  # fmt: skip
        if not options:
            stack.pop()
            continue
        ny, nx = options[int(rng.integers(len(options)))]
        seen[ny, nx] = True
        open_block(ny, nx)
        # the wall between the two cells
        y0, x0 = width + min(cy, ny) * pitch, width + min(cx, nx) * pitch
        if ny != cy:
            blocked[y0 + width : y0 + pitch, x0 : x0 + width] = False
        else:
            blocked[y0 : y0 + width, x0 + width : x0 + pitch] = False
        stack.append((ny, nx))
    return blocked


def map_model(blocked: np.ndarray, name: str) -> MapModel:
    h, w = blocked.shape
    return MapModel(name=name, format="movingai", bounds=(0.0, 0.0, float(w), float(h)),
                    raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip


def movemap_of(blocked: np.ndarray, name: str, radius: float = 0.25):
    from covcli.movemap import movement_map

    return movement_map(map_model(blocked, name), cell_size=1.0, robot_radius=radius)


def largest_component(mm) -> np.ndarray:
    """Flat cell indices of the largest set of free cells joined by legal moves (row-major order)."""
    from covcli.divide import _reachable

    free = np.array(mm.free, dtype=bool)
    moves = np.array(mm.moves, dtype=np.uint8)
    left = free.ravel().copy()
    best = np.empty(0, dtype=np.int64)
    while left.any():
        seed = int(np.flatnonzero(left)[0])
        comp = _reachable(free, moves, [seed]).ravel()
        cells = np.flatnonzero(comp)
        if cells.size > best.size:
            best = cells
        left &= ~comp
    return best


def dock_starts(mm, k: int, seed: int) -> list[tuple[float, float, float]]:
    """k robots side by side, all facing the same way: k consecutive cells of a row (or, if no
    row has room, of a column) of the largest component, joined by legal moves, chosen at random
    among all such placements; where no straight line of k cells exists (a maze with short
    corridors), a chain of k joined cells grown from a random cell (see :func:`_chain_starts`)."""
    from covcli.grid import MOVE_NAMES

    moves = np.array(mm.moves, dtype=np.uint8)
    ny, nx = moves.shape
    in_comp = np.zeros(ny * nx, dtype=bool)
    in_comp[largest_component(mm)] = True
    in_comp = in_comp.reshape(ny, nx)
    rng = np.random.default_rng([seed, 4])
    g = mm.grid

    def pose(ix, iy, heading):
        return (g.xmin + (ix + 0.5) * g.cell_size, g.ymin + (iy + 0.5) * g.cell_size, heading)

    for axis in ("row", "column"):
        # run[iy, ix] = length of the line of joined component cells ending at (ix, iy)
        bit = MOVE_NAMES.index("right" if axis == "row" else "up")
        run = np.zeros((ny, nx), dtype=np.int64)
        for i in range(nx if axis == "row" else ny):
            if axis == "row":
                prev = run[:, i - 1] if i > 0 else np.zeros(ny, dtype=np.int64)
                joined = (moves[:, i - 1] >> bit) & 1 if i > 0 else np.zeros(ny, dtype=np.uint8)
                run[:, i] = np.where(in_comp[:, i], np.where(joined == 1, prev + 1, 1), 0)
            else:
                prev = run[i - 1, :] if i > 0 else np.zeros(nx, dtype=np.int64)
                joined = (moves[i - 1, :] >> bit) & 1 if i > 0 else np.zeros(nx, dtype=np.uint8)
                run[i, :] = np.where(in_comp[i, :], np.where(joined == 1, prev + 1, 1), 0)
        ends = np.argwhere(run >= k)  # (iy, ix) of the last cell of a line of k
        if len(ends):
            iy, ix = (int(v) for v in ends[rng.integers(len(ends))])
            if axis == "row":
                return [pose(ix - k + 1 + i, iy, 90.0) for i in range(k)]
            return [pose(ix, iy - k + 1 + i, 0.0) for i in range(k)]
    return _chain_starts(mm, k, rng)


def _chain_starts(mm, k: int, rng) -> list[tuple[float, float, float]]:
    """k joined cells in a chain grown from a random free cell of the largest component,
    each next cell a neighbour of the last (right, left, up, down first, then the diagonals)."""
    from covcli.grid import MOVE_DX, MOVE_DY

    moves = np.array(mm.moves, dtype=np.uint8).ravel()
    nx = mm.grid.nx
    comp = largest_component(mm)
    order = [1, 0, 2, 3, 4, 5, 6, 7]  # covcli.grid's bits: right, left, up, down, then the diagonals
    for _attempt in range(200):
        cell = int(comp[rng.integers(comp.size)])
        line = [cell]
        used = {cell}
        while len(line) < k:
            v = line[-1]
            y, x = divmod(v, nx)
            nxt = None
            for kk in order:
                if (moves[v] >> kk) & 1:
                    t = (y + int(MOVE_DY[kk])) * nx + x + int(MOVE_DX[kk])
                    if t not in used:
                        nxt = t
                        break
            if nxt is None:
                break
            line.append(nxt)
            used.add(nxt)
        if len(line) == k:
            g = mm.grid
            return [(g.xmin + (c % nx + 0.5) * g.cell_size, g.ymin + (c // nx + 0.5) * g.cell_size, 90.0)
                    for c in line]  # fmt: skip
    raise ValueError(f"no line of {k} joined free cells found")
