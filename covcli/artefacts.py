"""The artefact envelope: versioned pydantic models, canonical JSON, content hashes, load and save.

Every file a stage writes is one artefact::

    {"kind": "covcli.movemap", "version": 1, "producer": "covcli 0.1.0",
     "inputs": {"map": "<sha256>"}, "params": {...}, ...payload...}

``inputs`` holds the sha256 of each input (a map file's bytes, or an upstream artefact's content
hash), ``params`` the parameters that, with the inputs, determine the payload. Files are written
with :func:`covcli.canonical.dumps_pretty` (grids one row per line) and hashed with RFC 8785 text
(:func:`content_hash`), so the hash of an artefact does not depend on its file layout.

Readers accept only kinds and versions in :data:`REGISTRY`; anything else is a clear error.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from covcli import CovcliError, __version__, artefact_checks
from covcli.canonical import dumps_pretty, sha256_of_data
from covcli.input_files import parse_json, read_input

PRODUCER = f"covcli {__version__}"

Point = tuple[float, float]
Pose = tuple[float, float, float]


class _Strict(BaseModel):
    # NaN and infinities are refused in every float field: a NaN setpoint would be driven
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False, defer_build=True)


class Envelope(_Strict):
    """Fields every artefact has."""

    kind: str
    version: int
    producer: str = Field(description="covcli version that wrote the file, e.g. 'covcli 0.1.0'")
    inputs: dict[str, str] = Field(
        description="role -> sha256 of each input (file bytes or artefact content hash)"
    )
    params: dict[str, Any] = Field(description="parameters that, with the inputs, determine the payload")


# --------------------------------------------------------------------------------------- movemap


class GridSpec(_Strict):
    """Grid geometry; see covcli.grid for the frame."""

    xmin: float
    ymin: float
    cell_size: float = Field(gt=0)
    nx: int = Field(ge=1)
    ny: int = Field(ge=1)

    @model_validator(mode="after")
    def _fits(self) -> GridSpec:
        artefact_checks.grid_size(self.nx, self.ny)
        artefact_checks.coordinates("grid", (self.xmin, self.ymin, self.xmin + self.nx * self.cell_size,
                                             self.ymin + self.ny * self.cell_size))  # fmt: skip
        return self


class PolygonSpec(_Strict):
    exterior: list[Point] = Field(min_length=3)
    holes: list[list[Point]] = Field(default_factory=list)

    @model_validator(mode="after")
    def _rings(self) -> PolygonSpec:
        if any(len(h) < 3 for h in self.holes):
            raise ValueError("every hole needs at least 3 points")
        artefact_checks.coordinates("obstacles", [v for p in self.exterior for v in p])
        return self


class RasterSpec(_Strict):
    """Blocked pixels of a raster map: ``rows[j][i]`` is '#' (blocked) or '.' (free).

    Row ``j = 0`` is the bottom row (at ``origin[1]``), as in the grid frame.
    """

    origin: Point
    resolution: float = Field(gt=0)
    width: int = Field(ge=1)
    height: int = Field(ge=1)
    rows: list[str]

    @model_validator(mode="after")
    def _rows_match(self) -> RasterSpec:
        if len(self.rows) != self.height or any(len(r) != self.width for r in self.rows):
            raise ValueError(f"raster rows must be {self.height} strings of {self.width} characters")
        if any(set(r) - {"#", "."} for r in self.rows):
            raise ValueError("raster rows may hold only '#' and '.'")
        return self


class ObstacleSpec(_Strict):
    """The obstacle geometry the movement map was built from (later stages check clearance with it)."""

    polygons: list[PolygonSpec] = Field(default_factory=list)
    raster: RasterSpec | None = None
    boundary: list[Point] | None = Field(
        default=None, min_length=3, description="outer boundary polygon, if the map has one"
    )
    boundary_is_wall: bool = Field(
        description="True when the robot's disk must stay inside the bounds/boundary"
    )


class MapInfo(_Strict):
    name: str
    format: Literal["covcli-yaml", "ros", "movingai", "geojson", "wkt"]
    bounds: tuple[float, float, float, float] = Field(description="xmin, ymin, xmax, ymax in metres")

    @model_validator(mode="after")
    def _ordered(self) -> MapInfo:
        artefact_checks.coordinates("map.bounds", self.bounds)
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin < xmax and ymin < ymax):
            raise ValueError("'map.bounds' must be xmin < xmax and ymin < ymax")
        return self


class MovemapCounts(_Strict):
    cells: int
    free_cells: int
    legal_moves: int = Field(description="directed legal moves (a <-> b counts twice)")
    components: int = Field(description="connected components of the free cells under the legal moves")


class MovemapV1(Envelope):
    """Stage 1 output: grid, free mask and 8-bit legal-move mask per cell."""

    kind: Literal["covcli.movemap"] = "covcli.movemap"
    version: Literal[1] = 1
    map: MapInfo
    grid: GridSpec
    robot_radius: float = Field(ge=0)
    move_order: list[str] = Field(description="name of the move of bit 0, 1, ..., 7")
    start_sets: dict[str, list[Pose]] = Field(default_factory=dict)
    obstacles: ObstacleSpec
    counts: MovemapCounts
    free: list[list[int]] = Field(description="rows iy = 0 (ymin) first; 1 = free")
    moves: list[list[int]] = Field(description="rows iy = 0 first; bit k set = move k legal")

    @model_validator(mode="after")
    def _consistent(self) -> MovemapV1:
        artefact_checks.movemap(self)
        return self


# --------------------------------------------------------------------------------------- division


class RobotRegion(_Strict):
    index: int = Field(ge=0)
    pose: Pose = Field(description="start pose [x, y, heading_deg] in the map frame")
    cell: tuple[int, int] = Field(description="start cell [ix, iy]")
    share: float = Field(gt=0, le=1, description="wanted share of the cells")
    target: float = Field(description="wanted number of cells (share x assignable cells)")
    cells: int = Field(ge=1, description="cells assigned")


class DivisionEnding(_Strict):
    """Where the run ended in the report's Table 3.2."""

    row: int = Field(
        ge=1,
        description="row of Table 3.2 as built for the run's dcells (with the default dcells = 2: rows 1-3 are "
        "the first run, eq. 3.10, rows 4-6 the second, eq. 3.12)",
    )
    run: int = Field(ge=1, le=2)
    allowed_cell_difference: float | None = Field(description="the ending condition; null = lowest Gini kept")
    description: str


