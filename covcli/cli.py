"""The ``covcli`` command: one thin function per subcommand (parse, load, call the stage, write).

Heavy modules (numpy, shapely, numba, Pillow) are imported inside the commands so that ``--help``
stays instant in Makefile loops. Every user error is one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import os
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from covcli import CovcliError, __version__

_APP_SETTINGS = dict(
    name="covcli",
    help="Multi-robot coverage planning in cluttered environments (movement map, division, paths, trajectories).",
    no_args_is_help=True,
    add_completion=True,  # --install-completion / --show-completion for bash, zsh, fish, PowerShell
    rich_markup_mode=None,  # help texts show as written: "[x, y, heading]" is not markup
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app = typer.Typer(**_APP_SETTINGS)

EXIT_ERROR = 1
EXIT_USAGE = 2


def _version(value: bool) -> None:
    if value:
        typer.echo(f"covcli {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """covcli: map -> movement map -> division -> coverage paths -> trajectories -> robots."""


def _info(message: str, quiet: bool) -> None:
    if not quiet:
        typer.echo(message, err=True)


def _check_output(output: str, *inputs) -> None:
    """Fail before any work when the output file cannot be written where asked, or would replace
    one of the command's inputs."""
    if output == "-":
        return
    from covcli.artefacts import check_writable

    check_writable(output)
    for given in inputs:
        if given is None or str(given) == "-":
            continue
        same = False
        try:
            same = Path(output).exists() and os.path.samefile(output, given)
        except OSError:
            same = Path(output).resolve() == Path(given).resolve()
        if same:
            raise CovcliError(f"-o {output} would replace the input {given}: give another output file")


def _shown(output: str) -> str:
    return "standard output" if output == "-" else output


OutputOpt = Annotated[str, typer.Option("-o", "--output", help="Output file ('-' for standard output).")]
QuietOpt = Annotated[bool, typer.Option("-q", "--quiet", help="Print nothing but errors.")]


# Choice options: help lists the values, and a wrong one is a usage error before anything runs.
def _choices(name: str, *values: str) -> type[Enum]:
    """A string enum whose members are named after their values, in help's order."""
    return Enum(name, [(v, v) for v in values], type=str)


Distance = _choices("Distance", "geodesic", "euclidean")
Connectivity = _choices("Connectivity", "bfs", "euclidean")
Update = _choices("Update", "offset", "darp")
Planner = _choices("Planner", "improved", "greedy", "stc")
Balance = _choices("Balance", "cells", "time")
Executor = _choices("Executor", "local", "dask")
PictureFormat = _choices("PictureFormat", "png", "svg")
MapFormat = _choices("MapFormat", "covcli-yaml", "ros", "movingai", "geojson", "wkt")
ExportFormat = _choices("ExportFormat", "setpoints", "csv", "geojson", "rosbag2")


def _value(choice):
    """The plain string of a choice option (None stays None)."""
    return None if choice is None else choice.value


