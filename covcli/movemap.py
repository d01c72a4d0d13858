"""Stage 1: the Movement Map (report chapter 2).

A cell is **free** when a disk of the robot radius at its centre touches no obstacle, i.e. the
centre's distance to every obstacle is greater than the radius. A **move** between two
neighbouring free cells (8 directions, ``covcli.grid.MOVES``) is **legal** when the straight segment
between their centres, widened by the robot radius, touches no obstacle: the segment's distance to
every obstacle is greater than the radius. This is the exact test; the report built the widened
segment as a polygon and intersected it with shapely, which only approximates the round ends.

The map's boundary, when it is a wall (``boundary_is_wall``), is different from an obstacle: the
robot's disk must stay inside it, and touching it is allowed, so that a cell the size of the robot
fits in a corridor of exactly one cell against the boundary. When the boundary is not a wall (the
arena: floor tape with open doors), only the cell centres must lie inside the bounds.

"Exactly at the radius" is decided with a slack of 1e-9 of the map's scale, so that a centre lying
exactly one radius from a wall does not flip with the last bit of a float product.

Cost: for vector maps every obstacle is exploded into its edges and put into a shapely STRtree; one
vectorised ``dwithin`` query over all cell centres and one over all candidate segments does the
work, so the cost grows with the number of (segment, nearby edge) pairs, not with cells times
obstacles. For raster maps a numba kernel looks at the blocked pixels in each disk's or segment's
window only when a summed-area table says the window holds any.
"""

from __future__ import annotations

import math

import numpy as np

from covcli import CovcliError
from covcli._arrays import unique
from covcli.artefacts import (
    PRODUCER,
    GridSpec,
    MapInfo,
    MovemapCounts,
    MovemapV1,
    ObstacleSpec,
    PolygonSpec,
    RasterSpec,
)
from covcli.grid import FORWARD_MOVES, MOVE_DX, MOVE_DY, MOVE_NAMES, OPPOSITE, GridGeometry, neighbour_valid
from covcli.maps.model import MapModel

#: Bumped whenever the movement map of the same inputs changes (part of the `run` cache key).
STAGE_VERSION = 1


def resolve_params(
    map_model: MapModel, cell_size: float | None, robot_radius: float | None
) -> tuple[float, float]:
    """The (cell size, robot radius) to use: explicit values, then the map's defaults, then the
    report's choice of a cell as wide as the robot."""
    if robot_radius is None:
        robot_radius = map_model.robot_radius
    if robot_radius is None:
        raise CovcliError(f"map '{map_model.name}' has no robot radius; give --robot-radius")
    if not (math.isfinite(robot_radius) and robot_radius >= 0):
        raise CovcliError(f"robot radius must be a number >= 0, got {robot_radius:g}")
    if cell_size is None:
        cell_size = map_model.cell_size
    if cell_size is None:
        if robot_radius <= 0:
            raise CovcliError("a robot radius of 0 gives no default cell size; give --cell-size")
        cell_size = 2.0 * robot_radius
    if not (math.isfinite(cell_size) and cell_size > 0):
        raise CovcliError(f"cell size must be a number > 0, got {cell_size:g}")
    return float(cell_size), float(robot_radius)


def no_free_cell_warning(movemap) -> str | None:
    """A warning for a movement map without a single free cell (nothing to cover), or None."""
    if movemap.counts.free_cells:
        return None
    g = movemap.grid
    return (
        f"no free cell: at cell size {g.cell_size:g} and robot radius {movemap.robot_radius:g} no cell of "
        f"{movemap.map.name} has room for the robot (a smaller radius or cell, or the map's own settings?)"
    )


def movement_map(
    map_model: MapModel, cell_size: float | None = None, robot_radius: float | None = None
) -> MovemapV1:
    """Build the movement map artefact of a map.

    ``cell_size`` and ``robot_radius`` are in the map's units (metres; pixels for Moving AI maps);
    ``None`` takes the map's defaults (see :func:`resolve_params`).
    """
    cell_size, radius = resolve_params(map_model, cell_size, robot_radius)
    xmin, ymin, xmax, ymax = map_model.bounds
    grid = GridGeometry.covering(xmin, ymin, xmax, ymax, cell_size)
    free, moves = free_and_moves(map_model, grid, radius)
    counts = MovemapCounts(
        cells=grid.n_cells,
        free_cells=int(free.sum()),
        legal_moves=int(np.unpackbits(moves[..., None], axis=-1).sum()),
        components=count_components(free, moves),
    )
    return MovemapV1(
        producer=PRODUCER,
        inputs=dict(sorted(map_model.source_hashes.items())),
        params={"cell_size": cell_size, "robot_radius": radius},
        map=MapInfo(name=map_model.name, format=map_model.format, bounds=tuple(map_model.bounds)),
        grid=GridSpec(xmin=grid.xmin, ymin=grid.ymin, cell_size=grid.cell_size, nx=grid.nx, ny=grid.ny),
        robot_radius=radius,
        move_order=list(MOVE_NAMES),
        start_sets={k: [tuple(p) for p in v] for k, v in sorted(map_model.start_sets.items())},
        obstacles=_obstacle_spec(map_model),
        counts=counts,
        free=free.astype(int).tolist(),
        moves=moves.astype(int).tolist(),
    )


