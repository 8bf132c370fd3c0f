"""A trial recorded straight into an MCAP episode (``record --format mcap``): ``<trial>.mcap`` in
the trial folder, in the episode format of CONTRACT §4.

The sources only hand their samples over (a deque append: they never wait on the file). A writer
thread of its own turns them into messages at least every :data:`FLUSH_S` (the IMU's bytes into
``sensor_msgs/Imu`` cycles, timed as ``convert`` times ``imu.bin`` through its arrival log),
holds them a little (:data:`REORDER_S`, and an IMU cycle until the next one begins, at most
:data:`MAX_HOLD_S`) so that they go out in time order, and writes those older than that as whole
chunks, fsynced: a killed recorder loses at most the hold, the cadence and one write (well under
the second of CONTRACT §7; a message made after later ones were written goes into the next chunk).
``convert`` reads the whole chunks of a killed recording; a clean stop writes the summary, then
rewrites the file with the episode's phases, info and metadata.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.converters.witmotion_binary import cycle_starts, parse_imu_bin
from tactile_data.converters.witmotion_packets import (
    ANGLES,
    LINEAR_ACCELERATION,
    PACKET_SIZE,
    TEMPERATURE,
    encode_imu_bin,
)
from tactile_data.converters.witmotion_samples import ImuError
from tactile_data.episode import Episode
from tactile_data.formats.mcap_episode import McapEpisodeWriter, rewrite_mcap_episode
from tactile_data.frames import ensure_huffman_tables
from tactile_data.opencv import cv2
from tactile_data.recorders.source import HostClock, failure_line
from tactile_data.ros.messages import Message, frame_message
from tactile_data.ros.typestore import typestore
from tactile_data.streams import DISPLACEMENT, IMU, camera_stream

__all__ = ["FLUSH_S", "MAX_HOLD_S", "McapSink", "REORDER_S"]

FLUSH_S = 0.25  # the longest time between two writes of whole chunks
MAX_GARBAGE = 4096  # bytes kept while none holds a WitMotion packet
REORDER_S = 0.1  # how long messages wait for other sources' earlier ones (a stamp taken, not yet handed over)
MAX_HOLD_S = 0.25  # the longest hold: a slow IMU's cycle, made once the next begins, goes out late instead


class _Stream:
    """A source's samples waiting for the writer thread (a deque: the source's append and the
    writer's take never lose one between them)."""

    def __init__(self) -> None:
        self._pending: deque[tuple[Any, ...]] = deque()
        self.lost = 0  # samples that came after the file failed

    def _taken(self) -> list[tuple[Any, ...]]:
        pending, taken = self._pending, []
        while pending:
            taken.append(pending.popleft())
        return taken

    def messages(self, final: bool) -> list[Message]:
        raise NotImplementedError

    def idle(self) -> None:
        """Nothing: the writer thread fsyncs on its own time."""

    def close(self) -> None:
        """Nothing: the sink writes what is pending when it finishes."""


class _Frames(_Stream):
    def __init__(self, k: int) -> None:
        super().__init__()
        self.stream = camera_stream(k)

    def add(self, index: int, t_ns: int, jpeg: bytes, fps: float) -> None:
        self._pending.append((index, t_ns, jpeg))

    def messages(self, final: bool) -> list[Message]:
        return [frame_message(self.stream, t_ns, ensure_huffman_tables(jpeg), index)  # whole JPEG files
                for index, t_ns, jpeg in self._taken()]


class _Displacement(_Stream):
    def add(self, t_ns: int, mm: float) -> None:
        self._pending.append((t_ns, mm))

    def messages(self, final: bool) -> list[Message]:
        taken = self._taken()
        if not taken:
            return []
        t_ns, mm = zip(*taken)
        frame = pd.DataFrame({"t_ns": np.array(t_ns, np.int64), "gripper_opening": np.array(mm) / 1000.0})
        return list(DISPLACEMENT.to_messages(DISPLACEMENT.name, frame, DISPLACEMENT.name))


class _Imu(_Stream):
    """The IMU's bytes, decoded a whole cycle at a time: the bytes from the first cycle not yet
    made and the arrival rows (offset of a read's last byte, time) that time them."""

    def __init__(self) -> None:
        super().__init__()
        self.buffer = bytearray()
        self.base = 0  # the offset in the IMU's byte stream of buffer[0]
        self.rows: list[tuple[int, int]] = []

    def add(self, data: bytes, t_ns: int) -> None:
        self._pending.append((data, t_ns))

    def messages(self, final: bool) -> list[Message]:
        for data, t_ns in self._taken():
            self.buffer += data
            self.rows.append((self.base + len(self.buffer) - 1, t_ns))
        starts, _ = cycle_starts(bytes(self.buffer))  # as the converter cuts imu.bin
        if not len(starts) and len(self.buffer) > MAX_GARBAGE:  # no packet at all: not held without end
            self._drop(len(self.buffer) - PACKET_SIZE)
        end = len(self.buffer) if final else (int(starts[-1]) if len(starts) > 1 else None)
        if end is None or not len(starts) or len(self.rows) < 2:
            return []
        offsets, times = (np.array(column, np.int64) for column in zip(*self.rows))
        try:
            samples, _ = parse_imu_bin(bytes(self.buffer[:end]), offset_times=(offsets - self.base, times))
        except ImuError:  # whole cycles without a value packet: nothing to make of them
            samples = pd.DataFrame()
        self._drop(end)
        return list(IMU.to_messages(IMU.name, samples, IMU.name)) if len(samples) else []

    def _drop(self, count: int) -> None:
        """Forgets the first ``count`` bytes, and their rows but the last before the rest."""
        del self.buffer[:count]
        self.base += count
        before = [row for row in self.rows if row[0] < self.base]
        self.rows = before[-1:] + [row for row in self.rows if row[0] >= self.base]

    def set_aside(self) -> None:
        """Nothing: bytes without a cycle make no message."""


