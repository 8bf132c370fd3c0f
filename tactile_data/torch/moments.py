"""Hyttinen et al.'s grasp features: image moments of each tactile pad plus joint values, at the
moment the hand is closed, standardised with the training split's statistics."""

from __future__ import annotations

import hashlib
import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tactile_data.features import is_fingertip, moment_names, pad_moments
from tactile_data.files import open_regular
from tactile_data.progress import progress_bar
from tactile_data.torch.base import LABEL_VALUES, NON_FINITE, EpisodeDataset
from tactile_data.torch.cache import cache_folder, write_cache_file
from tactile_data.torch.splits import Split, groups_of
from tactile_data.torch.taxels import joint_names, joint_series, pad_grids

__all__ = ["DEFAULT_JOINTS", "MomentFeatureDataset", "pad_moments"]

# The joint values of each hand's features: Robotiq's three proximal finger joints and its
# scissor (the paper's 4); Barrett's spread and three proximal flexion joints. Other sources:
# every joint with a position.
DEFAULT_JOINTS = {
    "robotiq": ("finger_1_joint_1", "finger_2_joint_1", "finger_middle_joint_1", "palm_finger_1_joint"),
    "barrett": ("bh_j11_joint", "bh_j12_joint", "bh_j22_joint", "bh_j32_joint"),
}
FORMAT = "2"  # 2: episodes with non-finite features are left out


