"""Vector maps in the formats GIS and coverage-planning tools write: GeoJSON and WKT (via shapely).

GeoJSON (``.geojson``, or ``.json`` holding a FeatureCollection), coordinates in metres in the
map's frame; each feature's ``role`` property says what it is (without one: polygons are
obstacles, line strings walls, points starts):

- ``boundary``: a Polygon, the area to cover; the robot stays inside it; its holes are obstacles;
- ``obstacle``: a Polygon or MultiPolygon the robot must not touch;
- ``wall``: a LineString (or MultiLineString) widened by its ``width`` property (metres), the way
  tape on a lab floor is drawn;
- ``start``: a Point, a robot's start; properties ``heading`` (degrees, default 0) and
  ``start_set`` (the set's name, default ``default``), in the order listed.

The collection's own ``name`` names the map (else the file name), and its ``properties`` may give
``robot_radius``, ``cell_size`` and ``boundary_is_wall`` as a covcli map does. Without a boundary
the map covers the bounding box of every feature.

WKT (``.wkt``): one Polygon or MultiPolygon, the area to cover (a field); holes are obstacles.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from covcli import CovcliError
from covcli.canonical import sha256_of_bytes
from covcli.maps.model import MapModel

ROLES = ("boundary", "obstacle", "wall", "start")


def _fail(path: Path, where: str, what: str) -> CovcliError:
    return CovcliError(f"{path}: {where}: {what}")


def _valid(path: Path, geom, where: str):
    import shapely

    if geom.is_empty:
        raise _fail(path, where, "empty geometry")
    if not shapely.is_valid(geom):
        raise _fail(path, where, f"invalid geometry ({shapely.is_valid_reason(geom).lower()})")
    coords = shapely.get_coordinates(geom)
    if not all(math.isfinite(v) for v in coords.ravel()):
        raise _fail(path, where, "coordinates must be finite numbers")
    return geom


def _polygons(geom) -> list:
    return list(geom.geoms) if geom.geom_type == "MultiPolygon" else [geom]


def _model(path: Path, fmt: str, blob: bytes, name: str, boundary, obstacles: list, starts: dict,
           settings: dict) -> MapModel:  # fmt: skip
    """A MapModel from a free area's outline, obstacle polygons and start sets."""
    import shapely

    holes = []
    if boundary is not None:
        holes = [shapely.Polygon(ring) for ring in boundary.interiors]
        boundary = shapely.Polygon(boundary.exterior)
        bounds = tuple(float(v) for v in boundary.bounds)
    else:
        everything = [*obstacles, *(shapely.Point(p[:2]) for poses in starts.values() for p in poses)]
        if not everything:
            raise CovcliError(f"{path}: the map has no boundary and no features to take its extent from")
        bounds = tuple(float(v) for v in shapely.GeometryCollection(everything).bounds)
    if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
        raise CovcliError(f"{path}: the map's extent has no area")
    area = boundary if boundary is not None else shapely.box(*bounds)
    for set_name, poses in starts.items():
        for i, (x, y, _) in enumerate(poses):
            if not area.covers(shapely.Point(x, y)):
                raise CovcliError(f"{path}: start {set_name}[{i}] ({x:g}, {y:g}) lies outside the map")
    radius, cell = settings.get("robot_radius"), settings.get("cell_size")
    for key, value, zero in (("robot_radius", radius, True), ("cell_size", cell, False)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or value < 0 or (value == 0 and not zero)
        ):  # fmt: skip
            raise CovcliError(f"{path}: properties.{key} must be a number {'>= 0' if zero else '> 0'}")
    wall = settings.get("boundary_is_wall", True)
    if not isinstance(wall, bool):
        raise CovcliError(f"{path}: properties.boundary_is_wall must be true or false")
    return MapModel(
        name=str(name),
        format=fmt,
        bounds=bounds,
        polygons=[*holes, *obstacles],
        boundary=boundary,
        boundary_is_wall=wall,
        robot_radius=None if radius is None else float(radius),
        cell_size=None if cell is None else float(cell),
        start_sets=starts,
        source_hashes={"map": sha256_of_bytes(blob)},
    )