class DivisionStep(_Strict):
    """One step of the division: DARP's iterations, or one of covcli's steps after them."""

    name: str = Field(
        description="darp (the report's iterations), repair (covcli.divide.repair) or balance (covcli.divide.balance)"
    )
    start: str = Field(description="what the step started from")
    iterations: int = Field(ge=0, description="DARP iterations, or transfers between regions")
    cells_moved: int = Field(ge=0)
    cell_difference: float | None = Field(description="after the step; null = regions not connected")


class DivisionBound(_Strict):
    """No connected division of these cells among these starts has a smaller cell difference."""

    cell_difference: float
    reasons: list[str] = Field(description="why fairness is impossible, when the bound says so")
    robots: list[int] = Field(description="robots the reasons name")


class DivisionMetrics(_Strict):
    iterations: int = Field(ge=0)
    average: float = Field(description="mean cells per robot")
    std: float = Field(description="population standard deviation of the cells per robot")
    gini: float = Field(ge=0, description="Gini coefficient of the sizes relative to the shares (eq. 3.13)")
    connected: bool
    cell_difference: float = Field(description="max minus min of (cells - target) over the robots")
    repaired_cells: int = Field(
        ge=0, description="cells moved by covcli's step that gave the result (repair or balance; see steps)"
    )
    ending: DivisionEnding
    fair: bool | None = Field(
        default=None, description="cell difference within Table 3.2's largest finite allowed difference"
    )
    bound: DivisionBound | None = None
    strategy: str | None = Field(
        default=None,
        description="how the result came about: darp, darp + repair, '<start> + balance', then possibly "
        "' + re-split + balance' and ' + anneal + balance'",
    )
    steps: list[DivisionStep] | None = None


class TimeBalanceRound(_Strict):
    shares: list[float]
    cells: list[int]
    mission_times: list[float] = Field(description="s per robot: path length at speed, turning at turn_rate")
    makespan: float
    mean: float
    connected: bool


