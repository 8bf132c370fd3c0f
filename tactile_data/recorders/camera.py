"""A tactile camera through OpenCV, stored as Motion JPEG in Matroska (``tactip_<k>.mkv``) with its
frame log (``tactip_<k>.frames.csv``: ``frame,t_ns``).

The source is a camera index, a device path or a video file; a file is replayed in real time
(frame i is read when it is due, ``i / fps`` after the first), so that a recording can be re-run
and the recorder tested without a camera. Where the backend hands over the compressed frames
(OpenCV's raw mode: a UVC camera's MJPEG, an MJPEG file) they are stored as they came; other
frames are encoded as JPEG.

Matroska stays readable when cut: the muxer writes a cluster at least every
:data:`CLUSTER_MS`, through a :class:`~.journal.Journal`, and a frame enters the frame log only
once the cluster holding it is in the file, so the log never lists a frame the video lacks.
"""

from __future__ import annotations

import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from tactile_data.converters.video import JPEG_QUALITY
from tactile_data.opencv import cv2
from tactile_data.recorders.journal import Journal
from tactile_data.recorders.source import HostClock, Source

__all__ = ["CLUSTER_MS", "CameraSource", "MatroskaMjpeg", "open_camera"]

CLUSTER_MS = 250  # the most video a killed recorder loses, besides the frame being written
MJPG = cv2.VideoWriter.fourcc(*"MJPG")


def _pyav() -> Any:
    """PyAV (the ``record`` extra), imported before a recording starts: not while frames are due."""
    try:
        import av
    except ImportError:
        raise OSError("recording video needs PyAV: pip install 'tactile-data[record]'") from None
    return av


class _Sink:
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
        av = _pyav()
        self.journal = Journal(path)
        self._out = av.open(_Sink(self.journal), "w", format="matroska",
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


def open_camera(spec: str) -> tuple[Any, bool]:
    """Opens a camera index, device path or video file; returns the capture and whether it is a
    file (replayed in real time). Raw mode is asked for where the frames are MJPEG.

    Raises:
        OSError: It cannot be opened (one line naming it).
    """
    replay = Path(spec).is_file()
    if replay:
        cap = cv2.VideoCapture(spec, cv2.CAP_FFMPEG)
    else:
        device: int | str = int(spec) if spec.isdigit() else spec
        cap = cv2.VideoCapture(device, cv2.CAP_V4L2) if hasattr(cv2, "CAP_V4L2") else cv2.VideoCapture(device)
        cap.set(cv2.CAP_PROP_FOURCC, MJPG)  # UVC cameras send MJPEG at full resolution
    if not cap.isOpened():
        raise OSError(f"{spec}: cannot open the camera (no such device or video file, or a format OpenCV lacks)")
    if int(cap.get(cv2.CAP_PROP_FOURCC)) == MJPG:
        cap.set(cv2.CAP_PROP_FORMAT, -1)  # the JPEG bytes as the camera sent them
    return cap, replay


def _jpeg(frame: np.ndarray) -> bytes:
    """A frame as JPEG: raw-mode bytes as they are, decoded pixels encoded."""
    if frame.ndim == 1 or (frame.ndim == 2 and frame.shape[0] == 1):
        return frame.tobytes()
    ok, encoded = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("a frame does not encode as JPEG")
    return encoded.tobytes()


def _size(jpeg: bytes) -> tuple[int, int]:
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("the camera's first frame is not a JPEG image")
    return image.shape[1], image.shape[0]


class CameraSource(Source):
    """Camera ``k`` recording into ``folder`` (see the module docstring)."""

    def __init__(self, folder: Path, clock: HostClock, k: int, spec: str) -> None:
        super().__init__(f"tactip_{k}", clock)
        _pyav()
        self.spec = spec
        self.video_path = folder / f"tactip_{k}.mkv"
        self.log = Journal(folder / f"tactip_{k}.frames.csv", b"frame,t_ns\n")
        self._video: MatroskaMjpeg | None = None
        self._pending: list[bytes] = []  # frame log rows of frames not yet in the file
        self._cap: Any = None
        self.replay_start_ns: int | None = None  # monotonic ns at which a replayed file's frame 0 was due
        self.fps = 0.0

    def record(self) -> None:
        self._cap, replay = open_camera(self.spec)
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 30.0
        index = 0
        while not self.stopping:
            if replay:
                if self.replay_start_ns is None:
                    self.replay_start_ns = time.monotonic_ns()
                if not self._wait_until(self.replay_start_ns + round(index * 1e9 / self.fps)):
                    break
            ok, frame = self._cap.read()
            t_ns = self.clock.now()
            if not ok:
                if replay:
                    self.finished = True
                    return
                raise OSError(f"{self.spec}: the camera stopped delivering frames")
            jpeg = _jpeg(frame)
            if self._video is None:
                self._video = MatroskaMjpeg(self.video_path, *_size(jpeg), self.fps)
            self._pending.append(f"{index},{t_ns}\n".encode())
            if self._video.write(jpeg, t_ns):
                self._log(self._pending[:-1])
                self._pending = self._pending[-1:]
            self.stats.stored(t_ns)
            index += 1

    def _wait_until(self, due_monotonic_ns: int) -> bool:
        """Sleeps until a frame is due; False when stopped meanwhile."""
        while (left := due_monotonic_ns - time.monotonic_ns()) > 0:
            if self.stopping:
                return False
            time.sleep(min(left / 1e9, 0.05))
        return True

    def _log(self, rows: list[bytes]) -> None:
        if rows:
            assert self._video is not None
            self._video.journal.sync_if_due()  # the video before its log: the log never runs ahead on disk
            self.log.append(b"".join(rows))
            self.log.sync_if_due()

    def close(self) -> None:
        try:
            if self._video is not None:
                self._video.close()  # the last cluster: every pending frame is in the file
                self.log.append(b"".join(self._pending))
        finally:  # a video that did not close (a full disk) keeps its pending frames out of the log
            self.log.close()
            if self._cap is not None:
                self._cap.release()
