"""The in-memory map every reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RasterObstacles:
    """Blocked pixels of an occupancy image, in the map frame (row 0 at the bottom, y up)."""

    blocked: np.ndarray  # (height, width) bool
    resolution: float  # metres (or map units) per pixel
    origin: tuple[float, float]  # lower-left corner of pixel (0, 0)

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin
        return (x0, y0, x0 + self.width * self.resolution, y0 + self.height * self.resolution)


@dataclass
class MapModel:
    """A map: where the robots may go and what they must not touch.

    Exactly one of ``polygons`` (vector maps: shapely polygons, walls already widened) and
    ``raster`` describes the obstacles. ``bounds`` is the rectangle the grid covers; with
    ``boundary_is_wall`` the robot's disk must stay inside ``boundary`` (or the bounds when there is
    no boundary polygon); without it the bounds only say which area to cover.
    """

    name: str
    format: str  # "covcli-yaml" | "ros" | "movingai" | "geojson" | "wkt"
    bounds: tuple[float, float, float, float]
    polygons: list = field(default_factory=list)  # shapely Polygons
    raster: RasterObstacles | None = None
    boundary: object | None = None  # shapely Polygon
    boundary_is_wall: bool = True
    robot_radius: float | None = None  # default from the file, if it has one
    cell_size: float | None = None  # default from the file, if it has one
    start_sets: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    source_hashes: dict[str, str] = field(default_factory=dict)  # role -> sha256 of the bytes read
    source_files: list[str] = field(default_factory=list)  # files read besides the map file itself
    warnings: list[str] = field(default_factory=list)  # what a user should know (e.g. a scale assumed)

    def __post_init__(self):
        import math

        from covcli import CovcliError
        from covcli.artefact_checks import MAX_COORDINATE

        xmin, ymin, xmax, ymax = self.bounds
        if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in self.bounds):
            raise CovcliError(
                f"map {self.name!r}: bounds {list(self.bounds)} reach beyond +-{MAX_COORDINATE:g} map units"
            )
        if not (xmin < xmax and ymin < ymax):
            raise CovcliError(f"map {self.name!r}: bounds must have xmin < xmax and ymin < ymax")
