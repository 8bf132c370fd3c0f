"""A compact, memory-mapped cache of the ML-ready frames, built on first use.

Reading a triplet from the Parquet ``frames`` table means decoding a whole row group; the cache
holds each (episode, camera) stream as one uncompressed ``uint8 [frames, size, size]`` ``.npy``
array beside its ``int64`` frame times, so an item is nine slices of a memory map. DataLoader
workers open the same files and share the pages (nothing is copied into them when they start).

Entries are named by the content of the frames file they came from: its SHA-256 in the convert
manifest (``OUT/.tactile-data/<id>.json``) when the dataset sits in a convert output and the size
agrees, else its path, size and modification time. A changed episode is a new name, so the cache
never serves stale frames; two processes building one entry each write their own temporary and
rename it into place. Each entry's record (``.json``, written last) holds the size and a sampled
checksum of its two files; an entry that disagrees with it (truncated, altered) is built again with
a warning naming it, or, in a cache that cannot be written, is a one-line error naming it. The
folder is ``$TACTILE_DATA_CACHE``, else ``$XDG_CACHE_HOME/tactile-data``, else ``~/.cache/tactile-data``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np
import pyarrow.compute as pc

from tactile_data.errors import FileError
from tactile_data.files import not_regular, open_regular
from tactile_data.formats.parquet_dataset import Dataset, read_parquet
from tactile_data.jsonfile import load_json_file
from tactile_data.manifest import read_manifest
from tactile_data.opencv import cv2
from tactile_data.progress import progress_bar

__all__ = ["CACHE_VARIABLE", "CacheError", "FrameCache", "cache_folder", "write_cache_file"]

CACHE_VARIABLE = "TACTILE_DATA_CACHE"
FORMAT = "2"  # bumped when the layout of an entry changes (2: each entry's record)
BLOCK = 1 << 12  # the checksum reads the first and last block of a file and SAMPLES blocks between
SAMPLES = 8
RECORD_BYTES = 1 << 16  # an entry's record: two files' names, sizes and checksums


class CacheError(OSError):
    """A cache file that cannot be written or repaired (the message names it).

    Attributes:
        reason: Why, in the system's words (``"Read-only file system"``).
    """

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


def cache_folder() -> Path:
    """The cache's root folder (see the module's docstring)."""
    if folder := os.environ.get(CACHE_VARIABLE):
        return Path(folder)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tactile-data"


def frames_identity(dataset: Dataset, episode_id: str) -> str:
    """A name for the content of an episode's frames file (see the module's docstring)."""
    path = dataset.root / "frames" / f"{episode_id}.parquet"
    info = path.stat()
    size = info.st_size
    manifest = read_manifest(dataset.root.parent, episode_id)
    record = (manifest or {}).get("outputs", {}).get(f"{dataset.root.name}/frames/{episode_id}.parquet")
    if isinstance(record, dict) and record.get("size") == size and isinstance(record.get("sha256"), str):
        return record["sha256"][:24]
    return hashlib.sha256(f"{path.resolve()}\0{size}\0{info.st_mtime_ns}".encode()).hexdigest()[:24]


def write_cache_file(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Writes a cache file with ``write`` through a temporary renamed into place (a failed write
    leaves nothing, and never a half-written file; a memory map of one would SIGBUS).

    Raises:
        CacheError: The cache cannot be written (read-only, full): one line naming ``path``.
    """
    tmp = path.with_name(f".~{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as file:
            write(file)
        os.replace(tmp, path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(error, OSError):
            reason = error.strerror or str(error)
            raise CacheError(f"{path}: cannot write the cache ({reason}); ${CACHE_VARIABLE} chooses its folder",
                             reason) from None
        raise


def _checksum(path: Path, size: int) -> str:
    """A cheap checksum of a file: SHA-256 of its size and of blocks at its start, end and between."""
    digest = hashlib.sha256(str(size).encode())
    offsets = sorted({0, max(0, size - BLOCK), *(size * i // (SAMPLES + 1) for i in range(1, SAMPLES + 1))})
    with open_regular(path) as file:
        for offset in offsets:
            file.seek(offset)
            digest.update(file.read(BLOCK))
    return digest.hexdigest()


def _file_record(path: Path) -> dict[str, Any]:
    size = path.stat().st_size
    return {"name": path.name, "size": size, "checksum": _checksum(path, size)}


def _damage(record_path: Path, files: tuple[Path, Path]) -> str | None:
    """What is wrong with an entry whose record exists, naming the file (``None``: sound)."""
    try:
        record = load_json_file(record_path, RECORD_BYTES)
        expected = {entry["name"]: entry for entry in record["files"]}
    except (OSError, ValueError, KeyError, TypeError) as error:  # FileError: a FIFO, too large, not JSON
        why = error.problem if isinstance(error, FileError) else type(error).__name__
        return f"{record_path}: unreadable record ({why})"
    for path in files:
        entry = expected.get(path.name)
        try:
            info = path.stat()
        except FileNotFoundError:
            return f"{path}: missing"
        if not isinstance(entry, dict) or not_regular(info.st_mode) is not None:
            return f"{path}: not the file its record describes"
        if info.st_size != (size := entry.get("size")):
            return f"{path}: {info.st_size:,} bytes, its record says {f'{size:,}' if isinstance(size, int) else size}"
        if _checksum(path, info.st_size) != entry.get("checksum"):
            return f"{path}: its content differs from its record"
    return None


class FrameCache:
    """The cached frame streams of one dataset at one size.

    Args:
        dataset: The Parquet dataset.
        size: The side of the cached frames (the dataset's own size needs no resampling).
        folder: The cache folder (default :func:`cache_folder`).
        progress: Show a progress bar (on a terminal) while entries are built.
    """

    def __init__(self, dataset: Dataset, size: int, folder: str | Path | None = None, *, progress: bool = True) -> None:
        self.dataset = dataset
        self.size = size
        self.folder = Path(folder) if folder is not None else cache_folder()
        self.progress = progress

    def entry(self, episode_id: str, stream: str) -> tuple[Path, Path, Path]:
        """The frames and times files of one stream and its entry's record: their sizes and
        checksums, written last (none may exist yet)."""
        stem = f"v{FORMAT}-{frames_identity(self.dataset, episode_id)}-{stream}-{self.size}"
        return (self.folder / f"{stem}.u8.npy", self.folder / f"{stem}.t_ns.npy", self.folder / f"{stem}.json")

    def ensure(self, streams: Iterable[tuple[str, str]]) -> dict[tuple[str, str], tuple[Path, Path]]:
        """Builds the missing and damaged entries of (episode id, stream) pairs (a damaged one
        with a warning naming it); returns each one's files.

        Raises:
            CacheError: An entry cannot be written (a damaged one: the message names it too).
            EpisodeFileError: A frames file is truncated or corrupt.
            KeyError: An episode has no such stream in its frames file.
        """
        entries = {key: self.entry(*key) for key in streams}
        missing: dict[str, list[str]] = {}
        damaged: dict[tuple[str, str], str] = {}
        for key, (frames, times, record) in entries.items():
            if record.exists() and (problem := _damage(record, (frames, times))) is not None:
                damaged[key] = problem
            if not record.exists() or key in damaged:
                missing.setdefault(key[0], []).append(key[1])
        for episode_id, names in progress_bar(missing.items(), desc="caching frames", unit="episode",
                                              enabled=self.progress):
            try:
                self._build(episode_id, {name: entries[(episode_id, name)] for name in names})
            except CacheError as error:
                problem = next((damaged[(episode_id, n)] for n in names if (episode_id, n) in damaged), None)
                if problem is None:
                    raise
                raise CacheError(f"{problem}: a damaged cache entry that cannot be built again ({error.reason}); "
                                 f"${CACHE_VARIABLE} chooses the cache's folder", error.reason) from None
        for problem in damaged.values():
            warnings.warn(f"{problem}: a damaged cache entry, built again", stacklevel=2)
        return {key: (frames, times) for key, (frames, times, _) in entries.items()}

    def _build(self, episode_id: str, entries: dict[str, tuple[Path, Path, Path]]) -> None:
        table = read_parquet(self.dataset.root / "frames" / f"{episode_id}.parquet")
        for stream, entry in entries.items():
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
            times = rows["t_ns"].to_numpy().astype(np.int64)[order]
            _write(entry, frames, times)


def _write(entry: tuple[Path, Path, Path], frames: np.ndarray, times: np.ndarray) -> None:
    """Writes an entry's two files, then its record (an entry is complete once that exists)."""
    frames_path, times_path, record = entry
    write_cache_file(times_path, lambda file: np.save(file, times))
    write_cache_file(frames_path, lambda file: np.save(file, frames))
    text = json.dumps({"files": [_file_record(frames_path), _file_record(times_path)]}).encode()
    write_cache_file(record, lambda file: file.write(text))
