"""The raw layout of CONTRACT §3, written live: what each source's samples become on disk.

Every file is a :class:`~.journal.Journal` (appended as data comes, fsynced every 0.5 s, each
append whole or absent). A camera is Motion JPEG in Matroska (``tactip_<k>.mkv``), which stays
readable when cut: the muxer writes a cluster at least every :data:`CLUSTER_MS`, and a frame
enters the frame log (``tactip_<k>.frames.csv``) only once the cluster holding it is in the file,
so that the log never lists a frame the video lacks. The IMU's bytes go to ``imu.bin`` as they
came, each read a row of ``imu.bin.times.csv`` (the offset of its last byte and when it arrived);
the displacement readings to ``displacement.csv``.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

from tactile_data.opencv import cv2, imdecode
from tactile_data.recorders.journal import Journal

__all__ = ["CLUSTER_MS", "MatroskaMjpeg", "RawDisplacement", "RawFrames", "RawImu", "pyav"]

CLUSTER_MS = 250  # the most video a killed recorder loses, besides the frame being written


def pyav() -> Any:
    """PyAV (the ``record`` extra), imported before a recording starts: not while frames are due."""
    try:
        import av
    except ImportError:
        raise OSError("recording video needs PyAV: pip install 'tactile-data[record]'") from None
    return av


class _JournalFile:
    """A non-seekable file for PyAV that appends to a journal (the muxer writes as a live stream)."""

    def __init__(self, journal: Journal) -> None:
        self.journal = journal

    def write(self, data: bytes) -> int:
        self.journal.append(bytes(data))
        return len(data)

    def seekable(self) -> bool:
        return False


class MatroskaMjpeg:
    """JPEG frames as Motion JPEG in Matroska, their stamps as the container's times (ms)."""

    def __init__(self, path: Path, width: int, height: int, fps: float) -> None:
        av = pyav()
        self.journal = Journal(path)
        self._out = av.open(_JournalFile(self.journal), "w", format="matroska",
                            options={"live": "1", "cluster_time_limit": str(CLUSTER_MS)})
        self._stream = self._out.add_stream("mjpeg", rate=Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, "yuvj420p"
        self._stream.time_base = Fraction(1, 1000)
        self._packet = av.Packet
        self._first_ns: int | None = None
        self._last_ms = -1

    def write(self, jpeg: bytes, t_ns: int) -> bool:
        """Adds a frame; tells whether every earlier frame is now in the file."""
        self._first_ns = t_ns if self._first_ns is None else self._first_ns
        ms = max(self._last_ms + 1, (t_ns - self._first_ns) // 1_000_000)  # strictly increasing
        self._last_ms = ms
        packet = self._packet(jpeg)
        packet.stream, packet.pts, packet.dts, packet.time_base = self._stream, ms, ms, Fraction(1, 1000)
        before = self.journal.size
        self._out.mux(packet)
        return self.journal.size > before  # a cluster was closed: it holds the frames before this one

    def close(self) -> None:
        """Writes the last cluster and closes the file."""
        try:
            self._out.close()
        finally:
            self.journal.close()


def _size(jpeg: bytes) -> tuple[int, int]:
    image = imdecode(jpeg, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("the camera's first frame is not a JPEG image")
    return image.shape[1], image.shape[0]


class RawFrames:
    """Camera ``k``'s frames: ``tactip_<k>.mkv`` and its frame log, which appear with the first frame."""

    def __init__(self, folder: Path, k: int) -> None:
        pyav()  # imported now, not while frames are due
        self.video_path = folder / f"tactip_{k}.mkv"
        self.log_path = folder / f"tactip_{k}.frames.csv"
        self.log: Journal | None = None
        self._video: MatroskaMjpeg | None = None
        self._pending: list[bytes] = []  # frame log rows of frames not yet in the file

    def add(self, index: int, t_ns: int, jpeg: bytes, fps: float) -> None:
        video, log = self._video, self.log
        if video is None or log is None:
            log = self.log = Journal(self.log_path, b"frame,t_ns\n")
            video = self._video = MatroskaMjpeg(self.video_path, *_size(jpeg), fps)
        self._pending.append(f"{index},{t_ns}\n".encode())
        if video.write(jpeg, t_ns):  # a cluster went to the file: the frames before this one
            if log.due:  # the video on disk before its log: the log never runs ahead of it
                video.journal.sync()
            log.append(b"".join(self._pending[:-1]))
            log.sync_if_due()
            self._pending = self._pending[-1:]

    def close(self) -> None:
        if self.log is None:
            return
        try:
            if self._video is not None:
                self._video.close()  # the last cluster: every pending frame is in the file
                self.log.append(b"".join(self._pending))
        finally:  # a video that did not close (a full disk) keeps its pending frames out of the log
            self.log.close()


class RawImu:
    """The IMU's bytes (``imu.bin``) and their arrival log (``imu.bin.times.csv``). Each file
    appears with its first data, the log with its first two rows (fewer cannot time anything):
    a recording killed before then leaves no file that ``convert`` would refuse."""

    TIMES_HEADER = b"offset,t_ns\n"

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.data: Journal | None = None
        self.times: Journal | None = None
        self._first_row = b""

    def add(self, data: bytes, t_ns: int) -> None:
        if self.data is None:
            self.data = Journal(self.folder / "imu.bin")
        offset = self.data.append(data)
        row = f"{offset + len(data) - 1},{t_ns}\n".encode()  # the last byte read arrived now
        if self.times is None and not self._first_row:
            self._first_row = row
            return
        if self.times is None:
            self.times = Journal(self.folder / "imu.bin.times.csv")
            row, self._first_row = self.TIMES_HEADER + self._first_row + row, b""
        if self.times.due:  # the data on disk first: the arrival log never runs ahead of it
            self.data.sync()
        self.times.append(row)
        self.times.sync_if_due()

    def idle(self) -> None:
        if self.times is not None and self.times.due:
            assert self.data is not None
            self.data.sync()
            self.times.sync()
        elif self.data is not None:
            self.data.sync_if_due()

    def set_aside(self, suffix: str = ".unreadable") -> None:
        """Renames the files (bytes that hold no WitMotion cycle), so that ``convert`` does not
        read them as the IMU."""
        for journal in (self.data, self.times):
            if journal is not None:
                journal.path.rename(journal.path.with_name(journal.path.name + suffix))

    def close(self) -> None:
        try:
            if self.data is not None:
                self.data.close()
        finally:
            if self.times is not None:
                self.times.close()


class RawDisplacement:
    """The displacement readings: ``displacement.csv`` (``t_ns,mm``), which appears with its first
    reading."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / "displacement.csv"
        self.csv: Journal | None = None

    def add(self, t_ns: int, mm: float) -> None:
        row = f"{t_ns},{mm!r}\n".encode()
        if self.csv is None:
            self.csv = Journal(self.path)
            row = b"t_ns,mm\n" + row
        self.csv.append(row)
        self.csv.sync_if_due()

    def idle(self) -> None:
        if self.csv is not None:
            self.csv.sync_if_due()

    def close(self) -> None:
        if self.csv is not None:
            self.csv.close()
