"""Pictures of artefacts, as PNG (Pillow) or SVG (plain text).

A picture is drawn once on an abstract :class:`Canvas` in map coordinates; the PNG and SVG
canvases only differ in how they put shapes on the page (SVG cells are vector rectangles, one path
per colour, so converters do not blur them). Each artefact kind adds its layers; the movement map
draws blocked and free cells, the obstacles, and each legal move as a short arrow from the cell
centre towards the neighbour it leads to (the report's Figures 2.3 to 2.6). Below the map a footer
holds a scale bar in metres and a legend: each robot's colour with its index and cells, and what
the marks mean (start and heading, end, revisits, uncovered cells). ROS maps, mostly unknown space
around what a robot saw, are cropped to their free cells.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from covcli import CovcliError
from covcli.artefacts import DivisionV1, Envelope, MovemapV1, PlanV1, write_text_atomic
from covcli.grid import MOVE_DX, MOVE_DY

BLOCKED_CELL = (217, 217, 217)
FREE_CELL = (255, 255, 255)
OBSTACLE = (40, 40, 40)
GRID_LINE = (200, 200, 200)
MOVE_ARROW = (31, 119, 180)
ROBOT_COLOURS = [(214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207), (227, 119, 194),
                 (140, 86, 75), (188, 189, 34), (127, 127, 127), (31, 119, 180)]  # fmt: skip
TITLE_HEIGHT = 28
MARGIN = 10
FOOTER_LINE = 22  # pixels per line of the scale bar and legend
LEGEND_TEXT = 12


def _hex(rgb) -> str:
    r, g, b = rgb
    return f"#{r:02x}{g:02x}{b:02x}"


class Canvas:
    """Map coordinates (x right, y up) -> page pixels, with a title band above the map and a footer
    (scale bar and legend entries, laid out in lines) below it."""

    def __init__(self, bounds: tuple[float, float, float, float], longest_side: int, legend=()):
        x0, y0, x1, y1 = bounds
        self.bounds = bounds
        span = max(x1 - x0, y1 - y0)
        self.scale = (longest_side - 2 * MARGIN) / span  # pixels per map unit
        self.width = int(math.ceil((x1 - x0) * self.scale)) + 2 * MARGIN
        self.map_bottom = int(math.ceil((y1 - y0) * self.scale)) + MARGIN + TITLE_HEIGHT
        self.legend_rows = _layout(list(legend), self.width, self._scale_bar_width())
        self.height = self.map_bottom + MARGIN + FOOTER_LINE * len(self.legend_rows)

    def px(self, x: float, y: float) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return (MARGIN + (x - x0) * self.scale, self.map_bottom - (y - y0) * self.scale)

    def _scale_bar_width(self) -> float:
        length = _nice_length(self.bounds[2] - self.bounds[0])
        return length * self.scale + 6 + _text_width(f"{length:g} m")

    def clip(self, rgba: np.ndarray, bounds):
        """The part of an image (rows = y up from bounds' ymin) that lies on the page, and its bounds,
        or None; so a large raster cropped to a small page is never scaled up whole."""
        x0, y0, x1, y1 = bounds
        ny, nx = rgba.shape[:2]
        sx, sy = (x1 - x0) / nx, (y1 - y0) / ny
        bx0, by0, bx1, by1 = self.bounds
        i0, i1 = max(0, int(math.floor((bx0 - x0) / sx))), min(nx, int(math.ceil((bx1 - x0) / sx)))
        j0, j1 = max(0, int(math.floor((by0 - y0) / sy))), min(ny, int(math.ceil((by1 - y0) / sy)))
        if i0 >= i1 or j0 >= j1:
            return None
        return rgba[j0:j1, i0:i1], (x0 + i0 * sx, y0 + j0 * sy, x0 + i1 * sx, y0 + j1 * sy)

    # Subclasses implement these.
    def image(self, rgba: np.ndarray, bounds) -> None: ...
    def polygon(self, points, fill, outline=None) -> None: ...
    def lines(self, segments: np.ndarray, colour, width: float) -> None: ...
    def circle(self, x, y, radius, fill, outline) -> None: ...
    def text(self, x_px, y_px, text, size) -> None: ...
    def box_px(self, x_px, y_px, w, h, fill, outline=None) -> None: ...
    def save(self, path: str) -> None: ...


def _text_width(text: str) -> int:
    return int(0.62 * LEGEND_TEXT * len(text))  # a generous estimate of the sans-serif text width


def _layout(entries: list, width: int, scale_bar: float) -> list[list]:
    """Legend entries (swatch, label) in lines that fit the page width."""
    rows, row, used = [], [], MARGIN
    for entry in entries:
        need = (scale_bar if entry[0] == "scale" else 18 + _text_width(entry[1])) + 16
        if row and used + need > width - MARGIN:
            rows.append(row)
            row, used = [], MARGIN
        row.append(entry)
        used += need
    if row:
        rows.append(row)
    return rows


def _nice_length(span: float) -> float:
    """A round length (1, 2 or 5 x 10^k) of at most a fifth of ``span``, for the scale bar."""
    target = span / 5
    k = math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * 10**k <= target:
            return m * 10**k
    return 10**k


def draw_footer(canvas: Canvas) -> None:
    """The scale bar (first line) and the legend entries (swatch, label) below the map."""
    y = canvas.map_bottom + MARGIN
    for row in canvas.legend_rows:
        x = MARGIN
        for swatch, label in row:
            if swatch == "scale":
                length = _nice_length(canvas.bounds[2] - canvas.bounds[0])
                w = length * canvas.scale
                canvas.box_px(x, y + 7, w, 5, (0, 0, 0))
                canvas.text(x + w + 6, y + 1, f"{length:g} m", LEGEND_TEXT)
                x += canvas._scale_bar_width() + 16
                continue
            kind, colour = swatch
            if kind == "fill":
                canvas.box_px(x, y + 2, 14, 14, colour, (60, 60, 60))
            elif kind == "start":
                canvas.box_px(x + 2, y + 4, 10, 10, (255, 255, 255), (0, 0, 0))
            elif kind == "end":
                canvas.box_px(x + 1, y + 3, 12, 12, (255, 255, 255), (0, 0, 0))
                canvas.box_px(x + 4, y + 6, 6, 6, (0, 0, 0))
            elif kind == "dot":
                canvas.box_px(x + 5, y + 7, 4, 4, (30, 30, 30))
            elif kind == "cross":
                canvas.box_px(x + 2, y + 8, 10, 2, (0, 0, 0))
                canvas.box_px(x + 6, y + 4, 2, 10, (0, 0, 0))
            canvas.text(x + 18, y + 1, label, LEGEND_TEXT)
            x += 18 + _text_width(label) + 16
        y += FOOTER_LINE


class PngCanvas(Canvas):
    SUPERSAMPLE = 2  # draw at twice the size and shrink: cheap anti-aliasing for Pillow's lines

    def __init__(self, bounds, longest_side, legend=()):
        super().__init__(bounds, longest_side, legend)
        from PIL import Image, ImageDraw

        s = self.SUPERSAMPLE
        need = self.width * self.height * s * s * 3 * 2  # the drawing and its shrunk copy's source
        from covcli._memory import available_bytes

        free = available_bytes()
        if free is not None and need > free:
            raise CovcliError(
                f"a {self.width} x {self.height} picture needs about {need / 2**30:.1f} GiB, "
                f"more than the {free / 2**30:.1f} GiB free: give a smaller --width"
            )
        self._img = Image.new("RGB", (self.width * s, self.height * s), (255, 255, 255))
        self._draw = ImageDraw.Draw(self._img)

    def _p(self, x, y):
        px, py = self.px(x, y)
        return (px * self.SUPERSAMPLE, py * self.SUPERSAMPLE)

    def image(self, rgba, bounds):
        from PIL import Image

        clipped = self.clip(rgba, bounds)
        if clipped is None:
            return
        rgba, (x0, y0, x1, y1) = clipped
        left, top = self._p(x0, y1)
        right, bottom = self._p(x1, y0)
        size = (max(1, round(right - left)), max(1, round(bottom - top)))
        tile = Image.fromarray(np.ascontiguousarray(rgba[::-1]), "RGBA").resize(size, Image.NEAREST)
        self._img.paste(tile, (round(left), round(top)), tile)

    def polygon(self, points, fill, outline=None):
        self._draw.polygon(
            [self._p(x, y) for x, y in points], fill=tuple(fill), outline=outline and tuple(outline)
        )

    def lines(self, segments, colour, width):
        w = max(1, round(width * self.SUPERSAMPLE))
        for (ax, ay), (bx, by) in segments:
            self._draw.line([self._p(ax, ay), self._p(bx, by)], fill=tuple(colour), width=w)

    def circle(self, x, y, radius, fill, outline):
        cx, cy = self._p(x, y)
        r = max(2.0, radius * self.scale * self.SUPERSAMPLE)
        self._draw.ellipse(
            [cx - r, cy - r, cx + r, cy + r], fill=tuple(fill), outline=tuple(outline), width=2
        )

    def box_px(self, x_px, y_px, w, h, fill, outline=None):
        s = self.SUPERSAMPLE
        self._draw.rectangle([x_px * s, y_px * s, (x_px + w) * s, (y_px + h) * s], fill=tuple(fill),
                             outline=outline and tuple(outline), width=2 if outline else 0)  # fmt: skip

    def text(self, x_px, y_px, text, size):
        from PIL import ImageFont

        s = self.SUPERSAMPLE
        try:
            font = ImageFont.load_default(size=size * s)
        except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
            font = ImageFont.load_default()
        self._draw.text((x_px * s, y_px * s), text, fill=(0, 0, 0), font=font)

    def save(self, path):
        from PIL import Image

        # a box filter averages each SUPERSAMPLE x SUPERSAMPLE block: the anti-aliasing asked for,
        # 3 x quicker than Lanczos and without its ringing (which also made the files 2.5 x larger)
        small = self._img.resize((self.width, self.height), Image.BOX)
        buf = io.BytesIO()
        small.save(buf, format="PNG", compress_level=6)  # optimize=True: 3 x slower for 5 % smaller
        write_text_atomic(path, buf.getvalue())


class SvgCanvas(Canvas):
    def __init__(self, bounds, longest_side, legend=()):
        super().__init__(bounds, longest_side, legend)
        self._parts: list[str] = []

    def image(self, rgba, bounds):
        # cells as rectangles: runs of one colour along each row, one path per colour
        clipped = self.clip(rgba, bounds)
        if clipped is None:
            return
        rgba, (x0, y0, x1, y1) = clipped
        ny, nx = rgba.shape[:2]
        sx, sy = (x1 - x0) / nx * self.scale, (y1 - y0) / ny * self.scale
        left, top = self.px(x0, y1)
        codes = rgba.astype(np.uint32)
        codes = (codes[..., 0] << 24) | (codes[..., 1] << 16) | (codes[..., 2] << 8) | codes[..., 3]
        runs: dict[int, list[str]] = {}
        for j in range(ny):
            row = codes[j]
            cut = np.flatnonzero(np.diff(row)) + 1
            starts, ends = np.concatenate([[0], cut]), np.concatenate([cut, [nx]])
            y = top + (ny - 1 - j) * sy
            for a, b in zip(starts.tolist(), ends.tolist()):
                if row[a] & 0xFF:  # not transparent
                    runs.setdefault(int(row[a]), []).append(
                        f"M{left + a * sx:.2f} {y:.2f}h{(b - a) * sx:.2f}v{sy:.2f}h{-(b - a) * sx:.2f}z"
                    )
        for code, parts in runs.items():
            colour = _hex(((code >> 24) & 0xFF, (code >> 16) & 0xFF, (code >> 8) & 0xFF))
            alpha = (code & 0xFF) / 255
            opacity = f' fill-opacity="{alpha:.3f}"' if alpha < 1 else ""
            self._parts.append(
                f'<path d="{"".join(parts)}" fill="{colour}"{opacity} shape-rendering="crispEdges"/>'
            )

    def polygon(self, points, fill, outline=None):
        pts = " ".join("{:.2f},{:.2f}".format(*self.px(x, y)) for x, y in points)
        stroke = f' stroke="{_hex(outline)}"' if outline else ""
        self._parts.append(f'<polygon points="{pts}" fill="{_hex(fill)}"{stroke}/>')

    def lines(self, segments, colour, width):
        if len(segments) == 0:
            return
        d = " ".join(
            "M{:.2f} {:.2f}L{:.2f} {:.2f}".format(*self.px(ax, ay), *self.px(bx, by))
            for (ax, ay), (bx, by) in segments
        )
        self._parts.append(f'<path d="{d}" stroke="{_hex(colour)}" stroke-width="{width:.2f}" fill="none"/>')

    def circle(self, x, y, radius, fill, outline):
        cx, cy = self.px(x, y)
        r = max(2.0, radius * self.scale)
        self._parts.append(
            f'<circle cx="{cx:.2f}" cy="{cy:.2f}" r="{r:.2f}" fill="{_hex(fill)}" stroke="{_hex(outline)}" stroke-width="2"/>'
        )

    def box_px(self, x_px, y_px, w, h, fill, outline=None):
        stroke = f' stroke="{_hex(outline)}" stroke-width="2"' if outline else ""
        self._parts.append(
            f'<rect x="{x_px:.2f}" y="{y_px:.2f}" width="{w:.2f}" height="{h:.2f}" fill="{_hex(fill)}"{stroke}/>'
        )

    def text(self, x_px, y_px, text, size):
        from xml.sax.saxutils import escape

        self._parts.append(
            f'<text x="{x_px}" y="{y_px + size}" font-family="sans-serif" font-size="{size}">{escape(text)}</text>'
        )

    def save(self, path):
        body = "\n".join(self._parts)
        svg = (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.width}" height="{self.height}" '
            f'viewBox="0 0 {self.width} {self.height}">\n<rect width="100%" height="100%" fill="white"/>\n{body}\n</svg>\n'
        )
        write_text_atomic(path, svg)


def _page_bounds(artefact) -> tuple[float, float, float, float]:
    """What a picture shows: the map's bounds and the whole grid (which may stick out of them); for
    a ROS map only the part around its free cells (a SLAM map is mostly unknown space)."""
    g, b = artefact.grid, artefact.map.bounds
    if artefact.map.format == "ros":
        cells = np.array(artefact.free if isinstance(artefact, MovemapV1) else artefact.assignment)
        iy, ix = np.nonzero(cells >= (1 if isinstance(artefact, MovemapV1) else 0))
        if len(ix):
            pad = 2  # cells of margin, so the walls around the free space show
            i0, i1 = max(0, ix.min() - pad), min(g.nx, ix.max() + 1 + pad)
            j0, j1 = max(0, iy.min() - pad), min(g.ny, iy.max() + 1 + pad)
            c = g.cell_size
            return (g.xmin + i0 * c, g.ymin + j0 * c, g.xmin + i1 * c, g.ymin + j1 * c)
    return (min(g.xmin, b[0]), min(g.ymin, b[1]),
            max(g.xmin + g.nx * g.cell_size, b[2]), max(g.ymin + g.ny * g.cell_size, b[3]))  # fmt: skip


def _canvas_for(path: str, bounds, longest_side: int, legend=()) -> Canvas:
    suffix = Path(path).suffix.lower()
    legend = [("scale", ""), *legend]
    if suffix == ".png":
        return PngCanvas(bounds, longest_side, legend)
    if suffix == ".svg":
        return SvgCanvas(bounds, longest_side, legend)
    raise CovcliError(f"{path}: picture format must be .png or .svg")


def _robot_legend(robots, cells) -> list:
    return [(("fill", _tint(ROBOT_COLOURS[r % len(ROBOT_COLOURS)], 0.3)), f"robot {r}: {n} cells")
            for r, n in zip(robots, cells)]  # fmt: skip


# ------------------------------------------------------------------------------------ layers


def draw_cells(canvas: Canvas, mm: MovemapV1) -> None:
    free = np.array(mm.free, dtype=bool)
    rgba = np.empty(free.shape + (4,), dtype=np.uint8)
    rgba[...] = (*BLOCKED_CELL, 255)
    rgba[free] = (*FREE_CELL, 255)
    g = mm.grid
    canvas.image(rgba, (g.xmin, g.ymin, g.xmin + g.nx * g.cell_size, g.ymin + g.ny * g.cell_size))
    if g.cell_size * canvas.scale >= 6:  # grid lines only where they do not blacken the picture
        xs = g.xmin + np.arange(g.nx + 1) * g.cell_size
        ys = g.ymin + np.arange(g.ny + 1) * g.cell_size
        x1, y1 = xs[-1], ys[-1]
        segs = [((x, g.ymin), (x, y1)) for x in xs] + [((g.xmin, y), (x1, y)) for y in ys]
        canvas.lines(segs, GRID_LINE, 1.0)


def draw_obstacles(canvas: Canvas, mm: MovemapV1) -> None:
    obs = mm.obstacles
    if obs.raster is not None:
        r = obs.raster
        blocked = np.array([[ch == "#" for ch in row] for row in r.rows], dtype=bool)
        rgba = np.zeros(blocked.shape + (4,), dtype=np.uint8)
        rgba[blocked] = (*OBSTACLE, 200)
        x0, y0 = r.origin
        canvas.image(rgba, (x0, y0, x0 + r.width * r.resolution, y0 + r.height * r.resolution))
    for poly in obs.polygons:
        canvas.polygon(poly.exterior, OBSTACLE)
        for hole in poly.holes:
            canvas.polygon(hole, FREE_CELL)
    if obs.boundary is not None:
        pts = list(obs.boundary) + [obs.boundary[0]]
        canvas.lines(list(zip(pts[:-1], pts[1:])), OBSTACLE, 2.0)


def draw_moves(canvas: Canvas, mm: MovemapV1) -> None:
    moves = np.array(mm.moves, dtype=np.uint8)
    g = mm.grid
    segs = []
    for k in range(8):
        iy, ix = np.nonzero(moves & np.uint8(1 << k))
        cx = g.xmin + (ix + 0.5) * g.cell_size
        cy = g.ymin + (iy + 0.5) * g.cell_size
        # an arrow to 40 % of the way: the two arrows of a legal pair do not touch
        tx = cx + 0.4 * MOVE_DX[k] * g.cell_size
        ty = cy + 0.4 * MOVE_DY[k] * g.cell_size
        segs.append(np.stack([np.stack([cx, cy], -1), np.stack([tx, ty], -1)], axis=1))
    segs = np.concatenate(segs) if segs else np.zeros((0, 2, 2))
    width = max(1.0, min(2.5, g.cell_size * canvas.scale / 25))
    if len(segs):
        # two short barbs at each tip make the arrow head
        tips = segs[:, 1, :]
        u = segs[:, 1, :] - segs[:, 0, :]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
        size = 0.12 * g.cell_size
        barbs = [np.stack([tips, tips - size * u + sign * 0.6 * size * perp], axis=1) for sign in (1, -1)]
        segs = np.concatenate([segs, *barbs])
    canvas.lines(segs, MOVE_ARROW, width)


def draw_starts(canvas: Canvas, poses, radius: float) -> None:
    for n, (x, y, heading) in enumerate(poses):
        colour = ROBOT_COLOURS[n % len(ROBOT_COLOURS)]
        canvas.circle(x, y, max(radius, 0.0), colour, (0, 0, 0))
        h = math.radians(heading)
        length = max(radius * 1.6, 12 / canvas.scale)
        canvas.lines([((x, y), (x + length * math.cos(h), y + length * math.sin(h)))], (0, 0, 0), 2.0)


def render_movemap(
    mm: MovemapV1, path: str, start_set: str | None, moves: bool | None, longest_side: int
) -> None:
    g = mm.grid
    legend = [(("fill", FREE_CELL), "free cell"), (("fill", BLOCKED_CELL), "blocked cell"),
              (("fill", OBSTACLE), "obstacle")]  # fmt: skip
    if start_set is not None:
        legend.append((("start", None), "start (line: heading)"))
    canvas = _canvas_for(path, _page_bounds(mm), longest_side, legend)
    draw_cells(canvas, mm)
    draw_obstacles(canvas, mm)
    legible = g.cell_size * canvas.scale >= 12
    if moves is None:
        moves = legible
    if moves:
        draw_moves(canvas, mm)
    if start_set is not None:
        if start_set not in mm.start_sets:
            known = ", ".join(sorted(mm.start_sets)) or "none"
            raise CovcliError(f"no start set {start_set!r} in this movemap (known: {known})")
        draw_starts(canvas, mm.start_sets[start_set], mm.robot_radius)
    c = mm.counts
    canvas.text(
        MARGIN,
        6,
        f"{mm.map.name}: {g.nx}x{g.ny} cells of {g.cell_size:g} m, robot radius {mm.robot_radius:g} m, "
        f"{c.free_cells} free, {c.legal_moves} moves, {c.components} component(s)",
        14,
    )
    draw_footer(canvas)
    canvas.save(path)


def _tint(rgb, amount: float = 0.55):
    """A light version of a colour, for region fills under darker marks."""
    return tuple(int(c + (255 - c) * amount) for c in rgb)


def draw_regions(canvas: Canvas, division: DivisionV1) -> None:
    a = np.array(division.assignment)
    rgba = np.empty(a.shape + (4,), dtype=np.uint8)
    rgba[...] = (*BLOCKED_CELL, 255)
    for r in range(len(division.robots)):
        rgba[a == r] = (*_tint(ROBOT_COLOURS[r % len(ROBOT_COLOURS)]), 255)
    g = division.grid
    canvas.image(rgba, (g.xmin, g.ymin, g.xmin + g.nx * g.cell_size, g.ymin + g.ny * g.cell_size))
    if g.cell_size * canvas.scale >= 6:
        xs = g.xmin + np.arange(g.nx + 1) * g.cell_size
        ys = g.ymin + np.arange(g.ny + 1) * g.cell_size
        segs = [((x, g.ymin), (x, ys[-1])) for x in xs] + [((g.xmin, y), (xs[-1], y)) for y in ys]
        canvas.lines(segs, GRID_LINE, 1.0)


def render_division(division: DivisionV1, path: str, longest_side: int) -> None:
    legend = _robot_legend([r.index for r in division.robots], [r.cells for r in division.robots])
    legend.append((("start", None), "start (line: heading)"))
    canvas = _canvas_for(path, _page_bounds(division), longest_side, legend)
    draw_regions(canvas, division)
    draw_obstacles(canvas, division)
    draw_starts(canvas, [r.pose for r in division.robots], division.robot_radius)
    m = division.metrics
    sizes = "/".join(str(r.cells) for r in division.robots)
    canvas.text(
        MARGIN, 6,
        f"{division.map.name}: {len(division.robots)} robots, cells {sizes} (of {division.grid.cell_size:g} m), "
        f"{m.iterations} iterations, Gini {m.gini:.4f}, Table 3.2 row {m.ending.row}",
        14,
    )  # fmt: skip
    draw_footer(canvas)
    canvas.save(path)


def render_plan(plan: PlanV1, path: str, longest_side: int) -> None:
    g = plan.grid
    legend = _robot_legend([r.index for r in plan.robots], [r.region_cells for r in plan.robots])
    legend += [(("start", None), "start (line: heading)"), (("end", None), "end"),
               (("dot", None), "revisit (a waypoint that covers nothing new)")]  # fmt: skip
    if plan.team.uncovered_cells:
        legend.append((("cross", None), "uncovered cell"))
    canvas = _canvas_for(path, _page_bounds(plan), longest_side, legend)
    draw_regions(canvas, plan)
    draw_obstacles(canvas, plan)
    step = g.cell_size / plan.subdivision
    width = max(1.5, min(4.0, step * canvas.scale / 8))
    for robot in plan.robots:
        colour = ROBOT_COLOURS[robot.index % len(ROBOT_COLOURS)]
        pts = [(g.xmin + (ix + 0.5) * step, g.ymin + (iy + 0.5) * step) for ix, iy in robot.waypoints]
        canvas.lines(list(zip(pts[:-1], pts[1:])), colour, width)
        # revisits: a dark dot on every waypoint that covers nothing new
        seen = set()
        for cell, (x, y) in zip(robot.waypoints, pts):
            if cell in seen:
                canvas.circle(x, y, step * 0.12, (30, 30, 30), (30, 30, 30))
            seen.add(cell)
        for ix, iy in robot.uncovered:  # cells the planner could not cover
            x0, y0 = g.xmin + ix * g.cell_size, g.ymin + iy * g.cell_size
            canvas.lines([((x0, y0), (x0 + g.cell_size, y0 + g.cell_size)),
                          ((x0, y0 + g.cell_size), (x0 + g.cell_size, y0))], (0, 0, 0), 2.0)  # fmt: skip
    for robot in plan.robots:  # end markers: a square around the last waypoint
        ix, iy = robot.waypoints[-1]
        x, y = g.xmin + (ix + 0.5) * step, g.ymin + (iy + 0.5) * step
        h = max(0.16 * step, 5 / canvas.scale)
        square = [(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h)]
        canvas.polygon(square, ROBOT_COLOURS[robot.index % len(ROBOT_COLOURS)], (0, 0, 0))
    draw_starts(canvas, [r.pose for r in plan.robots], plan.robot_radius)
    t = plan.team
    bound = max(t.bound_any_division_m, t.bound_this_division_m)
    longest = f"longest path {t.makespan_m:.1f} m" + (
        f" ({t.makespan_m / bound:.2f} x its lower bound)" if bound > 0 else ""
    )
    canvas.text(
        MARGIN, 6,
        f"{plan.map.name}: {plan.planner} plan, {t.waypoints} waypoints, overlap {100 * t.overlap:.1f} %, "
        + longest + (f", {t.uncovered_cells} cells uncovered" if t.uncovered_cells else ""),
        14,
    )  # fmt: skip
    draw_footer(canvas)
    canvas.save(path)


def render_file(artefact: Envelope, path: str, start_set: str | None = None, moves: bool | None = None,
                longest_side: int = 1600) -> None:  # fmt: skip
    """Draw an artefact to ``path`` (.png or .svg)."""
    if str(path) == "-":
        raise CovcliError("render needs a file name ending in .png or .svg, not '-'")
    if isinstance(artefact, MovemapV1):
        render_movemap(artefact, path, start_set, moves, longest_side)
        return
    if isinstance(artefact, DivisionV1):
        render_division(artefact, path, longest_side)
        return
    if isinstance(artefact, PlanV1):
        render_plan(artefact, path, longest_side)
        return
    raise CovcliError(f"cannot draw a {artefact.kind} artefact yet")


#: PNG text keyword of the content hash a picture was drawn from (what a cache checks).
_SOURCE_KEY = b"covcli-source"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_bytes(artefact: Envelope) -> bytes:
    """The PNG :func:`render_file` draws of an artefact, as bytes (for caches and result folders),
    stamped with the artefact's content hash in a tEXt chunk right after the header."""
    import struct
    import tempfile
    import zlib
    from pathlib import Path

    from covcli.artefacts import content_hash

    with tempfile.TemporaryDirectory(prefix="covcli-picture-") as tmp:
        path = Path(tmp) / "picture.png"
        render_file(artefact, str(path))
        blob = path.read_bytes()
    body = b"tEXt" + _SOURCE_KEY + b"\0" + content_hash(artefact).encode("ascii")
    chunk = struct.pack(">I", len(body) - 4) + body + struct.pack(">I", zlib.crc32(body))
    header_end = 8 + 4 + 4 + 13 + 4  # signature, IHDR length, type, data, crc
    return blob[:header_end] + chunk + blob[header_end:]


def png_source(blob: bytes) -> str | None:
    """The content hash :func:`png_bytes` stamped into a PNG, or None (not a PNG, not stamped)."""
    import struct

    if not blob.startswith(_PNG_SIGNATURE):
        return None
    at = 8
    while at + 12 <= len(blob):
        (length,) = struct.unpack(">I", blob[at : at + 4])
        kind, data = blob[at + 4 : at + 8], blob[at + 8 : at + 8 + length]
        if kind == b"tEXt" and data.startswith(_SOURCE_KEY + b"\0"):
            return data[len(_SOURCE_KEY) + 1 :].decode("ascii", "replace")
        if kind in (b"IDAT", b"IEND"):
            return None
        at += 12 + length
    return None
