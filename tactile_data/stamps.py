"""Time-stamp outliers: a stamp that jumps far from both of its neighbours is a glitch, not a sample time."""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_JUMP_NS", "jump_outliers"]

MAX_JUMP_NS = 60_000_000_000  # 60 s: no sample of one recording is this far from both neighbours


def jump_outliers(t_ns: np.ndarray, max_jump_ns: int = MAX_JUMP_NS) -> np.ndarray:
    """Returns a mask of the stamps, in recording order, that lie more than ``max_jump_ns``
    from both neighbours.

    An end stamp has one neighbour: it is an outlier when far from it while that neighbour is
    close to the next one. A step that later stamps follow (a clock jump, a pause) is kept.
    Call it before sorting: once sorted, a late stamp has moved to the end.
    """
    t = np.asarray(t_ns).astype(np.float64)  # float differences cannot overflow
    n = len(t)
    if n < 3:
        return np.zeros(n, bool)
    far = np.abs(np.diff(t)) > max_jump_ns  # far[i]: between i and i + 1
    mask = np.zeros(n, bool)
    mask[1:-1] = far[:-1] & far[1:]
    mask[0] = far[0] and not far[1]
    mask[-1] = far[-1] and not far[-2]
    return mask
