"""Stage 4: timed reference trajectories (report section 5.1.1).

Each robot follows its waypoints (cell centres) at a constant ``speed`` along straight segments,
the heading along the segment. The artefact (version 2) stores each robot's motion as knots
``(t, x, y, heading)`` between which it is linear in time: a straight run is two knots however
long, so the file grows with turns and waits, not with mission seconds. The report's setpoints,
one every ``dt`` seconds (equally spaced, ``speed * dt`` apart on a straight segment), are that
interpolation sampled (:func:`sample`, :func:`setpoints`; ``covcli export --format setpoints``).

A differential-drive robot turns in place at corners: with ``max_turn_rate`` (degrees per second)
the turn takes ``|turn| / max_turn_rate`` seconds, during which the robot stands still and the
heading changes linearly the short way round (the first turn is from the start pose's heading).
Without it the heading jumps at corners (two knots at one instant).

A robot that has finished stays at its last waypoint. Two robots closer than two robot radii
(plus ``clearance``) at the same instant would touch (touching exactly, as two robots of one cell's
width in neighbouring cells do, is allowed): :mod:`covcli.trajectory.collisions` tests the
continuous motions exactly and resolves conflicts by waits (a robot holds its pose and heading at
a knot until the way is clear); the artefact lists every wait and what it cost the makespan. The
stage fails, naming the robots, the time and the place, only when no order of priorities works.
"""

from __future__ import annotations

import math

import numpy as np

from covcli import CovcliError
from covcli.artefacts import (
    PRODUCER,
    PlanV1,
    RobotKnots,
    RobotTrajectory,
    TrajectoryDetour,
    TrajectoryV1,
    TrajectoryV2,
    TrajectoryWait,
    content_hash,
)
from covcli.trajectory import collisions

#: Bumped whenever the trajectory of the same inputs changes (part of the `run` cache key).
STAGE_VERSION = 3  # 3: knots (artefact version 2); 2: exact closest approach, waits, lower bound
#: Decimal places kept in the artefact: micrometres, microseconds, 1e-4 degrees (1e-6 for the
#: unwrapped headings of knots, which setpoints are interpolated from).
_ROUND_XY, _ROUND_T, _ROUND_DEG, _ROUND_KNOT_DEG = 6, 6, 4, 6
#: Most setpoints :func:`setpoints` makes (about 1.6 GB of floats before JSON).
MAX_SETPOINTS = 20_000_000


def waypoint_positions(plan: PlanV1, robot) -> np.ndarray:
    """Metric centres (n, 2) of a robot's waypoints."""
    return _centres(plan, robot.waypoints)


def _centres(plan: PlanV1, waypoints) -> np.ndarray:
    g = plan.grid
    step = g.cell_size / plan.subdivision
    cells = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    return np.stack([g.xmin + (cells[:, 0] + 0.5) * step, g.ymin + (cells[:, 1] + 0.5) * step], axis=1)


