"""The ``covcli`` command: one thin function per subcommand (parse, load, call the stage, write).

Heavy modules (numpy, shapely, numba, Pillow) are imported inside the commands so that ``--help``
stays instant in Makefile loops. Every user error is one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from covcli import CovcliError, __version__

app = typer.Typer(
    name="covcli",
    help="Multi-robot coverage planning in cluttered environments (movement map, division, paths, trajectories).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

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


OutputOpt = Annotated[str, typer.Option("-o", "--output", help="Output file ('-' for standard output).")]
QuietOpt = Annotated[bool, typer.Option("-q", "--quiet", help="Print nothing but errors.")]


@app.command("movemap")
def movemap_command(
    map_file: Annotated[
        Path, typer.Argument(help="Map: covcli .yaml, ROS map_server .yaml, or Moving AI .map.")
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
    artefact = movement_map(load_map(map_file), cell_size=cell_size, robot_radius=robot_radius)
    save_artefact(artefact, output)
    if render is not None:
        from covcli.render import render_file

        render_file(artefact, render)
    g, c = artefact.grid, artefact.counts
    _info(
        f"{output}: {g.nx} x {g.ny} cells of {g.cell_size:g}, {c.free_cells} free, "
        f"{c.legal_moves} legal moves, {c.components} connected component{'s' if c.components != 1 else ''}",
        quiet,
    )


@app.command("render")
def render_command(
    artefact_file: Annotated[
        str, typer.Argument(help="Artefact to draw (movemap.json, ...); '-' reads stdin.")
    ],
    output: Annotated[str, typer.Option("-o", "--output", help="Picture file: .png or .svg.")],
    start_set: Annotated[str | None, typer.Option(help="Mark the poses of this named start set.")] = None,
    moves: Annotated[
        bool | None,
        typer.Option("--moves/--no-moves", help="Draw legal moves as arrows (default: when legible)."),
    ] = None,
    width: Annotated[
        int, typer.Option(help="Longest side of the picture in pixels.", min=64, max=20000)
    ] = 1600,
    quiet: QuietOpt = False,
) -> None:
    """Draw an artefact: obstacles, free and blocked cells, legal moves (movemap)."""
    from covcli.artefacts import load_artefact
    from covcli.render import render_file

    artefact = load_artefact(artefact_file)
    render_file(artefact, output, start_set=start_set, moves=moves, longest_side=width)
    _info(f"{output}: picture of {artefact.kind}", quiet)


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


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app and turn every known error into one line on stderr."""
    args = sys.argv[1:] if argv is None else argv
    try:
        rc = app(args=args, prog_name="covcli", standalone_mode=False)
    except CovcliError as exc:
        typer.echo(f"covcli: error: {exc}", err=True)
        sys.exit(EXIT_ERROR)
    except KeyboardInterrupt:
        typer.echo("covcli: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(EXIT_ERROR)
    except Exception as exc:  # noqa: BLE001 - the last line of defence against tracebacks
        usage = getattr(exc, "format_message", None)
        if callable(usage) and hasattr(exc, "exit_code"):  # typer/click usage errors
            ctx = getattr(exc, "ctx", None)
            cmd = f" {ctx.info_name}" if ctx is not None and ctx.info_name != "covcli" else ""
            if usage().strip():  # empty for "no arguments": the help was printed already
                typer.echo(f"covcli{cmd}: error: {usage()} (see --help)", err=True)
            sys.exit(exc.exit_code if isinstance(exc.exit_code, int) and exc.exit_code else EXIT_USAGE)
        if os.environ.get("COVCLI_DEBUG"):
            raise
        typer.echo(
            f"covcli: internal error: {type(exc).__name__}: {exc} (set COVCLI_DEBUG=1 for a traceback)",
            err=True,
        )
        sys.exit(70)
    sys.exit(rc if isinstance(rc, int) else 0)
