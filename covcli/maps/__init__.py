"""Map readers. :func:`load_map` picks the reader from the file's extension and content.

Formats:

- covcli's native YAML (``.yaml``/``.yml`` without an ``image`` key): bounds or a boundary polygon,
  polygon obstacles, walls as widened segments, named start sets (see ``native.py``);
- ROS map_server YAML + PGM/PNG (``.yaml`` with an ``image`` key; see ``ros.py``);
- Moving AI ``.map`` (see ``movingai.py``);
- GeoJSON (``.geojson``) and WKT (``.wkt``) vector maps (see ``vector.py``).
"""

from __future__ import annotations

from pathlib import Path

from covcli import CovcliError
from covcli.maps.model import MapModel, RasterObstacles

__all__ = ["MapModel", "RasterObstacles", "load_map", "detect_format", "map_model_from_artefact"]


def detect_format(path: Path, blob: bytes) -> str:
    """'movingai', 'ros', 'covcli-yaml', 'geojson' or 'wkt', from the extension, confirmed by the
    content."""
    ext = path.suffix.lower()
    head = blob[:256].lstrip().lower()
    if ext == ".geojson" or (ext == ".json" and b"featurecollection" in blob[:4096].lower()):
        return "geojson"
    if ext == ".wkt":
        return "wkt"
    if ext == ".map" or (ext not in (".yaml", ".yml") and head.startswith(b"type ")):
        return "movingai"
    if ext in (".yaml", ".yml"):
        from covcli.maps.native import parse_yaml

        data = parse_yaml(blob, path)
        return "ros" if "image" in data else "covcli-yaml"
    if ext in (".pgm", ".png"):
        raise CovcliError(
            f"{path}: an occupancy image needs its ROS map_server YAML (resolution, origin, thresholds); "
            "give the .yaml file"
        )
    raise CovcliError(
        f"{path}: unknown map format '{ext or '(no extension)'}' (expected covcli .yaml, ROS map_server .yaml, Moving AI .map, .geojson or .wkt)"
    )


def bundled_maps() -> list[Path]:
    """The example maps that come with covcli (in the package, so an installed wheel has them)."""
    return sorted((Path(__file__).parent / "bundled").glob("*.yaml"))


def check_map_scale(map_scale) -> None:
    import math

    if map_scale is None:
        return
    if (
        isinstance(map_scale, bool)
        or not isinstance(map_scale, (int, float))
        or not (math.isfinite(map_scale) and map_scale > 0)
    ):
        raise CovcliError(f"map scale must be a positive number of metres per character, got {map_scale!r}")


#: Map formats by name (``--format`` of ``covcli movemap -``).
FORMATS = ("covcli-yaml", "ros", "movingai", "geojson", "wkt")


def sniff_format(blob: bytes) -> str:
    """The format of a map read without a file name (standard input), from its content alone."""
    head = blob[:4096].lstrip()
    low = head.lower()
    if low.startswith(b"type ") or low.startswith(b"height "):
        return "movingai"
    if low.startswith(b"{"):
        if b"featurecollection" in low:
            return "geojson"
        raise CovcliError("standard input holds JSON that is not a GeoJSON FeatureCollection: give --format")
    if low.startswith((b"polygon", b"multipolygon")):
        return "wkt"
    from covcli.maps.native import parse_yaml

    data = parse_yaml(blob, Path("<stdin>"))
    return "ros" if isinstance(data, dict) and "image" in data else "covcli-yaml"


def load_map(path: str | Path, map_scale: float | None = None, fmt: str | None = None) -> MapModel:
    """Read any supported map file into a :class:`MapModel`. ``map_scale``: metres per character
    of a Moving AI map (the one format without a scale of its own). ``path`` '-' reads standard
    input, in format ``fmt`` (one of :data:`FORMATS`) or, without it, the one its content shows; a
    ROS map's image is then found relative to the current folder."""
    from covcli.input_files import read_input

    check_map_scale(map_scale)
    if fmt is not None and fmt not in FORMATS:
        raise CovcliError(f"unknown map format {fmt!r} (known: {', '.join(FORMATS)})")
    if str(path) == "-":
        import sys

        blob = sys.stdin.buffer.read()
        fmt = fmt or sniff_format(blob)
        path = Path.cwd() / "stdin"
    else:
        path = Path(path)
        blob = read_input(path, "map file")
        fmt = fmt or detect_format(path, blob)
    if map_scale is not None and fmt != "movingai":
        raise CovcliError(
            f"{path}: a map scale applies to Moving AI maps only (this {fmt} map has its own units)"
        )
    if fmt == "movingai":
        from covcli.maps.movingai import read_movingai

        return read_movingai(path, blob, map_scale)
    if fmt in ("geojson", "wkt"):
        from covcli.maps.vector import read_geojson, read_wkt

        return (read_geojson if fmt == "geojson" else read_wkt)(path, blob)
    if fmt == "ros":
        from covcli.maps.ros import read_ros

        return read_ros(path, blob)
    from covcli.maps.native import read_native

    return read_native(path, blob)


def map_model_from_artefact(artefact) -> MapModel:
    """The obstacle geometry carried by an artefact (movemap, division, plan) as a MapModel, so a
    later stage can check clearance without the original map file."""
    import numpy as np

    obs = artefact.obstacles
    raster = None
    polygons = []
    boundary = None
    if obs.raster is not None:
        r = obs.raster
        blocked = np.array([[ch == "#" for ch in row] for row in r.rows], dtype=bool)
        raster = RasterObstacles(blocked=blocked, resolution=r.resolution, origin=tuple(r.origin))
    else:
        import shapely

        try:
            polygons = [shapely.Polygon(p.exterior, p.holes or None) for p in obs.polygons]
            if obs.boundary is not None:
                boundary = shapely.Polygon(obs.boundary)
        except (ValueError, TypeError, shapely.errors.ShapelyError) as exc:
            raise CovcliError(f"the artefact's obstacles are damaged: {exc}"[:300]) from None
    return MapModel(
        name=artefact.map.name,
        format=artefact.map.format,
        bounds=tuple(artefact.map.bounds),
        polygons=polygons,
        raster=raster,
        boundary=boundary,
        boundary_is_wall=obs.boundary_is_wall,
    )
