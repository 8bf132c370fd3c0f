"""Writes one episode to MCAP and/or Parquet as its samples arrive.

Sample streams (IMU, displacement, joints, taxels) are handed over whole; frames one at a time,
so a video is never held in memory: their messages wait, serialised, in an unlinked temporary
file. The MCAP file's messages are written when the episode is complete, all in time order: the
episode info first, the phases at their start times, the samples and frames between them (so
chunks never overlap in time). Whole streams are written to Parquet on a background thread
(pyarrow encodes and compresses without the GIL).

What a stream kind is (its table, topics, messages) comes from :mod:`tactile_data.streams`.
"""

from __future__ import annotations

import errno
import heapq
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
import pandas as pd

from tactile_data.atomic import DiskFull, Stage
from tactile_data.episode import Episode
from tactile_data.formats.mcap_episode import McapEpisodeWriter
from tactile_data.formats.parquet_dataset import StreamStats, StreamTableWriter, episode_row
from tactile_data.frames import DEFAULT_SIZE, preprocess
from tactile_data.opencv import cv2
from tactile_data.ros.messages import Message, episode_messages, frame_message
from tactile_data.ros.typestore import typestore
from tactile_data.streams import is_frame_stream, kind_of, sort_streams

__all__ = ["FORMATS", "EpisodeWriter", "FrameRecord", "fill_writer", "mcap_path_of", "write_episode"]

FORMATS = ("mcap", "parquet")


@dataclass(frozen=True)
class FrameRecord:
    """One tactile frame on its way out: JPEG for MCAP, the ML-ready image for Parquet.

    Attributes:
        stream: ``tactip_<k>``.
        index: The frame's index in its video.
        t_ns: Its time.
        jpeg: The JPEG bytes (MCAP).
        image: The ML-ready ``size`` x ``size`` grayscale uint8 image (Parquet's ``image``).
    """

    stream: str
    index: int
    t_ns: int
    jpeg: bytes
    image: np.ndarray

    @property
    def pixels(self) -> np.ndarray:
        """The former name of :attr:`image`."""
        return self.image


class Unfinished(Exception):
    """An episode writer left without :meth:`EpisodeWriter.finish` (its files are dropped)."""


