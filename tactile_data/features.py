"""Taxel pads in numpy (no torch): the largest grid a pad may have, Hyttinen et al.'s tactile
features (image moments of a pad's grid) and which pads are fingertips (moments of order 1) or
not (order 0). Used by the converters, the Parquet reader,
:class:`~tactile_data.torch.MomentFeatureDataset` and the viewer."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["MAX_PAD_CELLS", "is_fingertip", "moment_names", "pad_moments"]

# The most cells (rows x cols) one pad's grid may declare: 64 x 64. Real pads have 8 to 24 cells
# (Robotiq, Barrett, BioTac), tactile skins a few hundred a patch. Checked before anything is
# allocated for a pad: in pads.json, bags, CSV tables and the Parquet taxels table.
MAX_PAD_CELLS = 4096


def pad_moments(grid: np.ndarray, order: int) -> np.ndarray:
    """Moments m_pq = sum_a sum_b a^p b^q f(a, b) of pad grids, a = the cell's row and b its column
    (origin at cell (0, 0)); NaN cells (no cell there) count 0.

    Args:
        grid: ``[..., rows, cols]``.
        order: 0 gives ``[m00]``, 1 gives ``[m00, m10, m01]``.

    Returns:
        ``[..., 1]`` or ``[..., 3]``.
    """
    f = np.nan_to_num(np.asarray(grid, np.float64), nan=0.0)
    m00 = f.sum(axis=(-2, -1))
    if order == 0:
        return m00[..., None]
    a = np.arange(f.shape[-2], dtype=np.float64)[:, None]
    b = np.arange(f.shape[-1], dtype=np.float64)[None, :]
    return np.stack([m00, (a * f).sum(axis=(-2, -1)), (b * f).sum(axis=(-2, -1))], axis=-1)


def moment_names(fingertip: bool) -> tuple[str, ...]:
    """The moments of a pad's features: m00, m10, m01 for a fingertip, m00 for the others."""
    return ("m00", "m10", "m01") if fingertip else ("m00",)


def is_fingertip(pad: str, meta: dict[str, Any]) -> bool:
    """Whether a pad is a fingertip: as ``meta["pads"]`` (Robotiq's pads.json) says, else every
    pad but those named ``palm...`` (Barrett's finger pads, BioTac fingertips)."""
    for entry in meta.get("pads") or []:
        if isinstance(entry, dict) and entry.get("name") == pad and "fingertip" in entry:
            return bool(entry["fingertip"])
    return not pad.startswith("palm")