class TimeBalance(_Strict):
    """Rounds of covcli.team.balance_times: the division's shares adjusted to balance mission times."""

    planner: str = Field(
        description="the planner whose paths the times are of (the plan stage may plan more)"
    )
    speed: float = Field(gt=0)
    turn_rate: float = Field(gt=0, description="deg/s: the turning the planner priced")
    turns_in_place: bool = Field(
        True,
        description="the mission times count turning in place at turn_rate; false: the trajectory has no turn rate (its heading jumps at corners) and a time is the path's length at speed",
    )
    rounds: list[TimeBalanceRound] = Field(min_length=1)
    kept: int = Field(ge=0, description="index of the round the handovers started from")
    handovers: int = Field(
        0,
        ge=0,
        description="accepted handovers of cells from a robot to a quicker neighbour (the slowest robot's while it has one)",
    )
    cells_moved: int = Field(0, ge=0)
    evaluations: int = Field(0, ge=0, description="candidate handovers planned")
    mission_times: list[float] = Field(description="s per robot, of this division")
    makespan: float
    mean: float
    fell_back: bool = Field(
        False,
        description="planned and driven in full (waits included), the balanced division was slower: this is the cell-balanced one",
    )
    handovers_undone: int = Field(
        0,
        ge=0,
        description="handovers taken back after the final check: planned and driven in full, waits included, the state without them was quicker",
    )


class DivisionV1(Envelope):
    """Stage 2 output: one region per robot."""

    kind: Literal["covcli.division"] = "covcli.division"
    version: Literal[1] = 1
    map: MapInfo
    grid: GridSpec
    robot_radius: float = Field(ge=0)
    move_order: list[str]
    obstacles: ObstacleSpec
    robots: list[RobotRegion] = Field(min_length=1)
    unreachable_cells: int = Field(
        ge=0, description="free cells no robot can reach, left out (--ignore-unreachable)"
    )
    metrics: DivisionMetrics
    assignment: list[list[int]] = Field(description="rows iy = 0 first; robot index, -1 = not to cover")
    moves: list[list[int]] = Field(
        description="rows iy = 0 first; the legal moves that stay in the cell's own region and cross no "
        "other region's diagonal (report 3.2.2): what a coverage planner may use"
    )
    time_balance: TimeBalance | None = Field(
        default=None, description="only for divisions balanced by mission time (covcli.team)"
    )

    @model_serializer(mode="wrap")
    def _without_empty_time_balance(self, handler):
        data = handler(self)
        if data.get("time_balance") is None:
            data.pop("time_balance", None)  # cell-balanced divisions keep their bytes
        return data

    @model_validator(mode="after")
    def _consistent(self) -> DivisionV1:
        artefact_checks.division(self)
        return self


# --------------------------------------------------------------------------------------- plan


class PathMetrics(_Strict):
    waypoints: int = Field(ge=1)
    revisits: int = Field(ge=0, description="waypoints on cells visited before")
    overlap: float = Field(ge=0, le=1, description="revisits / waypoints (report section 4.3)")
    length_m: float = Field(ge=0)
    action_cost: float = Field(ge=0, description="sum of eq. 4.3 over the moves, from the start heading")
    turns: int = Field(ge=0)
    turning_deg: float = Field(ge=0, description="sum of the turning angles")


class Candidate(_Strict):
    heuristic: str
    weight: float
    waypoints: int
    overlap: float
    action_cost: float
    turns: int


