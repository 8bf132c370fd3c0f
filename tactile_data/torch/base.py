"""What every dataset class shares: the Parquet dataset, the split, the episodes it keeps and
the ones it leaves out (reported, never dropped silently)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from tactile_data.formats.parquet_dataset import Dataset, open_dataset
from tactile_data.torch.splits import SPLITS, Split, SplitSpec, assign_splits, load_split, save_split

__all__ = ["LABEL_VALUES", "NON_FINITE", "EpisodeDataset"]

LABEL_VALUES = {"stable": 1, "unstable": 0}  # label 1 = stable, 0 = unstable
NON_FINITE = "with non-finite taxel values"  # why an episode is left out (inf, or past the float range)
SHOWN = 5  # episode ids a report names before "and N more"


class EpisodeDataset(torch.utils.data.Dataset):
    """A torch Dataset over the labelled episodes of a converted ``dataset/`` in one split.

    Args:
        root: A ``dataset/`` folder, or a convert output holding one.
        split: ``"train"``, ``"val"``, ``"test"`` or ``None`` (every episode).
        split_by, test_fraction, val_fraction, folds, fold, leave_out, seed: The
            :class:`~tactile_data.torch.splits.SplitSpec`.
        split_file: A split saved with :meth:`save_split`; it replaces the arguments above.

    Attributes:
        dataset: The opened Parquet dataset.
        spec: The split's spec; ``assignment``: episode id -> split of every episode of the table.
        excluded: Why episodes of the split were left out: reason -> episode ids.
    """

    def __init__(self, root: str | Path, split: Split | None = None, *, split_by: str = "object",
                 test_fraction: float = 0.2, val_fraction: float = 0.0, folds: int | None = None, fold: int = 0,
                 leave_out: str | None = None, seed: int = 0, split_file: str | Path | None = None) -> None:
        if split not in (None, *SPLITS):
            raise ValueError(f"split must be one of {', '.join(SPLITS)} or None, not {split!r}")
        self.dataset: Dataset = open_dataset(root)
        self.split = split
        self.saved: dict[str, Any] = {}
        if split_file is not None:
            self.spec, self.assignment, self.saved = load_split(split_file)
        else:
            self.spec = SplitSpec(split_by, test_fraction, val_fraction, folds, fold, leave_out, seed)  # type: ignore[arg-type]
            self.assignment = assign_splits(self.dataset.episodes, self.spec)
        self.excluded: dict[str, list[str]] = {}

    def rows(self) -> pd.DataFrame:
        """The episodes of the split that have a label (the others are reported as excluded)."""
        episodes = self.dataset.episodes
        if self.split is not None:
            assigned = episodes["episode_id"].map(self.assignment)
            self.exclude("not in the saved split", episodes.loc[assigned.isna(), "episode_id"])
            episodes = episodes[assigned == self.split]
            if not len(episodes):
                warnings.warn(f"{type(self).__name__}: the {self.split} split is empty ({self.spec})", stacklevel=3)
        self.exclude("no label", episodes.loc[episodes["label"].isna(), "episode_id"])
        return episodes[episodes["label"].notna()].sort_values("episode_id", kind="stable")

    def exclude(self, reason: str, episode_ids: Iterable[str]) -> None:
        """Records episodes left out, and why."""
        ids = list(episode_ids)
        if ids:
            self.excluded.setdefault(reason, []).extend(ids)

    def warn_excluded(self) -> None:
        """Warns once with the count and the ids of the episodes left out (none: silent)."""
        if not self.excluded:
            return
        parts = []
        for reason, ids in self.excluded.items():
            more = f" and {len(ids) - SHOWN} more" if len(ids) > SHOWN else ""
            parts.append(f"{len(ids)} {reason} ({', '.join(ids[:SHOWN])}{more})")
        total = sum(len(ids) for ids in self.excluded.values())
        warnings.warn(f"{type(self).__name__}: {total} episodes left out: {'; '.join(parts)}", stacklevel=3)

    def save_split(self, path: str | Path) -> Path:
        """Writes the split (and what the class stores with it) for ``split_file=``."""
        return save_split(path, self.spec, self.assignment, **self.split_extra())

    def split_extra(self) -> dict[str, Any]:
        """What a dataset class stores with its split (standardisation statistics)."""
        return dict(self.saved)
