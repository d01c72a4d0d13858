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

Run: ``.venv/bin/python benchmarks/bench_cli.py [--repeat N]``; writes benchmarks/results/cli.md.
"""

from __future__ import annotations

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


def best_of(command: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 5
    lines = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    reference = best_of([sys.executable, "-c", "import numpy"], repeat)
    floor = best_of([sys.executable, "-c", STACK_FLOOR], repeat)
    say(f'Reference `python -c "import numpy"`: {reference:.3f} s (best of {repeat}).')
    say(f"Floor of the stack (numpy and pydantic imported, a typer command of five options run): "
        f"{floor:.3f} s = {floor / reference:.1f} x reference.")  # fmt: skip
    say()
    say("| command | cells | seconds | x reference |")
    say("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for cell in ("0.5", "0.2"):
            mm, d, p, tr = (str(t / f"{n}-{cell}.json") for n in ("mm", "d", "p", "t"))
            commands = [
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
            for _, args in commands:  # warm numba's cache and the files each command reads
                subprocess.run(
                    COVCLI + args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
            for name, args in commands:
                if name == "--help" and cell != "0.5":
                    continue
                seconds = best_of(COVCLI + args, repeat)
                say(f"| {name} | {cell} m | {seconds:.3f} | {seconds / reference:.1f} |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cli.md").write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT / 'cli.md'}")


if __name__ == "__main__":
    main()