def read_geojson(path: Path, blob: bytes) -> MapModel:
    from shapely.geometry import shape

    try:
        data = json.loads(blob)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CovcliError(f"{path}: not valid JSON ({exc})"[:300]) from None
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise CovcliError(f"{path}: a GeoJSON map must be a FeatureCollection")
    features = data.get("features")
    if not isinstance(features, list):
        raise CovcliError(f"{path}: 'features' must be a list")
    settings = data.get("properties") or {}
    if not isinstance(settings, dict):
        raise CovcliError(f"{path}: 'properties' must be a mapping")
    boundary, obstacles, starts = None, [], {}
    for i, feature in enumerate(features):
        where = f"features[{i}]"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise _fail(path, where, "expected a Feature")
        props = feature.get("properties") or {}
        if not isinstance(props, dict):
            raise _fail(path, where, "'properties' must be a mapping")
        try:
            geom = shape(feature.get("geometry"))
        except Exception as exc:  # noqa: BLE001 - shapely raises several kinds for a bad geometry
            raise _fail(path, where, f"unreadable geometry ({exc})"[:200]) from None
        geom = _valid(path, geom, where)
        kind = geom.geom_type
        default = {"Polygon": "obstacle", "MultiPolygon": "obstacle", "LineString": "wall",
                   "MultiLineString": "wall", "Point": "start"}.get(kind)  # fmt: skip
        role = props.get("role", default)
        if role not in ROLES:
            raise _fail(path, where, f"role must be one of {', '.join(ROLES)}, got {role!r}"[:200])
        if role == "boundary":
            if kind != "Polygon":
                raise _fail(path, where, f"a boundary must be a Polygon, not a {kind}")
            if boundary is not None:
                raise _fail(path, where, "a second boundary (give one)")
            boundary = geom
        elif role == "obstacle":
            if kind not in ("Polygon", "MultiPolygon"):
                raise _fail(path, where, f"an obstacle must be a Polygon or MultiPolygon, not a {kind}")
            obstacles.extend(_polygons(geom))
        elif role == "wall":
            if kind not in ("LineString", "MultiLineString"):
                raise _fail(path, where, f"a wall must be a LineString, not a {kind}")
            width = props.get("width")
            if (
                isinstance(width, bool)
                or not isinstance(width, (int, float))
                or not (math.isfinite(width) and width > 0)
            ):
                raise _fail(path, where, "a wall needs a 'width' property (metres, > 0)")
            if geom.length <= 0:
                raise _fail(path, where, "wall has zero length")
            obstacles.extend(_polygons(geom.buffer(width / 2, cap_style="square", join_style="mitre")))
        else:
            if kind != "Point":
                raise _fail(path, where, f"a start must be a Point, not a {kind}")
            heading = props.get("heading", 0.0)
            if (
                isinstance(heading, bool)
                or not isinstance(heading, (int, float))
                or not math.isfinite(heading)
            ):
                raise _fail(path, where, "heading must be a number of degrees")
            set_name = str(props.get("start_set", "default"))
            starts.setdefault(set_name, []).append((float(geom.x), float(geom.y), float(heading)))
    name = data.get("name", path.stem)
    return _model(path, "geojson", blob, name, boundary, obstacles, starts, settings)


def read_wkt(path: Path, blob: bytes) -> MapModel:
    import shapely

    try:
        geom = shapely.from_wkt(blob.decode("utf-8").strip())
    except (UnicodeDecodeError, shapely.errors.ShapelyError) as exc:
        raise CovcliError(f"{path}: not readable WKT ({exc})"[:300]) from None
    geom = _valid(path, geom, "geometry")
    if geom.geom_type == "Polygon":
        return _model(path, "wkt", blob, path.stem, geom, [], {}, {})
    if geom.geom_type == "MultiPolygon":
        # several fields: the box around them, with everything outside them an obstacle
        box = shapely.box(*geom.bounds)
        outside = box.difference(geom)
        return _model(
            path, "wkt", blob, path.stem, box, _polygons(outside) if not outside.is_empty else [], {}, {}
        )
    raise CovcliError(
        f"{path}: a WKT map must be a POLYGON or MULTIPOLYGON (the area to cover), not {geom.geom_type}"
    )
