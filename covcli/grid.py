"""Grid geometry (cell <-> metres) and the one table of the eight moves.

Frame: metres, x to the right, y up. Arrays are indexed ``[iy, ix]`` with shape ``(ny, nx)``; row
``iy = 0`` lies at ``ymin`` and column ``ix = 0`` at ``xmin``. Cell ``(ix, iy)`` has its centre at
``(xmin + (ix + 0.5) * cell_size, ymin + (iy + 0.5) * cell_size)``.

Moves are stored as an 8-bit mask per cell, bit ``k`` for ``MOVES[k]``, in the report's order
(section 2.3): left, right, up, down, down-left, up-left, down-right, up-right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covcli import CovcliError

#: (name, dx, dy) of each move; the index is the bit in the move mask. Nothing else repeats this.
MOVES: tuple[tuple[str, int, int], ...] = (
    ("left", -1, 0),
    ("right", 1, 0),
    ("up", 0, 1),
    ("down", 0, -1),
    ("down-left", -1, -1),
    ("up-left", -1, 1),
    ("down-right", 1, -1),
    ("up-right", 1, 1),
)
MOVE_NAMES: tuple[str, ...] = tuple(name for name, _, _ in MOVES)
MOVE_DX = np.array([dx for _, dx, _ in MOVES], dtype=np.int64)
MOVE_DY = np.array([dy for _, _, dy in MOVES], dtype=np.int64)
#: Length of each move in cells (1 or sqrt 2).
MOVE_LENGTH = np.hypot(MOVE_DX, MOVE_DY)
#: OPPOSITE[k] is the move that undoes move k.
OPPOSITE = np.array(
    [next(j for j in range(8) if MOVE_DX[j] == -MOVE_DX[k] and MOVE_DY[j] == -MOVE_DY[k]) for k in range(8)],
    dtype=np.int64,
)
#: One move of each opposite pair (the one with the smaller bit is dropped): right, up, down-right,
#: up-right. Checking these four per cell and mirroring them gives all eight, symmetric by construction.
FORWARD_MOVES: tuple[int, ...] = tuple(k for k in range(8) if OPPOSITE[k] < k)
DIAGONAL = (MOVE_DX != 0) & (MOVE_DY != 0)
#: MOVE_AT[dy + 1, dx + 1] is the move by (dx, dy); -1 for (0, 0).
MOVE_AT = np.full((3, 3), -1, dtype=np.int64)
MOVE_AT[MOVE_DY + 1, MOVE_DX + 1] = np.arange(8)


def moves_between(a: np.ndarray, b: np.ndarray, nx: int) -> np.ndarray:
    """For flat cells a[i], b[i] of a grid nx cells wide: the move from a[i] to b[i], -1 where b[i]
    is not one of a[i]'s eight neighbours."""
    ddx, ddy = b % nx - a % nx, b // nx - a // nx
    near = (np.abs(ddx) <= 1) & (np.abs(ddy) <= 1)
    return np.where(near, MOVE_AT[np.clip(ddy, -1, 1) + 1, np.clip(ddx, -1, 1) + 1], -1)


# Numerical slack for "exactly on the boundary" cases, relative to the cell size: coordinates of
# cell centres are computed in floating point, so a centre that lies exactly at the robot radius
# from an obstacle must not flip between free and blocked with the last bit of a product.
REL_TOL = 1e-9
#: Largest grid covcli builds: 20 million cells (the JSON artefact alone is about 100 MB then).
MAX_CELLS = 20_000_000


#: Memory a whole ``covcli run`` needs per grid cell, at its peak (the plan and MCAP stages),
#: measured on 64^2 to 1024^2 maps (benchmarks/bench_pipeline.py): about 0.8 KB, rounded up.
BYTES_PER_CELL = 1000


def check_memory(cells: int, cell_size: float, available: int | None = None) -> None:
    """Refuse a grid the machine's free memory cannot hold, naming a cell size that would fit."""
    from covcli._memory import available_bytes

    available = available_bytes() if available is None else available
    need = cells * BYTES_PER_CELL
    if available is None or need <= available:
        return
    fits = cell_size * math.sqrt(need / available) * 1.01
    raise CovcliError(
        f"{cells:,} cells need about {need / 2**30:.1f} GiB and this machine has {available / 2**30:.1f} GiB "
        f"free: choose --cell-size {fits:.3g} or larger"
    )


