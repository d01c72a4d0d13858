"""The report's Tables 3.3-3.5 and 4.1-4.5, with covcli's numbers beside the published ones.

Reads the ``results.jsonl`` of each sweep in ``sweeps/`` (run by the Makefile), writes the tables
as Markdown, copies each experiment's division and plan pictures to ``RESULTS/figures/`` under the
report's experiment names, and, with ``--readme``, replaces the tables in experiments/README.md.

    python tables.py results [-o results/tables.md] [--readme README.md]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

# Which start set and cell size each of the report's experiments used (../shared/maps/README.md:
# inferred from the report's cell counts; ip2, ip3 and ip5 matched by the nearest published std).
EXPERIMENTS = {
    "ip1": ("initial_positions", "good", 0.6),
    "ip2": ("initial_positions", "two-left-one-right", 0.6),
    "ip3": ("initial_positions", "all-middle", 0.6),
    "ip4": ("initial_positions", "all-right", 0.6),
    "ip5": ("initial_positions", "bad", 0.6),
    "ip6": ("initial_positions", "all-middle-down", 0.6),
    "cs1": ("cell_size", "good", 0.2),
    "cs2": ("cell_size", "good", 0.3),
    "cs3": ("cell_size", "good", 0.4),
    "cs4": ("cell_size", "good", 0.5),
    "mg1": ("robots", "seven-spread", 0.2),
    "mg2": ("robots", "seven-spread", 0.4),
    "mg3": ("robots", "seven-spread", 0.6),
    "mb1": ("robots", "six-middle-down", 0.2),
    "mb2": ("robots", "six-middle-down", 0.4),
    "mb3": ("robots", "six-middle-down", 0.6),
}

# The report's published figures: (nb iter, avg, std[, gini]) per experiment.
REPORT_DIVISION = {
    "ip1": (70, 13.00, 0.00, None), "ip2": (6000, 13.00, 3.26, None), "ip3": (6000, 13.00, 5.35, None),
    "ip4": (6000, 13.00, 9.42, None), "ip5": (6000, 13.00, 8.29, None), "ip6": (9000, 13.00, 15.56, None),
    "cs1": (215, 192.0, 0.00, 0.0000), "cs2": (83, 57.67, 0.47, 0.0039), "cs3": (134, 28.33, 0.47, 0.0078),
    "cs4": (78, 21.33, 0.47, 0.0104),
    "mg1": (575, 43.71, 0.45, 0.0047), "mg2": (7000, 12.14, 1.7, 0.0571), "mg3": (2000, 5.571, 0.73, 0.0586),
    "mb1": (18000, 51.00, 46, 0.4913), "mb2": (18000, 14.17, 13, 0.4804), "mb3": (18000, 6.500, 5.8, 0.4744),
}  # fmt: skip

# Per robot: (heuristic, action-cost weight, overlapping %); None where the report has "-".
_ = None
REPORT_PATHS = {
    "ip1": [("Horizontal", 0.25, 25.0), ("Diagonal Right", 1.0, 36.8), ("Vertical", 0.25, 20.0)],
    "ip2": [("Diagonal Both", 0.1, 20.0), ("Horizontal", 0.1, 0.0), ("Null", 0.1, 0.0)],
    "ip3": [("Vertical", 0.25, 25.0), ("Diagonal Left", 0.75, 13.6), ("Vertical", 0.25, 0.0)],
    "ip4": [_, ("Diagonal Left", 0.75, 11.5), ("Horizontal", 0.25, 13.3)],
    "ip5": [("Vertical", 0.75, 0.0), ("Diagonal Right", 0.75, 25.8), ("Vertical", 0.25, 16.7)],
    "ip6": [("Vertical", 0.1, 0.0), ("Vertical", 0.1, 0.0), ("Manhattan", 0.75, 10.5)],
    "cs1": [("Diagonal Both", 0.75, 9.8), ("Horizontal Vertical", 0.5, 14.4), ("Manhattan", 0.75, 7.3)],
    "cs2": [("Null", 0.1, 11.1), ("Vertical", 0.25, 10.9), ("Vertical", 0.5, 5.0)],
    "cs3": [("Chebyshev", 0.75, 9.7), ("Diagonal Left", 0.5, 20.6), ("Vertical", 0.5, 10.0)],
    "cs4": [("Diagonal Both", 0.75, 8.7), ("Null", 0.1, 20.0), ("Manhattan", 0.1, 13.0)],
    "mg1": [("Diagonal Both", 0.5, 10.6), ("Chebyshev", 0.5, 6.5), ("Diagonal Left", 0.5, 14.0),
            ("Diagonal Left", 1.5, 8.7), ("Horizontal", 0.1, 6.5), ("Vertical", 1.0, 14.0), ("Chebyshev", 0.5, 4.4)],
    "mg2": [("Diagonal Left", 1.0, 0.0), ("Vertical", 0.5, 0.0), ("Vertical", 0.75, 7.7), ("Vertical", 1.0, 20.0),
            ("Chebyshev", 0.5, 0.0), ("Diagonal Both", 0.5, 15.4), ("Manhattan", 0.75, 0.0)],
    "mg3": [("Diagonal Right", 0.25, 16.7), ("Vertical", 0.1, 0.0), ("Vertical", 0.1, 0.0), ("Vertical", 0.5, 28.6),
            ("Horizontal", 0.25, 0.0), ("Vertical", 0.25, 28.6), ("Horizontal", 0.1, 0.0)],
    "mb1": [("Diagonal Both", 1.0, 5.9), ("Vertical", 0.75, 0.0), ("Vertical", 0.1, 0.0), ("Diagonal Left", 1.0, 17.1),
            ("Euclidean", 1.0, 9.4), ("Vertical", 0.25, 7.5)],
    "mb2": [("Vertical", 0.1, 0.0), ("Vertical", 0.1, 0.0), ("Vertical", 0.25, 0.0), ("Horizontal", 0.25, 11.8),
            ("Vertical", 1.5, 15.4), ("Diagonal Right", 1.0, 13.3)],
    "mb3": [_, ("Vertical", 0.1, 0.0), _, ("Vertical", 1.0, 20.0), ("Vertical", 0.5, 20.0), ("Vertical", 1.0, 20.0)],
}  # fmt: skip

# Tables 4.4 and 4.5: one robot, 0.2 m: (overlapping %, action cost).
REPORT_HEURISTICS = {
    "vertical": (11.85, 679.36), "horizontal": (12.86, 669.36), "chebyshev": (12.61, 693.80),
    "manhattan": (12.61, 861.52), "euclidean": (15.04, 775.28), "diagonal-right": (16.21, 803.83),
    "diagonal-left": (17.57, 844.75), "diagonal-both": (18.88, 844.29), "horizontal-vertical": (15.75, 675.52),
    "null": (19.95, 654.62),
}  # fmt: skip
REPORT_WEIGHTS = {0.1: (11.85, 679.36), 0.25: (11.85, 679.36), 0.5: (12.36, 781.96), 0.75: (19.10, 662.78),
                  1.0: (21.99, 688.88), 1.5: (21.19, 670.88)}  # fmt: skip


def load(results: Path, sweep: str) -> list[dict]:
    path = results / sweep / "results.jsonl"
    if not path.is_file():
        sys.exit(f"tables.py: error: {path} is missing; run `make -C experiments all` first")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def find(rows: list[dict], starts: str, cell: float) -> dict:
    for r in rows:
        if r["starts_label"] == starts and r["params"]["movemap"]["cell_size"] == cell:
            return r
    sys.exit(f"tables.py: error: no job with starts {starts} at {cell} m in the results")


def pretty(h: str) -> str:
    return h.replace("-", " ").title()


def num(v, digits=2) -> str:
    if v is None:
        return "-"
    if isinstance(v, int) or float(v).is_integer() and abs(v) >= 100:
        return f"{int(v)}"
    return f"{v:.{digits}f}"


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def division_table(exps: list[str], rows_of: dict, gini: bool) -> str:
    header = ["Experiment", "start set, cell", "nb iter: report", "covcli", "avg: report", "covcli",
              "std: report", "covcli"] + (["gini: report", "covcli"] if gini else []) + ["covcli cells per robot"]  # fmt: skip
    out = []
    for e in exps:
        r = rows_of[e]
        d = r.get("divide")
        rep = REPORT_DIVISION[e]
        if d is None:
            out.append([e, f"{r['starts_label']}, {EXPERIMENTS[e][2]} m", rep[0], "failed", num(rep[1]), "-",
                        num(rep[2]), "-"] + ([num(rep[3], 4), "-"] if gini else []) + [r["error"]])  # fmt: skip
            continue
        cells = "/".join(str(p["cells"]) for p in d["per_robot"])
        row = [e, f"{r['starts_label']}, {EXPERIMENTS[e][2]} m", rep[0], d["iterations"], num(rep[1]),
               num(d["average"]), num(rep[2]), num(d["std"])]  # fmt: skip
        if gini:
            row += [num(rep[3], 4), num(d["gini"], 4)]
        out.append(row + [cells])
    return table(header, out)


def report_way(p: dict) -> float:
    """Overlap as the report's published figures count it: revisits / (waypoints - 1) (they fit that
    exactly, e.g. ip1: 4/16, 7/19, 3/15; Table 4.4: 41/346), where covcli divides by all waypoints."""
    n = p["waypoints"]
    revisits = round(p["overlap"] * n)
    return 100.0 * revisits / (n - 1) if n > 1 else 0.0


TALLY: list[str] = []


def tally(name: str, pairs: list[tuple[float, float]]) -> None:
    """How many rows covcli's overlap is below, equal to, above the report's (to 0.1 %)."""
    lower = sum(round(o, 1) < round(r, 1) for o, r in pairs)
    equal = sum(round(o, 1) == round(r, 1) for o, r in pairs)
    TALLY.append(f"- {name}: covcli's overlap (counted the report's way) is lower in {lower}, equal in "
                 f"{equal} and higher in {len(pairs) - lower - equal} of {len(pairs)} robots")  # fmt: skip


def paths_table(exps: list[str], rows_of: dict, name: str) -> str:
    header = ["Experiment", "robot", "report: heuristic", "weight", "overlap %", "covcli: heuristic", "weight",
              "overlap %", "overlap %, report's count", "cells", "action cost"]  # fmt: skip
    out = []
    pairs = []
    for e in exps:
        r = rows_of[e]
        ours = (r.get("plan") or {}).get("per_robot", [])
        for i, rep in enumerate(REPORT_PATHS[e]):
            o = ours[i] if i < len(ours) else None
            rep_cells = ["-", "-", "-"] if rep is None else [rep[0], num(rep[1]), num(rep[2], 1)]
            our_cells = (["-"] * 6 if o is None else
                         [pretty(o["heuristic"]), num(o["weight"]), num(100 * o["overlap"], 1),
                          num(report_way(o), 1), o["cells"], num(o["action_cost"], 1)])  # fmt: skip
            out.append([e if i == 0 else "", i + 1, *rep_cells, *our_cells])
            if o is not None and rep is not None:
                pairs.append((report_way(o), rep[2]))
    tally(name, pairs)
    return table(header, out)


def team_summary(exps: list[str], rows_of: dict) -> str:
    header = ["Experiment", "overlap % (team)", "action cost (sum)", "makespan (waypoints)", "lower bound",
              "trajectory makespan s", "status"]  # fmt: skip
    out = []
    for e in exps:
        r = rows_of[e]
        p, t = r.get("plan"), r.get("trajectory")
        status = "done" if r["status"] == "done" else f"{r['failed_stage']} failed: {r['error']}"
        if p is None:
            out.append([e, "-", "-", "-", "-", "-", status])
            continue
        out.append([e, num(100 * p["overlap"], 1), num(p["action_cost"], 1), p["makespan_waypoints"],
                    num(p["lower_bound_waypoints"], 1), num(t["makespan"], 1) if t else "-", status])  # fmt: skip
    return table(header, out)


#: The experiments of the team table (issues 14 and 15): those whose start set and cell size the
#: team sweep runs.
TEAM = ["cs1", "cs2", "cs3", "cs4", "ip1", "mg1", "mg2", "mg3", "mb1", "mb2", "mb3"]


def team_table(rows: list[dict]) -> str:
    """Per experiment: overlap and trajectory makespan of the greedy and improved planners on the
    cell-balanced division, and of the improved planner on the time-balanced one, with its
    makespan against the robots' mean mission time and against the lower bound, and its waits."""

    def pick(starts, cell, planner, balance):
        for r in rows:
            p = r["params"]
            if (r["starts_label"], p["movemap"]["cell_size"], p["plan"]["planner"], p["divide"]["balance"]) == (
                    starts, cell, planner, balance):  # fmt: skip
                return r
        sys.exit(f"tables.py: error: no team job with {starts} at {cell} m, {planner}, {balance}")

    header = ["Experiment", "overlap % greedy", "overlap % improved", "makespan s greedy", "makespan s improved",
              "makespan s improved, time-balanced", "makespan / mean (cells -> time)", "makespan / lower bound",
              "waits (s), makespan cost"]  # fmt: skip
    out = []
    for e in TEAM:
        _, starts, cell = EXPERIMENTS[e]
        g, i, t = (
            pick(starts, cell, pl, b)
            for pl, b in (("greedy", "cells"), ("improved", "cells"), ("improved", "time"))
        )
        if any(r["status"] != "done" for r in (g, i, t)):
            bad = next(r for r in (g, i, t) if r["status"] != "done")
            out.append(
                [e, "-", "-", "-", "-", "-", "-", "-", f"{bad['failed_stage']} failed: {bad['error']}"]
            )
            continue
        gt, it, tt = (r["trajectory"] for r in (g, i, t))
        waits = sum(w["duration"] for w in tt.get("wait_list", []))
        out.append([e, num(100 * g["plan"]["overlap"], 1), num(100 * i["plan"]["overlap"], 1), num(gt["makespan"], 1),
                    num(it["makespan"], 1), num(tt["makespan"], 1),
                    f"{it['makespan'] / it['mean_mission_time']:.3f} -> {tt['makespan'] / tt['mean_mission_time']:.3f}",
                    num(tt["makespan_ratio"], 3), f"{tt['waits']} ({waits:.1f} s), +{tt['wait_cost_s']:.1f} s"])  # fmt: skip
    return table(header, out)


