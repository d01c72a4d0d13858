"""covcli's native YAML map: vector obstacles in metres.

Example (``maps/*.yaml`` in the repository are complete examples)::

    name: my-lab
    bounds: {xmin: 0, ymin: 0, xmax: 8, ymax: 5}   # or  boundary: [[x, y], ...]  (a polygon)
    boundary_is_wall: true     # the robot's disk must stay inside the bounds (default true)
    robot_radius: 0.15         # optional defaults for `covcli movemap`
    cell_size: 0.3
    wall_width: 0.05           # default width of the walls below
    walls:                     # segments or polylines, widened to their width, with square ends
      - [[1, 0], [1, 3]]
      - {points: [[2, 5], [2, 3], [4, 3]], width: 0.1}
    obstacles:                 # polygons, rectangles, circles
      - [[5, 1], [6, 1], [5.5, 2]]
      - {polygon: [[0, 4], [1, 4], [1, 5], [0, 5]], holes: []}
      - {rectangle: [6, 3, 7, 4]}
      - {circle: [3, 1], radius: 0.3}
    start_sets:                # named sets of robot start poses [x, y, heading_deg]
      pair: [[0.5, 0.5, 90], [7.5, 4.5, -90]]

A wall ``[[x0, y0], [x1, y1]]`` of width w is the segment widened by w/2 on each side and extended by
w/2 past each end: the footprint of a strip of floor tape of width w laid from end to end.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from covcli import CovcliError
from covcli.artefact_checks import MAX_COORDINATE
from covcli.canonical import sha256_of_bytes
from covcli.maps.model import MapModel

_TOP_KEYS = {
    "covcli_map",
    "name",
    "bounds",
    "boundary",
    "boundary_is_wall",
    "robot_radius",
    "cell_size",
    "wall_width",
    "walls",
    "obstacles",
    "start_sets",
    "description",
}


def parse_yaml(blob: bytes, path: Path) -> dict:
    from covcli.input_files import parse_yaml as parse

    data = parse(blob, str(path))
    if not isinstance(data, dict):
        raise CovcliError(f"{path}: expected a YAML mapping of map keys (bounds, walls, obstacles, ...)")
    return data


class _Reader:
    """Small helpers that turn YAML values into numbers, naming the offending key on error."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, what: str) -> CovcliError:
        return CovcliError(f"{self.path}: {where}: {what}")

    def number(self, value: Any, where: str) -> float:
        try:
            number = (
                float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
            )
        except OverflowError:  # an integer too large for a float
            number = math.inf
        if not math.isfinite(number):
            raise self.fail(where, f"expected a finite number, got {repr(value)[:40]}")
        if abs(number) > MAX_COORDINATE:
            raise self.fail(
                where, f"{number:g} is beyond +-{MAX_COORDINATE:g}, larger than any map covcli handles"
            )
        return number

    def point(self, value: Any, where: str, size: int = 2) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != size:
            raise self.fail(where, f"expected [{', '.join('xyh'[:size])}], got {value!r}")
        return tuple(self.number(v, where) for v in value)

    def points(self, value: Any, where: str, at_least: int) -> list[tuple[float, float]]:
        if not isinstance(value, (list, tuple)) or len(value) < at_least:
            raise self.fail(where, f"expected a list of at least {at_least} [x, y] points")
        return [self.point(p, f"{where}[{i}]") for i, p in enumerate(value)]


def _valid_polygon(reader: _Reader, shell, holes, where: str):
    import shapely

    if shapely.MultiPoint(shell).convex_hull.area <= 0:  # collinear points: no polygon at all
        raise reader.fail(where, "polygon has zero area")
    poly = shapely.Polygon(shell, holes or None)
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        raise reader.fail(where, f"invalid polygon ({reason.lower()})")
    if poly.area <= 0:
        raise reader.fail(where, "polygon has zero area")
    return poly


def _obstacle(reader: _Reader, item: Any, where: str):
    import shapely

    if isinstance(item, list):
        return _valid_polygon(reader, reader.points(item, where, 3), None, where)
    if not isinstance(item, dict):
        raise reader.fail(
            where, "expected a polygon (list of points) or a mapping with polygon/rectangle/circle"
        )
    keys = set(item)
    if "polygon" in keys and keys <= {"polygon", "holes"}:
        shell = reader.points(item["polygon"], f"{where}.polygon", 3)
        raw_holes = item.get("holes") or []
        if not isinstance(raw_holes, list):
            raise reader.fail(f"{where}.holes", "expected a list of rings (lists of [x, y] points)")
        holes = [reader.points(h, f"{where}.holes[{i}]", 3) for i, h in enumerate(raw_holes)]
        return _valid_polygon(reader, shell, holes, where)
    if keys == {"rectangle"}:
        x0, y0, x1, y1 = reader.point(item["rectangle"], f"{where}.rectangle", 4)
        if not (x1 > x0 and y1 > y0):
            raise reader.fail(
                where, "rectangle must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin"
            )
        return shapely.box(x0, y0, x1, y1)
    if keys == {"circle", "radius"}:
        cx, cy = reader.point(item["circle"], f"{where}.circle")
        radius = reader.number(item["radius"], f"{where}.radius")
        if radius <= 0:
            raise reader.fail(where, "circle radius must be > 0")
        # 64 segments per quarter: the polygon is within 0.03 % of the radius of the true circle.
        return shapely.Point(cx, cy).buffer(radius, quad_segs=64)
    raise reader.fail(
        where, f"unknown obstacle keys {sorted(keys)} (use polygon/holes, rectangle or circle/radius)"
    )


