"""Whole ``covcli divide`` processes on the cases of issue 12's time limits.

Each row is one ``covcli divide MOVEMAP --starts ... --ignore-unreachable -o division.json``
process (read, divide, write), timed from outside, after one warm-up process that fills numba's
cache; the movement maps (10 % random obstacles, 1 m cells, radius 0.25 m) are written first.
The limits are issue 12's: 100 x 100 with 8 robots side by side < 3 s, 100 x 100 with 32 robots
< 5 s, 512 x 512 with 8 robots < 15 s, 1024 x 1024 with 8 robots < 60 s.

Run: ``.venv/bin/python benchmarks/bench_divide_cli.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COVCLI = ROOT / ".venv" / "bin" / "covcli"
CASES = [  # (n, robots, start kind, limit in seconds)
    (100, 8, "dock", 3.0),
    (100, 32, "random", 5.0),
    (512, 8, "random", 15.0),
    (512, 8, "dock", 15.0),
    (1024, 8, "random", 60.0),
    (1024, 8, "dock", 60.0),
]


def main() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import generated_maps as gm

    from covcli.artefacts import save_artefact
    from covcli.divide import random_starts

    print(
        f"{'case':<34} {'free':>9} {'seconds':>8} {'limit':>6} {'cell diff':>9} {'bound':>6} {'fair':>5}  strategy"
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        movemaps = {}
        for n in sorted({c[0] for c in CASES}):
            mm = gm.movemap_of(gm.random_obstacles(n, 0.10, 0), f"random-{n}")
            save_artefact(mm, folder / f"mm{n}.json")
            movemaps[n] = mm
        warm = random_starts(movemaps[100], 2, 0)
        _run(folder / "mm100.json", warm, folder / "warm.json")
        for n, k, kind, limit in CASES:
            mm = movemaps[n]
            starts = random_starts(mm, k, 1) if kind == "random" else gm.dock_starts(mm, k, 1)
            seconds = _run(folder / f"mm{n}.json", starts, folder / "d.json")
            m = json.loads((folder / "d.json").read_text())["metrics"]
            free = sum(map(sum, mm.free))
            name = f"{n} x {n}, {k} robots, {kind}"
            print(f"{name:<34} {free:>9,} {seconds:>8.2f} {limit:>6.0f} {m['cell_difference']:>9g} "
                  f"{m['bound']['cell_difference']:>6g} {'yes' if m['fair'] else 'no':>5}  {m['strategy']}")  # fmt: skip


def _run(movemap: Path, starts, out: Path) -> float:
    text = ";".join(f"{x:.9g},{y:.9g},{h:g}" for x, y, h in starts)
    t0 = time.perf_counter()
    subprocess.run([str(COVCLI), "divide", str(movemap), "--starts", text, "--ignore-unreachable", "-o", str(out),
                    "-q"], check=True)  # fmt: skip
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
