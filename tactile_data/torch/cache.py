"""A compact, memory-mapped cache of the ML-ready frames, built on first use.

Reading a triplet from the Parquet ``frames`` table means decoding a whole row group; the cache
holds each (episode, camera) stream as one uncompressed ``uint8 [frames, size, size]`` ``.npy``
array beside its ``int64`` frame times, so an item is nine slices of a memory map. DataLoader
workers open the same files and share the pages (nothing is copied into them when they start).

Entries are named by the content of the frames file they came from: its SHA-256 in the convert
manifest (``OUT/.tactile-data/<id>.json``) when the dataset sits in a convert output and the size
agrees, else its path, size and modification time. A changed episode is a new name, so the cache
never serves stale frames; two processes building one entry each write their own temporary and
rename it into place. The folder is ``$TACTILE_DATA_CACHE``, else ``$XDG_CACHE_HOME/tactile-data``,
else ``~/.cache/tactile-data``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
from tqdm import tqdm

from tactile_data.formats.parquet_dataset import Dataset, read_parquet
from tactile_data.manifest import read_manifest
from tactile_data.opencv import cv2

__all__ = ["CACHE_VARIABLE", "FrameCache", "cache_folder"]

CACHE_VARIABLE = "TACTILE_DATA_CACHE"
FORMAT = "1"  # bumped when the layout of an entry changes


def cache_folder() -> Path:
    """The cache's root folder (see the module's docstring)."""
    if folder := os.environ.get(CACHE_VARIABLE):
        return Path(folder)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tactile-data"


def frames_identity(dataset: Dataset, episode_id: str) -> str:
    """A name for the content of an episode's frames file (see the module's docstring)."""
    path = dataset.root / "frames" / f"{episode_id}.parquet"
    stat = path.stat()
    size = stat.st_size
    manifest = read_manifest(dataset.root.parent, episode_id)
    record = (manifest or {}).get("outputs", {}).get(f"{dataset.root.name}/frames/{episode_id}.parquet")
    if isinstance(record, dict) and record.get("size") == size and isinstance(record.get("sha256"), str):
        return record["sha256"][:24]
    return hashlib.sha256(f"{path.resolve()}\0{size}\0{stat.st_mtime_ns}".encode()).hexdigest()[:24]


class FrameCache:
    """The cached frame streams of one dataset at one size.

    Args:
        dataset: The Parquet dataset.
        size: The side of the cached frames (the dataset's own size needs no resampling).
        folder: The cache folder (default :func:`cache_folder`).
        progress: Show a progress bar while entries are built.
    """

    def __init__(self, dataset: Dataset, size: int, folder: str | Path | None = None, *, progress: bool = True) -> None:
        self.dataset = dataset
        self.size = size
        self.folder = Path(folder) if folder is not None else cache_folder()
        self.progress = progress

    def paths(self, episode_id: str, stream: str) -> tuple[Path, Path]:
        """The frames and times files of one stream (they may not exist yet)."""
        stem = f"v{FORMAT}-{frames_identity(self.dataset, episode_id)}-{stream}-{self.size}"
        return self.folder / f"{stem}.u8.npy", self.folder / f"{stem}.t_ns.npy"

    def ensure(self, streams: Iterable[tuple[str, str]]) -> dict[tuple[str, str], tuple[Path, Path]]:
        """Builds the missing entries of (episode id, stream) pairs; returns each one's files.

        Raises:
            EpisodeFileError: A frames file is truncated or corrupt.
            KeyError: An episode has no such stream in its frames file.
        """
        wanted = {key: self.paths(*key) for key in streams}
        missing: dict[str, list[str]] = {}
        for (episode_id, stream), (frames, times) in wanted.items():
            if not (frames.exists() and times.exists()):
                missing.setdefault(episode_id, []).append(stream)
        if missing:
            self.folder.mkdir(parents=True, exist_ok=True)
            bar = tqdm(missing.items(), desc="caching frames", unit="episode", disable=not self.progress)
            for episode_id, names in bar:
                self._build(episode_id, names, {name: wanted[(episode_id, name)] for name in names})
        return wanted

    def _build(self, episode_id: str, streams: list[str], paths: dict[str, tuple[Path, Path]]) -> None:
        table = read_parquet(self.dataset.root / "frames" / f"{episode_id}.parquet")
        for stream in streams:
            rows = table.filter(pc.equal(table["stream"], stream))
            if not len(rows):
                raise KeyError(f"{self.dataset.root}/frames/{episode_id}.parquet: no frames of {stream}")
            order = np.argsort(rows["t_ns"].to_numpy(), kind="stable")
            heights, widths = rows["height"].to_numpy(), rows["width"].to_numpy()
            images = rows["image"].to_pylist()
            frames = np.empty((len(order), self.size, self.size), np.uint8)
            for k, i in enumerate(order):
                image = np.frombuffer(images[i], np.uint8).reshape(int(heights[i]), int(widths[i]))
                frames[k] = image if image.shape == (self.size, self.size) else cv2.resize(
                    image, (self.size, self.size), interpolation=cv2.INTER_AREA)
            frames_path, times_path = paths[stream]
            _save(times_path, rows["t_ns"].to_numpy().astype(np.int64)[order])
            _save(frames_path, frames)  # last: an entry is complete once its frames file exists


def _save(path: Path, array: np.ndarray) -> None:
    """Writes an ``.npy`` file through a temporary renamed into place (a full disk raises OSError,
    leaves nothing, and never a half-written entry; a memory map written there would SIGBUS)."""
    tmp = path.with_name(f".~{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as file:
            np.save(file, array)
        os.replace(tmp, path)
    except BaseException as error:
        tmp.unlink(missing_ok=True)
        if isinstance(error, OSError):
            message = (f"{path}: cannot write the cache ({error.strerror or error}); "
                       f"${CACHE_VARIABLE} chooses its folder")
            raise (OSError(error.errno, message) if error.errno else OSError(message)) from None
        raise