def free_and_moves(
    map_model: MapModel, grid: GridGeometry, radius: float, touching: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Free mask ``(ny, nx)`` bool and move mask ``(ny, nx)`` uint8 of a map on a grid.

    ``touching``: a disk may touch obstacles, as it may touch a boundary wall (the spanning-tree
    planner's sub-cells, which are the robot's own footprint; the movement map keeps the report's
    rule, under which touching an obstacle blocks)."""
    xmin, ymin, xmax, ymax = map_model.bounds
    tol = 1e-9 * max(1.0, abs(xmin), abs(ymin), abs(xmax), abs(ymax))
    reach = _obstacle_reach(radius, tol, touching)
    if map_model.raster is not None:
        free, forward = _raster_free_and_forward(map_model, grid, radius, tol, reach)
    else:
        free, forward = _vector_free_and_forward(map_model, grid, radius, tol, reach)
    return free, _mirror_moves(free, forward, grid.shape)


def _obstacle_reach(radius: float, tol: float, touching: bool) -> float:
    """How near an obstacle may come before it blocks: within the radius (touching blocks), or,
    with ``touching``, closer than the radius (the boundary wall's rule)."""
    return max(radius - 2 * tol, 0.0) if touching else radius + tol


class SegmentChecker:
    """Tests segments against a map's obstacles the way legal moves are tested (see
    :func:`segments_clear`); the spatial index is built once, so later stages can call it often."""

    def __init__(self, map_model: MapModel, radius: float, touching: bool = False):
        import shapely

        self.model, self.radius = map_model, radius
        xmin, ymin, xmax, ymax = map_model.bounds
        self.tol = 1e-9 * max(1.0, abs(xmin), abs(ymin), abs(xmax), abs(ymax))
        self.reach = _obstacle_reach(radius, self.tol, touching)  # see free_and_moves
        if map_model.raster is not None:
            r = map_model.raster
            self.blocked = np.ascontiguousarray(r.blocked, dtype=np.bool_)
            self.sat = np.zeros((r.height + 1, r.width + 1), dtype=np.int64)
            self.sat[1:, 1:] = self.blocked.cumsum(0).cumsum(1)
            return
        edges = _edges(map_model.polygons)
        self.edge_tree = shapely.STRtree(shapely.linestrings(edges)) if len(edges) else None
        self.poly_tree = shapely.STRtree(map_model.polygons) if map_model.polygons else None
        self.area = None
        if map_model.boundary_is_wall:
            self.area = (
                map_model.boundary if map_model.boundary is not None else shapely.box(*map_model.bounds)
            )
            shapely.prepare(self.area)
            self.ring_tree = shapely.STRtree(shapely.linestrings(_edges([self.area])))

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        radius, tol = self.radius, self.tol
        a = np.ascontiguousarray(a, dtype=float).reshape(-1, 2)
        b = np.ascontiguousarray(b, dtype=float).reshape(-1, 2)
        if self.model.raster is not None:
            from covcli._movemap_kernels import raster_segments_clear

            r = self.model.raster
            ok = raster_segments_clear(self.blocked, self.sat, r.resolution, r.origin[0], r.origin[1],
                                       a[:, 0].copy(), a[:, 1].copy(), b[:, 0].copy(), b[:, 1].copy(), self.reach)  # fmt: skip
            bx0, by0, bx1, by1 = r.bounds
            for p in (a, b):
                ok &= (p[:, 0] - bx0 >= radius - tol) & (bx1 - p[:, 0] >= radius - tol)
                ok &= (p[:, 1] - by0 >= radius - tol) & (by1 - p[:, 1] >= radius - tol)
            return ok
        import shapely

        segs = shapely.linestrings(np.stack([a, b], axis=1))
        bad = _near(self.edge_tree, segs, self.reach)
        if self.poly_tree is not None:
            bad |= _near(self.poly_tree, segs, 0.0)
        if self.area is not None:
            bad |= ~shapely.covers(self.area, segs)
            if radius > 2 * tol:
                bad |= _near(self.ring_tree, segs, radius - 2 * tol)
        return ~bad


def segments_clear(map_model: MapModel, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """For segments a[i] -> b[i] (arrays (n, 2)) whose end points are free: True where the segment,
    widened by the radius, touches no obstacle and stays inside a boundary wall (the same test
    as for legal moves). Later stages use it to check paths that leave the cell centres."""
    return SegmentChecker(map_model, radius)(a, b)


def _mirror_moves(free: np.ndarray, forward: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Full 8-bit masks from the legality of the four forward moves (index into FORWARD_MOVES).

    A forward move k from cell a to b = a + d_k is the same segment as move OPPOSITE[k] from b to
    a, so setting both bits from one test makes the map symmetric by construction.
    """
    ny, nx = shape
    moves = np.zeros(shape, dtype=np.uint8)
    for n, k in enumerate(FORWARD_MOVES):
        legal = forward[n]
        moves |= legal.astype(np.uint8) << np.uint8(k)
        # cell b = a + d: shift the legal mask by d to land on b, and set the opposite bit there
        dx, dy = int(MOVE_DX[k]), int(MOVE_DY[k])
        back = np.zeros(shape, dtype=bool)
        src = legal[max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)]
        back[max(0, dy) : ny - max(0, -dy), max(0, dx) : nx - max(0, -dx)] = src
        moves |= back.astype(np.uint8) << np.uint8(OPPOSITE[k])
    return moves


def _candidate_moves(free: np.ndarray, shape: tuple[int, int]) -> list[np.ndarray]:
    """For each forward move: mask of cells whose move stays in the grid and joins two free cells."""
    ny, nx = shape
    inside = neighbour_valid(shape)
    out = []
    for k in FORWARD_MOVES:
        dx, dy = int(MOVE_DX[k]), int(MOVE_DY[k])
        target_free = np.zeros(shape, dtype=bool)
        target_free[max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)] = free[
            max(0, dy) : ny - max(0, -dy), max(0, dx) : nx - max(0, -dx)
        ]
        out.append(inside[..., k] & free & target_free)
    return out


# ------------------------------------------------------------------------------------ vector maps


def _edges(polygons) -> np.ndarray:
    """All ring edges of the polygons as an (m, 2, 2) array of segment end points."""

    chunks = []
    for poly in polygons:
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)
            chunks.append(np.stack([xy[:-1], xy[1:]], axis=1))
    return np.concatenate(chunks) if chunks else np.zeros((0, 2, 2))


def _near(tree, geoms, distance: float) -> np.ndarray:
    """Boolean per geometry: within ``distance`` of some geometry in the tree."""
    hit = np.zeros(len(geoms), dtype=bool)
    if tree is None or len(geoms) == 0:
        return hit
    pairs = tree.query(geoms, predicate="dwithin", distance=distance)
    hit[pairs[0]] = True
    return hit


def _vector_free_and_forward(
    map_model: MapModel, grid: GridGeometry, radius: float, tol: float, reach: float
):
    import shapely

    edges = _edges(map_model.polygons)
    edge_tree = shapely.STRtree(shapely.linestrings(edges)) if len(edges) else None
    poly_tree = shapely.STRtree(map_model.polygons) if map_model.polygons else None
    boundary = map_model.boundary
    ring_tree = None
    if boundary is not None:
        shapely.prepare(boundary)
        ring_tree = shapely.STRtree(shapely.linestrings(_edges([boundary])))
    xmin, ymin, xmax, ymax = map_model.bounds

    cx, cy = grid.centres()
    points = shapely.points(cx.ravel(), cy.ravel())
    # Obstacles: the centre must lie outside every polygon and farther than the radius from its edges.
    blocked = _near(edge_tree, points, reach)
    if poly_tree is not None:
        blocked[unique(poly_tree.query(points, predicate="intersects")[0])] = True
    # Boundary: the centre must lie inside; as a wall, the whole disk (touching allowed).
    x, y = cx.ravel(), cy.ravel()
    inside = (x >= xmin - tol) & (x <= xmax + tol) & (y >= ymin - tol) & (y <= ymax + tol)
    if map_model.boundary_is_wall and boundary is None:
        r = radius - tol
        inside &= (x - xmin >= r) & (xmax - x >= r) & (y - ymin >= r) & (ymax - y >= r)
    if boundary is not None:
        inside &= shapely.covers(boundary, points)
        if map_model.boundary_is_wall and radius > 2 * tol:
            inside &= ~_near(ring_tree, points, radius - 2 * tol)
    free = (~blocked & inside).reshape(grid.shape)

    forward = []
    for k, candidate in zip(FORWARD_MOVES, _candidate_moves(free, grid.shape)):
        iy, ix = np.nonzero(candidate)
        ax, ay = cx[iy, ix], cy[iy, ix]
        bx = ax + MOVE_DX[k] * grid.cell_size
        by = ay + MOVE_DY[k] * grid.cell_size
        segs = shapely.linestrings(np.stack([np.stack([ax, ay], -1), np.stack([bx, by], -1)], axis=1))
        bad = _near(edge_tree, segs, reach)
        if boundary is not None and map_model.boundary_is_wall:
            # A rectangle is convex, so segments between inside centres stay inside; a polygon may not be.
            bad |= ~shapely.covers(boundary, segs)
            if radius > 2 * tol:
                bad |= _near(ring_tree, segs, radius - 2 * tol)
        legal = np.zeros(grid.shape, dtype=bool)
        legal[iy[~bad], ix[~bad]] = True
        forward.append(legal)
    return free, forward


# ------------------------------------------------------------------------------------ raster maps


def _raster_free_and_forward(
    map_model: MapModel, grid: GridGeometry, radius: float, tol: float, reach: float
):
    from covcli._movemap_kernels import raster_free, raster_segments_clear

    raster = map_model.raster
    blocked = np.ascontiguousarray(raster.blocked, dtype=np.bool_)
    # summed-area table with a zero border: sat[j, i] = blocked pixels in rows < j, columns < i
    sat = np.zeros((raster.height + 1, raster.width + 1), dtype=np.int64)
    sat[1:, 1:] = blocked.cumsum(0).cumsum(1)
    ox, oy = raster.origin
    bx0, by0, bx1, by1 = raster.bounds
    cx, cy = grid.centres()
    x, y = cx.ravel(), cy.ravel()
    res = raster.resolution
    obstacle_clear = raster_free(blocked, sat, res, ox, oy, x, y, reach)
    # The raster's extent is the boundary wall: the disk must stay inside it (touching allowed).
    r = radius - tol
    inside = (x - bx0 >= r) & (bx1 - x >= r) & (y - by0 >= r) & (by1 - y >= r)
    free = (obstacle_clear & inside).reshape(grid.shape)

    forward = []
    for k, candidate in zip(FORWARD_MOVES, _candidate_moves(free, grid.shape)):
        iy, ix = np.nonzero(candidate)
        ax, ay = cx[iy, ix], cy[iy, ix]
        bx = ax + MOVE_DX[k] * grid.cell_size
        by = ay + MOVE_DY[k] * grid.cell_size
        ok = raster_segments_clear(blocked, sat, res, ox, oy, ax, ay, bx, by, reach)
        legal = np.zeros(grid.shape, dtype=bool)
        legal[iy[ok], ix[ok]] = True
        forward.append(legal)
    return free, forward


# ------------------------------------------------------------------------------------ components


def count_components(free: np.ndarray, moves: np.ndarray) -> int:
    """Connected components of the free cells under the legal moves (isolated free cells count).

    Union-find in numpy: hook each edge's larger root onto the smaller one, then jump pointers to
    the roots, until no edge joins two roots. Labels only decrease, so it terminates.
    """
    ny, nx = free.shape
    parent = np.arange(free.size, dtype=np.int64)
    flat_moves = moves.ravel()
    a_list, b_list = [], []
    for k in FORWARD_MOVES:
        a = np.nonzero(flat_moves & np.uint8(1 << k))[0]
        a_list.append(a)
        b_list.append(a + int(MOVE_DY[k]) * nx + int(MOVE_DX[k]))
    a = np.concatenate(a_list) if a_list else np.zeros(0, np.int64)
    b = np.concatenate(b_list) if b_list else np.zeros(0, np.int64)
    while True:
        ra, rb = parent[a], parent[b]
        differ = ra != rb
        if not differ.any():
            break
        ra, rb = ra[differ], rb[differ]
        low = np.minimum(ra, rb)
        np.minimum.at(parent, np.maximum(ra, rb), low)
        while True:  # pointer jumping until every node points at its root
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
        a, b = a[differ], b[differ]
    return int(unique(parent[free.ravel()]).size)


def _obstacle_spec(map_model: MapModel) -> ObstacleSpec:
    def ring(coords) -> list[tuple[float, float]]:
        return [(float(x), float(y)) for x, y in list(coords)[:-1]]

    polygons = [
        PolygonSpec(exterior=ring(p.exterior.coords), holes=[ring(h.coords) for h in p.interiors])
        for p in map_model.polygons
    ]
    raster = None
    if map_model.raster is not None:
        r = map_model.raster
        chars = np.where(r.blocked, ord("#"), ord(".")).astype(np.uint8)
        raster = RasterSpec(
            origin=(float(r.origin[0]), float(r.origin[1])),
            resolution=float(r.resolution),
            width=r.width,
            height=r.height,
            rows=[row.tobytes().decode("ascii") for row in chars],
        )
    boundary = ring(map_model.boundary.exterior.coords) if map_model.boundary is not None else None
    return ObstacleSpec(
        polygons=polygons, raster=raster, boundary=boundary, boundary_is_wall=map_model.boundary_is_wall
    )
