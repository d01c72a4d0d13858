"""The movement map against the report and against a slow, obviously-correct shapely reference."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.artefacts import to_text
from covcli.grid import MOVE_DX, MOVE_DY, OPPOSITE, GridGeometry
from covcli.maps import MapModel, RasterObstacles, load_map
from covcli.movemap import count_components, free_and_moves, movement_map

from .conftest import ARENA

# ------------------------------------------------------------------------------ the reference


def reference_movemap(map_model: MapModel, grid: GridGeometry, radius: float):
    """Cell by cell and move by move with shapely buffers, as the report describes (section 2.3).

    Returns (free, moves, ambiguous_cells, ambiguous_moves): the last two mark tests whose true
    clearance lies within BAND of the radius, where a polygonal buffer cannot decide "touching".
    """
    if map_model.raster is not None:
        r = map_model.raster
        jj, ii = np.nonzero(r.blocked)
        x0, y0 = r.origin
        boxes = [shapely.box(x0 + i * r.resolution, y0 + j * r.resolution,
                             x0 + (i + 1) * r.resolution, y0 + (j + 1) * r.resolution) for j, i in zip(jj, ii)]  # fmt: skip
        obstacles = shapely.union_all(boxes) if boxes else shapely.GeometryCollection()
        area = shapely.box(*r.bounds)
        wall = True
    else:
        obstacles = (
            shapely.union_all(map_model.polygons) if map_model.polygons else shapely.GeometryCollection()
        )
        area = map_model.boundary if map_model.boundary is not None else shapely.box(*map_model.bounds)
        wall = map_model.boundary_is_wall
    band = 1e-3 * radius + 1e-7

    def clear(shape_centre, body):
        """(clear?, ambiguous?) of a disk or capsule against obstacles and the boundary."""
        ok = obstacles.is_empty or not body.intersects(obstacles)
        d = shape_centre.distance(obstacles) if not obstacles.is_empty else np.inf
        amb = abs(d - radius) < band
        if wall:
            ok = ok and area.covers(body)
            amb = amb or abs(shape_centre.distance(area.exterior) - radius) < band
        return ok, amb

    ny, nx = grid.shape
    free = np.zeros((ny, nx), bool)
    amb_cells = np.zeros((ny, nx), bool)
    for iy in range(ny):
        for ix in range(nx):
            c = shapely.Point(grid.centre(ix, iy))
            inside = area.covers(c)
            body = c.buffer(radius, quad_segs=64) if radius > 0 else c
            ok, amb = clear(c, body)
            free[iy, ix] = inside and ok
            amb_cells[iy, ix] = amb or abs(c.distance(area.exterior)) < 1e-7
    moves = np.zeros((ny, nx), np.uint8)
    amb_moves = np.zeros((ny, nx, 8), bool)
    for iy in range(ny):
        for ix in range(nx):
            for k in range(8):
                tx, ty = ix + MOVE_DX[k], iy + MOVE_DY[k]
                if not (0 <= tx < nx and 0 <= ty < ny):
                    continue
                if amb_cells[iy, ix] or amb_cells[ty, tx]:
                    amb_moves[iy, ix, k] = True
                if not (free[iy, ix] and free[ty, tx]):
                    continue
                seg = shapely.LineString([grid.centre(ix, iy), grid.centre(tx, ty)])
                body = seg.buffer(radius, quad_segs=64) if radius > 0 else seg
                ok, amb = clear(seg, body)
                amb_moves[iy, ix, k] |= amb
                if ok:
                    moves[iy, ix] |= 1 << k
    return free, moves, amb_cells, amb_moves


def assert_matches_reference(map_model, grid, radius):
    free, moves = free_and_moves(map_model, grid, radius)
    ref_free, ref_moves, amb_cells, amb_moves = reference_movemap(map_model, grid, radius)
    decided = ~amb_cells
    bad = np.argwhere((free != ref_free) & decided)
    assert bad.size == 0, f"free mask differs from the reference at (iy, ix) {bad[:5].tolist()}"
    for k in range(8):
        got = (moves >> k) & 1
        want = (ref_moves >> k) & 1
        bad = np.argwhere((got != want) & ~amb_moves[..., k])
        assert bad.size == 0, f"move {k} differs from the reference at (iy, ix) {bad[:5].tolist()}"
    assert_symmetric(moves)
    # every legal move joins two free cells
    for k in range(8):
        iy, ix = np.nonzero((moves >> k) & 1)
        assert free[iy, ix].all() and free[iy + MOVE_DY[k], ix + MOVE_DX[k]].all()
    return free, moves, decided.mean()


def assert_symmetric(moves):
    ny, nx = moves.shape
    for k in range(8):
        iy, ix = np.nonzero((moves >> k) & 1)
        ty, tx = iy + MOVE_DY[k], ix + MOVE_DX[k]
        assert ((ty >= 0) & (ty < ny) & (tx >= 0) & (tx < nx)).all()
        assert ((moves[ty, tx] >> OPPOSITE[k]) & 1).all(), f"move {k} is not symmetric"


# ------------------------------------------------------------------------------ generated maps

coord = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def vector_maps(draw):
    width = draw(st.floats(1.5, 5.0))
    height = draw(st.floats(1.5, 5.0))
    polygons = []
    for _ in range(draw(st.integers(0, 6))):  # walls: tape strips of random width
        a = (draw(coord) * width, draw(coord) * height)
        b = (draw(coord) * width, draw(coord) * height)
        assume(np.hypot(a[0] - b[0], a[1] - b[1]) > 1e-3)
        w = draw(st.floats(0.01, 0.3))
        polygons.append(shapely.LineString([a, b]).buffer(w / 2, cap_style="square", join_style="mitre"))
    for _ in range(draw(st.integers(0, 4))):  # star-shaped polygons (valid by construction)
        cx, cy = draw(coord) * width, draw(coord) * height
        n = draw(st.integers(3, 8))
        radii = [draw(st.floats(0.05, 0.8)) for _ in range(n)]
        angles = np.sort(np.array([draw(st.floats(0, 1)) for _ in range(n)])) * 2 * np.pi
        assume(np.all(np.diff(np.concatenate([angles, [angles[0] + 2 * np.pi]])) > 1e-2))
        pts = [(cx + r * np.cos(t), cy + r * np.sin(t)) for r, t in zip(radii, angles)]
        poly = shapely.Polygon(pts)
        assume(poly.is_valid and poly.area > 1e-4)
        polygons.append(poly)
    for _ in range(draw(st.integers(0, 2))):  # round pillars
        polygons.append(
            shapely.Point(draw(coord) * width, draw(coord) * height).buffer(draw(st.floats(0.05, 0.5)))
        )
    for _ in range(draw(st.integers(0, 12))):  # small clutter between cell centres: near-misses for moves
        x, y, size = draw(coord) * width, draw(coord) * height, draw(st.floats(0.005, 0.08))
        if draw(st.booleans()):
            polygons.append(shapely.Point(x, y).buffer(size, quad_segs=4))
        else:
            polygons.append(shapely.box(x - size, y - size, x + size, y + size))
    boundary = None
    if draw(st.booleans()):
        # a boundary polygon: the bounding box with one corner pushed in (not convex)
        fx, fy = draw(st.floats(0.2, 0.8)), draw(st.floats(0.2, 0.8))
        boundary = shapely.Polygon([(0, 0), (width, 0), (width, height * fy), (width * fx, height * fy),
                                    (width * fx, height), (0, height)])  # fmt: skip
    model = MapModel(
        name="generated",
        format="covcli-yaml",
        bounds=(0.0, 0.0, width, height),
        polygons=polygons,
        boundary=boundary,
        boundary_is_wall=draw(st.booleans()),
    )
    radius = draw(st.one_of(st.just(0.0), st.floats(0.02, 0.4)))
    cell = draw(st.floats(max(0.2, 2 * radius * 0.5), 1.0))
    return model, cell, radius


@st.composite
def raster_maps(draw):
    h = draw(st.integers(2, 18))
    w = draw(st.integers(2, 18))
    density = draw(st.floats(0.0, 0.5))
    seed = draw(st.integers(0, 2**31))
    blocked = np.random.default_rng(seed).random((h, w)) < density
    res = draw(st.sampled_from([0.05, 0.1, 0.25, 1.0]))
    origin = (draw(st.floats(-5, 5)), draw(st.floats(-5, 5)))
    raster = RasterObstacles(blocked=blocked, resolution=res, origin=origin)
    model = MapModel(name="raster", format="ros", bounds=raster.bounds, raster=raster, boundary_is_wall=True)
    # cells of 1..4 pixels, or an arbitrary size; radii up to about one cell
    pixels = draw(st.one_of(st.integers(1, 4).map(float), st.floats(0.7, 4.0)))
    cell = pixels * res
    radius = draw(st.one_of(st.just(0.0), st.floats(0.01, 1.0))) * cell
    assume(cell <= min(w, h) * res)
    return model, cell, radius


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)
@given(vector_maps())
def test_vector_movemap_matches_shapely_reference(case):
    model, cell, radius = case
    xmin, ymin, xmax, ymax = model.bounds
    grid = GridGeometry.covering(xmin, ymin, xmax, ymax, cell)
    _, _, decided = assert_matches_reference(model, grid, radius)
    assert decided >= 0.25  # the comparison is not vacuous


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)
@given(raster_maps())
def test_raster_movemap_matches_shapely_reference(case):
    model, cell, radius = case
    grid = GridGeometry.covering(*model.bounds, cell)
    assert_matches_reference(model, grid, radius)


@pytest.mark.slow
@settings(
    max_examples=1500,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(st.one_of(vector_maps(), raster_maps()))
def test_movemap_matches_reference_many_maps(case):
    model, cell, radius = case
    grid = GridGeometry.covering(*model.bounds, cell)
    assert_matches_reference(model, grid, radius)


# ------------------------------------------------------------------------------ components


def reference_components(free, moves):
    ny, nx = free.shape
    seen = np.zeros_like(free, dtype=bool)
    count = 0
    for start in zip(*np.nonzero(free)):
        if seen[start]:
            continue
        count += 1
        seen[start] = True
        queue = deque([start])
        while queue:
            y, x = queue.popleft()
            for k in range(8):
                if (moves[y, x] >> k) & 1:
                    t = (y + MOVE_DY[k], x + MOVE_DX[k])
                    if not seen[t]:
                        seen[t] = True
                        queue.append(t)
    return count


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.floats(0, 0.6), st.floats(0, 1), st.integers(0, 2**31))
def test_component_count_matches_bfs(ny, nx, p_blocked, p_move, seed):
    rng = np.random.default_rng(seed)
    free = rng.random((ny, nx)) >= p_blocked
    moves = np.zeros((ny, nx), np.uint8)
    for k in range(8):
        if OPPOSITE[k] < k:
            continue  # set each pair once, symmetric
        iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
        ty, tx = iy + MOVE_DY[k], ix + MOVE_DX[k]
        ok = (ty >= 0) & (ty < ny) & (tx >= 0) & (tx < nx)
        ok[ok] &= free[iy[ok], ix[ok]] & free[ty[ok], tx[ok]]
        ok &= rng.random((ny, nx)) < p_move
        moves[ok] |= np.uint8(1 << k)
        moves[ty[ok], tx[ok]] |= np.uint8(1 << OPPOSITE[k])
    assert count_components(free, moves) == reference_components(free, moves)


def test_component_count_on_a_long_serpentine():
    # A one-cell-wide snake through a 60 x 60 grid: the worst case for label propagation.
    ny = nx = 60
    free = np.zeros((ny, nx), bool)
    free[::2, :] = True
    for row in range(1, ny, 2):
        free[row, nx - 1 if row % 4 == 1 else 0] = True
    model = MapModel(name="snake", format="ros", bounds=(0, 0, nx, ny),
                     raster=RasterObstacles(blocked=~free, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    assert mm.counts.components == 1
    assert mm.counts.free_cells == int(free.sum())


# ------------------------------------------------------------------------------ the report's arena


@pytest.fixture(scope="module")
def arena():
    return load_map(ARENA)


@pytest.mark.parametrize(("cell", "free_cells"), [(0.6, 39), (0.5, 64), (0.4, 85), (0.3, 173), (0.2, 306)])
def test_arena_free_cells_match_the_report(arena, cell, free_cells):
    mm = movement_map(arena, cell_size=cell, robot_radius=0.10)
    assert mm.counts.free_cells == free_cells


@pytest.mark.parametrize("cell", [0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6])
def test_arena_is_one_component_up_to_0_6(arena, cell):
    assert movement_map(arena, cell_size=cell, robot_radius=0.10).counts.components == 1


@pytest.mark.parametrize("cell", [0.7, 0.8, 0.9, 1.0])
def test_arena_splits_for_larger_cells(arena, cell):
    assert movement_map(arena, cell_size=cell, robot_radius=0.10).counts.components > 1


def test_robot_radius_reaches_the_geometry(arena):
    counts = [movement_map(arena, cell_size=0.3, robot_radius=r).counts for r in (0.0, 0.05, 0.10, 0.14)]
    free = [c.free_cells for c in counts]
    moves = [c.legal_moves for c in counts]
    assert free == sorted(free, reverse=True) and len(set(free)) > 1
    assert moves == sorted(moves, reverse=True) and len(set(moves)) == 4


def test_reruns_are_byte_identical(arena):
    a = to_text(movement_map(arena, cell_size=0.3))
    b = to_text(movement_map(load_map(ARENA), cell_size=0.3))
    assert a == b


def test_default_cell_is_the_robot_diameter(arena):
    mm = movement_map(arena)
    assert mm.grid.cell_size == pytest.approx(0.2) and mm.robot_radius == 0.1


# ------------------------------------------------------------------------------ exact semantics


def _one_box_map(boundary_is_wall=True):
    return MapModel(name="box", format="covcli-yaml", bounds=(0.0, 0.0, 4.0, 1.0),
                    polygons=[shapely.box(2.0, 0.0, 2.1, 1.0)], boundary_is_wall=boundary_is_wall)  # fmt: skip


def test_touching_an_obstacle_blocks_but_touching_the_boundary_does_not():
    # Cells of 0.5: centres at x = 1.75 and 2.35 are exactly 0.25 from the wall [2.0, 2.1];
    # centres at y = 0.25 and 0.75 are exactly 0.25 from the boundary.
    mm = movement_map(_one_box_map(), cell_size=0.5, robot_radius=0.25)
    free = np.array(mm.free, bool)
    assert free[:, :3].all()  # x = 0.25 .. 1.25 : they touch the boundary only
    assert not free[:, 3].any()  # x = 1.75: touches the wall
    assert not free[:, 4].any()  # x = 2.25: inside the wall's reach
    assert free[:, 5:].all()


def test_boundary_wall_blocks_cells_sticking_out():
    model = MapModel(name="room", format="covcli-yaml", bounds=(0.0, 0.0, 1.0, 1.0), boundary_is_wall=True)
    assert movement_map(model, cell_size=0.4, robot_radius=0.1).counts.free_cells == 4  # 3 x 3 grid
    model.boundary_is_wall = False  # then only the centres must lie in the closed bounds
    assert movement_map(model, cell_size=0.4, robot_radius=0.1).counts.free_cells == 9  # centres at 1.0: kept
    model.bounds = (0.0, 0.0, 0.9, 0.9)
    assert (
        movement_map(model, cell_size=0.4, robot_radius=0.1).counts.free_cells == 4
    )  # centres at 1.0: outside


def test_octile_semantics_on_a_moving_ai_style_map():
    # One blocked pixel in a 3 x 3 map: diagonal moves that cut its corner are illegal.
    blocked = np.zeros((3, 3), bool)
    blocked[1, 1] = True
    model = MapModel(name="m", format="movingai", bounds=(0, 0, 3, 3),
                     raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=1.0, robot_radius=0.25)
    moves = np.array(mm.moves)
    assert mm.counts.free_cells == 8
    # corner (0, 0): right and up are legal, up-right runs through the blocked pixel
    assert moves[0][0] == (1 << 1) | (1 << 2)
    # edge middle (1, 0): left and right only; its diagonals cut the blocked pixel's corners
    assert moves[0][1] == (1 << 0) | (1 << 1)


def test_a_cell_may_span_several_pixels():
    blocked = np.zeros((8, 8), bool)
    blocked[:, 4] = True  # a one-pixel wall splitting the map
    blocked[6:, 4] = False  # with a gap at the top
    model = MapModel(name="m", format="ros", bounds=(0, 0, 0.8, 0.8),
                     raster=RasterObstacles(blocked=blocked, resolution=0.1, origin=(0.0, 0.0)))  # fmt: skip
    mm = movement_map(model, cell_size=0.2, robot_radius=0.05)
    assert (mm.grid.nx, mm.grid.ny) == (4, 4)
    assert mm.counts.components == 1


def test_bad_parameters_are_clear_errors(arena):
    for kwargs, message in [
        ({"cell_size": 0.0}, "cell size"),
        ({"cell_size": -1.0}, "cell size"),
        ({"cell_size": 10.0}, "larger than the map"),
        ({"robot_radius": -0.1}, "robot radius"),
        ({"cell_size": float("nan")}, "cell size"),
    ]:
        with pytest.raises(CovcliError, match=message):
            movement_map(arena, **kwargs)


def test_a_point_on_a_cell_edge_belongs_to_the_cell_above_and_right():
    grid = GridGeometry.covering(-3.0, -1.5, 3.0, 1.5, 0.2)
    # (-0.2 + 3) / 0.2 is 13.999999999999998 in floating point; the pose still lies in column 14
    assert grid.cell_of(-0.2, -1.3) == (14, 1)
    assert grid.cell_of(-3.0, -1.5) == (0, 0)
    assert grid.cell_of(2.9999, 1.4999) == (29, 14)
    assert grid.cell_of(3.0, 0.0) is None


@pytest.mark.parametrize("kind", ["raster", "vector"])
def test_touching_an_obstacle_blocks_unless_asked(kind):
    """The report's rule (a disk touching an obstacle is blocked) by default; ``touching=True``
    (STC's sub-cells) lets a disk touch but not cross it, for pixels and polygons alike."""
    if kind == "raster":
        blocked = np.zeros((2, 4), bool)
        blocked[:, 2:] = True  # x >= 2 is blocked
        model = MapModel(name="t", format="movingai", bounds=(0, 0, 4, 2),
                         raster=RasterObstacles(blocked=blocked, resolution=1.0, origin=(0.0, 0.0)))  # fmt: skip
    else:
        model = MapModel(name="t", format="native", bounds=(0, 0, 4, 2), polygons=[shapely.box(2, 0, 4, 2)])
    grid = GridGeometry(0.0, 0.0, 0.5, 8, 4)  # centres at 0.25, 0.75, ...: 1.75 is 0.25 from x = 2
    strict, _ = free_and_moves(model, grid, 0.25)
    touch, _ = free_and_moves(model, grid, 0.25, touching=True)
    assert strict[:, :3].all() and not strict[:, 3:].any()
    assert touch[:, :4].all() and not touch[:, 4:].any()
    closer, _ = free_and_moves(model, grid, 0.26, touching=True)  # a disk that crosses: blocked
    assert closer[1:3, 1:3].all() and not closer[:, 3:].any()  # (0.26 is too near the boundary too)