class Improvement(_Strict):
    """What the improved planner did to one robot's path (covcli.plan.improve)."""

    method: str
    tried: int = Field(
        ge=0, description="orders improved: greedy candidates, then the sweeps (see construction)"
    )
    from_candidate: int = Field(ge=0, description="index in 'candidates' of the one the kept path came from")
    passes: int = Field(ge=0)
    moves: int = Field(ge=0, description="2-opt and Or-opt moves applied to the kept path")
    kicks: int = Field(0, ge=0, description="segment swaps of the iterated local search tried")
    mission_time_before: float = Field(
        ge=0, description="s, of the greedy path (plan params speed, turn_rate)"
    )
    mission_time_after: float = Field(ge=0)
    action_cost_before: float = Field(ge=0, description="eq. 4.3 of the greedy path")
    action_cost_after: float = Field(ge=0)
    kept: bool = Field(description="False: no improvement beat the greedy path, which is kept")
    seconds: float | None = Field(
        default=None,
        ge=0,
        description="only in plans written before 2026-12-15's session 6 (wall time made "
        "plans differ between runs); read and ignored",
    )

    @field_validator("seconds")
    @classmethod
    def _ignored(cls, value):
        return None

    @model_serializer(mode="wrap")
    def _without_seconds(self, handler):
        data = handler(self)
        if data.get("seconds") is None:
            data.pop("seconds", None)
        for key in ("stopped", "rounds", "windows", "windows_kept"):
            if data.get(key) is None:
                data.pop(key, None)  # plans without a time limit, rounds or windows keep their bytes
        if data.get("construction") == "greedy":
            data.pop("construction")  # (and those whose path came from a greedy candidate)
        return data

    construction: str = Field(
        default="greedy",
        description="where the kept path's order of first visits came from: 'greedy' (candidate "
        "from_candidate) or a boustrophedon sweep of the region's cells, 'rows' or 'columns' "
        "(plan stage 9 on), improved by the same local search; written only when not greedy",
    )
    skipped: str | None = None
    stopped: str | None = Field(
        default=None,
        description="'time limit': the plan's time_limit ended the improvement early (such a plan "
        "depends on the machine's speed)",
    )
    rounds: int | None = Field(
        default=None,
        ge=1,
        description="regions above covcli.plan.improve.MAX_CELLS cells (plan stage 8 on): rounds "
        "of the local search on distances on demand (one above ONE_ROUND_CELLS)",
    )
    windows: int | None = Field(
        default=None,
        ge=0,
        description="only in plans of stages 5-7, whose regions above WINDOW_CELLS cells (5,000 "
        "before stage 7, 120,000 in it) were improved a window of consecutive cells of the order "
        "at a time; read and kept",
    )
    windows_kept: int | None = Field(
        default=None, ge=0, description="stages 5-7: windows whose new stretch was shorter"
    )


class RobotPath(_Strict):
    index: int = Field(ge=0)
    pose: Pose
    region_cells: int = Field(ge=1)
    heuristic: str
    weight: float
    metrics: PathMetrics
    uncovered: list[tuple[int, int]] = Field(
        default_factory=list, description="region cells the planner cannot cover (STC: unusable cells)"
    )
    waypoints: list[tuple[int, int]] = Field(min_length=1, description="cells [ix, iy] in visiting order")
    candidates: list[Candidate] = Field(description="every (heuristic, weight) tried, in the order tried")
    improvement: Improvement | None = Field(default=None, description="only in plans of the improved planner")

    @model_serializer(mode="wrap")
    def _without_empty_improvement(self, handler):
        data = handler(self)
        if data.get("improvement") is None:
            data.pop("improvement", None)  # greedy and STC plans keep their bytes
        return data


class TeamMetrics(_Strict):
    robots: int
    waypoints: int
    overlap: float
    length_m: float
    action_cost: float
    turns: int
    turning_deg: float
    makespan_waypoints: int = Field(description="waypoints of the longest path")
    makespan_m: float
    lower_bound_waypoints: float = Field(description="cells to cover / robots")
    makespan_ratio: float = Field(description="makespan_waypoints / lower_bound_waypoints")
    bound_any_division_m: float = Field(
        0.0, ge=0, description="the longest path of any division is at least (cells - robots) x cell / robots"
    )
    bound_this_division_m: float = Field(
        0.0,
        ge=0,
        description="... of this division at least max over robots of (cells - 1) x cell and the way "
        "to the farthest cell of its region",
    )
    uncovered_cells: int = Field(ge=0)


class PlanV1(Envelope):
    """Stage 3 output: one coverage path per robot."""

    kind: Literal["covcli.plan"] = "covcli.plan"
    version: Literal[1] = 1
    planner: Literal["greedy", "improved", "stc"]
    subdivision: int = Field(1, ge=1, description="waypoints index cells of cell_size / subdivision (STC: 2)")
    map: MapInfo
    grid: GridSpec
    robot_radius: float = Field(ge=0)
    obstacles: ObstacleSpec
    assignment: list[list[int]] = Field(description="the division's regions (rows iy = 0 first)")
    team: TeamMetrics
    robots: list[RobotPath] = Field(min_length=1)

    @model_validator(mode="after")
    def _consistent(self) -> PlanV1:
        artefact_checks.plan(self)
        return self