def single_robot_tables(heur_rows: list[dict], weight_rows: list[dict]) -> tuple[str, str]:
    def ours(r):
        p = r["plan"]["per_robot"][0]
        return num(100 * p["overlap"]), num(p["action_cost"]), num(report_way(p))

    out = []
    for r in heur_rows:
        h = r["params"]["plan"]["heuristics"][0]
        rep = REPORT_HEURISTICS[h]
        out.append([pretty(h), "(0.1)" if h == "null" else "0.1", num(rep[0]), ours(r)[0], ours(r)[2], num(rep[1]),
                    ours(r)[1]])  # fmt: skip
    head = ["Heuristic", "weight", "overlap %: report", "covcli", "covcli, report's count", "action cost: report",
            "covcli"]  # fmt: skip
    t44 = table(head, out)
    out = []
    for r in weight_rows:
        w = r["params"]["plan"]["weights"][0]
        rep = REPORT_WEIGHTS[w]
        out.append(["Vertical", num(w), num(rep[0]), ours(r)[0], ours(r)[2], num(rep[1]), ours(r)[1]])
    t45 = table(head, out)
    return t44, t45


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("-o", "--output", type=Path)
    ap.add_argument("--readme", type=Path, help="replace the part between the tables markers of this file")
    args = ap.parse_args(argv)
    sweeps = {s: load(args.results, s) for s in ("initial_positions", "cell_size", "robots")}
    rows_of = {e: find(sweeps[s], starts, cell) for e, (s, starts, cell) in EXPERIMENTS.items()}
    ip = [f"ip{i}" for i in range(1, 7)]
    cs = [f"cs{i}" for i in range(1, 5)]
    mr = ["mg1", "mg2", "mg3", "mb1", "mb2", "mb3"]
    t44, t45 = single_robot_tables(load(args.results, "heuristics"), load(args.results, "weights"))
    others = [
        r
        for r in sweeps["initial_positions"]
        if r["starts_label"] not in {v[1] for v in EXPERIMENTS.values()}
    ]
    other_lines = [
        f"- `{r['starts_label']}`: " + (f"std {num(r['divide']['std'])}, cells {'/'.join(str(p['cells']) for p in r['divide']['per_robot'])}"
                                        if r.get("divide") else f"{r['failed_stage']} failed: {r['error']}")
        for r in others
    ]  # fmt: skip
    parts = [
        "### Table 3.3: influence of the initial positions (3 robots, 0.6 m)", division_table(ip, rows_of, False),
        "Other three-robot start sets of the map at 0.6 m (not in the report's table):\n\n" + "\n".join(other_lines),
        "### Table 3.4: influence of the cell size (3 robots, `good`)", division_table(cs, rows_of, True),
        "### Table 3.5: influence of the number of robots", division_table(mr, rows_of, True),
        "### Table 4.1: paths, initial positions", paths_table(ip, rows_of, "Table 4.1"),
        "### Table 4.2: paths, cell size", paths_table(cs, rows_of, "Table 4.2"),
        "### Table 4.3: paths, number of robots", paths_table(mr, rows_of, "Table 4.3"),
        "### The team's paths per experiment (covcli only; the report gives no team figures)",
        team_summary(ip + cs + mr, rows_of),
        "### Table 4.4: influence of the heuristic (one robot at (-2.1, -1, 90 deg), 0.2 m)", t44,
        "### Table 4.5: influence of the action-cost weight (same robot, Vertical)", t45,
        "### Overlap per robot against the report's (Tables 4.1 to 4.3)", "\n".join(TALLY),
        "### Team missions: the improved planner and time-balanced divisions (issues 14 and 15; robots "
        "turn at 90 deg/s)", team_table(load(args.results, "team")),
    ]  # fmt: skip
    text = "\n\n".join(parts) + "\n"
    out = args.output or args.results / "tables.md"
    out.write_text(text)
    figures = args.results / "figures"
    figures.mkdir(exist_ok=True)
    for e, r in rows_of.items():
        for name in ("division.png", "plan.png"):
            src = args.results / EXPERIMENTS[e][0] / "jobs" / r["job"] / name
            if src.is_file():
                shutil.copyfile(src, figures / f"{e}-{name}")
    if args.readme:
        begin, end = "<!-- tables:begin -->", "<!-- tables:end -->"
        readme = args.readme.read_text()
        if begin not in readme or end not in readme:
            sys.exit(f"tables.py: error: {args.readme} has no {begin} ... {end} markers")
        head, rest = readme.split(begin, 1)
        readme = head + begin + "\n\n" + text + "\n" + end + rest.split(end, 1)[1]
        args.readme.write_text(readme)
    print(f"{out}: {len(rows_of)} experiments, Tables 3.3-3.5 and 4.1-4.5; figures in {figures}")


if __name__ == "__main__":
    main()
