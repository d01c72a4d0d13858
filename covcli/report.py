"""Metrics of any artefact as plain data and as a text table (``covcli report``).

Batch scripts read these instead of parsing the artefacts: ``covcli report plan.json --json``.
"""

from __future__ import annotations

from covcli.artefacts import DivisionV1, Envelope, MovemapV1, PlanV1


def _sizes(t) -> dict:
    """Knots (trajectory version 2) or setpoints (version 1) of a trajectory or one of its robots."""
    robots = getattr(t, "robots", [t])
    name = "setpoints" if hasattr(robots[0], "setpoints") else "knots"
    return {name: sum(getattr(r, name) for r in robots)}


def metrics_of(artefact: Envelope, with_candidates: bool = False) -> dict:
    """The metrics an artefact carries, as JSON-ready data with a ``kind`` key."""
    out: dict = {"kind": artefact.kind, "version": artefact.version}
    if isinstance(artefact, MovemapV1):
        g = artefact.grid
        out.update(artefact.counts.model_dump())
        out.update({"nx": g.nx, "ny": g.ny, "cell_size": g.cell_size, "robot_radius": artefact.robot_radius})
    elif isinstance(artefact, DivisionV1):
        m = artefact.metrics
        out.update({k: v for k, v in m.model_dump().items() if k not in ("ending", "bound", "steps")})
        out["bound"] = m.bound.cell_difference if m.bound is not None else None
        out["bound_reasons"] = "; ".join(m.bound.reasons) if m.bound is not None else ""
        out["steps"] = ", ".join(f"{s.name} ({s.start})" for s in m.steps) if m.steps else ""
        out["ending_row"] = m.ending.row
        out["ending"] = m.ending.description
        out["robots"] = len(artefact.robots)
        out["per_robot"] = [{"robot": r.index, "cells": r.cells, "target": r.target} for r in artefact.robots]
        tb = artefact.time_balance
        if tb is not None:  # covcli.team: the cell-balanced division's times beside the kept one's
            first = tb.rounds[0]
            out.update({"balance": "time", "cell_balanced_makespan_s": first.makespan,
                        "cell_balanced_mean_s": first.mean, "makespan_s": tb.makespan, "mean_s": tb.mean,
                        "makespan_per_mean": round(tb.makespan / tb.mean, 6) if tb.mean else None,
                        "rounds": len(tb.rounds), "handovers": tb.handovers})  # fmt: skip
            for row, t, t_first in zip(out["per_robot"], tb.mission_times, first.mission_times):
                row.update(cell_balanced_cells=first.cells[row["robot"]], cell_balanced_time_s=t_first,
                           mission_time_s=t)  # fmt: skip
    elif artefact.kind == "covcli.trajectory":
        out.update({"robots": len(artefact.robots), "makespan": artefact.makespan,
                    "lower_bound_s": artefact.lower_bound_s, "makespan_ratio": artefact.makespan_ratio,
                    "mean_mission_time": round(sum(r.mission_time for r in artefact.robots) / len(artefact.robots), 6),
                    "min_robot_distance": artefact.min_robot_distance,
                    **_sizes(artefact),
                    "waits": len(artefact.waits),
                    "wait_cost_s": round(artefact.makespan - (artefact.makespan_without_waits or artefact.makespan), 6)})  # fmt: skip
        waited = {}
        for w in artefact.waits:
            waited[w.robot] = waited.get(w.robot, 0.0) + w.duration
        out["per_robot"] = [{"robot": r.index, "mission_time": r.mission_time, **_sizes(r),
                             "waiting_s": round(waited.get(r.index, 0.0), 6)}
                            for r in artefact.robots]  # fmt: skip
        if artefact.waits:
            out["wait_list"] = [w.model_dump() for w in artefact.waits]
    elif isinstance(artefact, PlanV1):
        out["planner"] = artefact.planner
        out.update(artefact.team.model_dump())
        bound = max(artefact.team.bound_any_division_m, artefact.team.bound_this_division_m)
        out["makespan_m_ratio"] = round(artefact.team.makespan_m / bound, 6) if bound > 0 else None
        # share of the region cells the paths cover, beside every ratio (makespan_ratio counts all
        # cells in its bound, makespan_m_ratio only the covered ones)
        cells = sum(r.region_cells for r in artefact.robots)
        out["coverage"] = round(1.0 - artefact.team.uncovered_cells / cells, 6) if cells else None
        out["per_robot"] = [
            {"robot": r.index, "heuristic": r.heuristic, "weight": r.weight, "cells": r.region_cells,
             "uncovered": len(r.uncovered), **r.metrics.model_dump(), **_improvement(r)}
            for r in artefact.robots
        ]  # fmt: skip
        if with_candidates:
            out["candidates"] = [
                {"robot": r.index, **c.model_dump()} for r in artefact.robots for c in r.candidates
            ]
    return out


def _improvement(robot) -> dict:
    """The improved planner's columns: the robot's mission time for greedy's path and for the kept
    one (seconds, at the plan's speed and turn rate), whether the improvement was kept, and what
    its order started from (a greedy candidate, or a sweep of the region by rows or columns)."""
    imp = robot.improvement
    if imp is None:
        return {}
    return {"greedy_time_s": round(imp.mission_time_before, 3), "time_s": round(imp.mission_time_after, 3),
            "improved": imp.kept, "from": imp.construction}  # fmt: skip


def _format(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1000 else f"{value:.1f}"
    return str(value)


def _table(rows: list[dict]) -> str:
    keys = list(rows[0])
    cells = [[_format(r[k]) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = ["  ".join(k.rjust(w) for k, w in zip(keys, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def render_table(data: dict) -> str:
    """Scalars as ``name: value`` lines, lists of rows as aligned tables."""
    lines = []
    tables = []
    for key, value in data.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):
            tables.append((key, value))
        else:
            lines.append(f"{key}: {_format(value)}")
    for key, rows in tables:
        lines.append("")
        lines.append(f"{key}:")
        lines.append(_table(rows))
    return "\n".join(lines)
