"""Guo et al.'s tactile input: the fingertip taxels and strains over the grasp, resized to a fixed
length along time."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch

from tactile_data.features import is_fingertip
from tactile_data.progress import progress_bar
from tactile_data.torch.base import LABEL_VALUES, NON_FINITE, EpisodeDataset
from tactile_data.torch.splits import Split
from tactile_data.torch.taxels import joint_series, pad_grids

__all__ = ["DEFAULT_LENGTH", "STRAIN_JOINTS", "TaxelSequenceDataset", "resize_time"]

DEFAULT_LENGTH = 64
# Where each source keeps its strain gauges: the Barrett driver writes finger i's into the effort
# of bh_ji2_joint (CONTRACT §3). Other sources have none.
STRAIN_JOINTS = {"barrett": ("bh_j12_joint", "bh_j22_joint", "bh_j32_joint")}


def resize_time(values: np.ndarray, length: int) -> np.ndarray:
    """Resizes ``[channels, samples]`` to ``[channels, length]`` by linear interpolation along time
    (the first and last samples kept; a single sample repeated)."""
    samples = values.shape[1]
    if samples == 1:
        return np.repeat(values, length, axis=1)
    at = np.linspace(0, samples - 1, length)
    left = np.minimum(at.astype(int), samples - 2)
    weight = at - left
    return values[:, left] * (1 - weight) + values[:, left + 1] * weight


class TaxelSequenceDataset(EpisodeDataset):
    """Per episode, the cells of the fingertip pads (cells that never exist, NaN in every sample,
    left out) and the strains, over the grasp, as ``float32[channels, length]``: Barrett gives
    3 fingers x 24 cells + 3 strains = 75 channels (the palm only with ``palm=True``).

    Args:
        root, split: See :class:`~tactile_data.torch.base.EpisodeDataset` (and its split keywords).
        length: L, the samples of every sequence (linear interpolation along time).
        window: ``"grasp"`` (default: from the grasp onset to the lift onset) or ``"all"`` (the
            whole recording).
        palm: Add the non-fingertip pads.
        progress: A progress bar while the sequences are read.

    Items: ``{"sequence": float32[C, L], "label": int64, "episode_id": str}``. Episodes without a
    label, taxels, phases (for ``"grasp"``) or the channel layout of the others are left out and
    reported.
    """

    def __init__(self, root: str | Path, split: Split | None = None, *, length: int = DEFAULT_LENGTH,
                 window: Literal["grasp", "all"] = "grasp", palm: bool = False, progress: bool = True,
                 **split_args: Any) -> None:
        super().__init__(root, split, **split_args)
        if window not in ("grasp", "all"):
            raise ValueError(f"window must be 'grasp' or 'all', not {window!r}")
        if length < 1:
            raise ValueError(f"length must be at least 1, not {length}")
        self.length, self.window, self.palm = length, window, palm
        self.channels: list[str] = []
        self.episode_ids: list[str] = []
        sequences, labels = [], []
        rows = self.rows()
        columns = ["episode_id", "label", "source", "meta_json", "grasp_start_ns", "lift_start_ns"]
        for row in progress_bar(rows[columns].to_dict("records"), desc="taxel sequences", unit="episode",
                                enabled=progress):
            episode_id, label = row["episode_id"], row["label"]
            found = self._sequence(row)
            if isinstance(found, str):
                self.exclude(found, [episode_id])
                continue
            names, sequence = found
            if not self.channels:
                self.channels = names
            if names != self.channels:
                self.exclude("another channel layout than the first episode's", [episode_id])
                continue
            self.episode_ids.append(episode_id)
            sequences.append(sequence)
            labels.append(LABEL_VALUES[label])
        self.sequences = np.stack(sequences).astype(np.float32) if sequences else np.zeros((0, 0, length), np.float32)
        self.labels = np.array(labels, np.int64)
        self.warn_excluded()

    def __len__(self) -> int:
        return len(self.episode_ids)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return {"sequence": torch.from_numpy(self.sequences[index]), "label": torch.tensor(self.labels[index]),
                "episode_id": self.episode_ids[index]}

    def _sequence(self, row: dict[str, Any]) -> tuple[list[str], np.ndarray] | str:
        """One episode's channel names and ``[C, L]`` sequence, or why it has none."""
        episode_id, meta = row["episode_id"], json.loads(row["meta_json"])
        found = pad_grids(self.dataset, episode_id)
        if found is None:
            return "without taxels"
        times, pads = found
        if self.window == "grasp":
            if pd.isna(row["grasp_start_ns"]) or pd.isna(row["lift_start_ns"]):
                return "without phases"
            inside = (times >= int(row["grasp_start_ns"])) & (times <= int(row["lift_start_ns"]))
            if not inside.any():
                return "without taxel samples in the grasp phase"
        else:
            inside = np.ones(len(times), bool)
        names, channels = [], []
        for pad in pads:
            if not (self.palm or is_fingertip(pad.name, meta)):
                continue
            cells = pad.values.reshape(len(times), -1)
            exists = ~np.isnan(cells).all(axis=0)
            columns = pad.values.shape[2]
            names += [f"{pad.name}[{i // columns},{i % columns}]" for i in np.flatnonzero(exists)]
            chosen = cells[inside][:, exists]
            if np.isinf(chosen).any():  # NaN is a cell that does not exist
                return NON_FINITE
            channels.append(np.where(np.isnan(chosen), 0.0, chosen).T)
        strains = STRAIN_JOINTS.get(row["source"], ())
        table = self.dataset.arrow("joints", episode_id) if strains else None
        for joint in strains:
            series = joint_series(table, joint, "effort")
            if series is None:
                return f"without the strain of {joint}"
            at = (times[inside] - times[0]).astype(np.float64)
            names.append(f"{joint}.effort")
            channels.append(np.interp(at, (series[0] - times[0]).astype(np.float64), series[1])[None, :])
        if not channels:
            return "without fingertip taxels"
        with np.errstate(all="ignore"):  # values past float32's range: left out below
            sequence = resize_time(np.concatenate(channels, axis=0), self.length).astype(np.float32)
        return (names, sequence) if np.isfinite(sequence).all() else NON_FINITE
