"""Spanning-tree coverage (STC), the baseline the report argues against (section 4.1).

Each region cell is split into 2 x 2 sub-cells of half the side. A spanning tree is grown over the
region's cells (4-neighbour moves), and the path walks around the tree through the sub-cells:
two sub-cells are consecutive when they are the two halves of a cell side that no tree edge
crosses, or face each other across a tree edge. Every sub-cell then has exactly two neighbours on
the walk, so the walk is one cycle through all sub-cells: complete coverage without revisits.

The catch, in a cluttered map: the robot must fit on every sub-cell centre (a quarter cell away
from the cell centre) and on every sub-cell step. A cell whose four sub-cells, or the steps
between them, do not keep the robot radius clear is unusable, and so is every cell that is only
reachable through unusable ones. The plan lists those cells as uncovered instead of hiding them.
Here the robot may touch an obstacle (as it may touch the boundary wall in the movement map): a
robot of half a cell's width fills its sub-cell exactly, and every sub-cell beside a wall would
otherwise be lost. The trajectory stage checks an STC plan's steps by the same rule.

Of a few tree shapes (breadth- and depth-first, preferring horizontal or vertical edges) the one
whose walk has the fewest turns is kept.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from covcli.artefacts import DivisionV1
from covcli.grid import MOVE_NAMES, GridGeometry

# sub-cell moves in the sub-grid, by name
_K = {name: k for k, name in enumerate(MOVE_NAMES)}
_RIGHT, _LEFT, _UP, _DOWN = _K["right"], _K["left"], _K["up"], _K["down"]
#: Tree-shape variants: (search order, neighbour preference).
SHAPES = (("bfs", "horizontal"), ("bfs", "vertical"), ("dfs", "horizontal"), ("dfs", "vertical"))


def subcell_movemap(division: DivisionV1) -> tuple[np.ndarray, np.ndarray]:
    """Free mask and legal moves of the half-size grid over the division's obstacles."""
    from covcli.maps import map_model_from_artefact
    from covcli.movemap import free_and_moves

    g = division.grid
    sub = GridGeometry(g.xmin, g.ymin, g.cell_size / 2.0, 2 * g.nx, 2 * g.ny)
    # a sub-cell is the robot's own footprint when the radius is a quarter cell (Moving AI's
    # default): it may touch the walls around it, or no sub-cell beside a wall would be usable
    return free_and_moves(map_model_from_artefact(division), sub, division.robot_radius, touching=True)


def _has(moves, y, x, k) -> bool:
    return bool((moves[y, x] >> k) & 1)


def usable_cells(a: np.ndarray, robot: int, sub_free: np.ndarray, sub_moves: np.ndarray) -> np.ndarray:
    """Cells of the robot's region whose four sub-cells and the four steps around them are clear."""
    ny, nx = a.shape
    ok = np.zeros((ny, nx), bool)
    for iy, ix in zip(*np.nonzero(a == robot)):
        y0, x0 = 2 * iy, 2 * ix
        if not sub_free[y0 : y0 + 2, x0 : x0 + 2].all():
            continue
        ok[iy, ix] = (
            _has(sub_moves, y0, x0, _RIGHT)
            and _has(sub_moves, y0 + 1, x0, _RIGHT)
            and _has(sub_moves, y0, x0, _UP)
            and _has(sub_moves, y0, x0 + 1, _UP)
        )
    return ok


def _tree_edge_ok(sub_moves, iy, ix, direction) -> bool:
    """Can the walk cross from cell (ix, iy) to its neighbour in ``direction`` on both sides?"""
    y0, x0 = 2 * iy, 2 * ix
    if direction == "right":
        return _has(sub_moves, y0, x0 + 1, _RIGHT) and _has(sub_moves, y0 + 1, x0 + 1, _RIGHT)
    if direction == "up":
        return _has(sub_moves, y0 + 1, x0, _UP) and _has(sub_moves, y0 + 1, x0 + 1, _UP)
    raise ValueError(direction)