# --------------------------------------------------------------------------------------- trajectory


class _RobotColumns(_Strict):
    """Fields both forms of a robot's timed path have: four columns t (s), x and y (m), heading
    (degrees) of equal length, and what the stage says about the robot."""

    index: int = Field(ge=0)
    mission_time: float = Field(ge=0, description="seconds until the robot reaches its last waypoint")
    corners_smoothed: int = Field(0, ge=0, description="corners rounded by --smooth")
    corners_sharp: int = Field(
        0, ge=0, description="corners --smooth had to leave sharp (too tight or unsafe)"
    )
    t: list[float]
    x: list[float]
    y: list[float]

    def _check_columns(self, count_name: str) -> None:
        n = getattr(self, count_name)
        if not (len(self.t) == len(self.x) == len(self.y) == len(self.heading) == n):
            raise ValueError(f"t, x, y and heading must each hold '{count_name}' values")


class RobotTrajectory(_RobotColumns):
    """Setpoints of one robot (version 1): heading in degrees, (-180, 180]."""

    setpoints: int = Field(ge=1)
    heading: list[float]

    @model_validator(mode="after")
    def _columns_match(self) -> RobotTrajectory:
        self._check_columns("setpoints")
        return self


class TrajectoryWait(_Strict):
    """A robot holding its pose and heading so that another can pass (covcli.trajectory.collisions)."""

    robot: int = Field(ge=0)
    time: float = Field(ge=0, description="s, when the robot starts holding its pose")
    duration: float = Field(gt=0, description="s")
    x: float
    y: float
    heading: float = Field(ge=-180, le=180)
    gives_way_to: int = Field(ge=0, description="the robot that passes")
    reason: str


class TrajectoryDetour(_Strict):
    """A change of the plan's path where no waits could keep two robots apart (covcli.trajectory):
    a diagonal step driven as two straight ones through a corner cell of the robot's own region
    (``corner``), or a robot stepping aside from its start to a neighbouring cell and back
    (``make-way``)."""

    robot: int = Field(ge=0)
    kind: Literal["corner", "make-way"]
    after_waypoint: int = Field(
        ge=0, description="index in the plan's waypoints of the cell the detour leaves from"
    )
    via: tuple[int, int] = Field(description="the cell [ix, iy] driven through")
    reason: str


class RobotKnots(_RobotColumns):
    """The timed path of one robot as knots, four columns: t (s), x and y (m), heading (degrees,
    unwrapped: consecutive values differ by the turn, so interpolation turns the right way).

    Between two knots the robot moves linearly in time (position and heading), so straight runs,
    turns in place (same position, heading changing), waits (nothing changing) and arcs (short
    chords) are all knots; two knots at the same time are an instantaneous change of heading, the
    later applying from that instant. After its last knot the robot stays where it is. Every
    setpoint of the report's sampled form, at any dt, is this interpolation
    (:func:`covcli.trajectory.sample`)."""

    knots: int = Field(ge=1)
    heading: list[float] = Field(description="degrees, unwrapped (not limited to -180..180)")

    @model_validator(mode="after")
    def _columns_match(self) -> RobotKnots:
        self._check_columns("knots")
        return self


