"""Time-stamp outliers: stamps that jump far away and back are glitches, not sample times."""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_JUMP_NS", "jump_outliers"]

MAX_JUMP_NS = 60_000_000_000  # 60 s: no sample of one recording is this far from both neighbours
END_RUN = (5, 0.05)  # a run cut off at an end is a glitch when at most 5 stamps or 5 % of them


def jump_outliers(t_ns: np.ndarray, max_jump_ns: int = MAX_JUMP_NS) -> np.ndarray:
    """Returns a mask of the stamps, in recording order, that are glitches.

    The stamps are cut into runs where consecutive stamps are more than ``max_jump_ns`` apart. A
    run in the middle is a glitch when the stamps on either side of it are close to each other
    (the clock jumped away and came back) and it holds fewer than half of the stamps; then a run
    cut off at an end, when it is short (at most 5 stamps or 5 % of them, and fewer than half).
    A step that the later stamps follow (a clock jump, a pause) is kept. Call it before sorting:
    once sorted, a late stamp has moved to the end.
    """
    t = np.asarray(t_ns).astype(np.float64)  # float differences cannot overflow
    mask = np.zeros(len(t), bool)
    if len(t) < 3:
        return mask
    for start, end in _runs(t, max_jump_ns)[1:-1]:  # away and back
        mask[start:end] = abs(t[end] - t[start - 1]) <= max_jump_ns and 2 * (end - start) < len(t)
    kept = np.flatnonzero(~mask)
    runs = _runs(t[kept], max_jump_ns)
    if len(runs) > 1:  # cut off at an end
        limit = max(END_RUN[0], int(len(kept) * END_RUN[1]))
        for start, end in (runs[0], runs[-1]):
            if end - start <= limit and 2 * (end - start) < len(kept):
                mask[kept[start:end]] = True
    return mask


def _runs(t: np.ndarray, max_jump_ns: int) -> list[tuple[int, int]]:
    """The runs of stamps without a jump of more than ``max_jump_ns``: (start, end) indices."""
    cuts = (np.flatnonzero(np.abs(np.diff(t)) > max_jump_ns) + 1).tolist()
    return list(zip([0, *cuts], [*cuts, len(t)], strict=True))