class _FrameSpool:
    """Serialised frame messages in an unlinked temporary file (gone however the process ends),
    with their times in memory, until they are written in time order."""

    def __init__(self, folder: Path, target: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.target = target
        self._file: BinaryIO = tempfile.TemporaryFile(dir=folder)
        self._index: list[tuple[int, int, str, str, int | None, int, int]] = []  # t, n, topic, type, seq, at, size
        self._size = 0

    def add(self, message: Message) -> None:
        data = typestore().serialize_cdr(message.data, message.type)
        try:
            self._file.write(data)
        except OSError as error:
            if error.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            free = shutil.disk_usage(self.target.parent).free / 1e6
            raise DiskFull(errno.ENOSPC, f"out of disk space writing {self.target} ({self._size / 1e6:.1f} MB of "
                                         f"frames held for it, {free:.1f} MB free)") from None
        self._index.append((message.t_ns, len(self._index), message.topic, message.type, message.sequence,
                            self._size, len(data)))
        self._size += len(data)

    def messages(self) -> Iterator[Message]:
        """The frames in time order (in the order added where times are equal)."""
        self._file.flush()
        fd = self._file.fileno()
        for t_ns, _, topic, typename, sequence, at, size in sorted(self._index):
            yield Message(t_ns, topic, typename, os.pread(fd, size, at), sequence)

    def close(self) -> None:
        self._file.close()


def mcap_path_of(out: Path, episode_id: str) -> Path:
    """Returns where an episode's MCAP file goes in a convert output."""
    return out / "episodes" / f"{episode_id}.mcap"


class EpisodeWriter:
    """Writes one episode under a convert output ``out``; nothing is in place before
    :meth:`commit` (or :meth:`finish`), and then every file at once (:class:`Stage`).

    Args:
        out: The convert output folder (``episodes/`` and ``dataset/`` go under it).
        episode_id: The episode's id.
        formats: Any of ``"mcap"``, ``"parquet"`` (none: the writer only counts).

    Attributes:
        stats: Stream name -> its count, time span and frame id, as added so far.
    """

    def __init__(self, out: Path, episode_id: str, formats: Iterable[str]) -> None:
        self.out, self.episode_id, self.formats = out, episode_id, set(formats)
        self.dataset = out / "dataset"
        self.stats: dict[str, StreamStats] = {}
        self.stage = Stage()
        self._stack = ExitStack()
        mcap_path = mcap_path_of(out, episode_id)
        self._mcap = (self._stack.enter_context(McapEpisodeWriter(mcap_path, stage=self.stage))
                      if "mcap" in self.formats else None)
        self._spool = _FrameSpool(mcap_path.parent, mcap_path) if self._mcap is not None else None
        if self._spool is not None:
            self._stack.callback(self._spool.close)
        self._tables: dict[str, StreamTableWriter] = {}
        self._background = ThreadPoolExecutor(1, thread_name_prefix="parquet") if "parquet" in self.formats else None
        self._written: list[Future[None]] = []  # the background writes of whole streams
        self._pending: list[Message] = []  # sample-stream messages, written with the frames at the end
        self._prepared = False

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        """Leaving without :meth:`prepare`, or on an exception, puts nothing in place."""
        if not self._prepared and kind is None:
            kind, value = Unfinished, Unfinished(f"{self.episode_id}: left without finish()")
        try:
            self._close(kind, value, tb)
        finally:
            self.stage.discard()  # whatever was not committed

    def _close(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        """Stops the background writes (waiting for them; dropping those not started when
        aborting), then closes every file: into place, or removed when ``kind`` is set."""
        try:
            if self._background is not None:
                self._background.shutdown(cancel_futures=kind is not None)
        finally:  # even when a second Ctrl-C lands in the wait
            self._stack.__exit__(kind, value, tb)

    def _table(self, stream: str) -> StreamTableWriter:
        table = kind_of(stream).table
        assert table is not None  # episode-level streams are refused before
        if table not in self._tables:
            self._tables[table] = StreamTableWriter(self.dataset, table, self.episode_id, stage=self.stage)
            self._stack.enter_context(self._tables[table])
        return self._tables[table]

    def add_stream(self, stream: str, df: pd.DataFrame, *, frame_id: str | None = None) -> None:
        """Adds a whole sample stream: a DataFrame of its table's columns but ``episode_id``,
        sorted by ``t_ns`` (long-form streams have one row per joint or pad and sample). The
        DataFrame must not be changed afterwards: it is written in the background.

        Args:
            stream: ``imu``, ``displacement``, ``joints`` or ``taxels``.
            df: The samples.
            frame_id: The MCAP ``header.frame_id`` (a bag's, kept as it was); by default
                ``df.attrs["frame_id"]``, else the stream's name.

        Raises:
            KeyError: Not a sample stream's name.
        """
        kind = kind_of(stream)
        if kind.frames or kind.episode_level:
            raise KeyError(f"{stream}: not a sample stream ({'add_frame' if kind.frames else 'the Episode'} takes it)")
        frame_id = frame_id or df.attrs.get("frame_id") or stream
        times = df["t_ns"].to_numpy()
        stats = self.stats.setdefault(stream, StreamStats(frame_id=frame_id))
        stats.add(np.unique(times) if kind.sample_key else times)
        if self._background is not None:
            self._written.append(self._background.submit(self._table(stream).write, df))
        if self._mcap is not None:
            self._pending.extend(kind.to_messages(stream, df, frame_id))

    def add_frame(self, frame: FrameRecord) -> None:
        """Adds one frame (any order: the MCAP file gets them in time order)."""
        self.stats.setdefault(frame.stream, StreamStats(frame_id=frame.stream)).add(frame.t_ns)
        if self._spool is not None:
            self._spool.add(frame_message(frame.stream, frame.t_ns, frame.jpeg, frame.index))
        if "parquet" in self.formats:
            height, width = frame.image.shape
            self._table(frame.stream).append({
                "t_ns": frame.t_ns, "stream": frame.stream, "frame": frame.index,
                "height": height, "width": width, "image": frame.image.tobytes(),
            })

    def finish(self, episode: Episode) -> dict[str, Any]:
        """:meth:`prepare`, then :meth:`commit`; returns the episode's row."""
        row = self.prepare(episode)
        self.commit()
        return row

    def commit(self) -> None:
        """Moves every file of the episode into place (with what else was added to :attr:`stage`)."""
        self.stage.commit()

    def prepare(self, episode: Episode) -> dict[str, Any]:
        """Writes every message in time order, the metadata, and completes every file, still as
        temporaries; returns the episode's row (``episodes.parquet`` columns and ``streams``)."""
        mcap_rel = None
        if self._mcap is not None and self._spool is not None:
            first = min((s.start_ns for s in self.stats.values() if s.start_ns is not None), default=None)
            samples = sorted(self._pending, key=attrgetter("t_ns"))  # stable: equal times keep their order
            self._pending = []
            self._mcap.write_all(heapq.merge(episode_messages(episode, first), samples, self._spool.messages(),
                                             key=attrgetter("t_ns")))
        for written in self._written:
            written.result()  # raises what a background write raised
        if self._mcap is not None:
            self._mcap.finish(episode)
            mcap_rel = mcap_path_of(self.out, self.episode_id).relative_to(self.out).as_posix()
        self._prepared = True
        self._close(None, None, None)
        return episode_row(episode, stats=self.stats, mcap_path=mcap_rel)


def write_episode(episode: Episode, out: Path, formats: Iterable[str] = FORMATS, *,
                  size: int = DEFAULT_SIZE) -> dict[str, Any]:
    """Writes an Episode that holds its streams (e.g. one read back from MCAP); returns its row."""
    with EpisodeWriter(out, episode.episode_id, formats) as writer:
        fill_writer(writer, episode, size=size)
        return writer.finish(episode)


def fill_writer(writer: EpisodeWriter, episode: Episode, *, size: int = DEFAULT_SIZE) -> None:
    """Adds every stream of an Episode that holds them to a writer, frames in time order.

    Frames are stored as JPEG in MCAP (JPEG sources pass through) and as the ML-ready
    ``size`` x ``size`` form in Parquet. A stream's ``df.attrs["frame_id"]`` is kept.
    """
    streams = sort_streams(episode.sources)
    for stream in streams:
        if not is_frame_stream(stream):
            writer.add_stream(stream, episode.stream(stream))
    frames = [
        (int(t), stream, int(i), image)
        for stream in streams if is_frame_stream(stream)
        for t, i, image in zip(*(episode.stream(stream)[c] for c in ("t_ns", "frame", "image")))
    ]
    for t, stream, index, image in sorted(frames, key=lambda f: f[0]):
        pixels = np.asarray(image)
        jpeg = image.data if image.encoding == "jpeg" else cv2.imencode(".jpg", pixels)[1].tobytes()
        square = pixels.ndim == 2 and pixels.shape == (size, size)
        writer.add_frame(FrameRecord(stream, index, t, jpeg, pixels if square else preprocess(pixels, size)))
