"""Small array helpers shared by the stages."""

from __future__ import annotations

import numpy as np


def unique(values) -> np.ndarray:
    """``np.unique(values)``: the sorted distinct values. numpy's own asks numpy.ma whether the
    input is masked unless counts are wanted, and importing numpy.ma costs about 17 ms, a
    twentieth of a small command's process; with counts asked for, it does not."""
    return np.unique(values, return_counts=True)[0]