def _warm_up() -> None:
    """Makes and serialises a message of each stream now, before the trial starts: the first write
    would otherwise load the message types and have rosbags build their serialisers (0.5 s, a
    second under load, with every sample of the trial waiting)."""
    imu, displacement, frames = _Imu(), _Displacement(), _Frames(0)
    values = dict.fromkeys((*LINEAR_ACCELERATION, *ANGLES, TEMPERATURE), 0.0)
    data, _ = encode_imu_bin(pd.DataFrame({"t_ns": [0, 10_000_000, 20_000_000], **values}))
    imu.add(data[:PACKET_SIZE], 1)
    imu.add(data[PACKET_SIZE:], 2)
    displacement.add(0, 50.0)
    frames.add(0, 0, cv2.imencode(".jpg", np.zeros((8, 8), np.uint8))[1].tobytes(), 30.0)
    store = typestore()
    for stream in (imu, displacement, frames):
        for message in stream.messages(final=True):
            store.serialize_cdr(message.data, message.type)


class McapSink:
    """One trial's MCAP episode, written live (see the module docstring); the file is created by
    :meth:`start`."""

    def __init__(self, path: Path, clock: HostClock, *, imu_rate_hz: float | None = None) -> None:
        _warm_up()
        self.path, self.clock = path, clock
        self.hold_ns = round(min(MAX_HOLD_S, REORDER_S + (2 / imu_rate_hz if imu_rate_hz else 0.0)) * 1e9)
        self._writer: McapEpisodeWriter | None = None
        self._streams: list[_Stream] = []
        self._held: list[tuple[int, int, Message]] = []  # (time, arrival, message): a heap
        self._count = itertools.count()
        self.failure: str | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="record mcap", daemon=True)

    def start(self) -> None:
        """Creates the file and starts the writer thread (before the sources).

        Raises:
            OSError: The file cannot be created (one line naming it).
        """
        try:
            self._writer = McapEpisodeWriter(self.path, live=True)
        except OSError as error:
            raise OSError(failure_line(error, self.path)) from None
        self._thread.start()

    def frames(self, k: int) -> _Frames:
        """Camera k's sink."""
        self._streams.append(stream := _Frames(k))
        return stream

    def imu(self) -> _Imu:
        self._streams.append(stream := _Imu())
        return stream

    def displacement(self) -> _Displacement:
        self._streams.append(stream := _Displacement())
        return stream

    def _run(self) -> None:
        try:
            written = time.monotonic()
            while not self._done.wait(max(0.0, written + FLUSH_S - time.monotonic())):
                written = time.monotonic()  # the cadence counts from each write's start, not its end
                self._write(self.clock.now() - self.hold_ns)
        except Exception as error:  # noqa: BLE001 - every source's data goes here: reported at the stop
            self.failure = failure_line(error, self.path)
            while not self._done.wait(FLUSH_S):  # nothing more can be written: samples are not held
                for stream in self._streams:
                    stream.lost += len(stream._taken())

    def _write(self, until_ns: int | None, *, final: bool = False) -> None:
        """Makes the pending messages, writes those up to ``until_ns`` (``None``: all) in time
        order as whole chunks, and fsyncs."""
        for stream in self._streams:
            for message in stream.messages(final):
                heapq.heappush(self._held, (message.t_ns, next(self._count), message))
        due = []
        while self._held and (until_ns is None or self._held[0][0] <= until_ns):
            due.append(heapq.heappop(self._held)[2])
        if due:
            assert self._writer is not None
            self._writer.write_all(due)
            self._writer.flush()

    def finish(self, episode: Episode) -> None:
        """Once every source has stopped: writes what is left, closes the file, and rewrites it
        with the episode's phases, info and metadata.

        Raises:
            OSError: The writer thread had failed (the file holds the chunks written before).
        """
        self._done.set()
        self._thread.join()
        if self.failure:
            lost = sum(stream.lost for stream in self._streams)
            raise OSError(f"{self.failure}; {lost} samples that came later were not kept" if lost else self.failure)
        try:
            self._write(None, final=True)
            assert self._writer is not None
            self._writer.finish(episode)
        except OSError as error:
            raise OSError(failure_line(error, self.path)) from None
        rewrite_mcap_episode(self.path, episode)

