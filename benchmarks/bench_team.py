"""Team missions (issue 15): conflicts between robots resolved by waits, and what they cost.

Per case (map, robots, start kind, planner): cells divided, the planned makespan (no waits), the
makespan with waits, the waits inserted (count, seconds in all), their cost to the makespan, the
team makespan against a lower bound (every robot must drive at least cells - 1 moves of a cell:
(free - robots) x cell / (robots x speed)), and the trajectory stage's seconds. Then a summary.

Maps: the JetBot arena at 0.2-0.6 m with every start set of the map that fits (radius 0.1 m: two
robots in neighbouring cells touch, the tightest case), the ROS map at radius 0.2 m, and generated
and Moving AI maps at 1 m cells with radius 0.5 m (again two radii = one cell, so robots on
neighbouring cells' diagonals can meet) with robots at random cells and in a dock.

    .venv/bin/python benchmarks/bench_team.py [--quick] [--jobs N]
"""

from __future__ import annotations

import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps"
sys.path.insert(0, str(ROOT / "benchmarks"))

PLANNERS = ("greedy", "improved")
#: Robot model of the trajectory stage for the 1 m grids (the arena keeps the report's 0.1 m/s).
FAST = {"speed": 1.0, "dt": 0.05, "max_turn_rate": 90.0}
ARENA = {"speed": 0.1, "dt": 0.02, "max_turn_rate": 90.0}


def cases(quick: bool) -> list[dict]:
    out = []
    from covcli.maps import load_map

    arena = ROOT / "maps" / "jetbot-arena.yaml"
    sets = sorted(load_map(arena).start_sets)
    for cell in (0.2, 0.4) if quick else (0.2, 0.3, 0.4, 0.5, 0.6):
        for name in sets:
            out.append({"map": "jetbot-arena", "file": str(arena), "cell": cell, "radius": None,
                        "set": name, "model": ARENA})  # fmt: skip
    if SHARED.exists():
        for path in sorted((SHARED / "ros").glob("*.yaml")):
            for k in (2, 4, 8):
                for kind in ("random", "dock"):
                    out.append({"map": f"ros/{path.stem}", "file": str(path), "cell": None, "radius": 0.2,
                                "robots": k, "kind": kind, "model": ARENA})  # fmt: skip
        maps = (
            ("room-32-32-8", "random-32-32-10", "maze-32-32-4")
            if quick
            else ("room-32-32-8", "random-32-32-10", "maze-32-32-4", "random-64-64-10", "arena")
        )
        for stem in maps:
            for k in (2, 4, 8) if quick else (2, 4, 8, 16):
                for kind in ("random", "dock"):
                    out.append({"map": f"movingai/{stem}", "file": str(SHARED / "movingai" / f"{stem}.map"),
                                "cell": 1.0, "radius": 0.5, "robots": k, "kind": kind, "model": FAST})  # fmt: skip
    for n in (32,) if quick else (32, 64):
        for gen in ("random", "rooms", "maze"):
            for k in (4, 8) if quick else (4, 8, 16):
                for kind in ("random", "dock"):
                    out.append({"map": f"{gen}-{n}", "gen": (gen, n), "robots": k, "kind": kind,
                                "model": FAST})  # fmt: skip
    return out


def _movemap(case):
    import generated_maps as gm

    if "gen" in case:
        gen, n = case["gen"]
        blocked = {"random": lambda: gm.random_obstacles(n, 0.15, 0), "rooms": lambda: gm.rooms(n, 8, 0),
                   "maze": lambda: gm.maze(n, 3, 0)}[gen]()  # fmt: skip
        return gm.movemap_of(blocked, case["map"], radius=0.5)
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    return movement_map(load_map(case["file"]), cell_size=case["cell"], robot_radius=case["radius"])


