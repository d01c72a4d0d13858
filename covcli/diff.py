"""Semantic comparison of two artefacts of one kind (``covcli diff``)."""

from __future__ import annotations

import numpy as np

from covcli.artefacts import DivisionV1, Envelope, MovemapV1, PlanV1, content_hash
from covcli.report import metrics_of


def _metric_deltas(a: Envelope, b: Envelope) -> dict:
    ma, mb = metrics_of(a), metrics_of(b)
    out = {}
    for key in sorted(set(ma) | set(mb)):
        va, vb = ma.get(key), mb.get(key)
        if isinstance(va, list) or isinstance(vb, list) or va == vb:
            continue
        delta = (
            vb - va
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool)
            else None
        )
        out[key] = {"a": va, "b": vb, **({"delta": delta} if delta is not None else {})}
    return out


def _grid_changes(name: str, ga, gb) -> int | None:
    a, b = np.array(ga), np.array(gb)
    if a.shape != b.shape:
        return None
    return int(np.count_nonzero(a != b))


def _same_motion(samples: np.ndarray, knots: np.ndarray, tol: float = 1e-5) -> bool:
    """Whether a version-1 robot's setpoints are samples of a version-2 robot's knots: the same
    arrival, and every setpoint on the knots' interpolation (within ``tol`` m and 1e-3 degrees)."""
    from covcli.trajectory import sample

    if samples[-1, 0] < knots[-1, 0] - tol:  # the setpoints end before the knots' motion does
        return False
    at = sample(knots, samples[:, 0])
    turned = (at[:, 2] - samples[:, 3] + 180.0) % 360.0 - 180.0
    return bool(np.abs(at[:, :2] - samples[:, 1:3]).max() <= tol and np.abs(turned).max() <= 1e-3)


def diff_artefacts(a: Envelope, b: Envelope) -> tuple[list[str], dict]:
    """(human-readable lines, JSON-ready data with a ``differs`` flag)."""
    data: dict = {"kind": a.kind, "differs": content_hash(a) != content_hash(b)}
    lines: list[str] = []
    if not data["differs"]:
        return lines, data
    if a.params != b.params:
        changed = sorted(k for k in set(a.params) | set(b.params) if a.params.get(k) != b.params.get(k))
        data["params"] = {k: {"a": a.params.get(k), "b": b.params.get(k)} for k in changed}
        lines += [f"param {k}: {a.params.get(k)!r} -> {b.params.get(k)!r}" for k in changed]
    grids = []
    if isinstance(a, MovemapV1):
        grids = [("free", a.free, b.free), ("moves", a.moves, b.moves)]
    elif isinstance(a, DivisionV1):
        grids = [("assignment", a.assignment, b.assignment)]
    elif isinstance(a, PlanV1):
        grids = [("assignment", a.assignment, b.assignment)]
        changed = [ra.index for ra, rb in zip(a.robots, b.robots) if ra.waypoints != rb.waypoints]
        if len(a.robots) != len(b.robots):
            lines.append(f"robots: {len(a.robots)} -> {len(b.robots)}")
        if changed:
            data["paths_changed"] = changed
            lines.append(f"paths changed: robots {', '.join(map(str, changed))}")
    elif a.kind == "covcli.trajectory":
        if a.version != b.version:
            lines.append(f"version: {a.version} -> {b.version} (setpoints and knots: compared as motions)")
        pairs = list(zip(a.robot_knots(), b.robot_knots()))
        if a.version == 2 and b.version == 1:
            pairs = [(kb, ka) for ka, kb in pairs]
        changed = [
            ra.index
            for ra, rb, (k1, k2) in zip(a.robots, b.robots, pairs)
            if ((ra.x, ra.y, ra.t, ra.heading) != (rb.x, rb.y, rb.t, rb.heading) if a.version == b.version
                else not _same_motion(k1, k2))
        ]  # fmt: skip
        if changed:
            data["trajectories_changed"] = changed
            lines.append(f"trajectories changed: robots {', '.join(map(str, changed))}")
    for name, ga, gb in grids:
        n = _grid_changes(name, ga, gb)
        if n is None:
            data[f"{name}_cells_changed"] = "grid size differs"
            lines.append(f"{name}: grid size differs")
        elif n:
            data[f"{name}_cells_changed"] = n
            lines.append(f"{name}: {n} cell{'s' if n != 1 else ''} changed")
    deltas = _metric_deltas(a, b)
    if deltas:
        data["metrics"] = deltas
        for key, d in deltas.items():
            lines.append(f"{key}: {d['a']} -> {d['b']}" + (f" ({d['delta']:+g})" if "delta" in d else ""))
    if not lines:
        lines.append("the files differ in fields that carry no metric (e.g. producer, inputs)")
    return lines, data