class _TrajectoryFields(Envelope):
    """Fields both trajectory versions have."""

    kind: Literal["covcli.trajectory"] = "covcli.trajectory"
    map: MapInfo
    grid: GridSpec
    robot_radius: float = Field(ge=0)
    makespan: float = Field(ge=0, description="seconds until the last robot is done")
    lower_bound_s: float | None = Field(
        default=None,
        ge=0,
        description="the plan's lower bounds on the longest path (m) at this speed; "
        "turning and waits only add to it (smoothed corners can cut below it)",
    )
    makespan_ratio: float | None = Field(default=None, ge=0, description="makespan / lower_bound_s")
    min_robot_distance: float | None = Field(
        description="smallest distance (m) between two robots at the same instant, exact over continuous "
        "time (the motion between knots); null for one robot"
    )
    waits: list[TrajectoryWait] = Field(
        default_factory=list, description="waits inserted to keep the robots apart (left out when none)"
    )
    makespan_without_waits: float | None = Field(default=None, ge=0, description="only when there are waits")
    priority: list[int] | None = Field(
        default=None, description="the order in which robots were given the right of way (only with waits)"
    )
    detours: list[TrajectoryDetour] = Field(default_factory=list, description="left out when none")

    @model_serializer(mode="wrap")
    def _without_empty_waits(self, handler):
        data = handler(self)
        if not data.get("detours"):
            data.pop("detours", None)
        if not data.get("waits") and "detours" not in data:  # trajectories without conflicts keep their bytes
            for name in ("waits", "makespan_without_waits", "priority"):
                data.pop(name, None)
        return data

    @model_validator(mode="after")
    def _consistent(self):
        artefact_checks.trajectory(self)
        return self

    def robot_knots(self) -> list:
        """Per robot, its knots as a numpy array (n, 4): t, x, y, heading (degrees, unwrapped)."""
        import numpy as np

        return [
            np.column_stack([np.asarray(c, dtype=float) for c in (r.t, r.x, r.y, r.heading)]).reshape(-1, 4)
            for r in self.robots
        ]


class TrajectoryV1(_TrajectoryFields):
    """Stage 4 output up to covcli 0.1 (still read; written by ``covcli export --format setpoints``):
    every setpoint, one per dt (the report's sampled form)."""

    version: Literal[1] = 1
    robots: list[RobotTrajectory] = Field(min_length=1)

    def robot_knots(self) -> list:
        # setpoints are knots too; their headings are wrapped, so unwrap them (turns are < 180 per dt)
        import numpy as np

        out = super().robot_knots()
        for k in out:
            k[:, 3] = np.degrees(np.unwrap(np.radians(k[:, 3])))
        return out


class TrajectoryV2(_TrajectoryFields):
    """Stage 4 output: the timed path of every robot as knots (straight runs, turns in place, waits
    and arc chords), from which setpoints at any dt follow exactly; the size grows with turns and
    waits, not with mission seconds / dt."""

    version: Literal[2] = 2
    robots: list[RobotKnots] = Field(min_length=1)


#: The trajectory models, newest first; ``Trajectory`` for type hints.
Trajectory = TrajectoryV2 | TrajectoryV1


# --------------------------------------------------------------------------------------- registry

#: kind -> version -> model. Readers accept exactly these.
REGISTRY: dict[str, dict[int, type[Envelope]]] = {
    "covcli.movemap": {1: MovemapV1},
    "covcli.division": {1: DivisionV1},
    "covcli.plan": {1: PlanV1},
    "covcli.trajectory": {1: TrajectoryV1, 2: TrajectoryV2},
}


#: id -> (artefact, its content hash) while a remembered_hashes() block runs, else None
_remembered: dict[int, tuple[Any, str]] | None = None


@contextmanager
def remembered_hashes():
    """Within this block :func:`content_hash` hashes each artefact object once. A run hashes every
    artefact again and again (it is the next stage's input, the cache key, the pictures' source):
    2-3 s each time for the plan of a 1024 x 1024 map. The artefacts must not change inside the
    block (covcli's stages make new ones; a changed copy is a new object)."""
    global _remembered
    outer = _remembered is not None
    if not outer:
        _remembered = {}
    try:
        yield
    finally:
        if not outer:
            _remembered = None


def content_hash(artefact: Envelope | dict) -> str:
    """sha256 of an artefact's RFC 8785 canonical JSON."""
    if isinstance(artefact, dict):
        return sha256_of_data(artefact)
    memo = _remembered
    if memo is not None and id(artefact) in memo and memo[id(artefact)][0] is artefact:
        return memo[id(artefact)][1]
    digest = sha256_of_data(artefact.model_dump(mode="json"))
    if memo is not None:
        memo[id(artefact)] = (artefact, digest)  # (the artefact kept, so that its id is not reused)
    return digest


