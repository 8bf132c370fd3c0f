"""Train / val / test splits of a dataset's episodes: seeded, saved and reloadable.

The same :class:`SplitSpec` over the same ``episodes.parquet`` gives the same split everywhere (every
dataset class, every process): the split is drawn over all episodes of the table, sorted by id,
whatever a dataset class later keeps. Protocols of the seed papers:

- ``by="object"``: whole objects go to test (Zhao et al. hold out 3 of their 15 objects); with
  ``folds=k``, k-fold by object, fold ``fold`` tested; ``leave_out="mug"``: leave-one-object-out
  (Hyttinen et al.). Episodes without an object are each a group of their own.
- ``by="random"``: stratified by label (Guo et al. split 4:1 at random); ``folds=k`` gives
  stratified k-fold.

``val_fraction`` of the episodes (or objects) left after the test split become ``val``.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from tactile_data.errors import reason
from tactile_data.jsonfile import load_json_file

__all__ = ["SPLITS", "SplitSpec", "assign_splits", "groups_of", "load_split", "save_split"]

SPLITS = ("train", "val", "test")
Split = Literal["train", "val", "test"]


@dataclass(frozen=True)
class SplitSpec:
    """How episodes are split (the keyword arguments of every dataset class).

    Attributes:
        by: ``"object"`` (default) or ``"random"`` (stratified by label).
        test_fraction: Share of episodes in test (by object: objects are added until it is reached).
        val_fraction: Share of the remaining episodes in val.
        folds: k-fold instead of a test fraction (``fold`` is tested).
        fold: Which fold is the test split, ``0 <= fold < folds``.
        leave_out: By object: this object alone is the test split (leave-one-object-out).
        seed: The seed of every draw.
    """

    by: Literal["object", "random"] = "object"
    test_fraction: float = 0.2
    val_fraction: float = 0.0
    folds: int | None = None
    fold: int = 0
    leave_out: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.by not in ("object", "random"):
            raise ValueError(f"split_by must be 'object' or 'random', not {self.by!r}")
        for name in ("test_fraction", "val_fraction"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), not {getattr(self, name)}")
        if self.folds is not None and not (self.folds >= 2 and 0 <= self.fold < self.folds):
            raise ValueError(f"folds must be at least 2 and fold in [0, folds), not folds={self.folds}, "
                             f"fold={self.fold}")
        if self.leave_out is not None and (self.by != "object" or self.folds is not None):
            raise ValueError("leave_out needs split_by='object' and no folds")

    def __str__(self) -> str:
        """The split in words, for messages: ``split by object, test fraction 0.2, seed 0``."""
        held = (f"object {self.leave_out!r} left out" if self.leave_out is not None
                else f"fold {self.fold} of {self.folds}" if self.folds is not None
                else f"test fraction {self.test_fraction}")
        val = f", val fraction {self.val_fraction}" if self.val_fraction else ""
        return f"split by {self.by}, {held}{val}, seed {self.seed}"


def groups_of(episodes: pd.DataFrame, by: str = "object") -> pd.Series:
    """Each episode's group: its object (by object; an episode without one is its own), else itself."""
    ids = episodes["episode_id"].astype(str)
    if by == "random":
        return ids
    objects = episodes["object"].astype(object)
    return objects.where(objects.notna(), "episode:" + ids).astype(str)


def _take(groups: list[str], sizes: Counter[str], fraction: float) -> set[str]:
    """Groups (already shuffled) taken in order until they hold ``fraction`` of the episodes; at
    least one when the fraction is not 0, never all."""
    total, taken, count = sum(sizes[g] for g in groups), set(), 0
    for group in groups[:-1]:
        if count >= fraction * total or fraction == 0:
            break
        taken.add(group)
        count += sizes[group]
    return taken


def assign_splits(episodes: pd.DataFrame, spec: SplitSpec) -> dict[str, Split]:
    """Returns episode id -> ``"train"``, ``"val"`` or ``"test"`` for every row of ``episodes``.

    Raises:
        ValueError: ``leave_out`` names no object of the table, or there are fewer groups than folds.
    """
    episodes = episodes.sort_values("episode_id", kind="stable")
    rng = np.random.default_rng(spec.seed)
    group_of = dict(zip(episodes["episode_id"].astype(str), groups_of(episodes, spec.by)))
    strata = (episodes["label"].astype(object).fillna("none") if spec.by == "random"
              else pd.Series("all", index=episodes.index))
    test: set[str] = set()
    val: set[str] = set()
    for stratum, part in episodes.groupby(strata.to_numpy(), sort=True):
        sizes = Counter(group_of[e] for e in part["episode_id"].astype(str).tolist())
        groups = sorted(sizes)
        order = [groups[i] for i in rng.permutation(len(groups))]
        if spec.leave_out is not None:
            if spec.leave_out not in groups:
                raise ValueError(f"leave_out: no object {spec.leave_out!r} (objects: {', '.join(groups)})")
            held = {spec.leave_out}
        elif spec.folds is not None:
            if len(order) < spec.folds:
                what = "objects" if spec.by == "object" else f"{stratum} episodes"
                raise ValueError(f"{spec.folds} folds need at least as many {what}, there are {len(order)}")
            held = set(np.array_split(np.array(order, dtype=object), spec.folds)[spec.fold].tolist())
        else:
            held = _take(order, sizes, spec.test_fraction)
        rest = [g for g in order if g not in held]
        test |= held
        val |= _take(rest, sizes, spec.val_fraction) if len(rest) > 1 else set()
    return {e: "test" if g in test else "val" if g in val else "train" for e, g in group_of.items()}


def save_split(path: str | Path, spec: SplitSpec, assignment: dict[str, Split], **extra: Any) -> Path:
    """Writes a split (its spec, the assignment and ``extra``, e.g. standardisation statistics) as JSON."""
    path = Path(path)
    path.write_text(json.dumps({"spec": asdict(spec), "assignment": assignment, **extra}, indent=1, sort_keys=True))
    return path


def load_split(path: str | Path) -> tuple[SplitSpec, dict[str, Split], dict[str, Any]]:
    """Reads a split written by :func:`save_split`: its spec, assignment and extra fields.

    Raises:
        ValueError: The file is not a saved split (a :class:`~tactile_data.errors.FileError`:
            not a regular file, too large or deep, not JSON).
    """
    path = Path(path)
    try:
        data = load_json_file(path)
    except OSError as error:
        raise ValueError(f"{path}: not a saved split ({reason(error)})") from None
    try:
        spec = SplitSpec(**data.pop("spec"))
        assignment = data.pop("assignment")
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{path}: not a saved split ({reason(error)})") from None
    if not isinstance(assignment, dict) or not set(assignment.values()) <= set(SPLITS):
        raise ValueError(f"{path}: not a saved split (the assignment is not episode -> train/val/test)")
    return spec, assignment, data
