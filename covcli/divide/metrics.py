"""Fairness metrics of a division (report section 3.3), kept apart from the algorithm."""

from __future__ import annotations

import numpy as np


def gini(sizes) -> float:
    """Gini coefficient of region sizes, eq. 3.13: sum |x_i - x_j| / (2 n^2 mean); 0 = perfectly fair."""
    x = np.asarray(sizes, dtype=float)
    if x.size == 0 or x.mean() == 0:
        return 0.0
    return float(np.abs(x[:, None] - x[None, :]).sum() / (2.0 * x.size**2 * x.mean()))


def size_spread(sizes, targets) -> float:
    """Largest minus smallest deviation from the targets (cells). For equal shares this is
    max size - min size, the report's "cell difference across subareas"."""
    dev = np.asarray(sizes, dtype=float) - np.asarray(targets, dtype=float)
    return float(dev.max() - dev.min()) if dev.size else 0.0


def summary(sizes) -> dict:
    """Average and (population) standard deviation in cells, as the report's tables give them."""
    x = np.asarray(sizes, dtype=float)
    return {"average": float(x.mean()), "std": float(x.std()), "gini": gini(x)}
