"""Writes one episode to MCAP and/or Parquet as its samples arrive.

Sample streams (IMU, displacement, joints, taxels) are handed over whole; frames one at a time,
so a video is never held in memory. MCAP messages go out in time order: buffered sample-stream
messages are interleaved with the frames as they come. Whole streams are written to Parquet on a
background thread (pyarrow encodes and compresses without the GIL) while MCAP is written.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.atomic import Stage
from tactile_data.episode import Episode, is_frame_stream
from tactile_data.formats.mcap_episode import McapEpisodeWriter
from tactile_data.formats.parquet_dataset import StreamStats, StreamTableWriter, episode_row, table_of_stream
from tactile_data.formats.ros_messages import LONG_STREAMS, Message, frame_message, stream_messages
from tactile_data.frames import DEFAULT_SIZE, preprocess
from tactile_data.opencv import cv2

__all__ = ["FORMATS", "EpisodeWriter", "FrameRecord", "fill_writer", "mcap_path_of", "write_episode"]

FORMATS = ("mcap", "parquet")


@dataclass(frozen=True)
class FrameRecord:
    """One tactile frame on its way out: JPEG for MCAP, preprocessed pixels for Parquet."""

    stream: str
    index: int
    t_ns: int
    jpeg: bytes
    pixels: np.ndarray


class Unfinished(Exception):
    """An episode writer left without :meth:`EpisodeWriter.finish` (its files are dropped)."""


def mcap_path_of(out: Path, episode_id: str) -> Path:
    """Returns where an episode's MCAP file goes in a convert output."""
    return out / "episodes" / f"{episode_id}.mcap"


class EpisodeWriter:
    """Writes one episode under a convert output ``out``; nothing is in place before
    :meth:`commit` (or :meth:`finish`), and then every file at once (:class:`Stage`).

    Args:
        out: The convert output folder (``episodes/`` and ``dataset/`` go under it).
        episode_id: The episode's id.
        formats: Any of ``"mcap"``, ``"parquet"``.
    """

    def __init__(self, out: Path, episode_id: str, formats: Iterable[str]) -> None:
        self.out, self.episode_id, self.formats = out, episode_id, set(formats)
        self.dataset = out / "dataset"
        self.stats: dict[str, StreamStats] = {}
        self.stage = Stage()
        self._stack = ExitStack()
        self._mcap = (
            self._stack.enter_context(McapEpisodeWriter(mcap_path_of(out, episode_id), stage=self.stage))
            if "mcap" in self.formats else None
        )
        self._tables: dict[str, StreamTableWriter] = {}
        self._background = ThreadPoolExecutor(1, thread_name_prefix="parquet") if "parquet" in self.formats else None
        self._written: list[Future[None]] = []  # the background writes of whole streams
        self._pending: deque[Message] = deque()  # sample-stream messages not yet written, by time
        self._sorted = True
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
        table = table_of_stream(stream)
        if table not in self._tables:
            self._tables[table] = StreamTableWriter(self.dataset, table, self.episode_id, stage=self.stage)
            self._stack.enter_context(self._tables[table])
        return self._tables[table]

    def add_stream(self, stream: str, df: pd.DataFrame) -> None:
        """Adds a whole sample stream (a DataFrame of its table's columns, sorted by ``t_ns``;
        long-form streams have one row per joint or pad and sample). The DataFrame must not be
        changed afterwards: it is written in the background."""
        times = df["t_ns"].to_numpy()
        self.stats.setdefault(stream, StreamStats()).add(np.unique(times) if stream in LONG_STREAMS else times)
        if self._background is not None:
            self._written.append(self._background.submit(self._table(stream).write, df))
        if self._mcap is not None:
            self._pending.extend(stream_messages(stream, df))
            self._sorted = False

    def add_frame(self, frame: FrameRecord) -> None:
        """Adds one frame; frames of a stream come in time order."""
        self.stats.setdefault(frame.stream, StreamStats()).add(frame.t_ns)
        if self._mcap is not None:
            self._flush_until(frame.t_ns)
            self._mcap.write(frame_message(frame.stream, frame.t_ns, frame.jpeg), sequence=frame.index)
        if "parquet" in self.formats:
            height, width = frame.pixels.shape
            self._table(frame.stream).append({
                "t_ns": frame.t_ns, "camera": int(frame.stream.split("_")[1]), "frame": frame.index,
                "height": height, "width": width, "pixels": frame.pixels.tobytes(),
            })

    def _flush_until(self, t_ns: int | None) -> None:
        """Writes the pending messages up to ``t_ns`` (all of them for ``None``), in time order."""
        assert self._mcap is not None
        if not self._sorted:  # once per batch of streams; stable, so equal times keep their order
            self._pending = deque(sorted(self._pending, key=itemgetter(0)))
            self._sorted = True
        if t_ns is None:
            self._mcap.write_all(self._pending)
            self._pending.clear()
            return
        while self._pending and self._pending[0][0] <= t_ns:
            self._mcap.write(self._pending.popleft())

    def finish(self, episode: Episode) -> dict[str, Any]:
        """:meth:`prepare`, then :meth:`commit`; returns the episode's row."""
        row = self.prepare(episode)
        self.commit()
        return row

    def commit(self) -> None:
        """Moves every file of the episode into place (with what else was added to :attr:`stage`)."""
        self.stage.commit()

    def prepare(self, episode: Episode) -> dict[str, Any]:
        """Writes the phases and metadata and completes every file, still as temporaries;
        returns the episode's row."""
        if self._mcap is not None:
            self._flush_until(None)
        for written in self._written:
            written.result()  # raises what a background write raised
        mcap_rel = None
        if self._mcap is not None:
            start = min((s.first_ns for s in self.stats.values() if s.first_ns is not None), default=0)
            self._mcap.finish(episode, start)
            mcap_rel = str(mcap_path_of(self.out, self.episode_id).relative_to(self.out))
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
    ``size`` x ``size`` form in Parquet.
    """
    for stream in episode.sources:
        if not is_frame_stream(stream):
            writer.add_stream(stream, episode.stream(stream))
    frames = [
        (int(t), stream, int(i), image)
        for stream in episode.sources if is_frame_stream(stream)
        for t, i, image in zip(*(episode.stream(stream)[c] for c in ("t_ns", "frame", "image")))
    ]
    for t, stream, index, image in sorted(frames, key=lambda f: f[0]):
        pixels = np.asarray(image)
        jpeg = image.data if image.encoding == "jpeg" else cv2.imencode(".jpg", pixels)[1].tobytes()
        square = pixels.ndim == 2 and pixels.shape == (size, size)
        writer.add_frame(FrameRecord(stream, index, t, jpeg, pixels if square else preprocess(pixels, size)))
