"""Taxel pads and joints of an episode as numpy arrays, read straight from the Arrow tables (the
moment and sequence datasets read thousands of small episodes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from tactile_data.formats.parquet_dataset import Dataset

__all__ = ["PadGrids", "joint_names", "joint_series", "pad_grids"]


@dataclass(frozen=True)
class PadGrids:
    """One pad's samples.

    Attributes:
        name: The pad.
        values: ``float [samples, rows, cols]``, NaN where the pad has no cell.
    """

    name: str
    values: np.ndarray


def pad_grids(dataset: Dataset, episode_id: str) -> tuple[np.ndarray, list[PadGrids]] | None:
    """The sample times and each pad's grids of an episode's ``taxels`` stream (pads in recorded
    order; a pad missing from some samples, or changing shape, is left out); ``None`` without one.

    Raises:
        EpisodeFileError: The taxels file is truncated, corrupt or not of its layout (a pad's
            values that are not its rows x cols, a grid larger than a pad may have): the reader
            checks it, so that no pad is read from another's cells.
    """
    table = dataset.arrow("taxels", episode_id)
    if table is None or not len(table):
        return None
    t_ns = table["t_ns"].to_numpy()
    order = np.argsort(t_ns, kind="stable")
    times = np.unique(t_ns)
    names = np.asarray(table["pad"].to_pylist(), dtype=object)[order]
    rows, cols = table["rows"].to_numpy()[order], table["cols"].to_numpy()[order]
    values = pa.chunked_array(table["values"]).combine_chunks()
    offsets = values.offsets.to_numpy()[:-1][order]
    flat = values.values.to_numpy(zero_copy_only=False).astype(np.float64)
    pads = []
    for name in dict.fromkeys(names):
        at = np.flatnonzero(names == name)
        shapes = set(zip(rows[at].tolist(), cols[at].tolist()))
        if len(at) != len(times) or len(shapes) != 1:
            continue
        (r, c), = shapes
        cells = flat[offsets[at][:, None] + np.arange(r * c)[None, :]]
        pads.append(PadGrids(str(name), cells.reshape(len(at), r, c)))
    return times, pads


def joint_series(joints: pa.Table | None, joint: str, column: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The times and finite values of one joint's ``position``, ``velocity`` or ``effort`` in an
    episode's joints table (``None`` without them)."""
    if joints is None:
        return None
    chosen = np.asarray(joints["joint"].to_pylist(), dtype=object) == joint
    values = joints[column].to_numpy(zero_copy_only=False).astype(np.float64)[chosen]
    times = joints["t_ns"].to_numpy()[chosen]
    finite = np.isfinite(values)
    return (times[finite], values[finite]) if finite.any() else None


def joint_names(joints: pa.Table | None) -> list[str]:
    """The joints with a position, in recorded order."""
    if joints is None:
        return []
    positions = joints["position"].to_numpy(zero_copy_only=False).astype(np.float64)
    names = np.asarray(joints["joint"].to_pylist(), dtype=object)[np.isfinite(positions)]
    return list(dict.fromkeys(names.tolist()))