def _wall(reader: _Reader, item: Any, where: str, default_width: float | None):
    import shapely

    if isinstance(item, dict):
        unknown = set(item) - {"points", "width"}
        if unknown:
            raise reader.fail(where, f"unknown wall keys {sorted(unknown)} (use points, width)")
        pts = reader.points(item.get("points"), f"{where}.points", 2)
        width = reader.number(item["width"], f"{where}.width") if "width" in item else default_width
    else:
        pts = reader.points(item, where, 2)
        width = default_width
    if width is None:
        raise reader.fail(where, "wall has no width (give 'width' or a top-level 'wall_width')")
    if width <= 0:
        raise reader.fail(where, "wall width must be > 0")
    line = shapely.LineString(pts)
    if line.length <= 0:
        raise reader.fail(where, "wall has zero length")
    return line.buffer(width / 2, cap_style="square", join_style="mitre")


def read_native(path: Path, blob: bytes) -> MapModel:
    import shapely

    data = parse_yaml(blob, path)
    reader = _Reader(path)
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise CovcliError(f"{path}: unknown keys {sorted(unknown)} in a covcli map")
    if "covcli_map" in data and data["covcli_map"] != 1:
        raise CovcliError(
            f"{path}: covcli_map format {data['covcli_map']!r} is not supported (this covcli reads 1)"
        )

    boundary = None
    if "boundary" in data:
        if "bounds" in data:
            raise CovcliError(f"{path}: give either 'bounds' or 'boundary', not both")
        boundary = _valid_polygon(reader, reader.points(data["boundary"], "boundary", 3), None, "boundary")
        bounds = tuple(float(v) for v in boundary.bounds)
    elif "bounds" in data:
        b = data["bounds"]
        if not isinstance(b, dict) or set(b) != {"xmin", "ymin", "xmax", "ymax"}:
            raise CovcliError(f"{path}: bounds: expected {{xmin, ymin, xmax, ymax}}")
        bounds = tuple(reader.number(b[k], f"bounds.{k}") for k in ("xmin", "ymin", "xmax", "ymax"))
        if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
            raise CovcliError(f"{path}: bounds: need xmax > xmin and ymax > ymin")
    else:
        raise CovcliError(f"{path}: a covcli map needs 'bounds' or 'boundary'")

    wall_width = reader.number(data["wall_width"], "wall_width") if "wall_width" in data else None
    if wall_width is not None and wall_width <= 0:
        raise CovcliError(f"{path}: wall_width must be > 0")
    polygons = []
    for i, item in enumerate(_list(reader, data, "walls")):
        polygons.append(_wall(reader, item, f"walls[{i}]", wall_width))
    for i, item in enumerate(_list(reader, data, "obstacles")):
        polygons.append(_obstacle(reader, item, f"obstacles[{i}]"))

    radius = _optional_positive(reader, data, "robot_radius", allow_zero=True)
    cell = _optional_positive(reader, data, "cell_size")

    boundary_is_wall = data.get("boundary_is_wall", True)
    if not isinstance(boundary_is_wall, bool):
        raise CovcliError(f"{path}: boundary_is_wall must be true or false")

    start_sets = {}
    raw_sets = data.get("start_sets") or {}
    if not isinstance(raw_sets, dict):
        raise CovcliError(f"{path}: start_sets: expected a mapping of name -> list of [x, y, heading_deg]")
    area = boundary if boundary is not None else shapely.box(*bounds)
    for name, poses in raw_sets.items():
        if not isinstance(poses, list) or not poses:
            raise CovcliError(f"{path}: start_sets.{name}: expected a non-empty list of [x, y, heading_deg]")
        parsed = [reader.point(p, f"start_sets.{name}[{i}]", 3) for i, p in enumerate(poses)]
        for i, (x, y, _) in enumerate(parsed):
            if not area.covers(shapely.Point(x, y)):
                raise CovcliError(f"{path}: start_sets.{name}[{i}]: pose ({x:g}, {y:g}) lies outside the map")
        start_sets[str(name)] = parsed

    name = data.get("name", path.stem)
    return MapModel(
        name=str(name),
        format="covcli-yaml",
        bounds=bounds,
        polygons=polygons,
        boundary=boundary,
        boundary_is_wall=boundary_is_wall,
        robot_radius=radius,
        cell_size=cell,
        start_sets=start_sets,
        source_hashes={"map": sha256_of_bytes(blob)},
    )


def _list(reader: _Reader, data: dict, key: str) -> list:
    value = data.get(key) or []
    if not isinstance(value, list):
        raise reader.fail(key, "expected a list")
    return value


def _optional_positive(reader: _Reader, data: dict, key: str, allow_zero: bool = False) -> float | None:
    if key not in data or data[key] is None:
        return None
    value = reader.number(data[key], key)
    if value < 0 or (value == 0 and not allow_zero):
        raise reader.fail(key, f"must be {'>= 0' if allow_zero else '> 0'}, got {value:g}")
    return value
