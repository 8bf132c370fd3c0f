"""Zhao et al.'s "3D-like" inputs: per episode, one frame triplet from each grasp phase."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch

from tactile_data.episode import PHASES
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.streams import is_frame_stream
from tactile_data.torch.base import LABEL_VALUES, EpisodeDataset
from tactile_data.torch.cache import FrameCache
from tactile_data.torch.splits import Split
from tactile_data.torch.transforms import Transform

__all__ = ["PAPER_FPS", "TripletDataset", "triplet_step"]

PAPER_FPS = 30  # the frame rate whose neighbours make a triplet: k = round(fps / 30)


def triplet_step(fps: float) -> int:
    """k of the triplet (T - k, T, T + k): ``round(fps / 30)``, at least 1 (60 Hz: 2, as the paper says)."""
    return max(1, round(fps / PAPER_FPS))


@dataclass(frozen=True)
class _Stream:
    """One camera of an item: its cached frames and, per phase, the first and last frame of the
    phase (positions in time order) and the step k."""

    frames: Path
    bounds: tuple[tuple[int, int], ...]
    k: int


class TripletDataset(EpisodeDataset):
    """Per episode and camera, a triplet (T - k, T, T + k) of frames from each of the approach, grasp
    and lift phases (Zhao et al.), from the ML-ready frames of the Parquet dataset.

    T is the middle frame of the phase (evaluation; documented and fixed), or, with
    ``random_t=True``, drawn uniformly for each item among the frames whose whole triplet lies inside
    the phase (training; a new draw per :meth:`set_epoch`). A phase holds frames from its start time
    up to, not including, its end time (the lift: including it). Episodes without a label, without
    the camera, without phases, or with a phase too short for a triplet are left out and reported
    (:attr:`excluded`, and one warning).

    Args:
        root: A ``dataset/`` folder, or a convert output holding one.
        split: See :class:`~tactile_data.torch.base.EpisodeDataset` (and its split keywords).
        camera: ``k`` for ``tactip_<k>``; a sequence of them, stacked in each item; or ``"each"``:
            one item per episode and camera.
        size: The side of the frames (the dataset's own, 256 by default, needs no resampling).
        transform: Applied to the item's float frames with a per-item seeded generator
            (:mod:`tactile_data.torch.transforms`).
        dtype: ``"float32"`` (I / 255 in [0, 1]) or ``"uint8"`` (raw 0-255, for conversion on the GPU;
            no transform).
        random_t: Draw T within each phase (training) instead of its middle frame.
        cache_dir: Where the frame cache lives (:mod:`tactile_data.torch.cache`).
        progress: A progress bar while the cache is built.

    Items: ``{"triplets": [3 phases, 3 frames, H, W]`` (stacked cameras: ``[cameras, 3, 3, H, W]``),
    ``"label": int64`` (1 = stable), ``"episode_id": str``, ``"camera": int`` (``-1`` when stacked)``}``.
    """

    def __init__(self, root: str | Path, split: Split | None = None, *,
                 camera: int | Sequence[int] | Literal["each"] = 0, size: int = DEFAULT_SIZE,
                 transform: Transform | None = None, dtype: Literal["float32", "uint8"] = "float32",
                 random_t: bool = False, cache_dir: str | Path | None = None, progress: bool = True,
                 **split_args: Any) -> None:
        super().__init__(root, split, **split_args)
        if dtype not in ("float32", "uint8"):
            raise ValueError(f"dtype must be 'float32' or 'uint8', not {dtype!r}")
        if dtype == "uint8" and transform is not None:
            raise ValueError("transforms work on float frames: use dtype='float32' with a transform")
        self.camera, self.size, self.transform, self.dtype, self.random_t = camera, size, transform, dtype, random_t
        self.stacked = not isinstance(camera, int) and camera != "each"
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()  # seen by persistent workers too
        self._maps: dict[Path, np.ndarray] = {}
        wanted = self._wanted_streams()
        files = FrameCache(self.dataset, size, cache_dir, progress=progress).ensure(
            {(e, s) for e, _, streams in wanted for s in streams})
        rates = self.dataset.streams.set_index(["episode_id", "stream"])["rate_hz"]
        phases = {row["episode_id"]: row for row in self.dataset.episodes.to_dict("records")}
        self.items: list[tuple[str, int, int, tuple[_Stream, ...]]] = []
        for episode_id, label, streams in wanted:
            row = phases[episode_id]
            bounds = [(int(row[f"{p}_start_ns"]), int(row[f"{p}_end_ns"])) for p in PHASES]
            parts, short = [], []
            for stream in streams:
                frames, times = files[(episode_id, stream)]
                rate = rates.get((episode_id, stream))
                k = triplet_step(PAPER_FPS if rate is None or pd.isna(rate) or rate <= 0 else float(rate))
                spans = _phase_spans(np.load(times), bounds)
                short += [p for p, (lo, hi) in zip(PHASES, spans) if hi - lo < 2 * k]
                parts.append(_Stream(frames, spans, k))
            if short:
                self.exclude(f"too short for a triplet in the {short[0]} phase", [episode_id])
                continue
            cam = -1 if self.stacked else int(streams[0].removeprefix("tactip_"))
            self.items.append((episode_id, LABEL_VALUES[label], cam, tuple(parts)))
        self.warn_excluded()

    def _wanted_streams(self) -> list[tuple[str, str, tuple[str, ...]]]:
        """(episode id, label, frame streams) of each item; episodes that lack them are excluded."""
        rows = self.rows()
        has = self.dataset.streams.groupby("episode_id")["stream"].agg(lambda s: [n for n in s if is_frame_stream(n)])
        unphased = rows["approach_start_ns"].isna() | rows["grasp_start_ns"].isna() | rows["lift_start_ns"].isna()
        self.exclude("without phases", rows.loc[unphased, "episode_id"])
        wanted: list[tuple[str, str, tuple[str, ...]]] = []
        for episode_id, label in rows.loc[~unphased, ["episode_id", "label"]].itertuples(index=False):
            streams = sorted(has.get(episode_id, []), key=lambda s: int(s.removeprefix("tactip_")))
            chosen: list[tuple[str, ...]]
            if self.camera == "each":
                chosen = [(s,) for s in streams]
            else:
                cameras = [self.camera] if isinstance(self.camera, int) else list(self.camera)
                names = tuple(f"tactip_{c}" for c in cameras)
                chosen = [names] if set(names) <= set(streams) else []
            if not chosen:
                self.exclude(f"without camera {self.camera}" if self.camera != "each" else "without frames",
                             [episode_id])
            wanted += [(episode_id, label, names) for names in chosen]
        return wanted

    def __len__(self) -> int:
        return len(self.items)

    @property
    def epoch(self) -> int:
        """The epoch whose random T and perturbations the items draw."""
        return int(self._epoch)

    def set_epoch(self, epoch: int) -> None:
        """Draws new random T and perturbations for the next epoch (as ``DistributedSampler`` does),
        in DataLoader workers too (``persistent_workers=True`` included: the epoch is shared memory)."""
        self._epoch.fill_(epoch)

    def __getitem__(self, index: int) -> dict[str, Any]:
        episode_id, label, camera, streams = self.items[index]
        seed = int(np.random.SeedSequence([self.spec.seed, self.epoch, index]).generate_state(1)[0])
        generator = torch.Generator().manual_seed(seed)
        stacked = [self._triplets(stream, generator) for stream in streams]
        frames = torch.from_numpy(np.stack(stacked) if self.stacked else stacked[0])
        if self.dtype == "float32":
            frames = frames.float().div_(255)
            if self.transform is not None:
                frames = self.transform(frames, generator)
        return {"triplets": frames, "label": torch.tensor(label), "episode_id": episode_id, "camera": camera}

    def _triplets(self, stream: _Stream, generator: torch.Generator) -> np.ndarray:
        """The stream's ``uint8 [3 phases, 3 frames, H, W]``."""
        k, centres = stream.k, []
        for lo, hi in stream.bounds:
            if self.random_t:
                centres.append(lo + k + int(torch.randint(hi - lo - 2 * k + 1, (), generator=generator)))
            else:
                centres.append((lo + hi) // 2)
        positions = np.array([[t - k, t, t + k] for t in centres]).reshape(-1)
        frames = self._map(stream.frames)[positions]
        return frames.reshape(3, 3, *frames.shape[1:])

    def _map(self, path: Path) -> np.ndarray:
        """The memory map of a cached stream, opened once per process."""
        if path not in self._maps:
            self._maps[path] = np.load(path, mmap_mode="r")
        return self._maps[path]

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers open their own memory maps
        return {**self.__dict__, "_maps": {}}


def _phase_spans(times: np.ndarray, bounds: list[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    """Per phase, the positions of its first and last frame (the last phase includes its end time)."""
    spans = []
    for i, (start, end) in enumerate(bounds):
        lo = int(np.searchsorted(times, start, "left"))
        hi = int(np.searchsorted(times, end, "right" if i == len(bounds) - 1 else "left")) - 1
        spans.append((lo, hi))
    return tuple(spans)
