"""A tactile camera through OpenCV: a camera index, a device path or a video file.

A file is replayed in real time (frame i is read when it is due, ``i / fps`` after the first), so
that a recording can be re-run and the recorder tested without a camera. Where the backend hands
over the compressed frames (OpenCV's raw mode: a UVC camera's MJPEG, an MJPEG file) they are
passed on as they came; other frames are encoded as JPEG. Each frame is stamped when read.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tactile_data.converters.video import JPEG_QUALITY
from tactile_data.opencv import cv2
from tactile_data.recorders.source import HostClock, Source

__all__ = ["CameraSource", "FrameSink", "open_camera"]

MJPG = cv2.VideoWriter.fourcc(*"MJPG")


class FrameSink(Protocol):
    """Where a camera's frames go (the raw layout's video and frame log, or an MCAP episode)."""

    def add(self, index: int, t_ns: int, jpeg: bytes, fps: float) -> None: ...

    def close(self) -> None: ...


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


class CameraSource(Source):
    """Camera ``k`` (see the module docstring), its frames handed to ``sink``."""

    def __init__(self, sink: FrameSink, clock: HostClock, k: int, spec: str) -> None:
        super().__init__(f"tactip_{k}", clock)
        self.sink, self.spec = sink, spec
        self._cap: Any = None
        self._replay = False
        self.replay_start_ns: int | None = None  # monotonic ns at which a replayed file's frame 0 was due
        self.fps = 0.0

    def open(self) -> None:
        self._cap, self._replay = open_camera(self.spec)
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 30.0

    def record(self) -> None:
        index = 0
        while not self.stopping:
            if self._replay:
                if self.replay_start_ns is None:
                    self.replay_start_ns = time.monotonic_ns()
                if not self._wait_until(self.replay_start_ns + round(index * 1e9 / self.fps)):
                    break
            ok, frame = self._cap.read()
            t_ns = self.clock.now()
            if not ok:
                if self._replay:
                    self.finished = True
                    return
                raise OSError(f"{self.spec}: the camera stopped delivering frames")
            self.sink.add(index, t_ns, _jpeg(frame), self.fps)
            self.stats.stored(t_ns)
            index += 1

    def _wait_until(self, due_monotonic_ns: int) -> bool:
        """Sleeps until a frame is due; False when stopped meanwhile."""
        while (left := due_monotonic_ns - time.monotonic_ns()) > 0:
            if self.stopping:
                return False
            time.sleep(min(left / 1e9, 0.05))
        return True

    def release(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def close(self) -> None:
        try:
            self.sink.close()
        finally:
            self.release()