def to_text(artefact: Envelope) -> str:
    """The artefact's file text (deterministic)."""
    return dumps_pretty(artefact.model_dump(mode="json"))


def _describe(source: str) -> str:
    return "standard input" if source == "-" else source


def parse_artefact(text: str | bytes, source: str = "<artefact>", expect: str | None = None) -> Envelope:
    """Validate artefact text; raise CovcliError naming what is wrong."""
    where = _describe(source)
    data = parse_json(text, where)
    if not isinstance(data, dict) or not isinstance(data.get("kind"), str):
        raise CovcliError(f"{where} is not a covcli artefact (no 'kind' field)")
    kind, version = data["kind"], data.get("version")
    if kind not in REGISTRY:
        raise CovcliError(f"{where} has unknown artefact kind {kind!r}")
    if expect is not None and kind != expect:
        raise CovcliError(f"{where} is a {kind} artefact, but a {expect} artefact is needed here")
    versions = REGISTRY[kind]
    if type(version) is not int or version not in versions:
        known = ", ".join(str(v) for v in sorted(versions))
        raise CovcliError(
            f"{where}: {kind} version {version!r} is not supported by {PRODUCER} (reads version {known})"
        )
    try:
        return versions[version].model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        raise CovcliError(f"{where} is damaged: {loc + ': ' if loc else ''}{msg}") from None


def load_artefact(path: str | Path, expect: str | None = None) -> Envelope:
    """Read an artefact from a file, or from standard input when path is '-'."""
    source = str(path)
    if source == "-":
        return parse_artefact(sys.stdin.buffer.read(), "-", expect)
    return parse_artefact(read_input(source, "artefact file"), source, expect)


def current_umask() -> int:
    """The process's file-mode mask (read without changing it for long)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable(path: str | Path) -> Path:
    """The folder an output file will go to; a clear error when it cannot be written there."""
    text = str(path)
    if text.endswith(("/", os.sep)):
        raise CovcliError(f"{text} names a folder; give a file name for the output")
    target = Path(path)
    try:
        if target.is_dir():
            raise CovcliError(f"{target} is a directory; give a file name for the output")
        parent = target.parent if str(target.parent) else Path(".")
        if not parent.is_dir():
            raise CovcliError(f"cannot write {target}: folder {parent} does not exist")
        if target.is_symlink() and not target.exists():
            raise CovcliError(f"cannot write {target}: it is a symbolic link to nothing (or a loop)")
    except OSError as exc:
        raise CovcliError(f"cannot write {target}: {exc.strerror or exc}") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CovcliError(f"cannot write {target}: folder {parent} is not writable")
    return parent


def write_text_atomic(path: str | Path, text: str | bytes) -> None:
    """Write a file so that readers (and make) never see a half-written one; '-' means stdout."""
    if str(path) == "-":
        if isinstance(text, bytes):
            sys.stdout.buffer.write(text)
        else:
            sys.stdout.write(text)
        sys.stdout.flush()
        return
    target = Path(path)
    parent = check_writable(target)
    blob = text.encode("utf-8") if isinstance(text, str) else text
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise CovcliError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, target)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise CovcliError(f"cannot write {target}: {exc.strerror or exc}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_artefact(artefact: Envelope, path: str | Path) -> None:
    """Write an artefact atomically (or to stdout for '-')."""
    write_text_atomic(path, to_text(artefact))


# --------------------------------------------------------------------------------------- schemas


def json_schema(kind: str, version: int) -> dict:
    """JSON Schema (draft 2020-12) of one artefact kind and version."""
    model = REGISTRY[kind][version]
    schema = model.model_json_schema(mode="validation")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"https://covcli.invalid/schemas/{kind}.v{version}.json",
        **schema,
    }


def schema_files() -> dict[str, str]:
    """File name -> text of every schema, as ``make schemas`` writes them."""
    files = {}
    for kind, versions in REGISTRY.items():
        for version in versions:
            files[f"{kind}.v{version}.json"] = dumps_pretty(json_schema(kind, version))
    return files


def write_schemas(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CovcliError(f"cannot make folder {folder}: {exc.strerror or exc}") from None
    written = []
    for name, text in schema_files().items():
        write_text_atomic(folder / name, text)
        written.append(folder / name)
    return written
