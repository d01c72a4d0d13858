"""Fair divisions on third-party and generated maps: covcli's default against the report's update.

The grid (issue 12, point 1): every map of ``../shared/maps`` (Moving AI and LS-MCPP maps at 1 m
cells and robot radius 0.25 m, the ROS map with radius 0.2 m, the JetBot arena at its own cell
size) and generated maps (:mod:`generated_maps`: 10, 20 and 30 % random obstacles, rooms with
doors, mazes with corridors two cells wide; 64 x 64 to 512 x 512 cells), with k = 2, 4, 8, 16, 32
robots (when the map has at least 4 k joined free cells) at seeded random joined cells
(``covcli.divide.random_starts``) and side by side in a dock (:func:`generated_maps.dock_starts`).
Free cells no robot can reach are left out (``--ignore-unreachable``).

Per case: free cells, robots, start kind, then for covcli's default ``divide`` the seconds (in
process, after a warm-up), DARP iterations, the cell difference (spread), the bound on it (no
connected division can do better, covcli.divide.bound), whether it is fair (Table 3.2's largest
finite allowed difference) and which starting division won; then the same for the report's
update (``update="darp", repair=False``), capped at 80 + 20 + 20 iterations per stage of each
run as a budget (20 + 5 + 5 where free cells x robots > 2 million).
The summary line gives fair cases / cases, the cases the bound proves impossible, the worst
spread above the bound, the median and worst time, and the same for the report's update.

``--table RESULTS.json`` prints the summary and the per-family table of an earlier run.
``--seeds N`` reruns every fair case with ``--seed 1 .. N-1`` and counts those that stay fair.
``--quick`` keeps maps up to 128 x 128. ``--jobs J`` runs J worker processes (default 2).
Results go to ``benchmarks/results/divide_maps.json`` and ``.md``.

Run: ``.venv/bin/python benchmarks/bench_divide_maps.py [--quick] [--seeds 10] [--jobs 2]``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps"
OUT = ROOT / "benchmarks" / "results"
ROBOTS = (2, 4, 8, 16, 32)
REPORT_CAP = {"max_iter": 80, "second_run_iter": 20, "final_iter": 20}
#: ... and a fourth of that where free cells x robots pass REPORT_BIG (its iterations cost
#: about 30 ns per cell and robot each, and its 300 iterations would take minutes there)
REPORT_CAP_BIG = {"max_iter": 20, "second_run_iter": 5, "final_iter": 5}
REPORT_BIG = 2_000_000


def map_specs(quick: bool) -> list[dict]:
    specs = []
    if SHARED.exists():
        for path in sorted((SHARED / "movingai").glob("*.map")) + sorted((SHARED / "ls-mcpp").glob("*.map")):
            specs.append(
                {"name": f"{path.parent.name}/{path.stem}", "file": str(path), "cell": 1.0, "radius": 0.25}
            )
        for path in sorted((SHARED / "ros").glob("*.yaml")):
            specs.append({"name": f"ros/{path.stem}", "file": str(path), "cell": None, "radius": 0.2})
        specs.append(
            {"name": "jetbot-arena", "file": str(SHARED / "jetbot-arena.yaml"), "cell": None, "radius": None}
        )
    sizes = (64, 128) if quick else (64, 128, 256, 512)
    for n in sizes:
        for p in (10, 20, 30):
            specs.append({"name": f"random-{n}-{p}%", "gen": ("random", n, p / 100)})
        specs.append({"name": f"rooms-{n}", "gen": ("rooms", n, 9)})
        specs.append({"name": f"maze-{n}", "gen": ("maze", n, 2)})
    return specs


def _movemap(spec):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import generated_maps as gm

    if "gen" in spec:
        kind, n, arg = spec["gen"]
        blocked = {"random": lambda: gm.random_obstacles(n, arg, 0), "rooms": lambda: gm.rooms(n, arg, 0),
                   "maze": lambda: gm.maze(n, arg, 0)}[kind]()  # fmt: skip
        return gm.movemap_of(blocked, spec["name"])
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    return movement_map(load_map(spec["file"]), cell_size=spec["cell"], robot_radius=spec["radius"])


def _divide(mm, starts, params):
    from covcli import CovcliError
    from covcli.divide import divide

    t0 = time.perf_counter()
    try:
        d = divide(mm, starts, params=params, ignore_unreachable=True)
    except CovcliError as exc:
        return {"seconds": time.perf_counter() - t0, "error": str(exc)}
    m = d.metrics
    return {
        "seconds": time.perf_counter() - t0, "iterations": m.iterations, "spread": m.cell_difference,
        "bound": m.bound.cell_difference, "fair": m.fair, "strategy": m.strategy,
        "reasons": m.bound.reasons, "sizes": [r.cells for r in d.robots],
    }  # fmt: skip


def run_map(spec: dict, seeds: int) -> list[dict]:
    """All cases of one map (run in a worker process)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import generated_maps as gm
    import numpy as np

    from covcli.divide import random_starts
    from covcli.divide.darp import DarpParams

    mm = _movemap(spec)
    joined = gm.largest_component(mm).size
    warm = random_starts(mm, 2, 0)
    _divide(mm, warm, DarpParams())  # load the numba kernels
    rows = []
    for k in ROBOTS:
        if joined < 4 * k:
            continue
        for kind in ("random", "dock"):
            starts = random_starts(mm, k, 1) if kind == "random" else gm.dock_starts(mm, k, 1)
            ours = _divide(mm, starts, DarpParams())
            cap = REPORT_CAP if int(np.sum(mm.free)) * k <= REPORT_BIG else REPORT_CAP_BIG
            report = _divide(mm, starts, DarpParams(update="darp", repair=False, **cap))
            row = {"map": spec["name"], "free": int(np.sum(mm.free)), "robots": k, "starts": kind,
                   "covcli": ours, "report": report}  # fmt: skip
            if seeds > 1 and ours.get("fair"):
                stayed = sum(
                    bool(_divide(mm, starts, DarpParams(seed=s)).get("fair")) for s in range(1, seeds)
                )
                row["seeds_fair"] = [stayed + 1, seeds]
            rows.append(row)
            print(_line(row), flush=True)
    return rows


