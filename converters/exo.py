"""The hand exoskeleton of Zhao, He and Lu (RA-L 2024): two Mini-TacTip cameras, a WitMotion
IMU and a displacement sensor.

Only ``tactip_0.<video>`` is required; every other stream is optional and its absence is
reported. Frames are streamed: decoded (or passed through, for MJPEG), preprocessed and written
one at a time, in time order: a frame log whose times go backwards is sorted as frames stream
(holding back at most :data:`MAX_REORDER_FRAMES`; further out of order, the trial fails) and
reported, and a frame whose logged time jumps far from both neighbours is dropped and reported.
"""

from __future__ import annotations

import heapq
from collections.abc import Generator, Iterable, Iterator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.converters import DECLARED
from tactile_data.converters.exo_recorded import read_recorded, recorded_name
from tactile_data.converters.trial import (
    ConvertOptions,
    Trial,
    read_csv,
    read_times,
    set_phases,
    time_outliers,
)
from tactile_data.converters.video import VideoError, VideoInfo, iter_frames, probe, video_names
from tactile_data.converters.witmotion import ImuError, ImuReport, parse_imu_bin, parse_imu_text, read_times_csv
from tactile_data.episode import Episode, Note, NoteKind
from tactile_data.errors import TrialError
from tactile_data.formats.episode_writer import EpisodeWriter, FrameRecord
from tactile_data.frames import DEFAULT_SIZE, preprocess
from tactile_data.phases import FrameChange, Signals

__all__ = ["EXPECTS", "MAX_REORDER_FRAMES", "SOURCE", "SYNTH", "convert_trial", "detect", "phase_signals"]

SOURCE = "exo"
EXPECTS, SYNTH = DECLARED[SOURCE].EXPECTS, DECLARED[SOURCE].SYNTH
MAX_CAMERAS = 8
DEFAULT_FPS = 30.0  # the paper's rate, for a container that states none

IMU_TEXT = ("imu.txt", "imu.csv")
TIMES_CSV = "imu.bin.times.csv"
# Frames a frame log may list out of time order that are held back (JPEG and ML-ready pixels,
# some 100 kB each at 720p) to pass them on in time order; a log further out of order fails.
MAX_REORDER_FRAMES = 64


def video_of(trial: Trial, camera: int) -> Path | None:
    """Returns ``tactip_<camera>.<video suffix>`` of a trial (the suffix in any case), if there is one.

    Raises:
        TrialError: Two videos for the camera (``tactip_0.avi`` and ``tactip_0.mkv``, or
            ``tactip_0.avi`` and ``tactip_0.AVI``), or one that is not a regular file.
    """
    stream = f"tactip_{camera}"
    return trial.find_one(video_names(trial.path, stream), stream, max_bytes=None)


def detect(trial_dir: Path) -> bool:
    """Tells whether a folder is an exoskeleton trial: it holds ``tactip_0.<video suffix>`` (the
    suffix in any case), or ``<trial>.mcap`` (recorded straight into MCAP)."""
    return (any((trial_dir / name).exists() for name in video_names(trial_dir, "tactip_0"))
            or (trial_dir / recorded_name(trial_dir)).exists())


def read_offset_times(trial: Trial) -> tuple[np.ndarray, np.ndarray] | None:
    """Returns ``imu.bin.times.csv`` (byte offsets and host times), or ``None`` without one.

    Raises:
        TrialError: The file is not a table of increasing offsets and times.
    """
    path = trial.find(TIMES_CSV)
    if path is None:
        return None
    try:
        return read_times_csv(path)
    except ImuError as error:
        raise TrialError(f"{trial.rel(path.name)}: {error}") from None


