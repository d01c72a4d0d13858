"""Time and peak memory of every stage, on the arena and over grid size and robot count.

Three tables, each row one whole ``covcli.pipeline.run`` (no cache) in a fresh process, after a
warm-up run on a tiny map in that process (so numba's compile or cache load is not counted):

1. the JetBot arena at 0.5, 0.2 and 0.1 m cells, the report's ``good`` starts (3 robots), with the
   pictures;
2. grid size: generated n x n maps with 10 % random obstacles (n = 64 ... 1024) and the Moving AI
   maps of ``../shared/maps`` (when present), 4 robots at random joined cells;
3. robot count: 2 ... 32 robots on a generated 128 x 128 map.

Peak memory is the process's resident set size at its highest during each stage, in the order
movemap/divide/plan/trajectory/mcap (covcli._memory); it includes the interpreter, numpy, numba
and the earlier stages' artefacts (the baseline, after imports and the warm-up, is printed). ms
per iteration of the division includes the size repair's attempts. On the generated and Moving AI maps the division's iterations are capped
(``max_iter`` 100, ``second_run_iter`` 50, ``final_iter`` 100) so that a division that does not
converge costs a bounded time; the tables give the iterations and the final cell difference, and
ms per iteration is the figure that scales. The trajectory uses 1 m/s and 0.5 s steps there (cells
are 1 m). Writes ``benchmarks/results/scaling.md`` and the log-log plot ``scaling.svg``.

No ratio against a reference is claimed here; the in-process ratios against plain references are
in bench_movemap.py, bench_divide.py and bench_plan.py (``make bench`` runs all four).

A fourth table compares the trajectory and MCAP files (knots) with the sampled form of the same
trajectory (every setpoint), both made in one process; ``--only-sizes`` runs just that table
(into ``benchmarks/results/trajectory_sizes.md``).

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_pipeline.py [--quick] [--only-sizes]``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps" / "movingai"
OUT = ROOT / "benchmarks" / "results"
STAGES = ("movemap", "divide", "plan", "trajectory", "mcap")
CAPPED = {"max_iter": 100, "second_run_iter": 50, "final_iter": 100}
COLOURS = {
    "movemap": "#1f77b4",
    "divide": "#d62728",
    "plan": "#2ca02c",
    "trajectory": "#9467bd",
    "mcap": "#8c564b",
}


def generated_map(n: int, folder: Path, seed: int = 0) -> Path:
    """An n x n Moving AI map, 10 % of the cells blocked at random."""
    import numpy as np

    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < 0.10
    rows = ["".join("@" if b else "." for b in row) for row in blocked]
    path = folder / f"random-{n}-{n}-10.map"
    path.write_text(f"type octile\nheight {n}\nwidth {n}\nmap\n" + "\n".join(rows) + "\n")
    return path


def measure(case: dict) -> dict:
    """Run one case in this process (called in a child process) and return its figures."""
    import time

    from covcli import _memory
    from covcli.pipeline import merge_params, run

    with tempfile.TemporaryDirectory() as tmp:
        tiny = generated_map(16, Path(tmp))
        warm = merge_params({"movemap": {"robot_radius": 0.25, "cell_size": 1.0},
                             "divide": {"ignore_unreachable": True}, "trajectory": {"speed": 1.0, "dt": 0.5}}, {})  # fmt: skip
        run(tiny, Path(tmp) / "warm", random_starts=(2, 0), params=warm, cache_dir=None, pictures=True)
        baseline = _memory.current_bytes()
        params = merge_params(case["config"], {})
        t0 = time.perf_counter()
        report = run(case["map"], Path(tmp) / "out", start_set=case.get("start_set"),
                     random_starts=tuple(case["random"]) if case.get("random") else None, params=params,
                     cache_dir=None, pictures=case.get("pictures", False))  # fmt: skip
        wall = time.perf_counter() - t0
    mm, division, plan = (report.artefacts[k] for k in ("movemap", "division", "plan"))
    return {
        "seconds": {s: report.compute_seconds.get(s) for s in STAGES},
        "peak_mib": {s: report.peak_bytes.get(s, 0) / 2**20 for s in STAGES},
        "baseline_mib": baseline / 2**20,
        "wall": wall,
        "cells": mm.grid.nx * mm.grid.ny,
        "free": mm.counts.free_cells,
        "robots": len(division.robots),
        "iterations": division.metrics.iterations,
        "cell_difference": division.metrics.cell_difference,
        "overlap": plan.team.overlap,
    }


def measure_sizes(case: dict) -> dict:
    """One run (in a child process), then the trajectory's size against its sampled form (the
    version-1 artefact of every setpoint, and an MCAP of every setpoint, as covcli wrote before
    trajectories were knots), both made here in the same process from the same trajectory."""
    import time

    from covcli.artefacts import to_text
    from covcli.mcap_io import write_mcap
    from covcli.pipeline import merge_params, run
    from covcli.trajectory import setpoints

    with tempfile.TemporaryDirectory() as tmp:
        params = merge_params(case["config"], {})
        report = run(case["map"], Path(tmp) / "out", start_set=case.get("start_set"),
                     random_starts=tuple(case["random"]) if case.get("random") else None, params=params,
                     cache_dir=None, pictures=False)  # fmt: skip
        traj, plan = report.artefacts["trajectory"], report.artefacts["plan"]
        out = {
            "robots": len(traj.robots),
            "makespan": traj.makespan,
            "knots": sum(r.knots for r in traj.robots),
            "json_bytes": (Path(tmp) / "out" / "trajectory.json").stat().st_size,
            "mcap_bytes": (Path(tmp) / "out" / "trajectory.mcap").stat().st_size,
            "seconds": report.compute_seconds["trajectory"] + report.compute_seconds["mcap"],
            "reference": None,
        }
        dt = params["trajectory"]["dt"]
        count = sum(int(math.ceil(r.mission_time / dt)) + 1 for r in traj.robots)
        out["setpoints"] = count
        if count <= 2_000_000:  # the sampled form of longer missions takes minutes and gigabytes
            t0 = time.perf_counter()
            sampled = setpoints(traj)
            text = to_text(sampled)
            write_mcap(Path(tmp) / "ref.mcap", plan, sampled, {}, rate=1e-9)  # a pose at every setpoint
            out["reference"] = {"seconds": time.perf_counter() - t0, "json_bytes": len(text.encode()),
                                "mcap_bytes": (Path(tmp) / "ref.mcap").stat().st_size}  # fmt: skip
    return out


def size_row(name: str, r: dict) -> str:
    if "error" in r:
        return f"| {name} | failed: {r['error']} |"
    ref = r["reference"]
    cells = [name, str(r["robots"]), f"{r['makespan']:,.0f}", f"{r['knots']:,}", f"{r['setpoints']:,}",
             f"{r['json_bytes'] / 1e3:,.1f}", f"{r['mcap_bytes'] / 1e6:,.2f}", f"{r['seconds']:.3f}",
             f"{(r['json_bytes'] + r['mcap_bytes']) / r['knots']:,.0f}"]  # fmt: skip
    if ref:
        cells += [f"{ref['json_bytes'] / r['json_bytes']:,.0f}", f"{ref['mcap_bytes'] / r['mcap_bytes']:,.1f}",
                  f"{ref['seconds'] / r['seconds']:,.1f}"]  # fmt: skip
    else:
        cells += ["-", "-", "-"]
    return "| " + " | ".join(cells) + " |"


SIZE_HEADER = ("| case | robots | makespan s | knots | setpoints at dt | trajectory.json kB | MCAP MB | "
               "trajectory + MCAP s | bytes per knot | JSON x smaller | MCAP x smaller | x faster |")  # fmt: skip


def in_child(case: dict, what: str = "--case") -> dict:
    """Run a case in a fresh interpreter, so that memory left by earlier cases does not count."""
    proc = subprocess.run([sys.executable, __file__, what, json.dumps(case)], capture_output=True,
                          text=True, timeout=3600)  # fmt: skip
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def grid_config() -> dict:
    return {"movemap": {"robot_radius": 0.25, "cell_size": 1.0},
            "divide": {"ignore_unreachable": True, **CAPPED},
            "trajectory": {"speed": 1.0, "dt": 0.5}}  # fmt: skip


def fmt_row(name: str, r: dict) -> str:
    if "error" in r:
        return f"| {name} | failed: {r['error']} |"
    cells = [name, f"{r['cells']:,}", f"{r['free']:,}", str(r["robots"])]
    cells += [f"{r['seconds'][s]:.3f}" if r["seconds"][s] is not None else "-" for s in STAGES]
    cells += ["/".join(f"{r['peak_mib'][s]:.0f}" for s in STAGES), f"{r['baseline_mib']:.0f}"]
    it = r["iterations"]
    cells += [str(it), f"{1000 * r['seconds']['divide'] / max(it, 1):.2f}", f"{r['cell_difference']:g}"]
    return "| " + " | ".join(cells) + " |"


HEADER = ("| case | cells | free | robots | " + " | ".join(f"{s} s" for s in STAGES)
          + " | peak MiB per stage | baseline MiB | divide iter | ms/iter | cell diff |")  # fmt: skip
RULE = "|" + "---|" * (HEADER.count("|") - 1)


def svg_plot(series: list[tuple[str, list[tuple[float, dict]]]], path: Path) -> None:
    """Log-log plot, one panel per series: x = the series' variable, y = seconds per stage."""
    width, height, pad = 460, 340, 56
    panels = []
    for p, (title, points) in enumerate(series):
        ok = [(x, r) for x, r in points if "error" not in r]
        xs = [x for x, _ in ok]
        ys = [r["seconds"][s] for _, r in ok for s in STAGES if r["seconds"][s]]
        if not xs or not ys:
            continue
        x0, x1 = math.log10(min(xs)), math.log10(max(xs))
        y0, y1 = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
        x1 = x1 if x1 > x0 else x0 + 1

        def px(x, x0=x0, x1=x1, ox=p * width):
            return ox + pad + (math.log10(x) - x0) / (x1 - x0) * (width - 1.6 * pad)

        def py(y, y0=y0, y1=y1):
            return height - pad + (math.log10(y) - y0) / (y0 - y1) * (height - 1.6 * pad)

        ox = p * width
        g = [f'<text x="{ox + width / 2}" y="18" text-anchor="middle" font-size="14">{title}</text>']
        for e in range(y0, y1 + 1):
            y = py(10.0**e)
            g.append(
                f'<line x1="{ox + pad}" y1="{y:.1f}" x2="{ox + width - 0.6 * pad}" y2="{y:.1f}" stroke="#ddd"/>'
            )
            g.append(
                f'<text x="{ox + pad - 6}" y="{y + 4:.1f}" text-anchor="end" font-size="11">1e{e} s</text>'
            )
        for x in xs:
            g.append(
                f'<line x1="{px(x):.1f}" y1="{height - pad}" x2="{px(x):.1f}" y2="{pad * 0.6}" stroke="#eee"/>'
            )
            g.append(
                f'<text x="{px(x):.1f}" y="{height - pad + 16}" text-anchor="middle" font-size="11">{x:,.0f}</text>'
            )
        for s in STAGES:
            pts = [(px(x), py(r["seconds"][s])) for x, r in ok if r["seconds"][s]]
            line = " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)
            g.append(f'<polyline points="{line}" fill="none" stroke="{COLOURS[s]}" stroke-width="2"/>')
            g += [f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3" fill="{COLOURS[s]}"/>' for a, b in pts]
        for i, s in enumerate(STAGES):
            g.append(
                f'<text x="{ox + pad + 8}" y="{pad * 0.6 + 14 * (i + 1)}" font-size="11" fill="{COLOURS[s]}">{s}</text>'
            )
        panels.append("\n".join(g))
    svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width * len(series)}" height="{height}" '
           f'font-family="sans-serif">\n<rect width="100%" height="100%" fill="white"/>\n'
           + "\n".join(panels) + "\n</svg>\n")  # fmt: skip
    path.write_text(svg)