def _detour(plan: PlanV1, cells: dict, exc, clear, made_way: set):
    """A change of one robot's path for a conflict that waits cannot resolve, or None:
    (robot, index in its cells after which to insert, cells to insert, kind).

    - ``corner``: a diagonal step of one of the two robots at the conflict (the one with the right
      of way first) driven as two straight ones, through a corner cell of the robot's own region
      with both straight moves clear of obstacles, the corner further from the other robot;
    - ``make-way``: a robot still standing at its start first steps to a neighbouring cell of its
      own region and back (once per robot), so that a robot that must pass its start can. Robots
      side by side at a dock whose first steps are diagonals past each other's starts need it.
    """
    c = exc.conflict
    sub = plan.subdivision
    a = np.array(plan.assignment)
    pairs = ((c.other, exc.other_knots, exc.robot_knots), (c.robot, exc.robot_knots, exc.other_knots))
    for who, mine, theirs in pairs:
        path = cells[who]
        points = _centres(plan, path)
        along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
        driven = collisions.progress_at(mine, c.time)
        here = collisions.positions(theirs, np.array([c.time]))[0]
        tol = plan.grid.cell_size / sub
        near = [i for i in range(len(path) - 1) if along[i] - tol <= driven <= along[i + 1] + tol]
        for i in sorted(near, key=lambda i: abs(0.5 * (along[i] + along[i + 1]) - driven)):
            (ax, ay), (bx, by) = path[i], path[i + 1]
            if ax == bx or ay == by:
                continue
            options = []
            for corner in ((bx, ay), (ax, by)):
                if a[corner[1] // sub, corner[0] // sub] != who:
                    continue
                p = _centres(plan, [path[i], corner, path[i + 1]])
                if clear(p[:-1], p[1:]).all():
                    options.append((float(np.hypot(*(p[1] - here))), corner))
            if options:
                return who, i, [max(options)[1]], "corner"
    for who, mine, theirs in pairs:
        if who in made_way or collisions.progress_at(mine, c.time) > 1e-9:
            continue
        start = cells[who][0]
        # where the other robot is while this one stands in its way
        window = np.linspace(max(c.time - 2.0, 0.0), c.time + 2.0, 21)
        there = collisions.positions(theirs, window)
        options = []
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (start[0] + dx, start[1] + dy)
            if not (0 <= n[0] < a.shape[1] * sub and 0 <= n[1] < a.shape[0] * sub):
                continue
            if a[n[1] // sub, n[0] // sub] != who:
                continue
            p = _centres(plan, [start, n])
            if clear(p[:-1], p[1:]).all():
                options.append((float(np.min(np.hypot(*(there - p[1]).T))), n))
        if options:
            made_way.add(who)
            return who, 0, [max(options)[1], start], "make-way"
    return None


ARC_CHORDS = 32  # an arc is driven as this many chords: within 0.05 % of the radius of the true arc


def smooth_corners(points: np.ndarray, radius: float, safe, max_rate_deg: float | None, speed: float):
    """Replace corners by circular arcs of ``radius`` tangent to both segments, where they fit.

    An arc fits when its tangent points lie within the inner half of both segments (so arcs never
    overlap), the turn is not a reversal, ``safe(arc_points)`` holds (the caller checks obstacle
    clearance and the robot's region), and, with a turn-rate limit, ``speed / radius`` does not
    exceed it. Returns (new points, per point True where no turn in place is needed, arcs, sharp).
    """
    if len(points) < 3:
        return points, np.zeros(len(points), bool), 0, 0
    out = [points[0]]
    rolling = [False]
    done = sharp = 0
    for i in range(1, len(points) - 1):
        p0, p1, p2 = points[i - 1], points[i], points[i + 1]
        u_in, u_out = p1 - p0, p2 - p1
        l_in, l_out = float(np.hypot(*u_in)), float(np.hypot(*u_out))
        u_in, u_out = u_in / l_in, u_out / l_out
        cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
        turn = math.atan2(cross, float(np.dot(u_in, u_out)))  # signed deflection
        if abs(turn) < 1e-9:
            out.append(p1)
            rolling.append(True)
            continue
        d = radius * math.tan(abs(turn) / 2)
        fits = abs(turn) < math.radians(170) and d <= l_in / 2 + 1e-12 and d <= l_out / 2 + 1e-12
        if fits and max_rate_deg is not None:
            fits = math.degrees(speed / radius) <= max_rate_deg + 1e-9
        arc = None
        if fits:
            q_in = p1 - d * u_in
            normal = np.array([-u_in[1], u_in[0]]) * (1.0 if turn > 0 else -1.0)
            centre = q_in + radius * normal
            start = math.atan2(q_in[1] - centre[1], q_in[0] - centre[0])
            angles = start + np.linspace(0.0, turn, ARC_CHORDS + 1)
            arc = np.stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)], axis=1)
            if not safe(np.vstack([p0, arc, p2])):
                arc = None
        if arc is None:
            out.append(p1)
            rolling.append(False)
            sharp += 1
        else:
            out.extend(arc)
            rolling.extend([True] * len(arc))
            done += 1
    out.append(points[-1])
    rolling.append(False)
    # two arcs that meet at a segment's midpoint share a point: drop the repeat (a zero-length
    # segment has no direction)
    pts, roll = [out[0]], [rolling[0]]
    for p, r in zip(out[1:], rolling[1:]):
        if np.hypot(*(np.asarray(p) - pts[-1])) > 1e-12:
            pts.append(p)
            roll.append(r)
        else:
            roll[-1] = roll[-1] and r
    return np.array(pts), np.array(roll), done, sharp


