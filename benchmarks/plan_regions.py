"""The maps the planner benchmarks divide into regions, and how they summarise ratios.

Every map of ``../shared/maps`` (Moving AI and LS-MCPP at 1 m cells, robot radius 0.25 m; the ROS
maps at radius 0.2 m), then the JetBot arena at the given cell sizes (its own radius).
"""

from __future__ import annotations

import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps"


def map_specs(arena_cells: tuple[float, ...]) -> list[tuple[str, Path, float | None, float | None]]:
    """(name, path, cell size, robot radius) of each map; None: the map's own."""
    specs = []
    if SHARED.exists():
        for path in sorted((SHARED / "movingai").glob("*.map")) + sorted((SHARED / "ls-mcpp").glob("*.map")):
            specs.append((f"{path.parent.name}/{path.stem}", path, 1.0, 0.25))
        for path in sorted((SHARED / "ros").glob("*.yaml")):
            specs.append((f"ros/{path.stem}", path, None, 0.2))
    arena = ROOT / "maps" / "jetbot-arena.yaml"
    return specs + [(f"arena {c} m", arena, c, None) for c in arena_cells]


def spread(values) -> str:
    """'median M, worst W' of ratios (worst = largest)."""
    return f"median {statistics.median(values):.3f}, worst {max(values):.3f}"
