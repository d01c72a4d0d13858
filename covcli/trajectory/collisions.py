"""Collision-free team trajectories: an exact closest-approach test, and waits that resolve conflicts.

A robot's reference motion is piecewise linear in time between its knots ``(t, x, y, heading)``
(drives at constant speed, turns in place, arcs as chords, waits); its position is continuous, and
after its last knot it stays where it ended. Between two consecutive instants of the union of two
robots' knot times both move on straight lines at constant velocity, so their difference does too
and its smallest length on that stretch is a point-to-segment distance: the test is exact over
continuous time, not a check of sampled instants.

Conflicts are resolved by prioritised waiting. Robots are taken one at a time in a priority order
(the longest mission first, so the robot that decides the makespan does not wait); each must keep
clear of every robot taken before it. At its first conflict the robot waits, holding its pose, at
the latest knot before the conflict where a wait helps: the shortest wait (in whole multiples of a
time quantum, the setpoint step) after which its first conflict, if any, lies further along its path.
When no knot works (a robot parked for good on its way, or one that must leave its start first),
the robot is moved ahead of the one it conflicts with and the team is planned again; every order is
tried at most once. Each kept wait is recorded with the robot it gives way to and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covcli._arrays import unique

#: Distances are compared with this slack: robots of one cell's width in neighbouring cells touch
#: exactly, which is allowed.
_EPS = 1e-9
#: How many knots before a conflict are tried as the place to wait.
_KNOTS_TRIED = 48


@dataclass(frozen=True)
class Conflict:
    """Two robots closer than the limit: ``robot`` (list position) meets ``other`` at ``time``."""

    robot: int
    other: int
    time: float
    x: float
    y: float
    distance: float  # their closest approach on the stretch where they meet
    progress: float  # metres ``robot`` has driven at ``time``


@dataclass(frozen=True)
class Wait:
    robot: int  # list position
    time: float  # when the robot starts holding its pose
    duration: float
    x: float
    y: float
    heading: float
    gives_way_to: int
    conflict: Conflict  # what the wait avoids (before the wait was inserted)


class Unresolved(Exception):
    """No waits resolve ``conflict``; the two robots' knots as they were then."""

    def __init__(self, conflict: Conflict, robot_knots: np.ndarray, other_knots: np.ndarray):
        super().__init__(conflict)
        self.conflict = conflict
        self.robot_knots = robot_knots
        self.other_knots = other_knots