def spanning_tree(usable, start, sub_moves, shape: tuple[str, str]):
    """Tree edges {(cell, cell)} over the usable cells reachable from ``start`` (cells are (ix, iy))."""
    order, prefer = shape
    steps = (
        [(1, 0), (-1, 0), (0, 1), (0, -1)] if prefer == "horizontal" else [(0, 1), (0, -1), (1, 0), (-1, 0)]
    )
    ny, nx = usable.shape

    def linked(c, d) -> bool:
        (x1, y1), (x2, y2) = c, d
        if not (0 <= x2 < nx and 0 <= y2 < ny and usable[y2, x2]):
            return False
        if x2 == x1 + 1:
            return _tree_edge_ok(sub_moves, y1, x1, "right")
        if x2 == x1 - 1:
            return _tree_edge_ok(sub_moves, y2, x2, "right")
        if y2 == y1 + 1:
            return _tree_edge_ok(sub_moves, y1, x1, "up")
        return _tree_edge_ok(sub_moves, y2, x2, "up")

    seen = {start}
    edges = set()
    frontier = deque([start])
    while frontier:
        c = frontier.popleft() if order == "bfs" else frontier.pop()
        nexts = [(c[0] + dx, c[1] + dy) for dx, dy in steps]
        if order == "dfs":
            nexts.reverse()  # the preferred direction is popped first
        for d in nexts:
            if d not in seen and linked(c, d):
                seen.add(d)
                edges.add((c, d))
                edges.add((d, c))
                frontier.append(d)
    return seen, edges


def walk(cells: set, edges: set, start: tuple[int, int]) -> list[tuple[int, int]]:
    """The sub-cell cycle around the tree, from the start cell's lower-left sub-cell, as sub-grid
    cells (sx, sy); the last sub-cell is the one before coming back to the first."""

    def neighbours(s):
        sx, sy = s
        cx, cy = sx // 2, sy // 2
        qx, qy = sx % 2, sy % 2
        out = []
        # horizontal side of the sub-cell (towards the other column of the cell, or the next cell)
        side_x = (cx + 1, cy) if qx == 1 else (cx - 1, cy)
        if ((cx, cy), side_x) in edges:
            out.append((sx + (1 if qx == 1 else -1), sy))
        # the half-edge below/above: a vertical tree edge separates the two halves of that side
        vert = (cx, cy + 1) if qy == 1 else (cx, cy - 1)
        if ((cx, cy), vert) not in edges:
            out.append((sx + (-1 if qx == 1 else 1), sy))
        side_y = (cx, cy + 1) if qy == 1 else (cx, cy - 1)
        if ((cx, cy), side_y) in edges:
            out.append((sx, sy + (1 if qy == 1 else -1)))
        horiz = (cx + 1, cy) if qx == 1 else (cx - 1, cy)
        if ((cx, cy), horiz) not in edges:
            out.append((sx, sy + (-1 if qy == 1 else 1)))
        return out

    first = (2 * start[0], 2 * start[1])
    path = [first]
    prev, cur = None, first
    total = 4 * len(cells)
    while len(path) < total:
        options = [n for n in neighbours(cur) if n != prev]
        nxt = min(options) if prev is None else options[0]
        prev, cur = cur, nxt
        path.append(cur)
    return path


def plan_stc(division: DivisionV1, a: np.ndarray, moves: np.ndarray):
    """STC plan artefact for a division (see covcli.plan.plan)."""
    from covcli.plan import _artefact
    from covcli.plan.greedy import candidate_stats

    sub_free, sub_moves = subcell_movemap(division)
    sub_nx = 2 * a.shape[1]
    per_robot = {}
    for robot in division.robots:
        usable = usable_cells(a, robot.index, sub_free, sub_moves)
        start = tuple(robot.cell)
        runs = []
        for shape in SHAPES:
            if not usable[start[1], start[0]]:
                path = [(2 * start[0], 2 * start[1])]  # the start cell itself is unusable: stay put
            else:
                cells, edges = spanning_tree(usable, start, sub_moves, shape)
                path = walk(cells, edges, start)
            flat = np.array([sy * sub_nx + sx for sx, sy in path], dtype=np.int64)
            runs.append((flat, candidate_stats(flat, sub_nx, robot.pose[2])))
        per_robot[robot.index] = runs
    pairs = [(f"stc-{order}-{prefer}", 1.0) for order, prefer in SHAPES]
    return _artefact(
        division, a, "stc", per_robot, pairs, {"shapes": [f"{o}-{p}" for o, p in SHAPES]}, subdivision=2
    )