def _knots(points: np.ndarray, start_heading: float, speed: float, turn_rate: float | None, rolling=None):
    """Piecewise-linear knots (t, x, y, heading_unwrapped_deg) of one robot's motion. At points
    marked ``rolling`` (on an arc) the heading changes without stopping."""
    headings = []
    if len(points) > 1:
        seg = np.diff(points, axis=0)
        headings = np.degrees(np.arctan2(seg[:, 1], seg[:, 0])).tolist()
        lengths = np.hypot(seg[:, 0], seg[:, 1])
    t = 0.0
    h = float(start_heading)
    knots = [(t, points[0, 0], points[0, 1], h)]
    for i, direction in enumerate(headings):
        # turn in place towards the segment, the short way round
        turn = (direction - h + 180.0) % 360.0 - 180.0
        if rolling is not None and rolling[i]:
            # on an arc: the heading turns while the robot drives this chord (at speed / radius)
            h += turn
        elif turn_rate is not None and abs(turn) > 1e-12:
            t += abs(turn) / turn_rate
            h += turn
            knots.append((t, points[i, 0], points[i, 1], h))
        else:
            h += turn
            knots.append((t, points[i, 0], points[i, 1], h))  # an instantaneous change of heading
        t += lengths[i] / speed
        knots.append((t, points[i + 1, 0], points[i + 1, 1], h))
    return np.array(knots, dtype=float)