def positions(knots: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(len(times), 2) positions; held at the last knot after it (positions are continuous, so
    knots that share a time - instantaneous turns - agree)."""
    return np.stack(
        [np.interp(times, knots[:, 0], knots[:, 1]), np.interp(times, knots[:, 0], knots[:, 2])], axis=1
    )


def _stretches(a: np.ndarray, b: np.ndarray, since: float):
    """Instants where either robot changes velocity from ``since`` on, and the robots' relative
    position there (b - a). The last instant is where both have stopped for good."""
    times = unique(np.concatenate((a[:, 0], b[:, 0])))  # np.union1d, without numpy.ma
    times = times[times > since]
    times = np.concatenate([[since], times])
    rel = positions(b, times) - positions(a, times)
    return times, rel


def _closest_on_stretches(rel: np.ndarray):
    """Per stretch between consecutive relative positions: the smallest distance and where (0..1)."""
    r0, d = rel[:-1], np.diff(rel, axis=0)
    dd = np.einsum("ij,ij->i", d, d)
    s = np.where(dd > 0, -np.einsum("ij,ij->i", r0, d) / np.where(dd > 0, dd, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = r0 + s[:, None] * d
    return np.hypot(closest[:, 0], closest[:, 1]), s


def closest_approach(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Exact smallest distance between two robots over all time, and the instant of it."""
    times, rel = _stretches(a, b, 0.0)
    if len(times) == 1:
        return float(np.hypot(*rel[0])), 0.0
    dist, s = _closest_on_stretches(rel)
    k = int(np.argmin(dist))
    return float(dist[k]), float(times[k] + s[k] * (times[k + 1] - times[k]))


def team_closest_approach(knots: list[np.ndarray]) -> tuple[float, int, int, float]:
    """Smallest distance between any two robots at the same instant: (distance, i, j, time)."""
    best = (math.inf, -1, -1, 0.0)
    for i in range(len(knots)):
        for j in range(i + 1, len(knots)):
            d, t = closest_approach(knots[i], knots[j])
            if d < best[0]:
                best = (d, i, j, t)
    return best


def _entry(r0: np.ndarray, d: np.ndarray, limit: float) -> float:
    """Smallest s in [0, 1] with |r0 + s d| < limit (the stretch is known to come that close)."""
    a, b, c = float(d @ d), 2.0 * float(r0 @ d), float(r0 @ r0) - limit * limit
    if c < 0 or a == 0:
        return 0.0
    disc = max(b * b - 4 * a * c, 0.0)
    return min(max((-b - math.sqrt(disc)) / (2 * a), 0.0), 1.0)


def _path_progress(knots: np.ndarray) -> np.ndarray:
    """Metres driven at each knot (constant through turns in place and waits)."""
    step = np.hypot(np.diff(knots[:, 1]), np.diff(knots[:, 2]))
    return np.concatenate([[0.0], np.cumsum(step)])


def progress_at(knots: np.ndarray, t: float) -> float:
    """Metres driven by time ``t``."""
    return float(np.interp(t, knots[:, 0], _path_progress(knots)))


class _Robot:
    """One robot's knots with the bounding box of what is left of its motion from a knot on."""

    def __init__(self, knots: np.ndarray, tags: np.ndarray | None = None):
        self.knots = knots
        # per knot: -1, or the number of the wait that ends at this knot (it holds the pose of the
        # knot before it), so waits keep their true times when another is inserted before them
        self.tags = np.full(len(knots), -1) if tags is None else tags
        self.progress = _path_progress(knots)
        # bounding box of knots[k:], for every k (suffix minima and maxima)
        self.lo = np.minimum.accumulate(knots[::-1, 1:3], axis=0)[::-1]
        self.hi = np.maximum.accumulate(knots[::-1, 1:3], axis=0)[::-1]

    @property
    def end(self) -> float:
        return float(self.knots[-1, 0])

    def box_from(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        k = max(int(np.searchsorted(self.knots[:, 0], t, side="right")) - 1, 0)
        return self.lo[k], self.hi[k]


def first_conflict(me: int, robot: _Robot, others: dict[int, _Robot], limit: float, since: float = 0.0):
    """The earliest instant from ``since`` on at which ``robot`` comes closer than ``limit`` to any of
    ``others`` (a Conflict), or None."""
    lo, hi = robot.box_from(since)
    best = None
    for j, other in others.items():
        olo, ohi = other.box_from(since)
        if (olo - hi > limit).any() or (lo - ohi > limit).any():
            continue  # what is left of the two motions never comes that close
        times, rel = _stretches(robot.knots, other.knots, since)
        if best is not None:  # only what happens before the earliest conflict found so far matters
            cut = int(np.searchsorted(times, best.time, side="right")) + 1
            times, rel = times[:cut], rel[:cut]
        if len(times) == 1:  # both stand still for good from here on
            d = float(np.hypot(*rel[0]))
            if d >= limit - _EPS:
                continue
            t = float(times[0])
        else:
            dist, _ = _closest_on_stretches(rel)
            hits = np.flatnonzero(dist < limit - _EPS)
            if hits.size == 0:
                continue
            k = int(hits[0])
            t = float(
                times[k] + _entry(rel[k], rel[k + 1] - rel[k], limit - _EPS) * (times[k + 1] - times[k])
            )
            d = float(dist[k])
        if best is None or t < best.time:
            p = positions(robot.knots, np.array([t]))[0]
            best = Conflict(
                me, j, t, float(p[0]), float(p[1]), d, float(np.interp(t, robot.knots[:, 0], robot.progress))
            )
    return best


def with_wait(robot: _Robot, k: int, duration: float, tag: int) -> _Robot:
    """The robot with a wait of ``duration`` at knot ``k``: pose and heading held, the rest later."""
    knots = robot.knots
    hold = knots[k].copy()
    hold[0] += duration
    rest = knots[k + 1 :].copy()
    rest[:, 0] += duration
    tags = np.concatenate([robot.tags[: k + 1], [tag], robot.tags[k + 1 :]])
    return _Robot(np.vstack([knots[: k + 1], hold[None, :], rest]), tags)


def _shortest_wait(me, robot: _Robot, k: int, others, limit, beyond: float, quantum: float, tag: int):
    """The shortest wait (whole quanta) at knot k after which the robot's first conflict, if any, lies
    further along its path than ``beyond`` metres; None when no wait at k does."""
    start = float(robot.knots[k, 0])
    horizon = max(o.end for o in others.values()) - start  # after that everyone else stands still
    if horizon <= 0:
        return None
    cap = int(math.ceil(horizon / quantum)) + 1

    def helps(n: int):
        trial = with_wait(robot, k, n * quantum, tag)
        c = first_conflict(me, trial, others, limit, since=start)
        return (c is None or c.progress > beyond + 1e-9), trial

    n, lo = 1, 0
    while True:
        ok, trial = helps(n)
        if ok:
            break
        if n >= cap:
            return None
        lo, n = n, min(2 * n, cap)
    hi, best = n, trial
    while hi - lo > 1:  # the shortest that helps between a failing and a helping wait
        mid = (lo + hi) // 2
        ok, trial = helps(mid)
        if ok:
            hi, best = mid, trial
        else:
            lo = mid
    return hi * quantum, best


def _plan_in_order(knots: list[np.ndarray], order: list[int], limit: float, quantum: float, max_waits: int):
    fixed: dict[int, _Robot] = {}
    why: list[tuple[int, Conflict]] = []  # per wait: the robot and the conflict it avoids
    for me in order:
        robot = _Robot(knots[me])
        for _ in range(max_waits):
            conflict = first_conflict(me, robot, fixed, limit)
            if conflict is None:
                break
            before = np.flatnonzero(robot.knots[:, 0] <= conflict.time)[::-1][:_KNOTS_TRIED]
            # first ask for a wait that gets the robot past the whole stretch it meets the other
            # robot on (one wait, not a stop-and-go of short ones behind a robot it follows), then
            # for any progress at all
            later = robot.progress[robot.knots[:, 0] > conflict.time]
            targets = [float(later[0])] if later.size and later[0] > conflict.progress + 1e-9 else []
            found = None
            for beyond in targets + [conflict.progress]:
                for k in before:
                    found = _shortest_wait(me, robot, int(k), fixed, limit, beyond, quantum, len(why))
                    if found is not None:
                        break
                if found is not None:
                    break
            if found is None:
                raise Unresolved(conflict, robot.knots, fixed[conflict.other].knots)
            robot = found[1]
            why.append((me, conflict))
        else:
            raise Unresolved(conflict, robot.knots, fixed[conflict.other].knots)
        fixed[me] = robot
    waits = []
    for me, robot in fixed.items():
        for h in np.flatnonzero(robot.tags >= 0):
            _, conflict = why[int(robot.tags[h])]
            start, end = robot.knots[h - 1], robot.knots[h]
            waits.append(
                Wait(me, float(start[0]), float(end[0] - start[0]), float(start[1]), float(start[2]),
                     float(start[3]), conflict.other, conflict)
            )  # fmt: skip
    waits.sort(key=lambda w: (w.robot, w.time))
    return [fixed[i].knots for i in range(len(knots))], waits


def resolve(knots: list[np.ndarray], limit: float, quantum: float, max_orders: int | None = None):
    """Waits that keep every two robots at least ``limit`` apart at every instant.

    Returns (new knots, waits, priority order used). Raises :class:`Unresolved` with the first
    conflict of the last order tried when none of the orders works.
    """
    n = len(knots)
    order = sorted(range(n), key=lambda i: (-float(knots[i][-1, 0]), i))
    tried = set()
    max_orders = max_orders or 2 * n + 2
    last = None
    for _ in range(max_orders):
        tried.add(tuple(order))
        try:
            new, waits = _plan_in_order(knots, order, limit, quantum, max_waits=20 * n + 20)
            return new, waits, order
        except Unresolved as exc:
            last = exc
            me, other = exc.conflict.robot, exc.conflict.other
            promoted = [i for i in order if i != me]
            promoted.insert(promoted.index(other), me)
            if tuple(promoted) in tried:
                # promote it to the front instead; stop when that was tried too
                promoted = [me] + [i for i in order if i != me]
                if tuple(promoted) in tried:
                    break
            order = promoted
    raise last