def main() -> None:
    quick = "--quick" in sys.argv
    OUT.mkdir(parents=True, exist_ok=True)
    lines = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    arena = str(ROOT / "maps" / "jetbot-arena.yaml")
    say("## Stages on the JetBot arena, `good` starts (3 robots), with pictures")
    say()
    say(HEADER)
    say(RULE)
    for cell in (0.5, 0.2, 0.1):
        case = {
            "map": arena,
            "start_set": "good",
            "config": {"movemap": {"cell_size": cell}},
            "pictures": True,
        }
        say(fmt_row(f"arena {cell} m", in_child(case)))

    say()
    from covcli.mcap_io import DEFAULT_RATE

    say(
        "## Trajectory and MCAP size: knots against every setpoint"
        f" (speed 0.1 m/s, dt 0.02 s, {DEFAULT_RATE:g} Hz MCAP poses)"
    )
    say()
    say("The x columns compare with the sampled form made from the same trajectory in the same process")
    say("(every setpoint in the JSON and in the MCAP, as before trajectories were knots); '-' where that")
    say("form would exceed 2 million setpoints. Moving AI maps at 1 m per character, random starts (seed 1).")
    say()
    say(SIZE_HEADER)
    say("|" + "---|" * (SIZE_HEADER.count("|") - 1))
    for cell in (0.5, 0.2, 0.1):
        case = {"map": arena, "start_set": "good", "config": {"movemap": {"cell_size": cell}}}
        say(size_row(f"arena {cell} m", in_child(case, "--sizes")))
    if SHARED.is_dir():
        for name, robots in (("room-32-32-8", 2), ("maze-128-128-2", 4), ("den520d", 8)):
            config = {"movemap": {"map_scale": 1.0}, "divide": {"ignore_unreachable": True, **CAPPED}}
            case = {"map": str(SHARED / f"{name}.map"), "random": [robots, 1], "config": config}
            say(size_row(f"Moving AI {name}", in_child(case, "--sizes")))
    if "--only-sizes" in sys.argv:
        (OUT / "trajectory_sizes.md").write_text("\n".join(lines) + "\n")
        return

    with tempfile.TemporaryDirectory() as tmp:
        sizes = [64, 128, 256] if quick else [64, 128, 256, 512, 1024]
        grid_series = []
        say()
        say("## Grid size: 4 robots at random joined cells (seed 1), division capped (see the docstring)")
        say()
        say(HEADER)
        say(RULE)
        for n in sizes:
            case = {"map": str(generated_map(n, Path(tmp))), "random": [4, 1], "config": grid_config()}
            r = in_child(case)
            grid_series.append((float(r.get("cells", n * n)), r))
            say(fmt_row(f"generated {n} x {n}", r))
        if SHARED.is_dir():
            for name in ("random-64-64-10", "maze-128-128-2", "den520d"):
                case = {"map": str(SHARED / f"{name}.map"), "random": [4, 1], "config": grid_config()}
                say(fmt_row(f"Moving AI {name}", in_child(case)))
        else:
            say("(../shared/maps is missing: the Moving AI rows are left out)")

        robots_series = []
        say()
        say("## Robot count on a generated 128 x 128 map (random joined cells, seed 1)")
        say()
        say(HEADER)
        say(RULE)
        m128 = str(generated_map(128, Path(tmp)))
        for k in [2, 4, 8] if quick else [2, 4, 8, 16, 32]:
            r = in_child({"map": m128, "random": [k, 1], "config": grid_config()})
            robots_series.append((float(k), r))
            say(fmt_row(f"{k} robots", r))

    svg_plot([("seconds per stage vs grid cells", grid_series), ("seconds per stage vs robots (128 x 128)", robots_series)],
             OUT / "scaling.svg")  # fmt: skip
    for title, series in (("grid cells", grid_series), ("robots", robots_series)):
        ok = [(x, r) for x, r in series if "error" not in r]
        if len(ok) >= 2:
            (xa, ra), (xb, rb) = ok[0], ok[-1]
            slopes = []
            for s in STAGES:
                a, b = ra["seconds"][s], rb["seconds"][s]
                if a and b:
                    slopes.append(f"{s} {math.log(b / a) / math.log(xb / xa):.2f}")
            say()
            say(f"log-log slope from {xa:g} to {xb:g} {title} (1 = linear): " + ", ".join(slopes))
    (OUT / "scaling.md").write_text("\n".join(lines) + "\n")
    (OUT / "scaling.json").write_text(
        json.dumps({"grid": grid_series, "robots": robots_series}, indent=1) + "\n"
    )
    print(f"\nwrote {OUT / 'scaling.md'} and {OUT / 'scaling.svg'}")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--case":
        print(json.dumps(measure(json.loads(sys.argv[2]))))
    elif len(sys.argv) > 2 and sys.argv[1] == "--sizes":
        print(json.dumps(measure_sizes(json.loads(sys.argv[2]))))
    else:
        main()
