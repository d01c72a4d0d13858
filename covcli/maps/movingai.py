"""Moving AI benchmark ``.map`` files (https://movingai.com/benchmarks/formats.html).

The format has no scale: one character is ``scale`` metres (``--map-scale``, movemap parameter
``map_scale``), 1 m when none is given, with a warning, since a robot's mission time depends on it.
The default cell is one character and the default robot radius a quarter of one. Passable: ``.`` ``G`` ``S``; blocked: ``@`` ``O`` ``T`` ``W``. The file's first map line is
the top of the map: covcli's y points up, so the last line becomes row ``iy = 0``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covcli import CovcliError
from covcli.canonical import sha256_of_bytes
from covcli.maps.model import MapModel, RasterObstacles

PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")
_PASSABLE_CODES = np.frombuffer("".join(sorted(PASSABLE)).encode("ascii"), dtype=np.uint8)
#: Defaults for a format without scale, in characters: one cell per character, a robot half a
#: cell wide; and metres per character when no scale is given.
DEFAULT_CELL_SIZE = 1.0
DEFAULT_ROBOT_RADIUS = 0.25
DEFAULT_SCALE = 1.0


def read_movingai(path: Path, blob: bytes, scale: float | None = None) -> MapModel:
    try:
        text = blob.decode("ascii")
    except UnicodeDecodeError:
        raise CovcliError(f"{path}: not a Moving AI map (non-ASCII bytes)") from None
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    header: dict[str, str] = {}
    n = 0
    while n < len(lines) and lines[n].strip().lower() != "map":
        line = lines[n].strip()
        n += 1
        if not line:
            continue
        key, _, value = line.partition(" ")
        if key.lower() not in ("type", "height", "width"):
            raise CovcliError(f"{path}: not a Moving AI map (unexpected header line {n}: {line[:40]!r})")
        header[key.lower()] = value.strip()
    if n >= len(lines) or "height" not in header or "width" not in header:
        raise CovcliError(
            f"{path}: not a Moving AI map (needs 'type', 'height', 'width' and 'map' header lines)"
        )
    try:
        height, width = int(header["height"]), int(header["width"])
    except ValueError:
        raise CovcliError(f"{path}: height and width must be integers") from None
    if height < 1 or width < 1:
        raise CovcliError(f"{path}: height and width must be >= 1")
    rows = lines[n + 1 :]
    while rows and rows[-1] == "":
        rows.pop()
    if len(rows) != height:
        raise CovcliError(f"{path}: header says height {height} but the map has {len(rows)} lines")
    if any(len(row) != width for row in rows):  # before the array: a header may claim 10^19 columns
        j = next(j for j, row in enumerate(rows) if len(row) != width)
        raise CovcliError(
            f"{path}: map line {j + 1} has {len(rows[j])} characters, header says width {width}"
        )
    blocked = np.zeros((height, width), dtype=bool)
    for j, row in enumerate(rows):
        if len(row) != width:
            raise CovcliError(
                f"{path}: map line {j + 1} has {len(row)} characters, header says width {width}"
            )
        bad = set(row) - PASSABLE - BLOCKED
        if bad:
            raise CovcliError(f"{path}: map line {j + 1}: unknown terrain character {sorted(bad)[0]!r}")
        codes = np.frombuffer(row.encode("ascii"), dtype=np.uint8)
        blocked[j] = ~np.isin(codes, _PASSABLE_CODES)
    warnings = []
    if scale is None:
        scale = DEFAULT_SCALE
        warnings.append(
            f"{path.name}: Moving AI maps have no scale; taking {DEFAULT_SCALE:g} m per character "
            "(give --map-scale, or map_scale in the movemap config, for the real size)"
        )
    raster = RasterObstacles(blocked=blocked[::-1].copy(), resolution=scale, origin=(0.0, 0.0))
    return MapModel(
        name=path.stem,
        format="movingai",
        bounds=raster.bounds,
        raster=raster,
        boundary_is_wall=True,
        robot_radius=DEFAULT_ROBOT_RADIUS * scale,
        cell_size=DEFAULT_CELL_SIZE * scale,
        source_hashes={"map": sha256_of_bytes(blob)},
        warnings=warnings,
    )