def read_imu(trial: Trial, start_time_ns: int | None) -> tuple[pd.DataFrame | None, list[Note]]:
    """Returns the IMU samples (or ``None``) and report lines.

    ``imu.bin`` wins over a text export beside it (which is reported as not read).

    Args:
        trial: The trial.
        start_time_ns: When the recording started (trial.json, else the first frame time): the
            origin of rate-timed samples.

    Raises:
        TrialError: An IMU file exists but cannot be read or yields no samples (the message names
            it, or ``imu.bin.times.csv`` when that is what is wrong), or two text exports are
            there.
    """
    binary, text = trial.find("imu.bin"), trial.find_one(IMU_TEXT, "the IMU text export")
    source = binary or text
    if source is None:
        return None, [Note("imu: absent")]
    notes = [Note(f"{text.name}: not read, imu.bin is the IMU recording", "warning")] if binary and text else []
    offset_times = read_offset_times(trial) if source is binary else None
    try:
        if source is binary:
            df, report = parse_imu_bin(binary.read_bytes(), offset_times=offset_times,
                                       start_time_ns=start_time_ns, rate_hz=trial.imu_rate_hz)
        else:
            df, report = parse_imu_text(source, start_time_ns=start_time_ns, rate_hz=trial.imu_rate_hz)
    except ImuError as error:
        raise TrialError(f"{trial.rel(source.name)}: {error}") from None
    except OSError as error:
        raise TrialError(f"{trial.rel(source.name)}: cannot be read ({error.strerror or error})") from None
    lost = report.bad_checksum + report.skipped_bytes + report.bad_rows > 0
    kind: NoteKind = "loss" if lost else "repair" if report.outlier_stamps else "info"
    summary = Note(f"{source.name}: {report.summary()}", kind)
    if report.timing in ("chip time", "host time") and start_time_ns is None:
        notes.append(Note(f"{source.name}: {report.timing} stamps taken as UTC (no start_time_ns to place them on the "
                          "host clock)", "warning"))
    return df, [summary, *backward_notes(source.name, report), *notes]


def backward_notes(name: str, report: ImuReport) -> list[Note]:
    """The report line on IMU times that go backwards (none without)."""
    count = report.backward_stamps
    if not count:
        return []
    if report.kind == "bin":
        return [Note(f"{TIMES_CSV}: {count} rows' times go backwards (the first at offset {report.first_backward}); "
                f"left out, the samples timed by the rows around them, in time order", "repair")]
    return [Note(f"{name}: {count} readings' time stamps go backwards; readings sorted by time", "repair")]


def read_displacement(trial: Trial) -> tuple[pd.DataFrame | None, list[Note]]:
    """Returns the gripper opening in metres (or ``None``) and report lines.

    Raises:
        TrialError: The file lacks its columns or holds values that are not numbers.
    """
    path = trial.find("displacement.csv")
    if path is None:
        return None, [Note("displacement: absent")]
    rel = trial.rel(path.name)
    raw = read_csv(path, rel)
    empty = [Note(f"{path.name}: holds no samples; treated as absent", "loss")]
    if raw is None or raw.empty:
        return None, empty
    if "mm" not in raw:
        raise TrialError(f"{rel}: no mm column (has {', '.join(map(str, raw.columns))})")
    t = read_times(raw, rel)
    numbers = pd.to_numeric(raw["mm"], errors="coerce")
    garbage = int((numbers.isna() & raw["mm"].notna()).sum())
    if garbage:
        raise TrialError(f"{rel}: {garbage} of {len(numbers)} mm values are not numbers")
    mm = numbers.to_numpy(float)
    outliers, notes = time_outliers(t, path.name)
    finite = np.isfinite(mm)
    if not finite.all():
        line = int(np.argmin(finite)) + 2
        notes.append(Note(f"{path.name}: {int((~finite).sum())} mm values are missing or not finite (the first on "
                     f"line {line}); dropped", "loss"))
    keep = finite & ~outliers
    t, mm = t[keep], mm[keep]
    if not len(t):
        return None, [*notes, *empty]
    notes.insert(0, Note(f"{path.name}: {len(t)} samples"))
    if np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        t, mm = t[order], mm[order]
        notes.append(Note(f"{path.name}: time stamps were not in order; sorted", "repair"))
    return pd.DataFrame({"t_ns": t, "gripper_opening": mm / 1000.0}), notes