@dataclass(frozen=True)
class GridGeometry:
    """A regular grid of square cells laid over a map's bounds."""

    xmin: float
    ymin: float
    cell_size: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, xmin: float, ymin: float, xmax: float, ymax: float, cell_size: float) -> GridGeometry:
        """The grid anchored at ``(xmin, ymin)`` whose cells cover the bounds.

        A last column or row that only partly fits is kept (its cells stick out past ``xmax`` or
        ``ymax``); whether such a cell is usable is decided by the geometry, as for any other cell.
        This reproduces the report's cell counts (e.g. 85 free cells on the arena at 0.4 m).
        """
        if not (cell_size > 0 and math.isfinite(cell_size)):
            raise CovcliError(f"cell size must be a positive number, got {cell_size}")
        width, height = xmax - xmin, ymax - ymin
        if cell_size > width + 1e-12 or cell_size > height + 1e-12:
            raise CovcliError(
                f"cell size {cell_size:g} is larger than the map ({width:g} x {height:g}); choose a smaller --cell-size"
            )
        fx, fy = width / cell_size, height / cell_size
        if not (fx * fy <= 2 * MAX_CELLS):  # also catches inf and nan before they meet math.ceil
            raise CovcliError(
                f"cell size {cell_size:g} gives about {fx:.3g} x {fy:.3g} cells, more than covcli handles "
                f"({MAX_CELLS:,}); choose a larger --cell-size"
            )
        nx = max(1, math.ceil(fx - REL_TOL))
        ny = max(1, math.ceil(fy - REL_TOL))
        if nx * ny > MAX_CELLS:
            raise CovcliError(
                f"cell size {cell_size:g} gives {nx} x {ny} cells, more than covcli handles ({MAX_CELLS:,}); "
                "choose a larger --cell-size"
            )
        check_memory(nx * ny, cell_size)
        return cls(float(xmin), float(ymin), float(cell_size), int(nx), int(ny))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre coordinates ``(x, y)`` of every cell, each of shape ``(ny, nx)``."""
        xs = self.xmin + (np.arange(self.nx) + 0.5) * self.cell_size
        ys = self.ymin + (np.arange(self.ny) + 0.5) * self.cell_size
        return np.meshgrid(xs, ys)

    def centre(self, ix: int, iy: int) -> tuple[float, float]:
        return (self.xmin + (ix + 0.5) * self.cell_size, self.ymin + (iy + 0.5) * self.cell_size)

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """The cell ``(ix, iy)`` containing point ``(x, y)``, or None when it lies outside the grid.

        Cells are half-open, ``[x0, x0 + cell)``: a point on a shared edge belongs to the cell above
        or to the right. The slack makes that hold for points such as x = -0.2 on a grid from -3 in
        steps of 0.2, where (-0.2 + 3) / 0.2 computes as 13.999999999999998."""
        fx = (x - self.xmin) / self.cell_size + REL_TOL
        fy = (y - self.ymin) / self.cell_size + REL_TOL
        if not (math.isfinite(fx) and math.isfinite(fy)):
            return None
        ix, iy = math.floor(fx), math.floor(fy)
        if 0 <= ix < self.nx and 0 <= iy < self.ny:
            return ix, iy
        return None

    @property
    def xmax(self) -> float:
        return self.xmin + self.nx * self.cell_size

    @property
    def ymax(self) -> float:
        return self.ymin + self.ny * self.cell_size


def neighbour_valid(shape: tuple[int, int]) -> np.ndarray:
    """Boolean ``(ny, nx, 8)``: True where move k from a cell stays inside the grid."""
    ny, nx = shape
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    tx = ix[..., None] + MOVE_DX
    ty = iy[..., None] + MOVE_DY
    return (tx >= 0) & (tx < nx) & (ty >= 0) & (ty < ny)