def run_case(case: dict) -> list[dict]:
    import generated_maps as gm

    from covcli import CovcliError
    from covcli.divide import divide, random_starts
    from covcli.maps import load_map
    from covcli.plan import plan
    from covcli.trajectory import trajectory

    mm = _movemap(case)
    label = case.get("set", case.get("kind"))
    row0 = {"map": case["map"] + (f" {case['cell']} m" if "set" in case else ""), "starts": label}
    try:
        if "set" in case:
            starts = load_map(case["file"]).start_sets[case["set"]]
        else:
            k = case["robots"]
            starts = random_starts(mm, k, 1) if case["kind"] == "random" else gm.dock_starts(mm, k, 1)
    except (CovcliError, ValueError) as exc:  # ValueError: no dock of k cells on this map
        return [{**row0, "robots": case.get("robots", 0), "error": f"divide: {exc}"}]
    try:
        d = divide(mm, starts, ignore_unreachable=True)
    except CovcliError as exc:
        return [{**row0, "robots": len(starts), "error": f"divide: {exc}"}]
    rows = []
    m = case["model"]
    for planner in PLANNERS:
        row = {**row0, "robots": len(starts), "planner": planner, "free": sum(r.cells for r in d.robots)}
        try:
            p = plan(d, planner=planner, speed=m["speed"], turn_rate=m["max_turn_rate"]) if planner == "improved" \
                else plan(d, planner=planner)  # fmt: skip
            t0 = time.perf_counter()
            t = trajectory(p, **m)
            row["seconds"] = time.perf_counter() - t0
        except CovcliError as exc:
            row["error"] = str(exc)
            rows.append(row)
            continue
        k = len(t.robots)
        lower = (row["free"] - k) * mm.grid.cell_size / (k * m["speed"])
        planned = t.makespan_without_waits if t.waits else t.makespan
        row.update(makespan=t.makespan, planned=planned, waits=len(t.waits),
                   waiting=sum(w.duration for w in t.waits), cost=t.makespan - planned,
                   ratio=t.makespan / lower if lower > 0 else float("nan"),
                   closest=t.min_robot_distance, limit=2 * t.robot_radius)  # fmt: skip
        rows.append(row)
    return rows


def _line(r: dict) -> str:
    head = f"{r['map']:<26} {r['starts']:<18} k={r['robots']:<2} {r.get('planner', ''):<8}"
    if "error" in r:
        return f"{head} ERROR {r['error']}"
    return (f"{head} free {r['free']:>5}  makespan {r['planned']:>8.1f} -> {r['makespan']:>8.1f} s "
            f"(+{100 * r['cost'] / r['planned']:.2f} %)  waits {r['waits']:>2} ({r['waiting']:.1f} s)  "
            f"/ lower bound {r['ratio']:.3f}  {r['seconds']:.2f} s")  # fmt: skip


def main() -> None:
    quick = "--quick" in sys.argv
    jobs = int(sys.argv[sys.argv.index("--jobs") + 1]) if "--jobs" in sys.argv else 1
    todo = cases(quick)
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(jobs) as pool:
        for result in pool.map(run_case, todo):
            for r in result:
                print(_line(r), flush=True)
                rows.append(r)
    ok = [r for r in rows if "error" not in r]
    failed = [r for r in rows if "error" in r and not r["error"].startswith("divide")]
    waited = [r for r in ok if r["waits"]]
    print(f"\n{len(rows)} rows ({len(todo)} cases) in {time.perf_counter() - t0:.0f} s with {jobs} workers")
    print(f"trajectories: {len(ok)}; unresolved conflicts: {len(failed)}; with waits: {len(waited)}")
    if waited:
        costs = [100 * r["cost"] / r["planned"] for r in waited]
        print(f"makespan cost of the waits where there are any: median {statistics.median(costs):.2f} %, "
              f"worst {max(costs):.2f} %; waits per case median {statistics.median(r['waits'] for r in waited)}, "
              f"most {max(r['waits'] for r in waited)}")  # fmt: skip
    if ok:
        secs = [r["seconds"] for r in ok]
        print(f"trajectory stage seconds: median {statistics.median(secs):.2f}, worst {max(secs):.2f}")
        for planner in PLANNERS:
            ratios = [r["ratio"] for r in ok if r["planner"] == planner]
            if ratios:
                print(
                    f"{planner}: makespan / lower bound median {statistics.median(ratios):.3f}, "
                    f"worst {max(ratios):.3f}"
                )
    for r in failed:
        print("unresolved:", _line(r))


if __name__ == "__main__":
    main()