@dataclass(frozen=True)
class FrameLog:
    """A camera's frame log (``tactip_<k>.frames.csv``).

    Attributes:
        t_ns: The time of each frame, by frame number.
        outlier: The frames whose time jumps far from both neighbours (dropped).
        order: The other frames' numbers in time order (stable: equal times keep frame order).
        notes: Report lines on the log.
    """

    t_ns: np.ndarray
    outlier: np.ndarray
    order: np.ndarray
    notes: list[Note]


def held_back(order: np.ndarray) -> int:
    """The most frames waiting at once when frames arrive by increasing number and leave in
    ``order``: the k-th to leave waits until frame ``max(order[:k + 1])`` has arrived."""
    arrived = np.sort(order)
    left = np.searchsorted(np.maximum.accumulate(order), arrived, side="right")
    return int((np.arange(1, len(order) + 1) - left).max(initial=0))


def read_frame_log(trial: Trial, stream: str) -> FrameLog | None:
    """Reads a camera's frame log (``None`` without one).

    Time stamp outliers are dropped; frames whose times go backwards are passed on in time order
    (at most :data:`MAX_REORDER_FRAMES` held back); frames sharing a time keep their order. Each
    is reported as a repair.

    Raises:
        TrialError: Not a ``frame,t_ns`` table counting frames 0, 1, 2, ...; or frames so far out
            of time order that more than :data:`MAX_REORDER_FRAMES` would be held back.
    """
    path = trial.find(f"{stream}.frames.csv")
    if path is None:
        return None
    rel = trial.rel(path.name)
    df = read_csv(path, rel)
    if df is None or "frame" not in df:
        raise TrialError(f"{rel}: needs the columns frame,t_ns")
    t = read_times(df, rel)
    frames = df["frame"].to_numpy()
    if not np.array_equal(frames, np.arange(len(frames))):
        raise TrialError(f"{rel}: frame column must count 0, 1, 2, ... in order")
    outlier, notes = time_outliers(t, path.name)
    kept = np.flatnonzero(~outlier)
    order = kept[np.argsort(t[kept], kind="stable")]
    back = kept[1:][np.diff(t[kept]) < 0]
    if len(back):
        first, depth = int(back[0]), held_back(order)
        if depth > MAX_REORDER_FRAMES:
            raise TrialError(f"{rel}: the time of frame {first} goes backwards, and frames are too far out of "
                             f"time order to sort ({depth} held back, at most {MAX_REORDER_FRAMES})")
        notes.append(Note(f"{path.name}: {len(back)} frames' times go backwards (the first: frame {first}); frames "
                     f"passed on in time order", "repair"))
    shared = order[1:][np.diff(t[order]) == 0]
    if len(shared):
        notes.append(Note(f"{path.name}: {len(shared)} frames share the time of another (the first: frame "
                     f"{int(shared.min())}); kept in frame order", "repair"))
    return FrameLog(t, outlier, order, notes)


def in_time_order(records: Iterable[FrameRecord], order: np.ndarray) -> Iterator[FrameRecord]:
    """Passes on frames that arrive by increasing number (only frames of ``order``, some maybe
    missing) in ``order``, holding each back only until the frames before it in time are through."""
    ready = np.maximum.accumulate(order)
    held: dict[int, FrameRecord] = {}
    k = 0
    for record in records:
        held[record.index] = record
        while k < len(order) and ready[k] <= record.index:
            if (frame := held.pop(int(order[k]), None)) is not None:
                yield frame
            k += 1
    yield from (frame for i in order[k:] if (frame := held.pop(int(i), None)) is not None)


