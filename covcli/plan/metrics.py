"""Metrics of coverage paths (report section 4.3 and eq. 4.3), kept apart from the planners."""

from __future__ import annotations

import math

from covcli.grid import MOVE_DX, MOVE_DY, MOVE_LENGTH, moves_between


def move_index(a: int, b: int, nx: int) -> int:
    """Index in covcli.grid.MOVES of the move from flat cell a to its neighbour b."""
    import numpy as np

    k = int(moves_between(np.array([a]), np.array([b]), nx)[0])
    if k < 0:
        raise ValueError(f"cells {a} and {b} are not neighbours")
    return k


#: Per move of covcli.grid's table: its direction (radians), as path_metrics adds it.
_ANGLE = [math.atan2(MOVE_DY[k], MOVE_DX[k]) for k in range(8)]


def path_metrics(path, nx: int, cell_size: float, heading_deg: float) -> dict:
    """Waypoints, length, overlap, action cost (eq. 4.3), turns of one path of flat cell indices.

    overlap = revisited waypoints / all waypoints (section 4.3); a turn is a move whose direction
    differs from the heading before it (the first move is measured from the start heading).
    The sums are taken move by move in path order (numpy's cumulative sums, not its pairwise
    ones), so the figures are those of a plain loop over the moves, to the bit.
    """
    import numpy as np

    p = np.asarray(path, dtype=np.int64).ravel()
    n = len(p)
    unique = len(set(p.tolist()))
    length = action = turning = 0.0
    turns = 0
    if n > 1:
        k = moves_between(p[:-1], p[1:], nx)
        if (k < 0).any():
            i = int(np.argmax(k < 0))
            raise ValueError(f"cells {int(p[i])} and {int(p[i + 1])} are not neighbours")
        step = MOVE_LENGTH[k]
        angle = np.asarray(_ANGLE)[k]
        heading = np.empty(n - 1)
        heading[0] = math.radians(heading_deg)
        heading[1:] = angle[:-1]
        d = np.remainder(angle - heading, 2 * math.pi)  # Python's float % to the bit
        d = np.minimum(d, 2 * math.pi - d)
        turned = d > 1e-9
        length = float(np.cumsum(step)[-1])
        action = float(np.cumsum(step + d / (math.pi / 4))[-1])
        turns = int(np.count_nonzero(turned))
        turning = float(np.cumsum(np.where(turned, d * (180.0 / math.pi), 0.0))[-1])
    return {
        "waypoints": n,
        "revisits": n - unique,
        "overlap": (n - unique) / n if n else 0.0,
        "length_m": length * cell_size,
        "action_cost": action,
        "turns": turns,
        "turning_deg": turning,
    }


def mission_time(metrics: dict, speed: float, turn_rate: float) -> float:
    """Seconds the trajectory stage's robot takes for a path: its length at ``speed`` (m/s) and
    its turning at ``turn_rate`` (degrees/s, turns in place)."""
    return metrics["length_m"] / speed + metrics["turning_deg"] / turn_rate


def farthest_distances(moves, assignment, starts) -> list[float]:
    """Per robot, the shortest-path distance (in cells; diagonals sqrt 2) from its start to the
    farthest cell of its own region over the region's legal moves: its path is at least that long.

    ``moves`` (ny, nx) bits of the division's moves, ``assignment`` (ny, nx) robot per cell,
    ``starts`` [(ix, iy)] per robot."""
    import numpy as np

    from covcli.plan._bound_kernels import farthest_in_region

    ny, nx = assignment.shape
    flat_moves = np.ascontiguousarray(moves, dtype=np.uint8).ravel()
    flat = np.ascontiguousarray(assignment, dtype=np.int64).ravel()
    return [float(farthest_in_region(flat_moves, flat, nx, i, int(iy) * nx + int(ix)))
            for i, (ix, iy) in enumerate(starts)]  # fmt: skip


def lower_bounds_m(region_cells: list[int], farthest_m: list[float], step: float) -> tuple[float, float]:
    """Two lower bounds on the metres the longest path of a team must drive.

    - any division: each robot covers its cells with at least cells - 1 moves of at least one step,
      so the longest path is at least the team's (cells - robots) x step / robots;
    - this division: the robot with the most to do must drive at least max(its cells - 1 steps,
      the way to its farthest cell).
    """
    n = len(region_cells)
    if n == 0:
        return 0.0, 0.0
    any_division = max(sum(region_cells) - n, 0) * step / n
    this_division = max(max(max(c - 1, 0) * step, f) for c, f in zip(region_cells, farthest_m))
    return float(any_division), float(this_division)


def team_metrics(
    paths_metrics: list[dict], cells_to_cover: int, bounds_m: tuple[float, float] = (0.0, 0.0)
) -> dict:
    """Whole-team figures: totals, the makespan (longest path) and its ratio to the lower bound
    (cells to cover / robots: each cell visited once, no travel), and the longest path in metres
    against :func:`lower_bounds_m`."""
    n = len(paths_metrics)
    waypoints = [m["waypoints"] for m in paths_metrics]
    total = sum(waypoints)
    lower = cells_to_cover / n if n else 0.0
    makespan = max(waypoints) if waypoints else 0
    return {
        "robots": n,
        "waypoints": total,
        "overlap": (sum(m["revisits"] for m in paths_metrics) / total) if total else 0.0,
        "length_m": float(sum(m["length_m"] for m in paths_metrics)),
        "action_cost": float(sum(m["action_cost"] for m in paths_metrics)),
        "turns": int(sum(m["turns"] for m in paths_metrics)),
        "turning_deg": float(sum(m["turning_deg"] for m in paths_metrics)),
        "makespan_waypoints": int(makespan),
        "makespan_m": float(max((m["length_m"] for m in paths_metrics), default=0.0)),
        "lower_bound_waypoints": float(lower),
        "makespan_ratio": float(makespan / lower) if lower else 0.0,
        "bound_any_division_m": round(bounds_m[0], 6),
        "bound_this_division_m": round(bounds_m[1], 6),
    }


__all__ = [
    "mission_time",
    "path_metrics",
    "team_metrics",
    "move_index",
    "farthest_distances",
    "lower_bounds_m",
]
