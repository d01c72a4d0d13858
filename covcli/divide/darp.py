"""A*-DARP with BFS connectivity (report chapter 3), and covcli's offset update.

The loop, top to bottom:

1. **Evaluation matrices** ``E0_i``: the distance of every cell from robot i's start cell, either
   obstacle-aware (``distance="geodesic"``, eq. 3.9: shortest paths over the legal moves, one
   Dijkstra search per robot for the whole matrix, with the other robots' start cells closed since
   they always belong to their own robot) or straight-line (``"euclidean"``, eq. 3.1).
2. **Assignment** (eq. 3.7): each cell goes to the robot with the smallest ``E_i``; start cells
   always go to their robot.
3. **Connectivity** (section 3.2.3): ``R_i`` = the cells of region i joined to its start by legal
   moves inside the region, where a diagonal does not count when the other two cells of its
   2 x 2 square belong to one other region and are joined by the crossing diagonal (section 3.2.2);
   ``Q_i`` = the rest of region i. When ``Q_i`` is not empty the connectivity matrix is
   ``C_i = d(x, R_i) - d(x, Q_i)`` (eq. 3.10; ``-d(x, Q_i)`` in the second run, eq. 3.12), with
   breadth-first distances (moves) over the movement map (``connectivity="bfs"``) or
   straight-line ones (``"euclidean"``),
   scaled into ``[1 - cc, 1 + cc]`` as the original DARP does; otherwise ``C_i = 1``.
4. **Fairness update**, one of:
   - ``update="darp"``: the report's eqs. 3.4 and 3.6 in the compounding form of the original
     code, ``E_i <- C_i * rand_i * (m_i * E_i)`` with ``m_i = 1 + c (k_i - f_i) / f_i``;
   - ``update="offset"`` (default): ``E_i = P_i * (E0_i + w_i)``, with an additive offset per robot,
     ``w_i <- w_i + step_i (k_i - f_i)``, and ``P_i`` the product of the connectivity matrices so far.
     With geodesic distances an additive offset keeps every region star-shaped along the shortest
     paths from its start, so regions stay connected by construction and only fairness is left
     to solve; the step is scaled by the region's boundary length and damped when it overshoots.
     Ties are broken by a tiny random perturbation of the move lengths (``random_level``), which
     keeps the distances a true metric.
5. **Ending conditions** (Table 3.2, section 3.2.5): stop when all regions are connected and the
   size spread is at most the allowed cell difference; after each block of iterations relax the
   allowed difference by one cell up to ``dcells - (1 - d0)``, then keep the connected division
   with the lowest Gini coefficient; if no connected division was seen, restart with eq. 3.12.

6. **covcli's steps** (``repair``, the default; covcli.divide.portfolio): when the loop stalls
   (its most nearly fair connected division has not improved for ``stall`` iterations, is
   within ``repair_from`` cells of the allowed difference, or ``handover`` iterations of a run
   have passed), it hands that division over to the size repair, the balance and its restarts,
   which aim at the allowed difference or at the bound of covcli.divide.bound when the map
   makes that impossible; the ending row is then the first whose condition the result meets.
   With ``repair=False`` the loop runs Table 3.2 to its end, as the report describes.

``f_i`` is robot i's share of the cells (eq. 3.8 for equal shares). The "cell difference" is the
spread ``max_i (k_i - f_i) - min_i (k_i - f_i)``: max size - min size for equal shares; ``d0`` is 0
when every ``f_i`` is a whole number and 1 otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from covcli import CovcliError
from covcli._arrays import unique
from covcli.divide import kernels
from covcli.divide.metrics import gini, size_spread
from covcli.grid import DIAGONAL, MOVE_DX, MOVE_DY, MOVE_LENGTH, OPPOSITE


@dataclass(frozen=True)
class DarpParams:
    distance: str = "geodesic"  # geodesic | euclidean
    connectivity: str = "bfs"  # bfs | euclidean
    update: str = "offset"  # offset | darp
    max_iter: int = 2000  # iterations of each stage of the first run (Table 3.2)
    second_run_iter: int = 1000  # iterations of the first stages of the second run
    final_iter: int = 12000  # iterations of the second run's lowest-Gini stage
    dcells: int = 2  # eq. 3.11
    c: float = 0.1  # eq. 3.4 (darp update)
    cc_variation: float = 0.01  # range of the scaled connectivity matrix
    random_level: float = 0.0001
    seed: int = 0
    repair: bool = (
        True  # covcli's steps after the iterations (covcli.divide.portfolio); False = the report's loop
    )
    repair_from: float = 8.0  # hand over once the spread is at most this many cells above the allowed
    patience: int = 200  # end a stage early once the assignment has not changed for this many iterations
    stall: int = 50  # hand over once the most nearly fair division has not improved for this long
    handover: int = 60  # ... or after this many iterations of a run without an ending condition met
    restarts: int = 6  # other starting divisions the balance may try when it misses the bound


@dataclass
class Stage:
    row: int  # row of Table 3.2, 1 to 6
    run: int  # 1 (eq. 3.10) or 2 (eq. 3.12)
    allowed: float  # allowed cell difference; inf = keep the lowest Gini
    iterations: int


@dataclass
class DarpResult:
    assignment: np.ndarray  # flat, robot index per cell, -1 where not assigned
    sizes: np.ndarray
    iterations: int
    connected: bool
    spread: float
    stage: Stage
    found: bool  # False when no connected division was ever seen (the last one is returned)
    repaired_cells: int = 0  # cells moved by covcli's steps after the iterations
    steps: list = field(default_factory=list)  # what ran: covcli.divide.portfolio.Step records
    strategy: str = "darp"  # which starting division the result came from
    bound: object = None  # covcli.divide.bound.SpreadBound


def stages(params: DarpParams, d0: int) -> list[Stage]:
    """Table 3.2 for the given initial cell difference d0."""
    threshold = params.dcells - (1 - d0)
    first = list(range(d0, max(d0, threshold) + 1))
    out = []
    row = 1
    for run, iters in ((1, params.max_iter), (2, params.second_run_iter)):
        for allowed in first:
            out.append(Stage(row, run, float(allowed), iters))
            row += 1
        out.append(Stage(row, run, math.inf, params.max_iter if run == 1 else params.final_iter))
        row += 1
    return out


def move_weights(moves: np.ndarray, random_level: float, seed: int) -> np.ndarray:
    """Length of each move (cells) with a symmetric random perturbation of relative size
    ``random_level``: the same for a -> b and b -> a, so distances stay a metric."""
    ny, nx = moves.shape
    rng = np.random.default_rng([seed, 7])
    noise = np.zeros((ny, nx, 8))
    for k in range(8):
        if OPPOSITE[k] < k:
            continue  # draw each pair once
        u = rng.uniform(-1.0, 1.0, size=(ny, nx))
        noise[..., k] = u
        # the reverse move starts at the neighbour and gets the same number
        dx, dy = int(MOVE_DX[k]), int(MOVE_DY[k])
        back = np.zeros((ny, nx))
        back[max(0, dy) : ny - max(0, -dy), max(0, dx) : nx - max(0, -dx)] = u[
            max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)
        ]
        noise[..., OPPOSITE[k]] = back
    weights = MOVE_LENGTH[None, None, :] * (1.0 + random_level * noise)
    return np.ascontiguousarray(weights.reshape(ny * nx, 8))


class _Problem:
    """Arrays shared by every iteration."""

    def __init__(self, free, moves, start_cells, targets, params: DarpParams):
        self.ny, self.nx = free.shape
        self.n = free.size
        self.moves = np.ascontiguousarray(moves.ravel().astype(np.uint8))
        self.free = np.ascontiguousarray(free.ravel().astype(np.bool_))
        self.starts = np.asarray(start_cells, dtype=np.int64)
        self.targets = np.asarray(targets, dtype=float)
        self.params = params
        self.dx = MOVE_DX.astype(np.int64)
        self.dy = MOVE_DY.astype(np.int64)
        self.diagonal = DIAGONAL.astype(np.bool_)
        self.weights = move_weights(moves, params.random_level, params.seed)
        self.n_robots = len(self.starts)
        self.candidates = self.free.copy()
        self.n_candidates = int(np.count_nonzero(self.candidates))
        self._last = None  # survey(): the last assignment and what it found
        self._mark = np.zeros(self.n, dtype=np.bool_)
        iy, ix = np.divmod(np.arange(self.n), self.nx)
        self.cell_y, self.cell_x = iy.astype(float), ix.astype(float)

    def distance_matrices(self, seed: int | None = None) -> np.ndarray:
        """E0: one row per robot; inf where the robot cannot go. ``seed`` perturbs the move
        lengths with another seed (covcli.divide.portfolio's restarts)."""
        weights = self.weights
        if seed is not None and self.params.distance == "geodesic":
            weights = move_weights(self.moves.reshape(self.ny, self.nx), self.params.random_level, seed)
        e0 = np.empty((self.n_robots, self.n))
        for r, s in enumerate(self.starts):
            if self.params.distance == "geodesic":
                passable = self.free.copy()
                passable[self.starts] = False
                passable[s] = True
                e0[r] = kernels.geodesic_distances(
                    self.moves, self.nx, self.dx, self.dy, weights, np.array([s]), passable
                )
            else:
                sy, sx = divmod(int(s), self.nx)
                e0[r] = np.hypot(self.cell_x - sx, self.cell_y - sy)
                e0[r, ~self.free] = np.inf
                others = np.delete(self.starts, r)
                e0[r, others] = np.inf
        return e0

    def assign(self, evaluation: np.ndarray) -> np.ndarray:
        a = kernels.assign_argmin(evaluation, self.candidates)
        a[self.starts] = np.arange(self.n_robots)
        return a

    def regions(self, assignment: np.ndarray) -> tuple[np.ndarray, bool]:
        """Mask of the cells joined to their own robot's start, and whether every region is connected."""
        reached = kernels.reached_from_starts(
            assignment, self.moves, self.nx, self.dx, self.dy, self.diagonal, self.starts
        )
        # a candidate cell nobody took (all its values NaN or inf) also counts as not connected
        connected = np.count_nonzero(reached) == np.count_nonzero(self.candidates)
        return reached, connected

    def survey(self, assignment: np.ndarray) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
        """:meth:`regions`, each region's cells and its cells on a boundary with another region
        (float arrays): the loop's look at each iteration. Searches again only the regions near
        the cells that changed robot since the last call (kernels.survey_changes): late in the
        loop, a few cells of a few regions."""
        if self._last is None:
            reached, sizes, borders, flag = kernels.survey_regions(
                assignment, self.moves, self.nx, self.dx, self.dy, self.diagonal, self.starts
            )
            self._last = (assignment.copy(), reached, flag, sizes, borders)
        else:
            prev, reached, flag, sizes, borders = self._last
            kernels.survey_changes(assignment, prev, reached, flag, sizes, borders, self.moves, self.nx,
                                   self.dx, self.dy, self.diagonal, self.starts, self._mark)  # fmt: skip
        connected = np.count_nonzero(reached) == self.n_candidates
        return reached.copy(), connected, sizes.copy(), borders.copy()

    def set_distance(self, mask: np.ndarray) -> np.ndarray:
        if self.params.connectivity == "bfs":
            return kernels.bfs_hops(self.moves, self.nx, self.dx, self.dy, np.nonzero(mask)[0], self.free)
        return kernels.euclidean_distance_to_set(mask.reshape(self.ny, self.nx)).ravel()

    def connectivity_matrices(self, assignment, reached, connected, run) -> list[np.ndarray | None]:
        """C_i for every robot (None where region i is connected)."""
        out: list[np.ndarray | None] = [None] * self.n_robots
        if connected:
            return out
        stray = assignment[(assignment >= 0) & ~reached]
        for r in unique(stray):
            mine = assignment == r
            out[int(r)] = self.connectivity(mine & reached, mine & ~reached, run)
        return out

    def connectivity(self, reached_r, q, run) -> np.ndarray | None:
        """C_i of eq. 3.10 (run 1) or 3.12 (run 2), scaled into [1 - cc, 1 + cc]."""
        to_q = _finite(self.set_distance(q))
        raw = -to_q if run == 2 else _finite(self.set_distance(reached_r)) - to_q
        lo, hi = raw[self.free].min(), raw[self.free].max()
        cc = self.params.cc_variation
        if not hi > lo:  # a flat matrix carries no information (and would divide by zero)
            return None
        return (raw - lo) * (2.0 * cc / (hi - lo)) + (1.0 - cc)


def _finite(d: np.ndarray) -> np.ndarray:
    """Replace unreachable (inf) distances by one more than the largest finite one."""
    finite = np.isfinite(d)
    top = d[finite].max() + 1.0 if finite.any() else 1.0
    return np.where(finite, d, top)


class _DarpUpdate:
    """The report's compounding multiplicative update (eqs. 3.4 and 3.6)."""

    def __init__(self, problem: _Problem, e0: np.ndarray, rng: np.random.Generator):
        self.p = problem
        self.rng = rng
        self.evaluation = np.where(np.isfinite(e0), e0, np.inf)

    def assign(self) -> np.ndarray:
        return self.p.assign(self.evaluation)

    def step(self, sizes, conn):
        p = self.p
        rl = p.params.random_level
        # one draw for all robots: the same numbers, robot by robot, as one draw per robot
        noise = 1.0 + rl * self.rng.uniform(-1.0, 1.0, size=(p.n_robots, p.n))
        for r in range(p.n_robots):
            m = 1.0 + p.params.c * (sizes[r] - p.targets[r]) / max(p.targets[r], 1.0)
            m = max(m, 1e-3)
            if conn[r] is None:
                noise[r] *= m
            else:
                noise[r] *= conn[r] * m
        self.evaluation *= noise
        # keep the numbers in range: the argmin only needs their ratios per cell
        finite = np.isfinite(self.evaluation)
        scale = self.evaluation[finite].max() if finite.any() else 1.0
        if scale > 1e100 or scale < 1e-100:
            self.evaluation /= scale


class _OffsetUpdate:
    """covcli's additive offsets (see the module docstring).

    The step of robot i is ``gain_i * (k_i - f_i) / b_i`` with ``b_i`` the number of cells on the
    region's boundary: raising an offset by one cell length moves the boundary by about half a
    cell, so this asks each region to give or take its error in one go. ``gain_i`` shrinks each time
    robot i overshoots (its error changes sign) and recovers slowly otherwise, which damps the
    oscillations that many neighbouring robots cause when they all move at once.
    """

    GAIN_MAX = 0.5
    GAIN_DOWN = 0.6
    GAIN_UP = 1.02

    def __init__(self, problem: _Problem, e0: np.ndarray):
        self.p = problem
        self.e0 = e0
        self.offset = np.zeros(problem.n_robots)
        self.gain = np.full(problem.n_robots, self.GAIN_MAX)
        self.last_sign = np.zeros(problem.n_robots)
        self.product = np.ones_like(e0)
        self.corrected = False  # whether any connectivity matrix has been applied yet
        self.borders = None  # cells of each region on its boundary, for the current assignment

    def assign(self) -> np.ndarray:
        p = self.p
        a = kernels.assign_offsets(
            self.e0, self.offset - self.offset.min(), self.product, self.corrected, p.candidates
        )
        a[p.starts] = np.arange(p.n_robots)
        return a

    def step(self, sizes, conn):
        p = self.p
        err = sizes - p.targets
        boundary = self.borders
        sign = np.sign(np.round(err, 9))
        flipped = (sign != 0) & (sign == -self.last_sign)
        self.gain = np.where(
            flipped, self.gain * self.GAIN_DOWN, np.minimum(self.gain * self.GAIN_UP, self.GAIN_MAX)
        )
        self.last_sign = np.where(sign != 0, sign, self.last_sign)
        self.offset += self.gain * err / np.maximum(boundary, 1.0)
        for r in range(p.n_robots):
            if conn[r] is not None:
                self.product[r] *= conn[r]
                self.corrected = True


def check_params(params: DarpParams) -> None:
    """Numbers that would make the loop meaningless are refused (NaN, negative levels, ...)."""

    def finite(name, value, lo=None, hi=None, lo_open=False):
        ok = isinstance(value, (int, float)) and math.isfinite(value)
        ok = ok and (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value < hi)
        if not ok:
            bounds = f"{'>' if lo_open else '>='} {lo}" if lo is not None else "finite"
            raise CovcliError(
                f"{name} must be a number {bounds}{f' and < {hi}' if hi is not None else ''}, got {value!r}"
            )

    finite("c", params.c, 0, lo_open=True)
    finite("random level", params.random_level, 0, 1)
    finite("cc variation", params.cc_variation, 0, 1)
    for name in ("max_iter", "second_run_iter", "final_iter", "patience", "stall", "handover"):
        if getattr(params, name) < 1:
            raise CovcliError(f"{name.replace('_', ' ')} must be >= 1")
    if not (0 <= params.dcells <= 1000):
        raise CovcliError(f"dcells must be between 0 and 1000, got {params.dcells}")
    if params.seed < 0:
        raise CovcliError(f"seed must be >= 0, got {params.seed}")
    finite("repair_from", params.repair_from, 0)
    if not (0 <= params.restarts <= 100):
        raise CovcliError(f"restarts must be between 0 and 100, got {params.restarts}")


def run_darp(
    free: np.ndarray,
    moves: np.ndarray,
    start_cells: list[int],
    targets: np.ndarray,
    params: DarpParams,
    progress: Callable[[int, float, bool, Stage], None] | None = None,
) -> DarpResult:
    """Divide the free cells (``free`` True, reachable) among the robots; see the module docstring.

    ``start_cells`` are flat indices, ``targets`` the wanted number of cells per robot. With
    ``params.repair`` the loop hands its most nearly fair connected division over to covcli's
    steps (:mod:`covcli.divide.portfolio`) once it stalls, instead of running Table 3.2 to its end.
    """
    from covcli.divide import portfolio
    from covcli.divide.bound import spread_bound

    if params.distance not in ("geodesic", "euclidean"):
        raise CovcliError(f"distance must be 'geodesic' or 'euclidean', not {params.distance!r}")
    if params.connectivity not in ("bfs", "euclidean"):
        raise CovcliError(f"connectivity must be 'bfs' or 'euclidean', not {params.connectivity!r}")
    if params.update not in ("offset", "darp"):
        raise CovcliError(f"update must be 'offset' or 'darp', not {params.update!r}")
    check_params(params)
    problem = _Problem(free, moves, start_cells, targets, params)
    integral = np.all(np.abs(problem.targets - np.round(problem.targets)) < 1e-9)
    d0 = 0 if integral else 1
    plan = stages(params, d0)
    e0 = problem.distance_matrices()
    bound = spread_bound(problem.free, problem.moves, problem.nx, problem.dx, problem.dy, problem.starts,
                         problem.targets)  # fmt: skip
    finisher = portfolio.Finisher(problem, e0, plan, d0, bound) if params.repair else None

    total = 0
    best: tuple[float, np.ndarray, float] | None = None  # lowest-Gini connected division: (gini, a, spread)
    last = None
    run = 0
    for stage in plan:
        if stage.run != run:  # a new run starts from scratch (section 3.2.5)
            run = stage.run
            run_iterations = 0
            rng = np.random.default_rng([params.seed, run])
            updater = (
                _DarpUpdate(problem, e0.copy(), rng)
                if params.update == "darp"
                else _OffsetUpdate(problem, e0)
            )
        stage_best: tuple[float, np.ndarray] | None = None  # most nearly fair connected division of the stage
        previous, unchanged, since_better = None, 0, 0
        for _ in range(stage.iterations):
            assignment = updater.assign()
            reached, connected, sizes, borders = problem.survey(assignment)
            spread = size_spread(sizes, problem.targets)
            total += 1
            run_iterations += 1
            last = (assignment, sizes, connected, spread)
            if progress is not None:
                progress(total, spread, connected, stage)
            since_better += 1
            improved = False
            if connected:
                if stage_best is None or spread < stage_best[0]:
                    stage_best = (spread, assignment.copy())
                    since_better, improved = 0, True
                if math.isinf(stage.allowed):
                    g = gini(sizes / np.maximum(problem.targets, 1e-12))
                    if best is None or g < best[0] - 1e-15:
                        best = (g, assignment.copy(), spread)
                elif spread <= stage.allowed + 1e-9:
                    return DarpResult(assignment, sizes, total, True, spread, stage, True, bound=bound,
                                      steps=[portfolio.darp_step(total, spread)])  # fmt: skip
            if finisher is not None and (
                (improved and spread <= stage.allowed + params.repair_from)
                or since_better >= params.stall
                or run_iterations >= params.handover
            ):
                # the iterations have done what they can: covcli's steps take the best division on
                candidate = (
                    stage_best[1] if stage_best is not None else (best[1] if best is not None else None)
                )
                return finisher.finish(candidate, total, params, stage if stage_best is not None else None)
            # an update that no longer changes the assignment will not change it later either
            unchanged = unchanged + 1 if previous is not None and np.array_equal(previous, assignment) else 0
            if unchanged >= params.patience:
                break
            previous = assignment
            conn = problem.connectivity_matrices(assignment, reached, connected, run)
            if isinstance(updater, _OffsetUpdate):
                updater.borders = borders
            updater.step(sizes, conn)
        if math.isinf(stage.allowed) and best is not None:
            a = best[1]
            sizes = np.bincount(a[a >= 0], minlength=problem.n_robots).astype(float)
            spread = size_spread(sizes, problem.targets)
            return DarpResult(a, sizes, total, True, spread, stage, True, bound=bound,
                              steps=[portfolio.darp_step(total, spread)])  # fmt: skip
    if finisher is not None:
        return finisher.finish(None, total, params)
    assignment, sizes, connected, spread = last
    return DarpResult(assignment, sizes, total, connected, spread, plan[-1], False, bound=bound,
                      steps=[portfolio.darp_step(total, spread)])  # fmt: skip
