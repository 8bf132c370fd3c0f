"""An exoskeleton trial recorded straight into MCAP (``tactile-data record --format mcap``): its
``<trial>.mcap`` (an episode file, named as convert names episodes) holds the streams as
messages, its ``trial.json`` what the raw layout's does. The file is read as far as it is whole:
a recording that was killed keeps every chunk it wrote, and the trial, marked interrupted,
converts with what is there (reported)."""

from __future__ import annotations

import heapq
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from tactile_data.converters.trial import Trial
from tactile_data.episode import MAX_FRAME_PIXELS, Note, declared_size
from tactile_data.errors import EpisodeFileError, TrialError
from tactile_data.formats.episode_writer import FrameRecord
from tactile_data.formats.mcap_episode import salvage_messages
from tactile_data.frames import preprocess
from tactile_data.opencv import cv2, imdecode
from tactile_data.ros.messages import frames_from_messages
from tactile_data.streams import DISPLACEMENT, FRAMES, IMU, is_frame_stream, stream_of_topic

__all__ = ["Recorded", "read_recorded", "recorded_name"]


def recorded_name(trial_dir: Path) -> str:
    """The name of a trial's recorded MCAP episode: ``<trial>.mcap``."""
    return f"{trial_dir.name}.mcap"


@dataclass
class Recorded:
    """A recorded trial's streams: IMU and displacement tables, frames per camera, report lines."""

    imu: pd.DataFrame | None
    displacement: pd.DataFrame | None
    frames: dict[str, pd.DataFrame]
    notes: list[Note]

    def frame_records(self, size: int) -> Iterator[FrameRecord]:
        """Every camera's frames in time order, with their ML-ready pixels (a frame that does not
        decode, or declares a size other than its stream's, is left out undecoded and counted in
        :attr:`notes`)."""
        records = (self._records(stream, frames, size) for stream, frames in sorted(self.frames.items()))
        return heapq.merge(*records, key=lambda record: record.t_ns)

    def _records(self, stream: str, frames: pd.DataFrame, size: int) -> Iterator[FrameRecord]:
        corrupt = 0
        sizes = [declared_size(image.data) for image in frames["image"]]
        shape = _stream_size(sizes)
        for index, t_ns, image, declared in zip(frames["frame"], frames["t_ns"], frames["image"], sizes):
            gray = imdecode(image.data, cv2.IMREAD_GRAYSCALE) if declared == shape else None
            if gray is None:
                corrupt += 1
                continue
            yield FrameRecord(stream, int(index), int(t_ns), image.data, preprocess(gray, size))
        if odd := sum(declared not in (shape, None) for declared in sizes):
            usual = f"the stream's {shape[1]}x{shape[0]}" if shape else f"one of at most {MAX_FRAME_PIXELS:,} pixels"
            self.notes.append(Note(f"{stream}: {odd} frames declare a size other than {usual} and were dropped "
                                   "undecoded", "loss"))
        if corrupt - odd:
            self.notes.append(Note(f"{stream}: {corrupt - odd} frames failed to decode and were dropped", "loss"))


def _stream_size(sizes: list[tuple[int, int] | None]) -> tuple[int, int] | None:
    """A camera's frame size: the one most of its frames declare, among those of at most
    :data:`~tactile_data.episode.MAX_FRAME_PIXELS` (``None``: none does)."""
    plausible = Counter(s for s in sizes if s is not None and s[0] * s[1] <= MAX_FRAME_PIXELS)
    return plausible.most_common(1)[0][0] if plausible else None


def read_recorded(trial: Trial, path: Path) -> Recorded:
    """Reads a recorded trial's ``<trial>.mcap``.

    Raises:
        TrialError: It is not an MCAP file, it holds no tactile frames, or it was cut short and
            the trial is not marked interrupted.
    """
    rel = trial.rel(path.name)
    try:
        messages, sequences, complete = salvage_messages(path)
    except EpisodeFileError as error:
        raise TrialError(f"{rel}: {error.problem}") from None
    notes = []
    if not complete:
        if not trial.interrupted:
            raise TrialError(f"{rel}: ends before its summary (cut short) but trial.json does not say interrupted")
        notes.append(Note(f"{path.name}: cut short; trial marked interrupted, kept the messages of its whole chunks",
                          "repair"))
    streams = {s for topic in messages if (s := stream_of_topic(topic)) is not None}
    frames = {s: frames_from_messages(messages[FRAMES.topics_of(s)[0].name], sequences[FRAMES.topics_of(s)[0].name])
              for s in streams if is_frame_stream(s)}
    if "tactip_0" not in frames:
        raise TrialError(f"{rel}: holds no frames of tactip_0")
    imu = IMU.from_messages(IMU.name, messages, sequences) if IMU.name in streams else None
    displacement = (DISPLACEMENT.from_messages(DISPLACEMENT.name, messages, sequences)
                    if DISPLACEMENT.name in streams else None)
    return Recorded(imu, displacement, frames, notes)
