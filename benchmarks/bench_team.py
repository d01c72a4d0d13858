"""Team missions (issue 15): time-balanced against cell-balanced divisions, and the waits that
keep the robots apart.

Per case (map, robots, start kind, planner): cells divided; for the cell-balanced division (the
report's goal) and the time-balanced one (`--balance time`, covcli.team): the team makespan of the
trajectory (with its waits) and its ratio to the robots' mean mission time, the time-balanced
makespan against the lower bound of the plan (the longest path at speed), the waits inserted in the
time-balanced trajectory (count, seconds) and their cost to its makespan, and seconds (division
with balancing, trajectory stage). Then a summary with medians and worst cases.

Maps: the JetBot arena's experiments (its start sets at 0.2-0.6 m, radius 0.1 m: two robots in
neighbouring cells at 0.2 m touch, the tightest case), the ROS map at radius 0.2 m, and Moving AI,
LS-MCPP and generated maps at 1 m cells with radius 0.45 m (robots on neighbouring cells' diagonals
meet) with robots at random cells and side by side in a dock.

    .venv/bin/python benchmarks/bench_team.py [--quick] [--jobs N] [--instant-turns]

``--instant-turns`` drives the trajectory stage without a turn rate (its default: the heading
jumps at corners), so the missions take their length at speed; the planner still prices turning
at 90 deg/s, as `covcli run` does when no ``--max-turn-rate`` is given.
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
RADIUS = 0.45
#: The arena's experiments (experiments/README.md): name -> (cell size, start set)
EXPERIMENTS = {"cs1": (0.2, "good"), "cs2": (0.3, "good"), "cs3": (0.4, "good"), "cs4": (0.5, "good"),
               "mg1": (0.2, "seven-spread"), "mg2": (0.4, "seven-spread"), "mg3": (0.6, "seven-spread"),
               "mb1": (0.2, "six-middle-down"), "mb2": (0.4, "six-middle-down"), "mb3": (0.6, "six-middle-down"),
               "ip1": (0.6, "good"), "ip-two-left": (0.6, "two-left-one-right"), "ip-all-middle": (0.6, "all-middle"),
               "ip-all-right": (0.6, "all-right"), "ip-bad": (0.6, "bad"), "ip-all-middle-down": (0.6, "all-middle-down")}  # fmt: skip


def cases(quick: bool) -> list[dict]:
    out = []
    arena = ROOT / "maps" / "jetbot-arena.yaml"
    for name, (cell, start_set) in EXPERIMENTS.items():
        if quick and name not in ("cs1", "cs3", "mg1", "mb1"):
            continue
        out.append({"map": f"arena {name}", "file": str(arena), "cell": cell, "radius": None, "set": start_set,
                    "model": ARENA})  # fmt: skip
    if SHARED.exists():
        for path in sorted((SHARED / "ros").glob("*.yaml")):
            for k in (2, 4, 8):
                for kind in ("random", "dock"):
                    out.append({"map": f"ros/{path.stem}", "file": str(path), "cell": None, "radius": 0.2,
                                "robots": k, "kind": kind, "model": ARENA})  # fmt: skip
        stems = ["movingai/room-32-32-8", "movingai/random-32-32-10", "movingai/maze-32-32-4"]
        if not quick:
            stems += [
                "movingai/random-64-64-10",
                "movingai/empty-32-32",
                "ls-mcpp/real",
                "ls-mcpp/terrain_small",
            ]
        for stem in stems:
            for k in (2, 4, 8) if quick else (2, 4, 8, 16):
                for kind in ("random", "dock"):
                    out.append({"map": stem, "file": str(SHARED / f"{stem}.map"), "cell": 1.0, "radius": RADIUS,
                                "robots": k, "kind": kind, "model": FAST})  # fmt: skip
    for n in (32,) if quick else (32, 64):
        for gen in ("random", "rooms", "maze"):
            for k in (4, 8) if quick else (2, 4, 8, 16):
                for kind in ("random", "dock"):
                    out.append(
                        {"map": f"{gen}-{n}", "gen": (gen, n), "robots": k, "kind": kind, "model": FAST}
                    )
    return out


def _movemap(case):
    import generated_maps as gm

    if "gen" in case:
        gen, n = case["gen"]
        blocked = {"random": lambda: gm.random_obstacles(n, 0.15, 0), "rooms": lambda: gm.rooms(n, 8, 0),
                   "maze": lambda: gm.maze(n, 2, 0)}[gen]()  # fmt: skip
        return gm.movemap_of(blocked, case["map"], radius=RADIUS)
    from covcli.maps import load_map
    from covcli.movemap import movement_map

    return movement_map(load_map(case["file"]), cell_size=case["cell"], robot_radius=case["radius"])


def _pricing(m: dict) -> float:
    """The turn rate the planner prices turning at, as `covcli run` chooses it."""
    from covcli.pipeline import planning_turn_rate

    return planning_turn_rate(m["max_turn_rate"])


def _mission(division, planner, m):
    """(plan, trajectory, seconds of the trajectory stage) of a division."""
    from covcli.plan import plan
    from covcli.trajectory import trajectory

    p = plan(division, planner=planner, speed=m["speed"], turn_rate=_pricing(m))
    t0 = time.perf_counter()
    t = trajectory(p, **m)
    return p, t, time.perf_counter() - t0


def run_case(case: dict) -> list[dict]:
    import generated_maps as gm

    from covcli import CovcliError
    from covcli.divide import divide, random_starts
    from covcli.maps import load_map
    from covcli.team import balance_with_planner

    mm = _movemap(case)
    label = case.get("set", case.get("kind"))
    row0 = {"map": case["map"], "starts": label}
    try:
        if "set" in case:
            starts = load_map(case["file"]).start_sets[case["set"]]
        else:
            k = case["robots"]
            starts = random_starts(mm, k, 1) if case["kind"] == "random" else gm.dock_starts(mm, k, 1)
        cells = divide(mm, starts, ignore_unreachable=True)
    except (CovcliError, ValueError) as exc:  # ValueError: no dock of k cells on this map
        return [{**row0, "robots": case.get("robots", 0), "error": f"divide: {exc}"}]
    rows = []
    m = case["model"]
    for planner in PLANNERS:
        bound = cells.metrics.bound
        row = {**row0, "robots": len(starts), "planner": planner, "free": sum(r.cells for r in cells.robots),
               # the bound proves no fair connected division exists: a robot is fenced in
               "fenced": bound is not None and bound.cell_difference > 2}  # fmt: skip

        try:
            t0 = time.perf_counter()
            timed = balance_with_planner(mm, lambda sh: divide(mm, starts, shares=sh, ignore_unreachable=True),
                                         planner, m["speed"], _pricing(m), trajectory_model=m)  # fmt: skip
            row["balance_s"] = time.perf_counter() - t0
            for name, division in (("cells", cells), ("time", timed)):
                p, t, secs = _mission(division, planner, m)
                times = [r.mission_time for r in t.robots]
                row[name] = {"makespan": t.makespan, "mean": sum(times) / len(times), "ratio": t.makespan_ratio,
                             "waits": len(t.waits), "waiting": sum(w.duration for w in t.waits), "detours": len(t.detours),
                             "cost": t.makespan - (t.makespan_without_waits or t.makespan),
                             "trajectory_s": secs}  # fmt: skip
        except CovcliError as exc:
            row["error"] = str(exc)
        rows.append(row)
    return rows


def _line(r: dict) -> str:
    head = f"{r['map']:<24} {r['starts']:<18} k={r['robots']:<2} {r.get('planner', ''):<8}"
    if "error" in r:
        return f"{head} ERROR {r['error']}"
    c, t = r["cells"], r["time"]
    return (f"{head}{'F' if r['fenced'] else ' '} cells {r['free']:>5}  makespan cell-balanced {c['makespan']:>8.1f} s ({c['makespan'] / c['mean']:.3f} x mean)"
            f"  time-balanced {t['makespan']:>8.1f} s ({t['makespan'] / t['mean']:.3f} x mean, {t['ratio'] or 0:.3f} x bound)"
            f"  waits {t['waits']} ({t['waiting']:.1f} s, +{t['cost']:.1f} s), detours {t['detours']}  {r['balance_s']:.1f} s + {t['trajectory_s']:.2f} s")  # fmt: skip


def main() -> None:
    quick = "--quick" in sys.argv
    jobs = int(sys.argv[sys.argv.index("--jobs") + 1]) if "--jobs" in sys.argv else 1
    todo = cases(quick)
    if "--instant-turns" in sys.argv:
        todo = [{**c, "model": {**c["model"], "max_turn_rate": None}} for c in todo]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(jobs) as pool:
        for result in pool.map(run_case, todo):
            for r in result:
                print(_line(r), flush=True)
                rows.append(r)
    ok = [r for r in rows if "error" not in r]
    failed = [r for r in rows if "error" in r and not r["error"].startswith("divide")]
    print(f"\n{len(rows)} rows ({len(todo)} cases) in {time.perf_counter() - t0:.0f} s with {jobs} workers")
    print(f"missions: {len(ok)}; unresolved conflicts: {len(failed)}")
    for planner in PLANNERS:
        mine = [r for r in ok if r["planner"] == planner]
        if not mine:
            continue
        c = [r["cells"]["makespan"] / r["cells"]["mean"] for r in mine]
        t = [r["time"]["makespan"] / r["time"]["mean"] for r in mine]
        gain = [r["time"]["makespan"] / r["cells"]["makespan"] for r in mine]
        above = [r for r in mine if r["cells"]["makespan"] > 1.05 * r["cells"]["mean"]]
        better = [r for r in above if r["time"]["makespan"] < r["cells"]["makespan"] - 1e-6]
        stuck = [r for r in above if r not in better]
        within = sum(v <= 1.05 for v in t)
        bound = [r["time"]["ratio"] for r in mine if r["time"]["ratio"]]
        print(
            f"{planner}: makespan / mean cell-balanced {spread(c)}; time-balanced {spread(t)}; "
            f"time-balanced within 1.05 x the mean in {within}/{len(mine)}"
        )
        print(
            f"{planner}: time-balanced / cell-balanced makespan {spread(gain)} (best {min(gain):.3f}); "
            f"cell-balanced above 1.05 x the mean in {len(above)}, time-balanced quicker in {len(better)} of them; "
            f"of the {len(stuck)} others, {sum(r['fenced'] for r in stuck)} have a robot fenced in (the division's bound)"
        )
        if bound:
            print(f"{planner}: time-balanced makespan / lower bound {spread(bound)}")
        waited = [r for r in mine if r["time"]["waits"]]
        if waited:
            cost = [100 * r["time"]["cost"] / r["time"]["makespan"] for r in waited]
            print(
                f"{planner}: {len(waited)} missions with waits, cost to the makespan median "
                f"{statistics.median(cost):.2f} %, worst {max(cost):.2f} %; most waits {max(r['time']['waits'] for r in waited)}"
            )
        secs = [r["balance_s"] for r in mine]
        traj = [r["time"]["trajectory_s"] for r in mine]
        print(
            f"{planner}: seconds, division with time balance {spread(secs)}; trajectory stage {spread(traj)}"
        )
    for r in failed:
        print("unresolved:", _line(r))


def spread(values) -> str:
    return f"median {statistics.median(values):.3f}, worst {max(values):.3f}"


if __name__ == "__main__":
    main()