def sample(knots: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(len(times), 3) positions and headings (deg, unwrapped) at the given times; after the last
    knot the robot stays where it ended. Where two knots share a time (an instantaneous turn) the
    later one applies from that instant on."""
    kt = knots[:, 0]
    out = np.empty((times.size, 3))
    # index of the last knot at or before t; interpolate towards the next one
    idx = np.clip(np.searchsorted(kt, times, side="right") - 1, 0, len(kt) - 1)
    nxt = np.minimum(idx + 1, len(kt) - 1)
    span = kt[nxt] - kt[idx]
    frac = np.where(span > 0, (times - kt[idx]) / np.where(span > 0, span, 1.0), 0.0)
    frac = np.clip(frac, 0.0, 1.0)
    for c in range(3):
        a, b = knots[idx, c + 1], knots[nxt, c + 1]
        out[:, c] = a + frac * (b - a)
    return out


#: A mission longer than this (s) gets a warning: most likely the map's scale is not what was meant.
LONG_MISSION_S = 24 * 3600.0


def long_mission_warning(traj) -> str | None:
    """A warning for a mission of more than a day, or None."""
    if traj.makespan <= LONG_MISSION_S:
        return None
    speed = traj.params.get("speed")
    hint = (
        " (a Moving AI map: give --map-scale, metres per character)" if traj.map.format == "movingai" else ""
    )
    return (
        f"the mission takes {traj.makespan / 3600:,.0f} h at {speed:g} m/s: check the map's scale and the "
        f"speed{hint}"
    )


def compress_knots(knots: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The knots without those that interpolation does not need: repeats, middle knots of several
    at one instant, and knots on the straight line (in t, x, y, heading) between their neighbours.

    A knot on the line between its neighbours means the motion has the same velocity on both
    sides, so every knot of a run of such knots can go at once: the interpolation of what is left
    equals the original at every time (within ``tol``, far below the artefact's rounding)."""
    k = np.asarray(knots, dtype=float)
    if len(k) < 3:
        return k
    # repeats: the same instant and the same pose
    same = np.all(np.abs(np.diff(k, axis=0)) <= tol, axis=1)
    k = k[np.concatenate([[True], ~same])]
    if len(k) < 3:
        return k
    t = k[:, 0]
    prev, mid, nxt = k[:-2], k[1:-1], k[2:]
    keep = np.ones(len(k), dtype=bool)
    # of several knots at one instant only the first (reached from before) and last (left from) count
    keep[1:-1] &= ~((t[:-2] == t[1:-1]) & (t[1:-1] == t[2:]))
    span = nxt[:, 0] - prev[:, 0]
    inner = (prev[:, 0] < mid[:, 0]) & (mid[:, 0] < nxt[:, 0])
    f = np.where(inner, (mid[:, 0] - prev[:, 0]) / np.where(span > 0, span, 1.0), 0.0)
    line = prev[:, 1:] + f[:, None] * (nxt[:, 1:] - prev[:, 1:])
    keep[1:-1] &= ~(inner & np.all(np.abs(line - mid[:, 1:]) <= tol, axis=1))
    return k[keep]


def sampled_robots(traj, dt: float, only: int | None = None) -> list[RobotTrajectory]:
    """Every robot's pose every ``dt`` seconds until it arrives (see :func:`setpoints`); ``only``:
    that robot alone (by position in the trajectory's list), so that the cap counts its own."""
    if not (math.isfinite(dt) and dt >= 1e-6):
        raise CovcliError(f"dt must be a number of seconds >= 1e-06, got {dt:g}")
    chosen = list(zip(traj.robots, traj.robot_knots()))
    if only is not None:
        chosen = [chosen[only]]
    total = sum(int(math.ceil(float(k[-1, 0]) / dt - 1e-9)) + 1 for _, k in chosen)
    if total > MAX_SETPOINTS:
        raise CovcliError(f"{total:,} setpoints of {dt:g} s: choose a larger --dt")
    robots = []
    for r, k in chosen:
        n = int(math.ceil(r.mission_time / dt - 1e-9)) + 1  # this robot's own setpoints, up to its arrival
        times = np.arange(n) * dt
        track = sample(k, times)
        robots.append(
            RobotTrajectory(
                index=r.index,
                mission_time=r.mission_time,
                setpoints=n,
                corners_smoothed=r.corners_smoothed,
                corners_sharp=r.corners_sharp,
                t=np.round(times, _ROUND_T).tolist(),
                x=np.round(track[:, 0], _ROUND_XY).tolist(),
                y=np.round(track[:, 1], _ROUND_XY).tolist(),
                heading=np.round(_wrap(track[:, 2]), _ROUND_DEG).tolist(),
            )
        )
    return robots


def setpoints(traj, dt: float | None = None) -> TrajectoryV1:
    """The report's sampled form of a trajectory: every robot's pose every ``dt`` seconds (the
    trajectory's own ``dt`` by default) until it arrives, as a version-1 artefact. Exact: each
    setpoint is the knots' interpolation at k * dt (:func:`sample`)."""
    dt = float(traj.params.get("dt", 0.02) if dt is None else dt)
    robots = sampled_robots(traj, dt)
    fields = traj.model_dump(exclude={"kind", "version", "producer", "inputs", "params", "robots"})
    return TrajectoryV1(
        producer=PRODUCER,
        inputs={"trajectory": content_hash(traj)},
        params={**traj.params, "dt": dt},
        robots=robots,
        **fields,
    )


def _wrap(deg: np.ndarray) -> np.ndarray:
    """Angles in (-180, 180]."""
    w = (deg + 180.0) % 360.0 - 180.0
    return np.where(w == -180.0, 180.0, w)


def _segment_checker(plan: PlanV1):
    from covcli.maps import map_model_from_artefact
    from covcli.movemap import SegmentChecker

    # STC's sub-cells may touch obstacles (covcli.plan.stc.subcell_movemap): its steps are checked so
    return SegmentChecker(map_model_from_artefact(plan), plan.robot_radius, touching=plan.planner == "stc")


def check_steps(plan: PlanV1, clear=None) -> None:
    """Refuse a plan with a step that is not a legal move: each step between waypoint centres must
    pass the movement map's own test (clear of every obstacle by the robot radius). Loading checked
    that steps join neighbouring cells of the robot's region; this adds the walls between them."""
    clear = clear or _segment_checker(plan)
    for r in plan.robots:
        points = waypoint_positions(plan, r)
        if len(points) < 2:
            continue
        ok = clear(points[:-1], points[1:])
        if not ok.all():
            k = int(np.argmin(ok))
            a, b = r.waypoints[k], r.waypoints[k + 1]
            raise CovcliError(
                f"plan robot {r.index}: the step from waypoint {k} {list(a)} to {list(b)} runs into an "
                "obstacle (not a legal move): the plan is damaged or not made for this map"
            )


def _safety_checks(plan: PlanV1, clear):
    """safe(robot) -> safe(points): every point in one of the robot's cells, every chord clear of
    obstacles. The obstacle index is built once for the whole plan."""
    g = plan.grid
    a = np.array(plan.assignment)

    def for_robot(robot):
        def safe(pts: np.ndarray) -> bool:
            ix = np.floor((pts[:, 0] - g.xmin) / g.cell_size).astype(int)
            iy = np.floor((pts[:, 1] - g.ymin) / g.cell_size).astype(int)
            inside = (ix >= 0) & (ix < g.nx) & (iy >= 0) & (iy < g.ny)
            if not inside.all() or not (a[iy, ix] == robot.index).all():
                return False
            return bool(clear(pts[:-1], pts[1:]).all())

        return safe

    return for_robot


def check_params(
    speed: float, dt: float, max_turn_rate: float | None, smooth: float | None, clearance: float = 0.0
) -> None:
    """Refuse speeds, steps, turn rates and radii that are not positive finite numbers."""
    if not (math.isfinite(clearance) and clearance >= 0):
        raise CovcliError(f"clearance must be a number of metres >= 0, got {clearance:g}")
    for name, value in (("speed", speed), ("dt", dt)):
        if not (math.isfinite(value) and value > 0):
            raise CovcliError(f"{name} must be a positive number, got {value:g}")
    if dt < 1e-6:  # times are kept to the microsecond: a shorter step would repeat a time
        raise CovcliError(f"dt must be at least 1e-06 s (times are kept to the microsecond), got {dt:g}")
    if max_turn_rate is not None and not (math.isfinite(max_turn_rate) and max_turn_rate > 0):
        raise CovcliError(
            f"max turn rate must be a positive number (degrees per second), got {max_turn_rate:g}"
        )
    if smooth is not None and not (math.isfinite(smooth) and smooth > 0):
        raise CovcliError(f"smoothing radius must be a positive number (metres), got {smooth:g}")


def trajectory(
    plan: PlanV1,
    speed: float = 0.1,
    dt: float = 0.02,
    max_turn_rate: float | None = None,
    smooth: float | None = None,
    clearance: float = 0.0,
) -> TrajectoryV2:
    """The timed path of every robot of a plan as knots (see the module docstring).

    ``smooth`` rounds corners with arcs of that radius (metres) where :func:`smooth_corners` finds
    them safe: every point of the arc inside the robot's own region, and the arc clear of every
    obstacle by the robot radius (the movement map's own test, covcli.movemap.segments_clear).
    ``clearance`` (metres) is kept between robots beyond touching. Robots that would come closer
    wait for each other (:mod:`covcli.trajectory.collisions`); where no waits can help (two robots
    that start side by side and each leave diagonally past the other's start), a diagonal step is
    driven as two straight ones through a corner cell of the robot's own region (a detour), and
    waits are sought again; where that cannot be, a robot still at its start steps aside and back
    (robots side by side at a dock whose first steps are diagonals past each other's starts).
    """
    check_params(speed, dt, max_turn_rate, smooth, clearance)
    clear = _segment_checker(plan)
    check_steps(plan, clear)
    safety = _safety_checks(plan, clear) if smooth is not None else None
    cells = {r.index: [tuple(c) for c in r.waypoints] for r in plan.robots}
    origin = {r.index: list(range(len(r.waypoints))) for r in plan.robots}  # plan index of each cell

    def motion(r):
        points = _centres(plan, cells[r.index])
        rolling, done, sharp = None, 0, 0
        if smooth is not None:
            points, rolling, done, sharp = smooth_corners(points, smooth, safety(r), max_turn_rate, speed)
        return _knots(points, r.pose[2], speed, max_turn_rate, rolling), (done, sharp)

    knots, corners = (list(v) for v in zip(*(motion(r) for r in plan.robots)))
    planned_makespan = max(float(k[-1, 0]) for k in knots)
    limit = 2.0 * plan.robot_radius + clearance
    waits, order, detours, made_way = [], None, [], set()
    if len(knots) > 1:
        for _attempt in range(4 * len(knots) + 4):
            try:
                knots, waits, order = collisions.resolve(knots, limit, quantum=dt)
                break
            except collisions.Unresolved as exc:
                c = exc.conflict
                found = _detour(plan, cells, exc, clear, made_way)
                if found is None:
                    raise CovcliError(
                        f"robots {c.robot} and {c.other} come within {c.distance:.3f} m of each other at "
                        f"t = {c.time:.2f} s near ({c.x:.2f}, {c.y:.2f}), less than {limit:.3f} m (two robot radii"
                        + (f" + clearance {clearance:g} m" if clearance else "")
                        + "), and no waits resolve it (try another division or planner)"
                    ) from None
                who, after, inserted, kind = found
                cells[who][after + 1 : after + 1] = inserted
                origin[who][after + 1 : after + 1] = [origin[who][after]] * len(inserted)
                detours.append(TrajectoryDetour(
                    robot=who, kind=kind, after_waypoint=origin[who][after], via=inserted[0],
                    reason=f"robots {c.robot} and {c.other} would come within {c.distance:.3f} m at "
                           f"t = {c.time:.2f} s and no waits resolve it",
                ))  # fmt: skip
                knots[who], corners[who] = motion(plan.robots[who])
        else:
            raise CovcliError(f"robots would collide and {len(detours)} detours did not resolve it")
        distance, i, j, when = collisions.team_closest_approach(knots)
        if distance < limit - 1e-9:  # resolve() guarantees this; checked again on the final motions
            raise CovcliError(
                f"internal error: robots {i} and {j} still meet at t = {when:.2f} s after the waits"
            )
    else:
        distance = math.inf
    durations = [float(k[-1, 0]) for k in knots]
    makespan = max(durations)
    bound = max(plan.team.bound_any_division_m, plan.team.bound_this_division_m) / speed
    robots = []
    for r, k, duration, (done, sharp) in zip(plan.robots, knots, durations, corners):
        k = compress_knots(k)
        robots.append(
            RobotKnots(
                index=r.index,
                mission_time=round(duration, _ROUND_T),
                knots=len(k),
                corners_smoothed=done,
                corners_sharp=sharp,
                t=np.round(k[:, 0], _ROUND_T).tolist(),
                x=np.round(k[:, 1], _ROUND_XY).tolist(),
                y=np.round(k[:, 2], _ROUND_XY).tolist(),
                heading=np.round(k[:, 3], _ROUND_KNOT_DEG).tolist(),
            )
        )
    return TrajectoryV2(
        producer=PRODUCER,
        inputs={"plan": content_hash(plan)},
        params={
            "speed": speed,
            "dt": dt,
            "max_turn_rate": max_turn_rate,
            "smooth": smooth,
            "clearance": clearance,
        },
        map=plan.map,
        grid=plan.grid,
        robot_radius=plan.robot_radius,
        makespan=round(makespan, _ROUND_T),
        lower_bound_s=round(bound, _ROUND_T) if bound > 0 else None,
        makespan_ratio=round(makespan / bound, 6) if bound > 0 else None,
        min_robot_distance=None if math.isinf(distance) else round(distance, _ROUND_XY),
        robots=robots,
        waits=[
            TrajectoryWait(
                robot=w.robot,
                time=round(w.time, _ROUND_T),
                duration=round(w.duration, _ROUND_T),
                x=round(w.x, _ROUND_XY),
                y=round(w.y, _ROUND_XY),
                heading=round(float(_wrap(np.array(w.heading))), _ROUND_DEG),
                gives_way_to=w.gives_way_to,
                reason=(
                    f"robot {w.robot} would come within {w.conflict.distance:.3f} m of robot {w.gives_way_to} "
                    f"at t = {w.conflict.time:.2f} s near ({w.conflict.x:.2f}, {w.conflict.y:.2f})"
                ),
            )
            for w in waits
        ],
        makespan_without_waits=round(planned_makespan, _ROUND_T) if waits or detours else None,
        priority=order if waits or detours else None,
        detours=detours,
    )