@app.command("movemap")
def movemap_command(
    map_file: Annotated[
        Path,
        typer.Argument(
            help="Map: covcli .yaml, ROS map_server .yaml, Moving AI .map, .geojson or .wkt ('-' reads stdin)."
        ),
    ],
    output: OutputOpt,
    cell_size: Annotated[
        float | None,
        typer.Option(
            help="Cell side in map units (metres; pixels for Moving AI). Default: the map's, else the robot diameter."
        ),
    ] = None,
    robot_radius: Annotated[
        float | None, typer.Option(help="Robot radius in map units. Default: the map's (Moving AI: 0.25).")
    ] = None,
    map_scale: Annotated[
        float | None,
        typer.Option(help="Moving AI maps: metres per character (default 1, with a warning)."),
    ] = None,
    map_format: Annotated[
        MapFormat | None,
        typer.Option(
            "--format", help="The map's format (default: from its extension, or its content for '-')."
        ),
    ] = None,
    render: Annotated[
        str | None, typer.Option(help="Also draw the movement map to this .png or .svg file.")
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Build the movement map: grid cells, free cells and the legal moves of each cell."""
    from covcli.artefacts import save_artefact
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    if render is not None and Path(render).suffix.lower() not in (".png", ".svg"):
        raise CovcliError(f"{render}: picture format must be .png or .svg")
    _check_output(output, map_file)
    if render is not None:
        _check_output(render, map_file, output)
    map_model = load_map(map_file, map_scale, _value(map_format))
    for message in map_model.warnings:
        typer.echo(f"covcli: warning: {message}", err=True)
    _check_output(output, map_file, *map_model.source_files)
    artefact = movement_map(map_model, cell_size=cell_size, robot_radius=robot_radius)
    from covcli.movemap import no_free_cell_warning

    warning = no_free_cell_warning(artefact)
    if warning:
        typer.echo(f"covcli: warning: {warning}", err=True)
    if render is not None:  # the picture first: a failure then leaves no movement map behind
        from covcli.render import render_file

        render_file(artefact, render)
    save_artefact(artefact, output)
    g, c = artefact.grid, artefact.counts
    _info(
        f"{_shown(output)}: {g.nx} x {g.ny} cells of {g.cell_size:g}, {c.free_cells} free, "
        f"{c.legal_moves} legal moves, {c.components} connected component{'s' if c.components != 1 else ''}",
        quiet,
    )


class _Progress:
    """The division's iteration, cell difference and connectivity as a live line (rich), only when
    stderr is a terminal."""

    def __init__(self, enabled: bool):
        import time

        from covcli.progress import LiveLines

        self._time = time.monotonic
        self.enabled = enabled and sys.stderr.isatty()
        self._line = LiveLines(self.enabled)
        self._last = 0.0

    def __call__(self, iteration, spread, connected, stage) -> None:
        now = self._time()
        if not self.enabled or now - self._last < 0.1:
            return
        self._last = now
        allowed = "lowest Gini" if stage.allowed == float("inf") else f"<= {stage.allowed:g}"
        self._line.show(
            f"  iteration {iteration:6d}  cell difference {spread:6g} ({allowed}, row {stage.row})  "
            f"{'connected' if connected else 'not connected'}"
        )

    def close(self) -> None:
        self._line.close()


def _load_starts(starts: str | None, start_set: str | None, starts_file: Path | None, known: dict) -> list:
    from covcli.divide import parse_starts

    given = [x is not None for x in (starts, start_set, starts_file)]
    if sum(given) != 1:
        raise CovcliError("give exactly one of --starts, --start-set and --starts-file")
    if starts is not None:
        return parse_starts(starts)
    if start_set is not None:
        if start_set not in known:
            names = ", ".join(sorted(known)) or "none"
            raise CovcliError(f"no start set {start_set!r} in this movemap (known: {names})")
        return [tuple(p) for p in known[start_set]]
    from covcli.input_files import load_yaml

    data = load_yaml(starts_file, "YAML/JSON list of [x, y, heading]")
    if isinstance(data, dict) and "starts" in data:
        data = data["starts"]
    return _pose_list(data, str(starts_file))


def _pose_list(data, where: str) -> list:
    """Poses from a YAML value: a list of [x, y] or [x, y, heading_deg], or the 'x,y,h;...' text."""
    from covcli.divide import parse_starts

    if isinstance(data, str):
        try:
            return parse_starts(data)
        except CovcliError as exc:
            raise CovcliError(f"{where}: {exc}") from None
    if not isinstance(data, list) or not data:
        raise CovcliError(f"{where}: expected a list of [x, y, heading_deg]")
    poses = []
    for i, p in enumerate(data):
        numbers = isinstance(p, (list, tuple)) and len(p) in (2, 3)
        numbers = numbers and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
        if not numbers:
            raise CovcliError(f"{where}: start {i}: expected [x, y] or [x, y, heading_deg], got {p!r}"[:300])
        try:
            poses.extend(parse_starts(",".join(repr(float(v)) for v in p)))
        except (CovcliError, OverflowError) as exc:
            raise CovcliError(f"{where}: start {i}: {exc}") from None
    return poses


@app.command("divide")
def divide_command(
    movemap_file: Annotated[str, typer.Argument(help="movemap.json ('-' reads stdin).")],
    output: OutputOpt,
    starts: Annotated[
        str | None, typer.Option(help="Start poses 'x,y,heading;x,y,heading;...' (metres, degrees).")
    ] = None,
    start_set: Annotated[str | None, typer.Option(help="A named start set of the map file.")] = None,
    starts_file: Annotated[
        Path | None, typer.Option(help="YAML/JSON file with a list of [x, y, heading].")
    ] = None,
    shares: Annotated[
        str | None, typer.Option(help="Share of the cells per robot, e.g. 0.5,0.3,0.2 (default equal).")
    ] = None,
    distance: Annotated[
        Distance, typer.Option(help="Evaluation distances: geodesic (A*-DARP, eq. 3.9) or euclidean (DARP).")
    ] = Distance.geodesic,
    connectivity: Annotated[
        Connectivity, typer.Option(help="Connectivity matrices: bfs (eq. 3.10) or euclidean (DARP).")
    ] = Connectivity.bfs,
    update: Annotated[
        Update, typer.Option(help="Fairness update: offset (covcli) or darp (the report's eq. 3.4/3.6).")
    ] = Update.offset,
    repair: Annotated[
        bool,
        typer.Option("--repair/--no-repair", help="Finish nearly fair divisions by moving boundary cells."),
    ] = True,
    max_iter: Annotated[
        int, typer.Option(help="Iterations of each first-run stage of Table 3.2.", min=1)
    ] = 2000,
    second_run_iter: Annotated[
        int, typer.Option(help="Iterations of the first second-run stages.", min=1)
    ] = 1000,
    final_iter: Annotated[
        int, typer.Option(help="Iterations of the last (lowest Gini) stage.", min=1)
    ] = 12000,
    dcells: Annotated[int, typer.Option(help="d_cells of eq. 3.11.", min=0, max=1000)] = 2,
    c: Annotated[float, typer.Option("--c", help="c of eq. 3.4 (darp update).")] = 0.1,
    cc_variation: Annotated[float, typer.Option(help="Range of the scaled connectivity matrices.")] = 0.01,
    random_level: Annotated[float, typer.Option(help="Relative size of the random tie-breaking.")] = 0.0001,
    seed: Annotated[int, typer.Option(help="Random seed (same seed, same file).", min=0)] = 0,
    ignore_unreachable: Annotated[
        bool, typer.Option(help="Leave out free cells no robot can reach.")
    ] = False,
    quiet: QuietOpt = False,
) -> None:
    """Divide the free cells among the robots: connected, fair regions (A*-DARP with BFS connectivity)."""
    from covcli.artefacts import load_artefact, save_artefact
    from covcli.divide import divide, parse_shares, unfair_warning
    from covcli.divide.darp import DarpParams

    distance, connectivity, update = _value(distance), _value(connectivity), _value(update)
    _check_output(output, movemap_file, starts_file)
    movemap = load_artefact(movemap_file, expect="covcli.movemap")
    poses = _load_starts(starts, start_set, starts_file, movemap.start_sets)
    params = DarpParams(
        distance=distance, connectivity=connectivity, update=update, repair=repair, max_iter=max_iter,
        second_run_iter=second_run_iter, final_iter=final_iter, dcells=dcells, c=c, cc_variation=cc_variation,
        random_level=random_level, seed=seed,
    )  # fmt: skip
    progress = _Progress(enabled=not quiet)
    try:
        division = divide(
            movemap, poses, shares=parse_shares(shares) if shares else None, params=params,
            ignore_unreachable=ignore_unreachable, progress=progress,
            warn=lambda msg: typer.echo(f"covcli: warning: {msg}", err=True),
        )  # fmt: skip
    finally:
        progress.close()
    save_artefact(division, output)
    unfair = unfair_warning(division)
    if unfair:
        typer.echo(f"covcli: warning: {unfair}", err=True)
    m = division.metrics
    sizes = ", ".join(str(r.cells) for r in division.robots)
    _info(
        f"{_shown(output)}: {len(division.robots)} regions of {sizes} cells, {m.iterations} iterations, "
        f"Gini {m.gini:.4f}, ended on row {m.ending.row} of Table 3.2 ({m.ending.description})",
        quiet,
    )


@app.command("plan")
def plan_command(
    division_file: Annotated[str, typer.Argument(help="division.json ('-' reads stdin).")],
    output: OutputOpt,
    planner: Annotated[
        Planner,
        typer.Option(
            help="improved (the default: greedy, then 2-opt/Or-opt on the order of first visits), greedy "
            "(the report's epsilon*-based planner) or stc (spanning tree)."
        ),
    ] = Planner.improved,
    heuristics: Annotated[
        str | None, typer.Option(help="Comma-separated heuristics to try (default: all ten).")
    ] = None,
    weights: Annotated[
        str | None, typer.Option(help="Comma-separated action-cost weights (default: 0.1,...,1.5).")
    ] = None,
    jobs: Annotated[
        int | None, typer.Option(help="Threads for the candidates (default: all cores).", min=1)
    ] = None,
    speed: Annotated[float, typer.Option(help="improved: the robot's speed, m/s (as trajectory's).")] = 0.1,
    turn_rate: Annotated[
        float, typer.Option(help="improved: the robot's turn rate in place, degrees/s.")
    ] = 90.0,
    time_limit: Annotated[
        float | None,
        typer.Option(
            help="improved: seconds per robot for the improvement, best path so far kept "
            "(the plan then depends on the machine's speed)."
        ),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Plan one coverage path per robot inside its region."""
    from covcli.artefacts import load_artefact, save_artefact
    from covcli.plan import plan

    names = [h.strip() for h in heuristics.split(",") if h.strip()] if heuristics else None
    try:
        values = [float(w) for w in weights.split(",") if w.strip()] if weights else None
    except ValueError:
        raise CovcliError(f"--weights must be numbers separated by commas, got {weights!r}") from None
    _check_output(output, division_file)
    division = load_artefact(division_file, expect="covcli.division")
    from covcli.progress import Bar

    bars: dict[str, Bar] = {}

    def progress(step: str, done: int, total: int) -> None:  # a bar per step, on a terminal only
        if quiet:
            return
        if step not in bars:
            for other in bars.values():
                other.close()
            bars[step] = Bar(total, f"  {step}")
        bars[step].update(done)

    try:
        result = plan(division, planner=planner.value, heuristics=names, weights=values, jobs=jobs, speed=speed,
                      turn_rate=turn_rate, progress=progress, time_limit=time_limit)  # fmt: skip
    finally:
        for bar in bars.values():
            bar.close()
    save_artefact(result, output)
    t = result.team
    cells = sum(r.region_cells for r in result.robots)
    covered = f"coverage {100 * (cells - t.uncovered_cells) / max(cells, 1):.1f} % ({t.uncovered_cells} cells uncovered)"
    ratio = (
        f" ({t.makespan_ratio:.2f} x the lower bound)" if not t.uncovered_cells else ""
    )  # no bound for part of the cells
    _info(
        f"{_shown(output)}: {t.robots} paths, {t.waypoints} waypoints, overlap {100 * t.overlap:.1f} %, "
        f"makespan {t.makespan_waypoints} waypoints{ratio}"
        + (f", {covered}" if t.uncovered_cells else "")
        + _longest_path(t),
        quiet,
    )


@app.command("trajectory")
def trajectory_command(
    plan_file: Annotated[str, typer.Argument(help="plan.json ('-' reads stdin).")],
    output: OutputOpt,
    mcap: Annotated[
        str | None, typer.Option(help="Also write an MCAP file for Foxglove (a real file, not '-').")
    ] = None,
    speed: Annotated[float, typer.Option(help="Speed along the path, m/s (the report: 0.1).")] = 0.1,
    dt: Annotated[float, typer.Option(help="Time between setpoints, s (the report: 0.02).")] = 0.02,
    max_turn_rate: Annotated[
        float | None,
        typer.Option(help="Turn in place at corners at this rate, degrees/s (default: no turning time)."),
    ] = None,
    smooth: Annotated[
        float | None, typer.Option(help="Round corners with arcs of this radius (m) where it is safe.")
    ] = None,
    clearance: Annotated[
        float,
        typer.Option(help="Keep robots this much further apart than touching (m); waits resolve conflicts."),
    ] = 0.0,
    rate: Annotated[float, typer.Option(help="MCAP: poses per second of mission time between knots.")] = 20.0,
    foxglove_layout: Annotated[
        str | None, typer.Option(help="Also write a Foxglove layout for the MCAP file (JSON).")
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """The timed path (t, x, y, heading) of every robot as knots; optionally an MCAP file.

    Between knots the motion is linear in time; `covcli export --format setpoints` samples it
    every --dt seconds (the report's setpoints). Robots that would come closer than two radii
    (plus --clearance) wait for each other; the artefact lists every wait. It fails only when no
    waits resolve a conflict.
    """
    from covcli.artefacts import load_artefact, save_artefact
    from covcli.trajectory import trajectory

    if mcap == "-":
        raise CovcliError("an MCAP file needs a real, seekable file: give --mcap a file name, not '-'")
    _check_output(output, plan_file)
    if mcap is not None:
        _check_output(mcap, plan_file, output)
    if foxglove_layout is not None:
        _check_output(foxglove_layout, plan_file, output)
    from covcli.mcap_io import check_rate

    check_rate(rate)
    plan = load_artefact(plan_file, expect="covcli.plan")
    result = trajectory(
        plan, speed=speed, dt=dt, max_turn_rate=max_turn_rate, smooth=smooth, clearance=clearance
    )
    if mcap is not None:
        from covcli.mcap_io import write_mcap

        write_mcap(mcap, plan, result, {"plan.json": plan, "trajectory.json": result}, rate=rate)
    save_artefact(result, output)
    if foxglove_layout is not None:
        import json

        from covcli.artefacts import write_text_atomic
        from covcli.mcap_io import foxglove_layout as layout_of

        write_text_atomic(foxglove_layout, json.dumps(layout_of(result), indent=1, sort_keys=True) + "\n")
    from covcli.trajectory import long_mission_warning

    warning = long_mission_warning(result)
    if warning:
        typer.echo(f"covcli: warning: {warning}", err=True)
    d = result.min_robot_distance
    _info(
        f"{_shown(output)}: {len(result.robots)} robots, makespan {result.makespan:.1f} s"
        + (f" ({result.makespan_ratio:.2f} x the lower bound)" if result.makespan_ratio else "")
        + ", "
        f"{sum(r.knots for r in result.robots)} knots"
        + (f", closest approach {d:.3f} m" if d is not None else "")
        + _waits_summary(result)
        + (f"; {mcap} for Foxglove" if mcap else ""),
        quiet,
    )


def _longest_path(team) -> str:
    bound = max(team.bound_any_division_m, team.bound_this_division_m)
    if bound <= 0:
        return ""
    return f", longest path {team.makespan_m:.1f} m ({team.makespan_m / bound:.2f} x its lower bound {bound:.1f} m)"


def _waits_summary(traj) -> str:
    if not traj.waits:
        return ""
    cost = traj.makespan - traj.makespan_without_waits
    return (
        f", {len(traj.waits)} wait{'s' if len(traj.waits) > 1 else ''} of "
        f"{sum(w.duration for w in traj.waits):.1f} s in all (makespan +{cost:.1f} s)"
    )


@app.command("run")
def run_command(
    map_file: Annotated[Path, typer.Argument(help="Map file (covcli .yaml, ROS .yaml, Moving AI .map).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for every stage's output.")],
    starts: Annotated[str | None, typer.Option(help="Start poses 'x,y,heading;...'.")] = None,
    start_set: Annotated[str | None, typer.Option(help="A named start set of the map file.")] = None,
    config: Annotated[
        Path | None, typer.Option(help="YAML file with sections movemap/divide/plan/trajectory.")
    ] = None,
    cell_size: Annotated[float | None, typer.Option(help="movemap: cell side.")] = None,
    robot_radius: Annotated[float | None, typer.Option(help="movemap: robot radius.")] = None,
    map_scale: Annotated[
        float | None, typer.Option(help="movemap: metres per character of a Moving AI map.")
    ] = None,
    shares: Annotated[str | None, typer.Option(help="divide: share of the cells per robot.")] = None,
    update: Annotated[Update | None, typer.Option(help="divide: offset or darp.")] = None,
    balance: Annotated[
        Balance | None,
        typer.Option(help="divide: balance the cells (the report) or the robots' mission times (time)."),
    ] = None,
    seed: Annotated[int | None, typer.Option(help="divide: random seed.")] = None,
    planner: Annotated[Planner | None, typer.Option(help="plan: improved (default), greedy or stc.")] = None,
    heuristics: Annotated[str | None, typer.Option(help="plan: heuristics to try.")] = None,
    weights: Annotated[str | None, typer.Option(help="plan: action-cost weights to try.")] = None,
    time_limit: Annotated[
        float | None, typer.Option(help="plan: seconds per robot for the improvement (see plan --help).")
    ] = None,
    distance: Annotated[Distance | None, typer.Option(help="divide: geodesic or euclidean.")] = None,
    connectivity: Annotated[Connectivity | None, typer.Option(help="divide: bfs or euclidean.")] = None,
    repair: Annotated[bool | None, typer.Option("--repair/--no-repair", help="divide: size repair.")] = None,
    max_iter: Annotated[int | None, typer.Option(help="divide: iterations per first-run stage.")] = None,
    second_run_iter: Annotated[
        int | None, typer.Option(help="divide: iterations per second-run stage.")
    ] = None,
    final_iter: Annotated[int | None, typer.Option(help="divide: iterations of the last stage.")] = None,
    dcells: Annotated[int | None, typer.Option(help="divide: d_cells of eq. 3.11.")] = None,
    c: Annotated[float | None, typer.Option("--c", help="divide: c of eq. 3.4.")] = None,
    cc_variation: Annotated[float | None, typer.Option(help="divide: connectivity matrix range.")] = None,
    random_level: Annotated[float | None, typer.Option(help="divide: random tie-breaking level.")] = None,
    ignore_unreachable: Annotated[
        bool | None, typer.Option("--ignore-unreachable", help="divide: leave out unreachable cells.")
    ] = None,
    speed: Annotated[float | None, typer.Option(help="trajectory: speed, m/s.")] = None,
    dt: Annotated[float | None, typer.Option(help="trajectory: time step, s.")] = None,
    max_turn_rate: Annotated[float | None, typer.Option(help="trajectory: turn rate, degrees/s.")] = None,
    smooth: Annotated[float | None, typer.Option(help="trajectory: corner radius, m.")] = None,
    clearance: Annotated[
        float | None, typer.Option(help="trajectory: margin kept between robots beyond touching, m.")
    ] = None,
    rate: Annotated[float | None, typer.Option(help="mcap: poses per second between knots.")] = None,
    cache_dir: Annotated[
        Path | None, typer.Option(help="Cache folder (default $COVCLI_CACHE or ~/.cache/covcli).")
    ] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Compute every stage, store nothing.")] = False,
    pictures: Annotated[
        bool, typer.Option("--pictures/--no-pictures", help="Also draw division.png and plan.png.")
    ] = True,
    quiet: QuietOpt = False,
) -> None:
    """Run the whole pipeline (movemap, divide, plan, trajectory, MCAP, pictures), cached per stage."""
    from covcli.divide import parse_shares, parse_starts
    from covcli.pipeline import default_cache_dir, merge_params, run

    data = {}
    if config is not None:
        from covcli.input_files import load_yaml

        data = load_yaml(config, "YAML config file") or {}
        if not isinstance(data, dict):
            raise CovcliError(f"{config}: expected a mapping of sections (movemap, divide, plan, trajectory)")

    def split(text: str) -> list[str]:
        return [t.strip() for t in text.split(",") if t.strip()]

    try:
        weight_values = [float(w) for w in split(weights)] if weights else None
    except ValueError:
        raise CovcliError(f"--weights must be numbers separated by commas, got {weights!r}") from None
    params = merge_params(data, {
        "movemap": {"cell_size": cell_size, "robot_radius": robot_radius, "map_scale": map_scale},
        "divide": {"shares": parse_shares(shares) if shares else None, "update": _value(update), "seed": seed,
                   "distance": _value(distance), "connectivity": _value(connectivity), "repair": repair, "max_iter": max_iter,
                   "second_run_iter": second_run_iter, "final_iter": final_iter, "dcells": dcells, "c": c,
                   "cc_variation": cc_variation, "random_level": random_level,
                   "ignore_unreachable": ignore_unreachable, "balance": _value(balance)},
        "plan": {"planner": _value(planner), "heuristics": split(heuristics) if heuristics else None, "weights": weight_values,
                 "time_limit": time_limit},
        "trajectory": {"speed": speed, "dt": dt, "max_turn_rate": max_turn_rate, "smooth": smooth,
                       "clearance": clearance},
        "mcap": {"rate": rate},
    })  # fmt: skip
    if starts is None and start_set is None:
        start_set = data.get("start_set")
        if start_set is not None and not isinstance(start_set, str):
            raise CovcliError(f"{config}: start_set must be a name, got {start_set!r}"[:300])
        given = data.get("starts")
        pose_list = _pose_list(given, f"{config}: starts") if given is not None else None
    else:
        pose_list = parse_starts(starts) if starts is not None else None
    from covcli.progress import LiveLines

    live = LiveLines(enabled=not quiet)  # "divide: computing ..." while a stage runs, on a terminal
    try:
        report = run(
            map_file, output, starts=pose_list, start_set=start_set, params=params,
            cache_dir=None if no_cache else (cache_dir or default_cache_dir()), pictures=pictures,
            log=None if quiet else (lambda msg: live.print(f"  {msg}")),
            warn=lambda msg: live.print(f"covcli: warning: {msg}"),
            on_stage=lambda name: live.show(f"  {name}: computing ..."),
        )  # fmt: skip
    finally:
        live.close()
    hits = sum(report.cached.values())
    _info(_run_summary(report), quiet)
    _info(
        f"{output}: {', '.join(report.outputs)} ({hits} of {len(report.cached)} steps from the cache)", quiet
    )


def _run_summary(report) -> str:
    """What a user should see without opening the files: fairness, plan quality, the mission."""
    d, p, t = (report.artefacts[k] for k in ("division", "plan", "trajectory"))
    m = d.metrics
    cells = "/".join(str(r.cells) for r in d.robots)
    fair = "" if m.fair is None else (" (fair)" if m.fair else " (NOT fair: see the warning above)")
    team = p.team
    bound = max(team.bound_any_division_m, team.bound_this_division_m)
    # a plan that leaves cells out is measured against the bound of the cells it covers: say so
    # first, so that a ratio near 1 is not read as a good plan
    total = sum(r.region_cells for r in p.robots)
    covers = ""
    of = ""
    if team.uncovered_cells:
        covered = total - team.uncovered_cells
        covers = f"covers {covered} of {total} cells ({100 * covered / max(total, 1):.0f} %), "
        of = " of the covered cells"
    ratio = f" = {team.makespan_m / bound:.2f} x its lower bound{of}" if bound > 0 else ""
    lines = [
        f"  division: cells {cells}, difference {m.cell_difference:g}{fair}",
        f"  plan ({p.planner}): {covers}overlap {100 * team.overlap:.1f} %, longest path {team.makespan_m:.1f} m"
        + ratio,
        f"  mission: makespan {t.makespan:.1f} s"
        + (f" ({t.makespan_ratio:.2f} x the lower bound{of})" if t.makespan_ratio else "")
        + (f", {len(t.waits)} waits" if t.waits else ""),
    ]
    return "\n".join(lines)


class _SweepProgress:
    """Jobs done, failed and time left: a bar (rich) on a terminal, else one line per job."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.bar = None

    def __call__(self, info: dict) -> None:
        if self.quiet:
            return
        row = info["row"]
        left = info["seconds_left"]
        eta = f"{int(left // 60)} min {int(left % 60):02d} s" if left >= 60 else f"{left:.0f} s"
        head = f"{info['done']}/{info['total']} jobs, {info['failed']} failed, about {eta} left"
        if self.tty:
            from covcli.progress import Bar

            if self.bar is None:
                self.bar = Bar(info["total"], "jobs")
            self.bar.update(info["done"], f"jobs ({info['failed']} failed)")
            if row["status"] != "done":
                self.bar.print(f"  {row['job']}: FAILED: {row['error']}")
        else:
            what = "done" if row["status"] == "done" else f"FAILED: {row['error']}"
            typer.echo(f"  {row['job']}: {what} ({head})", err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@app.command("batch")
def batch_command(
    sweep_file: Annotated[
        Path, typer.Argument(help="Sweep file (YAML): maps, starts, cell sizes, radii, params.")
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Results folder (results.csv, results.jsonl, jobs/).")
    ],
    jobs: Annotated[int, typer.Option("-j", "--jobs", help="Worker processes (local) or Dask workers.")] = 1,
    executor: Annotated[
        Executor, typer.Option(help="local (processes on this machine) or dask.")
    ] = Executor.local,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address tcp://HOST:8786 (default: a local cluster).")
    ] = None,
    pictures: Annotated[
        bool | None, typer.Option("--pictures/--no-pictures", help="Draw division.png and plan.png per job.")
    ] = None,
    artefacts: Annotated[
        bool, typer.Option("--artefacts/--no-artefacts", help="Keep each job's JSON and MCAP files.")
    ] = True,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="Run failed jobs again.")] = False,
    allow_failures: Annotated[
        bool,
        typer.Option(
            "--allow-failures", help="Exit 0 even when some jobs failed (they stay in the results)."
        ),
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Check the sweep and list its jobs; run nothing.")
    ] = False,
    cache_dir: Annotated[
        Path | None, typer.Option(help="Cache folder (default $COVCLI_CACHE or ~/.cache/covcli).")
    ] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Compute every stage, store nothing.")] = False,
    quiet: QuietOpt = False,
) -> None:
    """Run a sweep of cached `covcli run` jobs; resumable; one row per job in results.csv/.jsonl."""
    from covcli.batch import check_options, expand, load_sweep, run_sweep
    from covcli.pipeline import default_cache_dir

    executor = executor.value
    if dry_run:
        check_options(jobs, executor, scheduler)
        cache = None if no_cache else (cache_dir or default_cache_dir())
        for job in expand(load_sweep(sweep_file), sweep_file.parent, str(sweep_file), cache):
            coords = " ".join(f"{k}={v}" for k, v in job.swept.items())
            typer.echo(f"{job.index}\t{job.id}\t{job.map_label}\t{job.starts_label}\t{coords}")
        return
    bar = _SweepProgress(quiet)
    try:
        result = run_sweep(
            sweep_file, output, jobs=jobs, executor=executor, scheduler=scheduler,
            cache_dir=None if no_cache else (cache_dir or default_cache_dir()), pictures=pictures,
            artefacts=artefacts, retry_failed=retry_failed, progress=bar,
        )  # fmt: skip
    finally:
        bar.close()
    _info(
        f"{output}: {result.jobs} jobs, {result.computed} run now, {result.already_done} done before, "
        f"{result.failed} failed; results.csv and results.jsonl",
        quiet,
    )
    if result.interrupted:
        raise typer.Exit(130)
    if result.failed and not allow_failures:
        raise CovcliError(
            f"{result.failed} of {result.jobs} jobs failed (their errors are in {output}/results.csv)"
        )


@app.command("diff")
def diff_command(
    a: Annotated[str, typer.Argument(help="First artefact.")],
    b: Annotated[str, typer.Argument(help="Second artefact (same kind).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the differences as JSON.")] = False,
) -> None:
    """Compare two artefacts of one kind: exit 0 when equal, 1 when they differ, 2 on trouble
    (as diff and cmp do)."""
    from covcli.artefacts import load_artefact
    from covcli.diff import diff_artefacts

    try:
        first = load_artefact(a)
        second = load_artefact(b, expect=first.kind)
    except CovcliError as exc:
        typer.echo(f"covcli: error: {exc}", err=True)
        raise typer.Exit(EXIT_USAGE) from None
    lines, data = diff_artefacts(first, second)
    if as_json:
        from covcli.canonical import dumps_pretty

        typer.echo(dumps_pretty(data), nl=False)
    else:
        typer.echo("\n".join(lines) if lines else "identical")
    raise typer.Exit(1 if data["differs"] else 0)


@app.command("export")
def export_command(
    artefact_file: Annotated[str, typer.Argument(help="A trajectory, plan or division ('-' reads stdin).")],
    output: OutputOpt,
    fmt: Annotated[
        ExportFormat,
        typer.Option("--format", "-f", help="setpoints: the sampled trajectory (JSON); csv; geojson."),
    ],
    dt: Annotated[
        float | None,
        typer.Option(help="Seconds between setpoints (setpoints, csv; default: the trajectory's dt)."),
    ] = None,
    robot: Annotated[int | None, typer.Option(help="csv: only this robot (and no robot column).")] = None,
    plan_file: Annotated[
        str | None, typer.Option("--plan", help="rosbag2: the plan the trajectory was made from.")
    ] = None,
    rate: Annotated[
        float | None, typer.Option(help="rosbag2: poses per second between knots (default 20).")
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Write an artefact in a form other tools read.

    setpoints: a trajectory sampled every --dt s (a version-1 trajectory, the report's form).
    csv: trajectory rows t,x,y,yaw (yaw in radians) every --dt s, or plan waypoints x,y.
    geojson: regions (polygons), paths (line strings) and starts (points) in map metres.
    rosbag2: a trajectory and its --plan as a ROS 2 bag folder (MCAP storage): /map, /regions,
    /robot_i/plan, /tf and /robot_i/pose; or a covcli track log (.mcap): its poses.
    """
    from covcli.artefacts import load_artefact, write_text_atomic
    from covcli.export import export

    if fmt is ExportFormat.rosbag2 and artefact_file.endswith(".mcap"):  # a covcli track log
        from covcli.rosbag import track_log_to_rosbag2

        counts = track_log_to_rosbag2(artefact_file, output)
        _info(f"{output}: rosbag2 of the track log, {sum(counts.values()):,} messages", quiet)
        return
    if fmt is ExportFormat.rosbag2:
        from covcli.rosbag import write_rosbag2

        if plan_file is None:
            raise CovcliError("a rosbag2 needs the plan too (the map and regions): give --plan plan.json")
        traj = load_artefact(artefact_file, expect="covcli.trajectory")
        plan = load_artefact(plan_file, expect="covcli.plan")
        counts = write_rosbag2(output, plan, traj, rate)
        _info(f"{output}: rosbag2 of {len(traj.robots)} robots, {sum(counts.values()):,} messages", quiet)
        return
    if plan_file is not None or rate is not None:
        raise CovcliError("--plan and --rate apply to --format rosbag2 only")
    _check_output(output, artefact_file)
    artefact = load_artefact(artefact_file)
    text = export(artefact, fmt.value, dt=dt, robot=robot)
    write_text_atomic(output, text)
    _info(f"{_shown(output)}: {artefact.kind} as {fmt.value}", quiet)


@app.command("inspect")
def inspect_command(
    file: Annotated[str, typer.Argument(help="An artefact (.json) or an MCAP file.")],
) -> None:
    """Say what a file holds: kind, version, producer, inputs, parameters and counts."""
    from covcli.canonical import dumps_pretty

    if file.endswith((".mcap", ".mcap.partial")):
        from covcli.mcap_io import read_summary

        typer.echo(dumps_pretty(read_summary(file)), nl=False)
        return
    from covcli.artefacts import content_hash, load_artefact
    from covcli.report import metrics_of

    artefact = load_artefact(file)
    info = {"kind": artefact.kind, "version": artefact.version, "producer": artefact.producer,
            "content_sha256": content_hash(artefact), "inputs": artefact.inputs, "params": artefact.params,
            "metrics": {k: v for k, v in metrics_of(artefact).items() if not isinstance(v, list)}}  # fmt: skip
    typer.echo(dumps_pretty(info), nl=False)


@app.command("report")
def report_command(
    artefact_file: Annotated[str, typer.Argument(help="Any covcli artefact ('-' reads stdin).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
    candidates: Annotated[bool, typer.Option(help="Plans: also print every heuristic/weight tried.")] = False,
) -> None:
    """Print the metrics of an artefact as a table (or JSON), for batch scripts."""
    from covcli.artefacts import load_artefact
    from covcli.report import metrics_of, render_table

    artefact = load_artefact(artefact_file)
    data = metrics_of(artefact, with_candidates=candidates)
    if as_json:
        from covcli.canonical import dumps_pretty

        typer.echo(dumps_pretty(data), nl=False)
    else:
        typer.echo(render_table(data))


@app.command("render")
def render_command(
    artefact_file: Annotated[
        str, typer.Argument(help="Artefact to draw (movemap.json, ...); '-' reads stdin.")
    ],
    output: Annotated[
        str, typer.Option("-o", "--output", help="Picture file: .png or .svg ('-': standard output).")
    ],
    picture_format: Annotated[
        PictureFormat | None,
        typer.Option("--format", help="png or svg (default: the output's suffix; png for '-')."),
    ] = None,
    start_set: Annotated[str | None, typer.Option(help="Mark the poses of this named start set.")] = None,
    moves: Annotated[
        bool | None,
        typer.Option("--moves/--no-moves", help="Draw legal moves as arrows (default: when legible)."),
    ] = None,
    width: Annotated[
        int, typer.Option(help="Longest side of the picture in pixels.", min=64, max=8000)
    ] = 1600,
    quiet: QuietOpt = False,
) -> None:
    """Draw an artefact: obstacles, free and blocked cells, legal moves (movemap)."""
    from covcli.artefacts import load_artefact
    from covcli.render import render_file

    _check_output(output, artefact_file)
    suffix = Path(output).suffix.lower() if output != "-" else ""
    fmt = _value(picture_format) or (
        suffix[1:] if suffix in (".png", ".svg") else "png" if output == "-" else None
    )
    if fmt is None:
        raise CovcliError(f"{output}: picture format must be .png or .svg (or give --format)")
    if output != "-" and suffix != f".{fmt}":
        raise CovcliError(f"{output}: the file name should end in .{fmt} for --format {fmt}")
    artefact = load_artefact(artefact_file)
    if output == "-":
        import tempfile

        with tempfile.TemporaryDirectory(prefix="covcli-render-") as tmp:
            picture = Path(tmp) / f"picture.{fmt}"
            render_file(artefact, str(picture), start_set=start_set, moves=moves, longest_side=width)
            sys.stdout.buffer.write(picture.read_bytes())
            sys.stdout.flush()
        return
    render_file(artefact, output, start_set=start_set, moves=moves, longest_side=width)
    _info(f"{output}: picture of {artefact.kind}", quiet)


class _TrackProgress:
    """One bar per robot on a terminal (rich): state, progress along its trajectory, tracking error."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = 0.0
        self.progress = None
        self.tasks: dict[int, int] = {}

    def __call__(self, host) -> None:
        import time

        if not self.enabled or time.monotonic() - self.last < 0.2:
            return
        self.last = time.monotonic()
        if self.progress is None:
            from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn

            from covcli.progress import stderr_console

            self.progress = Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                                     TextColumn("error {task.fields[error]}"), console=stderr_console())  # fmt: skip
            self.progress.start()
        for i, r in sorted(host.robots.items()):
            p = float(r.status.get("progress", 0.0))
            error = f"{100 * float(r.status.get('error', 0.0)):5.2f} cm"
            description = f"robot {i} {r.state:<8}"
            if i not in self.tasks:
                self.tasks[i] = self.progress.add_task(description, total=1.0, error=error)
            self.progress.update(self.tasks[i], completed=p, description=description, error=error)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def _robot_options(values: list[str]) -> dict[int, str]:
    robots: dict[int, str] = {}
    for text in values:
        index, sep, url = text.partition("=")
        if not sep or not index.strip().isdigit() or not url:
            raise CovcliError(f"--robot {text!r}: expected INDEX=URL, e.g. 0=udp://127.0.0.1:9000")
        if int(index) in robots:
            raise CovcliError(f"--robot: robot {int(index)} is given twice")
        robots[int(index)] = url
    return robots


def _read_key(path: str) -> bytes:
    from covcli.track.robot_agent import read_key_file

    try:
        return read_key_file(path)
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such key file") from None
    except (OSError, ValueError) as exc:
        raise CovcliError(
            f"{exc}" if isinstance(exc, ValueError) else f"cannot read {path}: {exc.strerror}"
        ) from None


def _robot_keys(values: list[str], insecure: bool, robots: dict[int, str]) -> dict[int, bytes]:
    """robot index -> key from --key-file FILE / INDEX=FILE; every robot needs one unless --insecure."""
    if insecure:
        if values:
            raise CovcliError("give --key-file or --insecure, not both")
        return {}
    if not values:
        raise CovcliError(
            "give --key-file FILE (the key the robots' agents were started with) or --insecure "
            "(anyone on the link could then drive the robots)"
        )
    common, keys = None, {}
    for text in values:
        index, sep, path = text.partition("=")
        if sep and index.strip().isdigit():
            keys[int(index)] = _read_key(path)
        elif common is None:
            common = _read_key(text)
        else:
            raise CovcliError("--key-file FILE (for every robot) is given twice")
    missing = [i for i in robots if i not in keys and common is None]
    if missing:
        raise CovcliError(f"no --key-file for robot {missing[0]}")
    return {i: keys.get(i, common) for i in robots}


@app.command("track")
def track_command(
    trajectory_file: Annotated[
        str, typer.Argument(help="covcli.trajectory artefact ('-' for standard input).")
    ],
    robot: Annotated[
        list[str],
        typer.Option(
            "--robot", help="INDEX=URL, one per robot: udp://HOST:PORT or serial:///dev/DEVICE?baud=N."
        ),
    ],
    log: Annotated[str | None, typer.Option(help="MCAP log of every frame and pose (Foxglove).")] = None,
    log_rosbag2: Annotated[
        str | None, typer.Option(help="Also write the logged poses as a rosbag2 folder (needs --log).")
    ] = None,
    max_error: Annotated[
        float | None, typer.Option(help="Stop every robot when one is this far (m) from its reference.")
    ] = None,
    connect_timeout: Annotated[
        float, typer.Option(help="Seconds to wait for each robot's hello reply.")
    ] = 3.0,
    link_timeout: Annotated[float, typer.Option(help="Stop all when a robot is silent this long (s).")] = 1.0,
    start_delay: Annotated[float, typer.Option(help="Seconds between the start order and the start.")] = 0.5,
    key_file: Annotated[
        list[str] | None,
        typer.Option(help="Key shared with the robots: FILE for all, or INDEX=FILE for one robot."),
    ] = None,
    insecure: Annotated[
        bool, typer.Option("--insecure", help="Run without keys: anyone on the link could drive the robots.")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    quiet: QuietOpt = False,
) -> None:
    """Drive robots along a trajectory: upload, verify, start together, watch, stop safely."""
    import json
    from dataclasses import asdict

    from covcli.artefacts import load_artefact
    from covcli.track.host import track

    robots = _robot_options(robot)
    keys = _robot_keys(key_file or [], insecure, robots)
    traj = load_artefact(trajectory_file, expect="covcli.trajectory")
    if log is not None:
        _check_output(log, trajectory_file)
    if log_rosbag2 is not None and log is None:
        raise CovcliError("--log-rosbag2 converts the MCAP log: give --log FILE too")
    progress = _TrackProgress(enabled=not quiet and sys.stderr.isatty())
    try:
        result = track(traj, robots, log_path=log, max_error=max_error, connect_timeout=connect_timeout,
                       link_timeout=link_timeout, start_delay=start_delay, progress=progress, keys=keys)  # fmt: skip
    finally:
        progress.close()
    if json_out:
        typer.echo(json.dumps(asdict(result), indent=2, sort_keys=True))
    elif not quiet:
        for r in result.robots:
            typer.echo(f"robot {r.index} ({r.url}): {r.state}, {100 * r.completion:.1f} % of the trajectory, tracking "
                       f"error RMS {100 * r.rms_error:.2f} cm, max {100 * r.max_error:.2f} cm "
                       f"({r.samples} poses logged)")  # fmt: skip
    if log_rosbag2 is not None and Path(log).is_file():
        from covcli.rosbag import track_log_to_rosbag2

        track_log_to_rosbag2(log, log_rosbag2)
    if not result.ok:
        told = " (every robot was told to stop)" if result.connected else ""
        kept = f"; log in {log}" if log is not None and result.connected else ""
        raise CovcliError(f"{result.reason}{told}{kept}")
    if log is not None:
        _info(f"{log}: MCAP log" + (f"; {log_rosbag2}: rosbag2" if log_rosbag2 else ""), quiet)


@app.command("sim-robot")
def sim_robot_command(
    udp: Annotated[
        str | None, typer.Option(help="Listen on HOST:PORT (port 0: any free one, printed).")
    ] = None,
    serial: Annotated[str | None, typer.Option(help="Serial device (e.g. one end of a pty pair).")] = None,
    baud: Annotated[int, typer.Option(help="Serial baud rate.")] = 115200,
    robot_id: Annotated[int | None, typer.Option("--id", help="Robot index (default: the host's).")] = None,
    speedup: Annotated[float, typer.Option(help="Mission seconds per real second.")] = 1.0,
    noise: Annotated[float, typer.Option(help="Pose noise, standard deviation in metres.")] = 0.0,
    latency: Annotated[float, typer.Option(help="Motor command latency, mission seconds.")] = 0.0,
    max_wheel_speed: Annotated[float, typer.Option(help="Wheel speed at motor value 1, m/s.")] = 0.3,
    max_accel: Annotated[float, typer.Option(help="Wheel acceleration limit, m/s^2.")] = 2.0,
    wheel_base: Annotated[float, typer.Option(help="Distance between the wheels, m.")] = 0.12,
    watchdog: Annotated[
        float, typer.Option(help="Stop when no valid frame came for this long (real s).")
    ] = 0.5,
    seed: Annotated[int, typer.Option(help="Noise seed.")] = 0,
    duration: Annotated[float | None, typer.Option(help="Exit after this many real seconds.")] = None,
    protocol_version: Annotated[int | None, typer.Option(hidden=True)] = None,
    key_file: Annotated[
        str | None, typer.Option(help="The key shared with the host (at least 16 bytes).")
    ] = None,
    insecure: Annotated[
        bool, typer.Option("--insecure", help="Run without a key: any host on the link can drive it.")
    ] = False,
    quiet: QuietOpt = False,
) -> None:
    """Run the robot agent on a simulated differential-drive robot (no hardware)."""
    import math
    import time

    from covcli.track import robot_agent
    from covcli.track.sim import sim_agent

    if (udp is None) == (serial is None):
        raise CovcliError("give exactly one of --udp HOST:PORT and --serial DEVICE")
    if (key_file is None) == (not insecure):
        raise CovcliError("give --key-file FILE (the key shared with the host) or --insecure")
    key = _read_key(key_file) if key_file is not None else b""
    for name, value in (("speedup", speedup), ("max-wheel-speed", max_wheel_speed), ("max-accel", max_accel),
                        ("wheel-base", wheel_base), ("watchdog", watchdog)):  # fmt: skip
        if not (math.isfinite(value) and value > 0):
            raise CovcliError(f"--{name} must be a positive number, got {value:g}")
    for name, value in (("noise", noise), ("latency", latency)):
        if not (math.isfinite(value) and value >= 0):
            raise CovcliError(f"--{name} must be zero or positive, got {value:g}")
    try:
        if udp is not None:
            host, port = robot_agent._host_port(udp)
            link = robot_agent.UdpLink(host, port)
        else:
            link = robot_agent.SerialLink(serial, baud)
    except Exception as exc:  # noqa: BLE001 - argparse and OS errors alike
        raise CovcliError(f"cannot open the robot's link: {exc}") from None
    log = (lambda m: None) if quiet else (lambda m: typer.echo(f"sim-robot: {m}", err=True))
    agent, _ = sim_agent(link, robot=robot_id, speedup=speedup, noise=noise, latency=latency,
                         max_wheel_speed=max_wheel_speed, max_accel=max_accel, wheel_base=wheel_base,
                         watchdog=watchdog, seed=seed, version=protocol_version, log=log, key=key)  # fmt: skip
    where = f"udp://{link.address[0]}:{link.address[1]}" if udp is not None else f"serial://{serial}"
    typer.echo(f"listening on {where}")
    sys.stdout.flush()
    try:
        agent.run(deadline=None if duration is None else time.monotonic() + duration)
    finally:
        link.close()


@app.command("maps")
def maps_command(
    copy: Annotated[
        Path | None, typer.Option(help="Copy the example maps into this folder (made if needed).")
    ] = None,
) -> None:
    """List the example maps that come with covcli (name, size, start sets), or copy them."""
    import shutil

    from covcli.maps import bundled_maps, load_map

    maps = bundled_maps()
    if copy is not None:
        try:
            copy.mkdir(parents=True, exist_ok=True)
            for path in maps:
                target = copy / path.name
                if target.exists():
                    raise CovcliError(f"{target} exists: move it away or choose another folder")
            for path in maps:
                shutil.copyfile(path, copy / path.name)
        except OSError as exc:
            raise CovcliError(f"cannot copy the maps into {copy}: {exc.strerror or exc}") from None
        typer.echo(f"{copy}: {', '.join(p.name for p in maps)}", err=True)
        return
    for path in maps:
        model = load_map(path)
        x0, y0, x1, y1 = model.bounds
        sets = ", ".join(sorted(model.start_sets)) or "none"
        typer.echo(f"{path.name}: {x1 - x0:g} m x {y1 - y0:g} m, start sets: {sets}\n  {path}")


@app.command("warmup")
def warmup_command(quiet: QuietOpt = False) -> None:
    """Compile covcli's numba kernels now (once per install, about 40 s on two cores): else the
    first run on a fresh install compiles them as it goes. `make setup` runs it."""
    from covcli.warmup import compile_kernels

    seconds = compile_kernels(None if quiet else lambda line: typer.echo(f"  {line}", err=True))
    if not quiet:
        typer.echo(f"covcli's kernels are compiled and cached ({seconds:.0f} s)", err=True)


@app.command("schemas")
def schemas_command(
    folder: Annotated[Path, typer.Argument(help="Folder to write schemas/<kind>.v<N>.json into.")] = Path(
        "schemas"
    ),
    check: Annotated[bool, typer.Option(help="Do not write; exit 1 if a file is missing or stale.")] = False,
) -> None:
    """Write (or check) the JSON Schema of every artefact kind and version."""
    from covcli.artefacts import schema_files, write_schemas

    if check:
        stale = [
            n
            for n, text in schema_files().items()
            if not (folder / n).is_file() or (folder / n).read_text() != text
        ]
        if stale:
            raise CovcliError(
                f"stale or missing schemas in {folder}: {', '.join(stale)} (run 'make schemas')"
            )
        return
    for path in write_schemas(folder):
        typer.echo(str(path), err=True)


class _Terminated(KeyboardInterrupt):
    """SIGTERM as an exception, so that clean-up (temporary files, a run's staging folder) runs,
    and whatever stops cleanly on Ctrl-C (batch keeps its finished jobs, track stops the robots)
    does so here too."""


_TERMINATED = []  # set by SIGTERM: an interruption is then reported as one, with exit 143


def _on_sigterm(signum, frame) -> None:
    _TERMINATED.append(signum)
    raise _Terminated()


def _app_for(args: list[str]) -> typer.Typer:
    """The app with only the command that ``args`` name, when they name one: typer builds the
    options of every command it holds on each call (about 15 % of a small command's process, for
    covcli's 15 commands), and a process runs one. ``covcli``, ``--help``, ``--version``, an
    unknown command and shell completion get the whole app."""
    if not args or args[0].startswith("-") or any(k.endswith("_COMPLETE") for k in os.environ):
        return app
    named = [c for c in app.registered_commands if c.name == args[0]]
    if len(named) != 1:
        return app
    one = typer.Typer(**_APP_SETTINGS)
    one.registered_commands = named
    one.registered_callback = app.registered_callback
    return one


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app and turn every known error into one line on stderr."""
    import signal
    import threading

    args = sys.argv[1:] if argv is None else argv
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    # pydantic would scan every installed distribution's entry points for plugins on first use
    # (about 15 ms of every command); covcli's models need none
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    # covcli's stages do no large linear algebra (k x k systems at most), and OpenBLAS starting a
    # thread per core on numpy's import costs every command about 0.1 s of CPU (2 cores), which
    # parallel Makefile loops pay; the user's own setting wins
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

    def stop(code: int):
        # interrupted, as a process of its own: the exit handlers join a worker pool's manager
        # thread, which a worker killed in the middle of sending its result can leave blocked for
        # good; if leaving takes more than a few seconds, go without them (every output was
        # written, atomically, before this point)
        if argv is None:
            sys.stdout.flush()
            sys.stderr.flush()
            watchdog = threading.Timer(5.0, os._exit, args=(code,))
            watchdog.daemon = True
            watchdog.start()
        sys.exit(code)

    try:
        rc = _app_for(args)(args=args, prog_name="covcli", standalone_mode=False)
    except _Terminated:
        typer.echo("covcli: terminated", err=True)
        stop(143)
    except CovcliError as exc:
        typer.echo(f"covcli: error: {exc}", err=True)
        sys.exit(EXIT_ERROR)
    except KeyboardInterrupt:
        typer.echo("covcli: terminated" if _TERMINATED else "covcli: interrupted", err=True)
        stop(143 if _TERMINATED else 130)
    except BrokenPipeError:
        sys.exit(EXIT_ERROR)
    except OSError as exc:  # the file system said no (full disk, permissions, /proc, ...): the user's to fix
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        typer.echo(f"covcli: error: {exc.strerror or exc}{where}", err=True)
        sys.exit(EXIT_ERROR)
    except Exception as exc:  # noqa: BLE001 - the last line of defence against tracebacks
        if type(exc).__name__ == "Abort":  # what typer makes of Ctrl-C (and SIGTERM) inside a command
            typer.echo("covcli: terminated" if _TERMINATED else "covcli: interrupted", err=True)
            stop(143 if _TERMINATED else 130)
        usage = getattr(exc, "format_message", None)
        if callable(usage) and hasattr(exc, "exit_code"):  # typer/click usage errors
            ctx = getattr(exc, "ctx", None)
            cmd = f" {ctx.info_name}" if ctx is not None and ctx.info_name != "covcli" else ""
            if type(exc).__name__ == "NoArgsIsHelpError":  # plain `covcli`: its message is the help
                typer.echo(usage(), err=True)
            elif usage().strip():
                typer.echo(f"covcli{cmd}: error: {usage()} (see --help)", err=True)
            sys.exit(exc.exit_code if isinstance(exc.exit_code, int) and exc.exit_code else EXIT_USAGE)
        if os.environ.get("COVCLI_DEBUG"):
            raise
        typer.echo(
            f"covcli: internal error: {type(exc).__name__}: {exc} (set COVCLI_DEBUG=1 for a traceback)",
            err=True,
        )
        sys.exit(70)
    if rc == 130 and _TERMINATED:
        typer.echo("covcli: terminated", err=True)
        stop(143)
    if rc == 130:  # click turns Ctrl-C inside a command into exit code 130, silently
        typer.echo("covcli: interrupted", err=True)
        stop(130)
    sys.exit(rc if isinstance(rc, int) else 0)
