"""ROS map_server maps: a YAML file naming an occupancy image (PGM, PNG, ...) and its geometry.

Keys: ``image`` (relative to the YAML), ``resolution`` (m/pixel), ``origin`` ([x, y, yaw] of the
lower-left pixel), ``negate``, ``occupied_thresh``, ``free_thresh``, ``mode`` (trinary, scale, raw).
A pixel of value v (0..maxval) has occupancy p = 1 - v/maxval (p = v/maxval with ``negate: 1``).
It is free when p < free_thresh; occupied and unknown pixels are both obstacles for covcli, since a
coverage robot must not plan through space nobody has seen. In ``raw`` mode the value is the
occupancy in percent (0..100) and anything else is unknown.

``negate`` may be 0/1 or false/true (as Nav2's map_io reads it). covcli reads two extra keys
that map_server ignores: ``robot_radius`` (metres), used as the default of ``--robot-radius``, and
``alpha``, for images whose transparency carries meaning: ``ignore`` (the default: the colour
decides, as map_server does in trinary mode; in scale mode a pixel that is not opaque is unknown,
as there), ``transparent-is-free`` (pixels with alpha below one half are free, e.g. obstacles
drawn on a transparent canvas) or ``transparent-is-blocked`` (they are obstacles). A map without a
single free pixel loads with a warning.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from covcli import CovcliError
from covcli.canonical import sha256_of_bytes
from covcli.maps.model import MapModel, RasterObstacles
from covcli.maps.native import parse_yaml


def _number(path: Path, data: dict, key: str, default: float | None = None) -> float:
    if key not in data:
        if default is None:
            raise CovcliError(f"{path}: ROS map YAML needs '{key}'")
        return default
    value = data[key]
    try:
        number = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise CovcliError(f"{path}: '{key}' must be a number, got {repr(value)[:40]}")
    return number


def read_pgm(path: Path, blob: bytes) -> np.ndarray:
    """Grey values of a binary (P5) or ASCII (P2) PGM, as a float array in 0..1, first row = top."""
    magic = blob[:2]
    if magic not in (b"P5", b"P2"):
        raise CovcliError(f"{path}: not a PGM image (magic {magic!r}, expected P5 or P2)")
    # Header: magic, width, height, maxval, separated by whitespace, with '#' comments.
    fields: list[bytes] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(blob) and blob[pos : pos + 1].isspace():
            pos += 1
        if pos < len(blob) and blob[pos : pos + 1] == b"#":
            while pos < len(blob) and blob[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(blob) and not blob[pos : pos + 1].isspace() and blob[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise CovcliError(f"{path}: truncated PGM header")
        fields.append(blob[start:pos])
    try:
        width, height, maxval = (int(f) for f in fields)
    except ValueError:
        raise CovcliError(f"{path}: malformed PGM header") from None
    if width < 1 or height < 1 or not (1 <= maxval <= 65535):
        raise CovcliError(f"{path}: PGM header has impossible size {width}x{height} or maxval {maxval}")
    if width * height > MAX_IMAGE_PIXELS:
        raise CovcliError(
            f"{path}: image of {width} x {height} pixels: covcli reads at most {MAX_IMAGE_PIXELS:,} pixels"
        )
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte ends the header
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        need = width * height * dtype.itemsize
        if len(blob) - pos < need:
            raise CovcliError(
                f"{path}: truncated PGM: {width}x{height} pixels need {need} bytes, file has {max(0, len(blob) - pos)}"
            )
        values = np.frombuffer(blob, dtype=dtype, count=width * height, offset=pos).astype(np.float64)
    else:
        try:
            values = np.array([int(t) for t in blob[pos:].split()], dtype=np.float64)
        except ValueError:
            raise CovcliError(f"{path}: malformed ASCII PGM pixel data") from None
        if values.size < width * height:
            raise CovcliError(f"{path}: truncated PGM: {values.size} of {width * height} pixels")
        values = values[: width * height]
    if values.max(initial=0) > maxval:
        raise CovcliError(f"{path}: PGM pixel values exceed maxval {maxval}")
    return (values / maxval).reshape(height, width)


#: Values of the ``alpha`` key: what transparent pixels mean.
ALPHA_RULES = ("ignore", "transparent-is-free", "transparent-is-blocked")
#: Image formats read (what map_server's image loader is used with); others are refused unopened.
IMAGE_FORMATS = ["PNG", "PPM", "BMP", "JPEG", "TIFF", "GIF"]
#: Largest occupancy image covcli reads (it is held as floats: about 40 bytes a pixel at the peak).
MAX_IMAGE_PIXELS = 64_000_000


def _read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None, bytes]:
    """(grey 0..1, alpha 0..1 or None, raw bytes) of an occupancy image, first row = top."""
    from covcli.input_files import read_regular_file

    try:
        blob = read_regular_file(path, "image file")
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such file (the image named by the ROS map YAML)") from None
    except OSError as exc:
        raise CovcliError(
            f"cannot read {path} (the image named by the ROS map YAML): {exc.strerror}"
        ) from None
    if blob[:2] in (b"P5", b"P2"):
        return read_pgm(path, blob), None, blob
    import io
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            # Pillow warns (a second stderr line) above 89 M pixels and refuses above 179 M
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            warnings.simplefilter("ignore")  # anything else Pillow says about odd files: not for the user
            img = Image.open(io.BytesIO(blob), formats=IMAGE_FORMATS)
    except (Image.DecompressionBombWarning, Image.DecompressionBombError):
        img = None
    except Exception as exc:  # noqa: BLE001 - Pillow's decoders raise many kinds for damaged files
        raise CovcliError(f"{path}: unreadable or truncated image ({type(exc).__name__})") from None
    if img is None or img.width * img.height > MAX_IMAGE_PIXELS:
        size = f" ({img.width} x {img.height} pixels)" if img is not None else ""
        raise CovcliError(f"{path}: image too large{size}: covcli reads at most {MAX_IMAGE_PIXELS:,} pixels")
    try:
        with img, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            img.load()
            if img.mode.startswith("I;16") or img.mode in ("I", "F"):
                # 16-bit and wider grey images: converting to RGBA would clip every value above 255
                top = 65535.0 if img.mode.startswith("I;16") or img.mode == "I" else 1.0
                grey = np.asarray(img, dtype=np.float64) / top
                return np.clip(grey, 0.0, 1.0), None, blob
            has_alpha = "A" in img.getbands()
            rgba = np.asarray(img.convert("RGBA"), dtype=np.float64) / 255.0
    except Exception as exc:  # noqa: BLE001 - Pillow's decoders raise many kinds for damaged files
        raise CovcliError(
            f"{path}: unreadable or truncated image ({type(exc).__name__}: {exc})"[:300]
        ) from None
    grey = rgba[..., :3].mean(axis=2)  # map_server averages the colour channels
    return grey, (rgba[..., 3] if has_alpha else None), blob


def read_ros(path: Path, blob: bytes) -> MapModel:
    data = parse_yaml(blob, path)
    image = data.get("image")
    if not isinstance(image, str) or not image:
        raise CovcliError(f"{path}: 'image' must name the occupancy image file")
    resolution = _number(path, data, "resolution")
    if resolution <= 0:
        raise CovcliError(f"{path}: resolution must be > 0")
    origin = data.get("origin")
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise CovcliError(f"{path}: 'origin' must be [x, y, yaw]")
    ox, oy, *rest = (_number(path, {"origin": v}, "origin") for v in origin)
    if rest and abs(rest[0]) > 1e-12:
        raise CovcliError(
            f"{path}: origin yaw {rest[0]:g} is not supported (covcli needs an axis-aligned map)"
        )
    negate = data.get("negate", 0)
    if negate not in (0, 1) or not isinstance(negate, (bool, int, float)):  # YAML true/false, 0/1
        raise CovcliError(f"{path}: 'negate' must be 0, 1, false or true, got {repr(negate)[:40]}")
    negate = bool(negate)
    alpha_rule = data.get("alpha", "ignore")
    if alpha_rule not in ALPHA_RULES:
        raise CovcliError(
            f"{path}: 'alpha' must be one of {', '.join(ALPHA_RULES)}, got {repr(alpha_rule)[:40]}"
        )
    occupied = _number(path, data, "occupied_thresh", 0.65)
    free = _number(path, data, "free_thresh", 0.196)
    if not (0 <= free <= occupied <= 1):
        raise CovcliError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1")
    mode = data.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise CovcliError(f"{path}: unknown mode {mode!r} (trinary, scale or raw)")
    radius = None
    if "robot_radius" in data:
        radius = _number(path, data, "robot_radius")
        if radius < 0:
            raise CovcliError(f"{path}: robot_radius must be >= 0")

    image_path = Path(image) if Path(image).is_absolute() else path.parent / image
    grey, alpha, image_blob = _read_image(image_path)
    if mode == "raw":
        value = np.rint(grey * 255.0)
        is_free = (value >= 0) & (value <= 100) & (value / 100.0 < free)
    else:
        p = grey if negate else 1.0 - grey
        is_free = p < free
        if mode == "scale" and alpha is not None and alpha_rule == "ignore":
            is_free &= alpha >= 1.0
    if alpha is not None and alpha_rule != "ignore":
        transparent = alpha < 0.5
        is_free = np.where(transparent, alpha_rule == "transparent-is-free", is_free)
    warnings = []
    if not is_free.any():
        hint = "negate, the thresholds and mode"
        if alpha is not None and (alpha < 0.5).any():
            hint += ", and 'alpha: transparent-is-free' (the image has transparent pixels)"
        warnings.append(f"{path.name}: no pixel of {image_path.name} is free (check {hint})")
    raster = RasterObstacles(blocked=~is_free[::-1].copy(), resolution=resolution, origin=(ox, oy))
    return MapModel(
        name=path.stem,
        format="ros",
        bounds=raster.bounds,
        raster=raster,
        boundary_is_wall=True,
        robot_radius=radius,
        cell_size=None,
        source_hashes={"map": sha256_of_bytes(blob), "image": sha256_of_bytes(image_blob)},
        source_files=[str(image_path)],
        warnings=warnings,
    )