class Camera:
    """One tactile camera of a trial: its video, its frame times, what decoded."""

    def __init__(self, trial: Trial, index: int, path: Path) -> None:
        self.trial, self.index, self.stream, self.name = trial, index, f"tactip_{index}", path.name
        self.rel = trial.rel(path.name)
        try:
            self.info: VideoInfo = probe(path)
        except VideoError as error:
            raise TrialError(f"{self.rel}: {error}") from None
        self.log = read_frame_log(trial, self.stream)
        self._decoder: Generator[FrameRecord, None, None] | None = None
        self.decoded = 0
        self.untimed = 0
        self.dropped = 0
        self.corrupt = 0

    @property
    def fps(self) -> float:
        return self.info.fps if self.info.fps > 0 else DEFAULT_FPS

    @property
    def first_ns(self) -> int | None:
        """The earliest time in the frame log (``None`` without one)."""
        return None if self.log is None or not len(self.log.order) else int(self.log.t_ns[self.log.order[0]])

    def frames(self, start_ns: int, size: int) -> Iterator[FrameRecord]:
        """Yields the frames that decode in time order, timed by the frame log or by
        ``start_ns + i / fps``."""
        self._decoder = records = self._decode(start_ns, size)
        return records if self.log is None else in_time_order(records, self.log.order)

    def close(self) -> None:
        """Stops decoding (and the video's encoder thread, if it has one) where it is."""
        if self._decoder is not None:
            self._decoder.close()

    def _decode(self, start_ns: int, size: int) -> Generator[FrameRecord, None, None]:
        """Yields the frames that decode and have a time, by frame number; counts the others."""
        log = self.log
        with closing(iter_frames(self.info, size=size)) as frames:
            for i, frame in enumerate(frames):
                if frame is None:
                    self.corrupt += 1
                elif log is not None and i >= len(log.t_ns):
                    self.untimed += 1  # more frames than the log lists: counted, checked at the end
                elif log is not None and log.outlier[i]:
                    self.dropped += 1  # its time is an outlier: reported with the log
                else:
                    self.decoded += 1
                    t = int(log.t_ns[i]) if log is not None else start_ns + round(i * 1e9 / self.fps)
                    yield FrameRecord(self.stream, i, t, frame[0], frame[1])

    def check(self) -> list[Note]:
        """Compares decoded frames with the frame log and container; returns report lines.

        Raises:
            TrialError: No frame decodes; or fewer (or more) frames decode than listed and the
                trial is not marked interrupted.
        """
        decoded = self.decoded + self.untimed + self.dropped
        if decoded == 0:
            raise TrialError(f"{self.rel}: no frame decodes")
        notes = [Note(f"{self.stream}: {self.decoded} frames, {self.info.width}x{self.info.height} {self.info.codec}"),
                 *(self.log.notes if self.log is not None else [])]
        if self.log is None and self.info.fps <= 0:
            notes.append(Note(f"{self.name}: the container gives no frame rate; assumed {DEFAULT_FPS} fps", "repair"))
        if self.corrupt:
            notes.append(Note(f"{self.name}: {self.corrupt} frames failed to decode and were dropped", "loss"))
        expected = {"frame log": None if self.log is None else len(self.log.t_ns), "container": self.info.frame_count}
        for what, count in expected.items():
            if count is None or count == decoded:
                continue
            problem = f"decodes {decoded} frames but its {what} lists {count}"
            if not self.trial.interrupted:
                raise TrialError(f"{self.rel}: {problem}")
            notes.append(Note(f"{self.name}: {problem}; trial marked interrupted, kept the {self.decoded} frames "
                         f"that decode and are timed", "repair"))
        return notes


