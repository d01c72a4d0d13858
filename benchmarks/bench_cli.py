"""Whole-process time of every covcli command, against ``python -c "import numpy"`` in the same run.

covcli is called from shell pipelines and Makefile loops, one process per stage, so what a user
waits for is the whole process: interpreter, imports, numba's cached kernels, the work, the
output. Each row is the best of ``--repeat`` runs (default 5) of one command on the JetBot arena
(3 robots, ``good`` starts) at 0.5 m and 0.2 m cells, with a warm numba cache (one run of each
command first) and, for ``run``, a cold stage cache (``--no-cache``). The reference is
``python -c "import numpy"`` measured in the same run; the ratio column is command / reference.
The targets of issue 17: single-stage commands <= 0.3 s at 0.5 m, ``run`` <= 1 s at 0.2 m. A
second reference, the floor of covcli's stack (numpy and pydantic imported and a typer command
run, :data:`STACK_FLOOR`), shows what no covcli command can go below. Kernels run as Python
until the work is worth numba's 0.4 s (covcli._jit); ``COVCLI_JIT=compiled`` in the environment
measures the always-numba processes.

This machine's speed drifts by a factor of two within an hour, so each command runs in turns
with the reference (reference, command, reference, command, ...) and the ratio is the median of
the ratios of neighbouring runs; the seconds are the command's best run. ``--against DIR`` also
times the covcli of another checkout (``PYTHONPATH=DIR``, e.g. a ``git worktree`` of an older
commit) in the same turns, for before/after ratios measured side by side.

Run: ``.venv/bin/python benchmarks/bench_cli.py [--repeat N] [--against DIR]``; writes
benchmarks/results/cli.md.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
COVCLI = [sys.executable, "-m", "covcli"]
ARENA = ROOT / "maps" / "jetbot-arena.yaml"


#: What any covcli command pays before its own work: numpy and pydantic imported, and a typer
#: command with five options parsed and run (typer builds a pydantic adapter per option).
STACK_FLOOR = """
from typing import Annotated
import numpy, pydantic, typer
app = typer.Typer()
@app.command()
def main(a: str, b: Annotated[float, typer.Option()] = 1.0, c: Annotated[int, typer.Option()] = 2,
         d: Annotated[str | None, typer.Option()] = None, q: bool = False):
    pass
app(["x", "--b", "2", "--q"], standalone_mode=False)
"""


def _seconds(command: list[str], env: dict | None = None) -> float:
    # run in an empty folder, not the checkout: `python -m covcli` would import the checkout's
    # covcli first, before --against's PYTHONPATH
    t0 = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                   cwd=_EMPTY.name)  # fmt: skip
    return time.perf_counter() - t0


_EMPTY = tempfile.TemporaryDirectory()


def in_turns(commands: list[tuple[list[str], dict | None]], repeat: int) -> list[list[float]]:
    """Seconds of every run of each command, the commands run in turns ``repeat`` times."""
    times: list[list[float]] = [[] for _ in commands]
    for _ in range(repeat):
        for i, (command, env) in enumerate(commands):
            times[i].append(_seconds(command, env))
    return times


def paired_ratio(times: list[float], reference: list[float]) -> float:
    """The median ratio of a command's runs to the reference runs next to them in time."""
    return statistics.median(t / r for t, r in zip(times, reference, strict=True))


def _commands(t: Path, cell: str) -> list[tuple[str, list[str]]]:
    """(name, arguments) of every command timed, at this cell size, with its files in folder t."""
    mm, d, p, tr = (str(t / f"{n}-{cell}.json") for n in ("mm", "d", "p", "t"))
    return [
        ("--help", ["--help"]),
        ("movemap", ["movemap", str(ARENA), "--cell-size", cell, "-o", mm, "-q"]),
        ("divide", ["divide", mm, "--start-set", "good", "-o", d, "-q"]),
        ("plan", ["plan", d, "-o", p, "-q"]),
        ("trajectory", ["trajectory", p, "-o", tr, "-q"]),
        ("trajectory --mcap", ["trajectory", p, "-o", tr, "--mcap", str(t / "t.mcap"), "-q"]),
        ("report", ["report", p]),
        ("render plan", ["render", p, "-o", str(t / "p.png"), "-q"]),
        (
            "run (no cache)",
            [
                "run",
                str(ARENA),
                "--start-set",
                "good",
                "--cell-size",
                cell,
                "-o",
                str(t / f"run-{cell}"),
                "--no-cache",
                "-q",
            ],
        ),  # fmt: skip
    ]


def main() -> None:
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 5
    against = sys.argv[sys.argv.index("--against") + 1] if "--against" in sys.argv else None
    other_env = None if against is None else {**os.environ, "PYTHONPATH": str(Path(against).resolve())}
    lines = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    numpy_only = [sys.executable, "-c", "import numpy"]
    ref, floor = in_turns([(numpy_only, None), ([sys.executable, "-c", STACK_FLOOR], None)], repeat)
    say(
        f'Reference `python -c "import numpy"`: {min(ref):.3f} s (best of {repeat}; median {statistics.median(ref):.3f} s).'
    )
    say(f"Floor of the stack (numpy and pydantic imported, a typer command of five options run): "
        f"{min(floor):.3f} s = {paired_ratio(floor, ref):.1f} x reference.")  # fmt: skip
    if against:
        say(
            f"Beside each command, the same command of the checkout {against} (PYTHONPATH) in the same turns."
        )
    say()
    if against:
        say(
            "| command | cells | seconds | x reference | seconds, other checkout | x reference, other checkout |"
        )
        say("|---|---|---|---|---|---|")
    else:
        say("| command | cells | seconds | x reference |")
        say("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for cell in ("0.5", "0.2"):
            commands = _commands(t, cell)
            # the other checkout writes files of its own (its artefacts may differ in version)
            other = dict(_commands(t / "other", cell)) if against else {}
            (t / "other").mkdir(exist_ok=True)
            for name, args in commands:  # warm numba's cache and the files each command reads
                _seconds(COVCLI + args)
                if against:
                    _seconds(COVCLI + other[name], other_env)
            for name, args in commands:
                if name == "--help" and cell != "0.5":
                    continue
                runs = [(numpy_only, None), (COVCLI + args, None)]
                if against:
                    runs.append((COVCLI + other[name], other_env))
                times = in_turns(runs, repeat)
                row = f"| {name} | {cell} m | {min(times[1]):.3f} | {paired_ratio(times[1], times[0]):.2f} |"
                if against:
                    row += f" {min(times[2]):.3f} | {paired_ratio(times[2], times[0]):.2f} |"
                say(row)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cli.md").write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT / 'cli.md'}")


if __name__ == "__main__":
    main()
