"""covcli's steps after DARP's iterations: balance, and a portfolio of starting divisions.

The A*-DARP loop (darp.py) runs as the report describes until it meets an ending condition of
Table 3.2 by itself. When it stalls instead, :class:`Finisher` takes over:

1. **bound** (bound.py): the smallest size spread any connected division can have, and why;
2. **repair** (repair.py) when the most nearly fair connected division the iterations found is
   within ``repair_from`` cells of the stage's allowed difference: single cells along chains of
   regions, as covcli has done since its first version; it ends the division when it reaches
   the allowed difference;
3. **balance** (balance.py) of the most nearly fair connected division the iterations found,
   aiming at Table 3.2's first allowed difference, or at the bound when that is higher;
4. **restarts** while the result misses that aim: the same balance from other starting
   divisions: lanes for robots side by side (lanes.py; when every start touches another one,
   also lanes to centred territories), the power division on smooth distances (power.py),
   balanced region growing (growth.py) and the geodesic Voronoi division of the evaluation
   matrices (iteration 1 of the offset update), the nearest to fair first; then the Voronoi
   division with the move lengths perturbed by other seeds (``restarts`` of them; a starting
   division equal to one balanced before is skipped); all within a
   total work bound (``FINISH_WORK``), except that small problems (``SMALL_PROBLEM``) always try
   every listed start and the lanes to centres have a bound of their own. The fairest result is
   kept (ties: the first);
5. **re-split** (resplit.py) when that result still misses the aim: pairs of adjacent regions
   split again along an st-ordering of their union, any size the union allows, then the balance
   again; repeated (``RESPLIT_PASSES``) while the division gets fairer. The strategy then ends
   in "+ re-split + balance";
6. **anneal** (anneal.py) when the result is still unfair (beyond Table 3.2's largest allowed
   difference) and the bound does not prove that no fair division exists: single boundary cells flipped between regions with uphill
   steps allowed (a flip chain with simulated annealing), which reshapes regions that no
   transfer of the balance could change (one-cell lanes side by side), then the balance again.
   At most ``ANNEAL_PROPOSALS`` proposals per cell, ``ANNEAL_PER_ROBOT`` per robot and
   ``ANNEAL_MAX`` in all; kept when fairer, and repeated from there (``ANNEAL_PASSES``) while
   that helps and the division is still unfair. The strategy then ends in "+ anneal + balance".

Every step is recorded (:class:`Step`), with what it started from, and the artefact names the
starting division that won. ``--no-repair`` switches all of this off: the report's loop alone.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from covcli.divide import kernels
from covcli.divide.anneal import anneal
from covcli.divide.balance import MAX_WORK, balance, join_strays
from covcli.divide.bound import side_by_side
from covcli.divide.growth import balanced_growth
from covcli.divide.lanes import lane_division
from covcli.divide.metrics import size_spread
from covcli.divide.power import power_division, travel_times
from covcli.divide.repair import repair_sizes
from covcli.divide.resplit import RESPLIT_WORK, resplit_rounds

#: Work all the balances of one division may spend, in passes over the cells (a balance's own
#: bound is covcli.divide.balance.MAX_WORK): three balances that use all theirs, more when they
#: end early. Deterministic, and about proportional to the time; it keeps the hard cases of a
#: 512 x 512 map with 32 robots under a minute here.
FINISH_WORK = 120
#: Below this many cells x robots every listed starting division gets its balance whatever the
#: work bound says (each balance keeps its own bound): a fraction of a second there.
SMALL_PROBLEM = 200_000
#: The lanes to centred territories (robots side by side): a start with a work bound of its own,
#: outside FINISH_WORK, so that adding it cannot keep a start that used to win from being tried.
CENTRED = "lanes to centres"
#: Passes of re-split then balance on the fairest result when it misses the aim (each pass
#: only while the one before made the division fairer). Each pass has the re-split's and the
#: balance's own work bounds; all of them together at most RESPLIT_CELLS cells visited (about
#: 10 s here: it keeps the worst case of the division grid, a 512 x 512 map with 32 robots side
#: by side, under a minute; smaller maps never reach it).
RESPLIT_PASSES = 4
RESPLIT_CELLS = 30_000_000
#: Proposals of one anneal per free cell and per robot (the borders it draws from grow with
#: the robots), and of all the passes together; about 0.5 us each here. Measured on the docks
#: of 32 robots of den520d, AR0205SR and random-64-10 % (323 -> 1, 175 -> 0, 41 -> 4-10 cells
#: apart): 300 per cell are not enough, 1,000 make the first two fair, 3,000 and a second pass
#: the third on most seeds; the per-robot bound keeps the mazes of 512 x 512 (129,000 cells,
#: 4-16 robots, where it finds nothing) within their time.
ANNEAL_PROPOSALS = 3000
ANNEAL_PER_ROBOT = 1_000_000
ANNEAL_MAX = 30_000_000
#: Anneals at most, each from the result of the one before, while they make it fairer.
ANNEAL_PASSES = 3


@dataclass
class Step:
    name: str  # "darp" (the iterations), "balance"
    start: str  # what the step started from
    iterations: int  # DARP iterations (darp), transfers between regions (balance)
    cells_moved: int
    cell_difference: float  # after the step; nan when it ended without connected regions


def darp_step(iterations: int, spread: float) -> Step:
    return Step("darp", "evaluation matrices", iterations, 0, spread)


class Finisher:
    """Runs the steps of the module docstring for one division problem (a darp._Problem)."""

    def __init__(self, problem, e0, plan, d0: int, bound):
        self.p = problem
        self.e0 = e0
        self.plan = plan
        self.d0 = d0
        self.bound = bound

    def finish(self, candidate, iterations: int, params, stage=None):
        from covcli.divide.darp import DarpResult

        p = self.p
        aim = max(float(self.d0), self.bound.spread)
        steps = [darp_step(iterations, self._spread(candidate) if candidate is not None else math.nan)]
        if candidate is not None and stage is not None and not math.isinf(stage.allowed):
            spread = self._spread(candidate)
            if spread <= stage.allowed + params.repair_from:
                a, moved, done = repair_sizes(
                    candidate, p, stage.allowed, int(2 * p.n_robots**2 * (spread + 1))
                )
                if done:
                    sizes = np.bincount(a[a >= 0], minlength=p.n_robots).astype(float)
                    spread = size_spread(sizes, p.targets)
                    steps.append(Step("repair", "darp", 0, moved, spread))
                    return DarpResult(a, sizes, iterations, True, spread, stage, True, repaired_cells=moved,
                                      steps=steps, strategy="darp + repair", bound=self.bound)  # fmt: skip
        best = None  # ((spread, sum of squared deviations), assignment, start name, cells moved)
        cells = max(int(np.count_nonzero(p.free)), 1)
        work_left = FINISH_WORK * cells
        small = cells * p.n_robots <= SMALL_PROBLEM
        tried = set()  # digests of the starting divisions balanced so far
        for name, start, e0, listed in self._starts(candidate, params):
            always = (small and listed) or name == CENTRED
            if work_left <= 0 and not always:
                break
            a = join_strays(start, p.moves, p.nx, p.starts)
            if a is None:
                continue
            digest = hashlib.blake2b(a.tobytes(), digest_size=16).digest()
            if digest in tried:  # balanced already (a maze's Voronoi division rarely moves with the seed)
                continue
            tried.add(digest)
            result = balance(a, p.moves, p.nx, p.starts, p.targets, e0, aim,
                             max_work=MAX_WORK if always else min(MAX_WORK, work_left / cells))  # fmt: skip
            if name != CENTRED:  # (its own budget: it never crowds out the starts it came after)
                work_left -= max(result.work, cells)  # a start costs at least one pass over the cells
            steps.append(Step("balance", name, result.transfers, result.moved, result.spread))
            if not p.regions(result.assignment)[1]:
                continue  # never seen; the balance keeps regions connected, but only such results count
            sizes = np.bincount(result.assignment[result.assignment >= 0], minlength=p.n_robots)
            score = (
                round(result.spread, 9),
                round(float(np.sum((sizes - p.targets) ** 2)), 6),
            )  # ties: the first
            if best is None or score < best[0]:
                best = (score, result.assignment, name, result.moved, e0)
            if result.spread <= aim + 1e-9:
                break
        if best is None:  # no starting division could be made connected (not seen in practice)
            return DarpResult(candidate, np.zeros(p.n_robots), iterations, False, math.nan, self.plan[-1], False,
                              bound=self.bound, steps=steps)  # fmt: skip
        a, moved, strategy = best[1], best[3], f"{best[2]} + balance"
        score = best[0]
        if score[0] > aim + 1e-9:
            a, score, moved, strategy = self._resplit(a, score, best[4], aim, steps, moved, strategy)
        limit = self._fair_limit()
        if score[0] > max(aim, limit) + 1e-9 and self.bound.spread <= limit + 1e-9:
            a, score, moved, strategy = self._anneal(
                a, score, best[4], aim, steps, moved, strategy, params.seed
            )
        reached, connected = p.regions(a)
        sizes = np.bincount(a[a >= 0], minlength=p.n_robots).astype(float)
        spread = size_spread(sizes, p.targets)
        return DarpResult(a, sizes, iterations, connected, spread, self._stage_for(spread), True,
                          repaired_cells=moved, steps=steps, strategy=strategy, bound=self.bound)  # fmt: skip

    def _resplit(self, a, score, e0, aim, steps, moved, strategy):
        """Re-split pairs of regions (resplit.py) of the fairest result, then balance it again;
        repeated while that makes the division fairer. Each pass is two steps of the artefact."""
        p = self.p
        n_cells = max(int(np.count_nonzero(p.free)), 1)
        work_left = RESPLIT_CELLS
        for _ in range(RESPLIT_PASSES):
            if work_left <= 0:
                break
            b, kept, cells, work = resplit_rounds(a, p.moves, p.nx, p.starts, p.targets, aim,
                                                  max_work=min(RESPLIT_WORK, work_left / n_cells))  # fmt: skip
            work_left -= max(work, n_cells)
            if kept == 0:
                break
            steps.append(Step("re-split", "balance", kept, cells, self._spread(b)))
            result = balance(b, p.moves, p.nx, p.starts, p.targets, e0, aim,
                             max_work=min(MAX_WORK, max(work_left, n_cells) / n_cells))  # fmt: skip
            work_left -= max(result.work, n_cells)
            steps.append(Step("balance", "re-split", result.transfers, result.moved, result.spread))
            new = self._fairer(result, score)
            if new is None:
                break
            a, score, moved = result.assignment, new, moved + cells + result.moved
            strategy = _ending_in(strategy, "re-split")
            if score[0] <= aim + 1e-9:
                break
        return a, score, moved, strategy

    def _anneal(self, a, score, e0, aim, steps, moved, strategy, seed):
        """Step 6 of the module docstring: anneal the fairest result and balance it again, kept
        when fairer; again from there (the next seed) while that helps and the division is still
        unfair, ``ANNEAL_PASSES`` times at most and within ``ANNEAL_MAX`` proposals in all. Two
        steps of the artefact per pass."""
        p = self.p
        n_cells = max(int(np.count_nonzero(p.free)), 1)
        proposals = min(ANNEAL_PROPOSALS * n_cells, ANNEAL_PER_ROBOT * p.n_robots, ANNEAL_MAX)
        limit = max(aim, self._fair_limit())
        left = ANNEAL_MAX  # all the passes together
        for attempt in range(ANNEAL_PASSES):
            if left < proposals:
                break
            left -= proposals
            b, taken = anneal(a, p.moves, p.nx, p.starts, p.targets, proposals=proposals, seed=seed + attempt)
            cells = int(np.count_nonzero(b != a))
            steps.append(Step("anneal", strategy.rsplit(" + ", 1)[-1], taken, cells, self._spread(b)))
            result = balance(b, p.moves, p.nx, p.starts, p.targets, e0, aim)
            steps.append(Step("balance", "anneal", result.transfers, result.moved, result.spread))
            new = self._fairer(result, score)
            if new is None:
                break
            a, score, moved = result.assignment, new, moved + cells + result.moved
            strategy = _ending_in(strategy, "anneal")
            if score[0] <= limit + 1e-9:
                break
        return a, score, moved, strategy

    def _starts(self, candidate, params):
        """(name, assignment, distances that order the balance's cells, listed): the loop's
        division first; then the other starting divisions, the nearest to fair first (the fewest
        cells to move: sum of squared deviations from the targets; ties in the listed order); then
        the Voronoi divisions of re-perturbed distances (not ``listed``)."""
        if candidate is not None:
            yield "darp", candidate, self.e0, True
        p = self.p
        others = []
        laned = lane_division(p.free, p.moves, p.nx, p.starts, p.targets)
        if laned is not None:
            others.append(("lanes", laned, self.e0))
        if side_by_side(p.starts, p.nx):
            centred = lane_division(p.free, p.moves, p.nx, p.starts, p.targets, centred=True)
            if centred is not None and (laned is None or not np.array_equal(centred, laned)):
                others.append((CENTRED, centred, self.e0))
        times = travel_times(p.free, p.moves, p.nx, p.starts)
        powered, _steps = power_division(times, p.candidates, p.starts, p.targets)
        others.append(("power", powered, times))
        grown = balanced_growth(p.free, p.moves, p.nx, p.starts, p.targets, self.e0)
        if grown is not None:
            others.append(("growth", grown, self.e0))
        others.append(("voronoi", self._voronoi(self.e0), self.e0))

        def distance_to_fair(item):
            sizes = np.bincount(item[1][item[1] >= 0], minlength=p.n_robots)
            return round(float(np.sum((sizes - p.targets) ** 2)), 6)

        for name, start, e0 in sorted(others, key=distance_to_fair):  # stable: ties keep the order above
            yield name, start, e0, True
        if params.distance != "geodesic":
            return  # straight-line distances have no move lengths to perturb
        for j in range(1, params.restarts + 1):
            e0 = self.p.distance_matrices(seed=params.seed + j)
            yield f"voronoi (seed {params.seed + j})", self._voronoi(e0), e0, False

    def _voronoi(self, e0) -> np.ndarray:
        """Each cell to the robot with the nearest start (the offset update's first assignment)."""
        p = self.p
        a = kernels.assign_offsets(e0, np.zeros(p.n_robots), np.ones((1, 1)), False, p.candidates)
        a[p.starts] = np.arange(p.n_robots)
        return a

    def _fairer(self, result, score):
        """The balance result's score when its regions are connected and it is fairer than
        ``score``; else None (the pass ends)."""
        if not self.p.regions(result.assignment)[1]:
            return None  # never seen (every step keeps every region joined), but only such results count
        new = self._score(result)
        return new if new < score else None

    def _score(self, result) -> tuple[float, float]:
        """What the steps compare (lower is fairer): a balance result's spread, then its sum of
        squared deviations from the targets."""
        a = result.assignment
        sizes = np.bincount(a[a >= 0], minlength=self.p.n_robots)
        return round(result.spread, 9), round(float(np.sum((sizes - self.p.targets) ** 2)), 6)

    def _fair_limit(self) -> float:
        """Table 3.2's largest finite allowed difference: a division within it is fair."""
        return max((s.allowed for s in self.plan if not math.isinf(s.allowed)), default=float(self.d0))

    def _spread(self, a) -> float:
        sizes = np.bincount(a[a >= 0], minlength=self.p.n_robots)
        return size_spread(sizes, self.p.targets)

    def _stage_for(self, spread: float):
        """The first row of Table 3.2 whose ending condition the division meets."""
        for stage in self.plan:
            if not math.isinf(stage.allowed) and spread <= stage.allowed + 1e-9:
                return stage
        return next(s for s in self.plan if math.isinf(s.allowed))


def _ending_in(strategy: str, step: str) -> str:
    """The strategy with one "+ <step> + balance" at its end (a repeated pass is named once)."""
    return f"{strategy.removesuffix(f' + {step} + balance')} + {step} + balance"