class MomentFeatureDataset(EpisodeDataset):
    """Per episode: moments of order <= 1 (m00, m10, m01) of each fingertip pad, m00 of the other
    pads, and the joint positions, at the episode's ``closed_ns`` (when the hand is fully closed;
    an episode with one taxel sample, a tabular row, uses it). The Robotiq layout gives
    3 x 3 + 4 = 13 tactile and 4 joint values, 17 features.

    Features are standardised to zero mean and unit variance with statistics of the training
    split only (stored with :meth:`save_split`); a feature constant in it is 0 everywhere. Episodes
    without a label, a closing time or the layout of the others are left out and reported.

    Args:
        root, split: See :class:`~tactile_data.torch.base.EpisodeDataset` (and its split keywords).
        joints: The joints whose positions are features (default :data:`DEFAULT_JOINTS` by source).
        standardize: Standardise (default) or give the raw values.
        cache_dir: Where the computed features are kept (:mod:`tactile_data.torch.cache`).
        progress: A progress bar while features are computed.

    Items: ``{"features": float32[F], "label": int64, "episode_id", "object": str, "prototype": int}``
    (``""`` and ``-1`` where unknown).
    """

    def __init__(self, root: str | Path, split: Split | None = None, *, joints: tuple[str, ...] | None = None,
                 standardize: bool = True, cache_dir: str | Path | None = None, progress: bool = True,
                 **split_args: Any) -> None:
        super().__init__(root, split, **split_args)
        everything = self.dataset.episodes[self.dataset.episodes["label"].notna()].sort_values("episode_id")
        self._rows = {r["episode_id"]: r for r in everything[["episode_id", "source", "meta_json"]].to_dict("records")}
        ids, names, raw, dropped = self._features(everything["episode_id"].tolist(), joints, cache_dir, progress)
        if not ids:
            raise ValueError(f"{self.dataset.root}: none of its labelled episodes has moment features "
                             f"({_reasons(dropped)}); moment features (klr's input) need taxel pads, as "
                             "robotiq, barrett and taxel-csv datasets have")
        self.feature_names: list[str] = names
        splits = np.array([self.assignment.get(e) for e in ids], dtype=object)
        chosen = set(self.rows()["episode_id"])  # the split's labelled episodes (the others reported)
        for reason, dropped_ids in dropped.items():
            self.exclude(reason, [e for e in dropped_ids if e in chosen])
        if "moment_stats" in self.saved:
            stats = self.saved["moment_stats"]
            if stats["names"] != names:
                raise ValueError("the saved split's features are not this dataset's: "
                                 f"{stats['names']} != {names}")
            mean, std = np.array(stats["mean"]), np.array(stats["std"])
        else:
            train = raw[splits == "train"]
            if standardize and not len(train):
                raise ValueError(f"{self.dataset.root}: the split has no training episodes to standardise with "
                                 "(pass standardize=False, or a split_file with saved statistics)")
            mean = train.mean(axis=0) if len(train) else np.zeros(len(names))
            std = train.std(axis=0) if len(train) else np.ones(len(names))
        self.mean, self.std = mean, std
        values = np.where(std > 0, (raw - mean) / np.where(std > 0, std, 1), 0.0) if standardize else raw
        keep = np.array([e in chosen for e in ids], bool)
        rows = everything.set_index("episode_id").loc[np.array(ids, dtype=object)[keep]]
        self.episode_ids: list[str] = list(rows.index)
        self.features = values[keep].astype(np.float32)
        self.labels = rows["label"].map(LABEL_VALUES).to_numpy(np.int64)
        self.objects = rows["object"].astype(object).fillna("").astype(str).to_numpy()
        self.groups = groups_of(rows.reset_index()).to_numpy()  # an episode without an object: its own group
        self.prototypes = rows["prototype"].astype("Int64").fillna(-1).to_numpy(np.int64)
        self.warn_excluded()

    def split_extra(self) -> dict[str, Any]:
        return {**self.saved, "moment_stats": {"names": self.feature_names, "mean": self.mean.tolist(),
                                               "std": self.std.tolist()}}

    def __len__(self) -> int:
        return len(self.episode_ids)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return {"features": torch.from_numpy(self.features[index]), "label": torch.tensor(self.labels[index]),
                "episode_id": self.episode_ids[index], "object": self.objects[index],
                "prototype": int(self.prototypes[index])}

    def to_numpy(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X, y, groups)``: features ``[N, F]``, labels (1 = stable) and objects (an episode without
        one is a group of its own), for scikit-style use."""
        return self.features, self.labels, self.groups

    def _features(self, episode_ids: list[str], joints: tuple[str, ...] | None, cache_dir: str | Path | None,
                  progress: bool) -> tuple[list[str], list[str], np.ndarray, dict[str, list[str]]]:
        """The raw features of the episodes that have them, and why the others have none; read from
        the cache when the taxels and joints files are unchanged."""
        root = self.dataset.root
        identity = hashlib.sha256(json.dumps([FORMAT, joints]).encode())
        for episode_id in episode_ids:  # what the features come from: the episode's row and its files
            row = self._rows[episode_id]
            identity.update(json.dumps([row["source"], row["meta_json"]]).encode())
            for table in ("taxels", "joints"):
                path = root / table / f"{episode_id}.parquet"
                stat = path.stat() if path.exists() else None
                identity.update(f"{path}\0{stat and (stat.st_size, stat.st_mtime_ns)}\n".encode())
        cached = Path(cache_dir) if cache_dir is not None else cache_folder()
        path = cached / f"moments-v{FORMAT}-{identity.hexdigest()[:24]}.npz"
        if path.exists() and (cached_features := _read_features(path)) is not None:
            return cached_features
        ids, names, rows = [], None, []
        dropped: dict[str, list[str]] = {}
        for episode_id in progress_bar(episode_ids, desc="moment features", unit="episode", enabled=progress):
            found = self._episode_features(episode_id, joints)
            if isinstance(found, str):
                dropped.setdefault(found, []).append(episode_id)
                continue
            if names is None:
                names = found[0]
            if found[0] != names:
                dropped.setdefault("another pad or joint layout than the first episode's", []).append(episode_id)
                continue
            ids.append(episode_id)
            rows.append(found[1])
        values = np.array(rows, np.float64).reshape(len(rows), len(names or []))
        write_cache_file(path, lambda file: np.savez(
            file, ids=np.array(ids, dtype=str), names=np.array(names or [], dtype=str), values=values,
            dropped=np.array(json.dumps(dropped))))
        return ids, names or [], values, dropped

    def _episode_features(self, episode_id: str, joints: tuple[str, ...] | None) -> tuple[list[str], list[float]] | str:
        """One episode's feature names and values, or why it has none."""
        row = self._rows[episode_id]
        meta = json.loads(row["meta_json"])
        found = pad_grids(self.dataset, episode_id)
        if found is None:
            return "without taxels"
        times, pads = found
        closed = meta.get("closed_ns")
        if closed is None and len(times) != 1:
            return "without a closing time (closed_ns)"
        at = int(closed) if closed is not None else int(times[0])
        sample = max(0, int(np.searchsorted(times, at, "right")) - 1)  # the last sample at or before it
        names, values = [], []
        for pad in pads:
            fingertip, grid = is_fingertip(pad.name, meta), pad.values[sample]
            if np.isinf(grid).any():  # NaN is a cell that does not exist
                return NON_FINITE
            names += [f"{pad.name}.{m}" for m in moment_names(fingertip)]
            with np.errstate(all="ignore"):  # sums past the float range: left out below
                values += pad_moments(grid, 1 if fingertip else 0).tolist()
        table = self.dataset.arrow("joints", episode_id)
        wanted = joints or DEFAULT_JOINTS.get(row["source"]) or tuple(joint_names(table))
        for joint in wanted:
            series = joint_series(table, joint, "position")
            if series is None:
                return f"without joint {joint}"
            offsets = (series[0] - at).astype(np.float64)  # exact before the cast
            names.append(f"{joint}.position")
            values.append(float(np.interp(0.0, offsets, series[1])))
        return (names, values) if np.isfinite(values).all() else NON_FINITE


def _read_features(path: Path) -> tuple[list[str], list[str], np.ndarray, dict[str, list[str]]] | None:
    """The cached features of :meth:`MomentFeatureDataset._features`; ``None`` (with a warning
    naming the file) when it is damaged, so that they are computed again."""
    try:
        with open_regular(path) as file, np.load(file, allow_pickle=False) as data:
            return data["ids"].tolist(), data["names"].tolist(), data["values"], json.loads(str(data["dropped"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        warnings.warn(f"{path}: a damaged cache entry ({type(error).__name__}), computed again", stacklevel=4)
        return None


def _reasons(dropped: dict[str, list[str]]) -> str:
    """Why episodes have no features, counted: ``"12 without taxels"``."""
    return "; ".join(f"{len(ids)} {reason}" for reason, ids in dropped.items()) or "it has no labelled episodes"