def _line(row: dict) -> str:
    o, r = row["covcli"], row["report"]

    def part(x, full):
        if "error" in x:
            return f"{'error':>8} {x['seconds']:7.2f}s"
        text = f"{x['spread']:8g} {x['seconds']:7.2f}s {x['iterations']:6d}it"
        if full:
            text += f" bound {x['bound']:7g} {'fair' if x['fair'] else 'UNFAIR':>6} {x['strategy']}"
        return text

    seeds = f" seeds {row['seeds_fair'][0]}/{row['seeds_fair'][1]}" if "seeds_fair" in row else ""
    return (f"{row['map']:<24} {row['free']:7d} k={row['robots']:<2d} {row['starts']:<6} | covcli {part(o, True)}"
            f"{seeds} | report {part(r, False)}")  # fmt: skip


def summary(rows: list[dict]) -> list[str]:
    def stats(key):
        ok = [r[key] for r in rows if "error" not in r[key]]
        times = sorted(x["seconds"] for x in ok)
        median = times[len(times) // 2] if times else math.nan
        return ok, median, (times[-1] if times else math.nan)

    ours, med, worst = stats("covcli")
    fair = sum(1 for x in ours if x["fair"])
    impossible = [r for r in rows if "error" not in r["covcli"] and r["covcli"]["bound"] > _allowed(r)]
    above = [x["spread"] - x["bound"] for x in ours]
    worst_row = max(
        (r for r in rows if "error" not in r["covcli"]),
        key=lambda r: r["covcli"]["spread"] - r["covcli"]["bound"],
    )
    rep, rmed, rworst = stats("report")
    rfair = sum(1 for x in rep if x["spread"] <= _allowed_of(x) + 1e-9)
    seeds = [r["seeds_fair"] for r in rows if "seeds_fair" in r]
    lines = [
        f"covcli: fair {fair}/{len(rows)} cases; the bound proves {len(impossible)} impossible; "
        f"worst spread above the bound {max(above):g} ({worst_row['map']}, k={worst_row['robots']}, "
        f"{worst_row['starts']}); median spread above the bound {sorted(above)[len(above) // 2]:g}; "
        f"time median {med:.2f} s, worst {worst:.2f} s; errors {len(rows) - len(ours)}",
        f"report's update (capped): fair {rfair}/{len(rows)}; time median {rmed:.2f} s, worst {rworst:.2f} s; "
        f"ended without connected regions {len(rows) - len(rep)}",
    ]
    if seeds:
        lines.append(f"seeds: {sum(a for a, _ in seeds)}/{sum(b for _, b in seeds)} runs of the fair cases stay fair "
                     f"over seeds 0-{seeds[0][1] - 1}; cases fair on every seed {sum(a == b for a, b in seeds)}/{len(seeds)}")  # fmt: skip
    return lines


def family_table(rows: list[dict]) -> list[str]:
    """One markdown row per map family and start kind: cases, fair, proven impossible, spread above
    the bound (median, worst), covcli's seconds (median, worst), the report's update fair."""

    def family(name: str) -> str:
        if name.startswith(("random-", "rooms-", "maze-")):
            kind, *rest = name.split("-")
            return f"{kind}{'-' + rest[1] if kind == 'random' else ''} (generated)"
        return name

    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((family(r["map"]), r["starts"]), []).append(r)
    out = ["| maps | starts | cases | fair | impossible (bound) | above bound: median / worst | "
           "seconds: median / worst | report's update fair |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (fam, kind), group in sorted(groups.items()):
        ok = [r for r in group if "error" not in r["covcli"]]
        above = sorted(r["covcli"]["spread"] - r["covcli"]["bound"] for r in ok)
        secs = sorted(r["covcli"]["seconds"] for r in ok)
        fair = sum(1 for r in ok if r["covcli"]["fair"])
        impossible = sum(1 for r in ok if r["covcli"]["bound"] > _allowed(r))
        rep = sum(
            1
            for r in group
            if "error" not in r["report"] and r["report"]["spread"] <= _allowed_of(r["report"]) + 1e-9
        )
        out.append(f"| {fam} | {kind} | {len(group)} | {fair} | {impossible} | {above[len(above) // 2]:g} / {above[-1]:g} | "
                   f"{secs[len(secs) // 2]:.2f} / {secs[-1]:.2f} | {rep} |")  # fmt: skip
    return out


def _allowed(row) -> float:
    return _allowed_of(row["covcli"])


def _allowed_of(x) -> float:
    # Table 3.2 with dcells = 2: 1 when the share is whole, else 2 (equal shares here)
    sizes = x["sizes"]
    n = len(sizes)
    return 1.0 if sum(sizes) % n == 0 else 2.0


def main() -> None:
    if "--table" in sys.argv:  # re-render the tables of an earlier run's results.json
        rows = json.loads(Path(sys.argv[sys.argv.index("--table") + 1]).read_text())
        print("\n".join([*summary(rows), "", *family_table(rows)]))
        return
    quick = "--quick" in sys.argv
    seeds = int(sys.argv[sys.argv.index("--seeds") + 1]) if "--seeds" in sys.argv else 1
    jobs = int(sys.argv[sys.argv.index("--jobs") + 1]) if "--jobs" in sys.argv else 2
    only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else None
    specs = [s for s in map_specs(quick) if only is None or only in s["name"]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs) as pool:
        results = list(pool.map(run_map, specs, [seeds] * len(specs)))
    rows = [r for part in results for r in part]
    print()
    print(f"{len(rows)} cases, {time.perf_counter() - t0:.0f} s with {jobs} workers")
    for line in [*summary(rows), "", *family_table(rows)]:
        print(line)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "divide_maps.json").write_text(json.dumps(rows, indent=1))
    (OUT / "divide_maps.md").write_text(
        "\n".join(["```", *(_line(r) for r in rows), "", *summary(rows), "```", ""])
    )


if __name__ == "__main__":
    main()