def phase_signals(episode: Episode) -> Signals:
    """The signals that segment an exoskeleton episode's phases (``tactile-data annotate``)."""
    change = FrameChange()
    if "tactip_0" in episode.sources:
        frames = episode.stream("tactip_0")
        for t, image in zip(frames["t_ns"], frames["image"]):
            pixels = np.asarray(image)
            change.add(t, pixels if pixels.ndim == 2 and pixels.shape[0] == pixels.shape[1] else preprocess(pixels))
    aperture = None
    if "displacement" in episode.sources:
        displacement = episode.stream("displacement")
        aperture = (displacement["t_ns"].to_numpy(), displacement["gripper_opening"].to_numpy())
    imu = episode.stream("imu") if "imu" in episode.sources else None
    return Signals(*(episode.time_range or (0, 0)), aperture, imu, change.signal())


def convert_trial(trial: Trial, writer: EpisodeWriter, *, size: int = DEFAULT_SIZE,
                  options: ConvertOptions | None = None) -> Episode:
    """Converts one exoskeleton trial into ``writer``; returns the episode (streams not attached).
    A trial recorded straight into MCAP (``<trial>.mcap``, no video) is read from that file.

    The exoskeleton takes no options (``options`` is part of every source's signature).

    Raises:
        TrialError: A stream is unreadable or the frames do not match their log.
    """
    cameras = [Camera(trial, k, path) for k in range(MAX_CAMERAS) if (path := video_of(trial, k))]
    recorded = None if cameras else read_recorded(trial, _recorded(trial))
    if recorded is not None:
        imu, displacement, report = recorded.imu, recorded.displacement, recorded.notes
        frames: Iterator[FrameRecord] = recorded.frame_records(size)
        report += [Note(f"{stream}: absent") for stream, df in (("imu", imu), ("displacement", displacement),
                                                                ("tactip_1", recorded.frames.get("tactip_1")))
                   if df is None]
    else:
        logged = [c.first_ns for c in cameras if c.first_ns is not None]
        start_ns = trial.start_time_ns if trial.start_time_ns is not None else min(logged, default=None)
        imu, imu_notes = read_imu(trial, start_ns)
        displacement, report = read_displacement(trial)
        report = [*imu_notes, *report] + ([Note("tactip_1: absent")] if len(cameras) == 1 else [])
        if start_ns is None:
            others = [int(df["t_ns"].iloc[0]) for df in (imu, displacement) if df is not None and len(df)]
            start_ns = min(others, default=0)
            origin = "the first IMU or displacement sample" if others else "0 (no stream has a time)"
            report.append(Note(f"frames: no frame log and no start_time_ns; frame times start at {origin}", "repair"))
        frames = heapq.merge(*(c.frames(start_ns, size) for c in cameras), key=lambda f: f.t_ns)

    for stream, df in (("imu", imu), ("displacement", displacement)):
        if df is not None and len(df):
            writer.add_stream(stream, df)
    change = FrameChange()
    try:
        for frame in frames:
            writer.add_frame(frame)
            if frame.stream == "tactip_0":
                change.add(frame.t_ns, frame.pixels)
    finally:  # a failure or an interruption stops every video at once, encoder threads included
        for camera in cameras:
            camera.close()
    for camera in cameras:
        report += camera.check()

    episode = Episode(
        episode_id=trial.episode_id, source=SOURCE, object=trial.object, label=trial.label, meta=dict(trial.meta),
        report=report,
    )
    times = [t for st in writer.stats.values() for t in (st.first_ns, st.last_ns) if t is not None]
    aperture = None if displacement is None else (displacement["t_ns"].to_numpy(),
                                                  displacement["gripper_opening"].to_numpy())
    set_phases(episode, trial, Signals(min(times), max(times), aperture, imu, change.signal()))
    return episode


def _recorded(trial: Trial) -> Path:
    """The trial's ``<trial>.mcap`` (a trial without ``tactip_0.<video>`` has one: :func:`detect`)."""
    name = recorded_name(trial.path)
    path = trial.find(name, max_bytes=None)
    if path is None:
        raise TrialError(f"{trial.rel('tactip_0')}: no video (and no {name})")
    return path
