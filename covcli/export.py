"""Artefacts in the forms other tools read (``covcli export``).

- ``setpoints``: a trajectory sampled every dt, the report's form (a version-1 trajectory artefact);
- ``csv``: a trajectory as ``t,x,y,yaw`` rows (yaw in radians, sampled every dt) or a plan's
  waypoints as ``x,y`` rows, with a leading ``robot`` column unless one robot is chosen;
- ``geojson``: a FeatureCollection in map coordinates (metres, the map's frame; GeoJSON readers
  that expect longitude and latitude must be told so): each robot's region as a (Multi)Polygon
  (division, plan), its path as a LineString (plan: waypoint centres; trajectory: knots) and its
  start as a Point, every feature with ``robot`` and ``kind`` properties.

Each function returns text; the CLI writes it atomically (or to standard output).
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np

from covcli import CovcliError

FORMATS = ("setpoints", "csv", "geojson")


def _robots(artefact, robot: int | None) -> list:
    if robot is None:
        return list(artefact.robots)
    if not 0 <= robot < len(artefact.robots):
        raise CovcliError(f"--robot {robot}: the {artefact.kind} has robots 0 to {len(artefact.robots) - 1}")
    return [artefact.robots[robot]]


def to_csv(artefact, dt: float | None = None, robot: int | None = None) -> str:
    """CSV text of a trajectory (``t,x,y,yaw``, every ``dt`` s, yaw in radians in (-pi, pi]) or of a
    plan's waypoints (``x,y``, cell centres in metres); a ``robot`` column first unless ``robot``
    picks one."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    lead = [] if robot is not None else ["robot"]
    if artefact.kind == "covcli.trajectory":
        from covcli.trajectory import sampled_robots

        _robots(artefact, robot)  # a clear error for a robot the trajectory has not
        step = float(artefact.params.get("dt", 0.02) if dt is None else dt)
        writer.writerow(lead + ["t", "x", "y", "yaw"])
        for r in sampled_robots(artefact, step, only=robot):
            yaw = np.radians(np.asarray(r.heading, dtype=float))
            head = [r.index] if robot is None else []
            for t, x, y, a in zip(r.t, r.x, r.y, np.round(yaw, 6).tolist()):
                writer.writerow(head + [repr(t), repr(x), repr(y), repr(a)])
    elif artefact.kind == "covcli.plan":
        from covcli.trajectory import waypoint_positions

        writer.writerow(lead + ["x", "y"])
        for r in _robots(artefact, robot):
            head = [r.index] if robot is None else []
            for x, y in np.round(waypoint_positions(artefact, r), 6).tolist():
                writer.writerow(head + [repr(x), repr(y)])
    else:
        raise CovcliError(f"CSV export needs a trajectory or a plan, not a {artefact.kind}")
    return out.getvalue()


def region_polygons(assignment, grid) -> dict[int, object]:
    """Robot index -> its region as a shapely (Multi)Polygon in map coordinates: the union of its
    cells, built from runs of cells along each row (so the union has few parts to merge)."""
    import shapely

    a = np.asarray(assignment)
    boxes: dict[int, list] = {}
    for iy in range(a.shape[0]):
        row = a[iy]
        edges = np.flatnonzero(np.diff(row)) + 1  # where a run of one value ends
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [len(row)]])
        for s, e in zip(starts.tolist(), ends.tolist()):
            if row[s] >= 0:
                boxes.setdefault(int(row[s]), []).append((s, iy, e, iy + 1))
    out = {}
    c = grid.cell_size
    for i, runs in sorted(boxes.items()):
        r = np.array(runs, dtype=float)
        polys = shapely.box(grid.xmin + r[:, 0] * c, grid.ymin + r[:, 1] * c, grid.xmin + r[:, 2] * c,
                            grid.ymin + r[:, 3] * c)  # fmt: skip
        out[i] = shapely.union_all(polys)
    return out


def _feature(geometry, **properties) -> dict:
    import shapely

    return {"type": "Feature", "properties": properties, "geometry": json.loads(shapely.to_geojson(geometry))}


def to_geojson(artefact) -> str:
    """GeoJSON text of a division, plan or trajectory (see the module docstring)."""
    import shapely

    features = []
    kind = artefact.kind
    if kind not in ("covcli.division", "covcli.plan", "covcli.trajectory"):
        raise CovcliError(f"GeoJSON export needs a division, plan or trajectory, not a {kind}")
    if kind in ("covcli.division", "covcli.plan"):
        cells = {
            r.index: getattr(r, "cells", None) or getattr(r, "region_cells", None) for r in artefact.robots
        }
        for i, region in region_polygons(artefact.assignment, artefact.grid).items():
            features.append(_feature(region, robot=i, kind="region", cells=cells.get(i)))
    if kind == "covcli.plan":
        from covcli.trajectory import waypoint_positions

        for r in artefact.robots:
            pts = waypoint_positions(artefact, r)
            line = shapely.linestrings(pts) if len(pts) > 1 else shapely.points(pts[0])
            features.append(_feature(line, robot=r.index, kind="path", waypoints=len(pts)))
    if kind == "covcli.trajectory":
        for r, k in zip(artefact.robots, artefact.robot_knots()):
            pts = k[:, 1:3]
            keep = np.concatenate([[True], np.any(np.diff(pts, axis=0) != 0, axis=1)])  # no zero-length steps
            pts = pts[keep]
            line = shapely.linestrings(pts) if len(pts) > 1 else shapely.points(pts[0])
            features.append(_feature(line, robot=r.index, kind="path", mission_time=r.mission_time))
    starts = (
        [(r.index, r.pose) for r in artefact.robots]
        if kind != "covcli.trajectory"
        else [(r.index, (r.x[0], r.y[0], r.heading[0])) for r in artefact.robots]
    )
    for i, (x, y, heading) in starts:
        wrapped = (float(heading) + 180.0) % 360.0 - 180.0
        features.append(_feature(shapely.Point(x, y), robot=i, kind="start", heading_deg=round(wrapped, 6)))
    for f in features:
        f["properties"] = {k: v for k, v in f["properties"].items() if v is not None}
    collection = {
        "type": "FeatureCollection",
        "name": artefact.map.name,
        "covcli": {
            "kind": kind,
            "version": artefact.version,
            "frame": "map (metres)",
            "bounds": list(artefact.map.bounds),
        },  # fmt: skip
        "features": features,
    }
    return json.dumps(collection, separators=(",", ":"), allow_nan=False) + "\n"


def export(artefact, fmt: str, dt: float | None = None, robot: int | None = None) -> str:
    """Text of ``artefact`` in format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt not in FORMATS:
        raise CovcliError(f"unknown export format {fmt!r} (known: {', '.join(FORMATS)})")
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise CovcliError(f"--dt must be a positive number of seconds, got {dt:g}")
    if fmt == "csv":
        return to_csv(artefact, dt, robot)
    if robot is not None:
        raise CovcliError(f"--robot applies to CSV export, not {fmt}")
    if fmt == "geojson":
        return to_geojson(artefact)
    if artefact.kind != "covcli.trajectory":
        raise CovcliError(f"setpoints are made from a trajectory, not a {artefact.kind}")
    from covcli.artefacts import to_text
    from covcli.trajectory import setpoints

    return to_text(setpoints(artefact, dt))
