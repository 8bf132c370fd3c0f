"""Tactile videos, streamed frame by frame: JPEG for MCAP and the ML-ready frame for Parquet.

Motion-JPEG sources (what UVC cameras record) pass their packets through unchanged (with the
standard Huffman tables added where missing) and are decoded at reduced scale in the DCT
domain; every other codec is decoded and re-encoded as JPEG.

A video that is re-encoded is decoded, JPEG-encoded and preprocessed in a thread of its own, at
most :data:`ENCODE_AHEAD` frames (and the one in hand) ahead of the caller, which writes them
(OpenCV releases the GIL while it works, so the two overlap on two cores; so do the threads of
a trial's two cameras). Frames come out in decode order; memory does not grow with the video's
length.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactile_data.frames import CROP_FRACTION, DEFAULT_SIZE, crop_square, ensure_huffman_tables, preprocess
from tactile_data.opencv import cv2, imdecode

__all__ = ["JPEG_QUALITY", "VIDEO_SUFFIXES", "VideoError", "VideoInfo", "is_video_name", "iter_frames", "probe",
           "video_names"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")  # in any case: tactip_0.AVI is a video too
JPEG_QUALITY = 90
# Containers whose frame count OpenCV reads from the file rather than estimating it.
EXACT_COUNT_SUFFIXES = (".mp4", ".avi", ".mov")
REDUCED_GRAYSCALE = ((8, cv2.IMREAD_REDUCED_GRAYSCALE_8), (4, cv2.IMREAD_REDUCED_GRAYSCALE_4),
                     (2, cv2.IMREAD_REDUCED_GRAYSCALE_2))
# Frames the encoder thread may have ready before the caller takes them (JPEG and ML-ready
# pixels, some 0.2 MB at 1280x720): enough to ride out the writer's bursts (a Parquet row group,
# an MCAP chunk), few enough that memory stays flat.
ENCODE_AHEAD = 16
ENCODER_THREAD = "jpeg-encoder"  # the name of each encoder thread starts so, the video's name follows


def is_video_name(name: str, stem: str) -> bool:
    """Tells whether a file name is ``stem`` plus a video suffix, the suffix in any case
    (``tactip_0.avi``, ``tactip_0.AVI``, ``tactip_0.Mp4``)."""
    base, dot, suffix = name.rpartition(".")
    return bool(dot) and base == stem and f".{suffix.lower()}" in VIDEO_SUFFIXES


def video_names(folder: Path, stem: str) -> list[str]:
    """Returns the names in ``folder`` that are ``stem`` plus a video suffix in any case, in the
    order of :data:`VIDEO_SUFFIXES` (then by name).

    The folder is listed rather than probed name by name, so that a case-insensitive filesystem
    yields each file once, under its own spelling; on a case-sensitive one ``tactip_0.avi`` and
    ``tactip_0.AVI`` are two files.
    """
    names = [name for name in os.listdir(folder) if is_video_name(name, stem)]
    return sorted(names, key=lambda name: (VIDEO_SUFFIXES.index(Path(name).suffix.lower()), name))


class VideoError(ValueError):
    """A video cannot be read."""


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about a video."""

    path: Path
    codec: str
    fps: float
    width: int
    height: int
    frame_count: int | None  # None where the container only estimates it

    @property
    def passthrough(self) -> bool:
        """Whether frames are JPEG packets that can be stored as they are."""
        return self.codec.upper() in ("MJPG", "MJPEG", "JPEG")


def probe(path: Path) -> VideoInfo:
    """Returns the container's view of a video.

    Raises:
        VideoError: OpenCV/FFmpeg cannot open it.
    """
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            raise VideoError("cannot open the video (not a video, or a codec FFmpeg lacks)")
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC))
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        return VideoInfo(
            path=path,
            codec=fourcc.to_bytes(4, "little").decode("latin-1").strip("\0 "),
            fps=float(cap.get(cv2.CAP_PROP_FPS)),
            width=int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            height=int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            frame_count=count if count > 0 and path.suffix.lower() in EXACT_COUNT_SUFFIXES else None,
        )
    finally:
        cap.release()


def _reduced_flag(info: VideoInfo, size: int) -> int:
    """The imdecode flag of the largest JPEG DCT scaling that keeps the crop >= ``size`` pixels."""
    side = round(min(info.width, info.height) * CROP_FRACTION)
    return next((flag for scale, flag in REDUCED_GRAYSCALE if side // scale >= size), cv2.IMREAD_GRAYSCALE)


def iter_frames(info: VideoInfo, *, size: int = DEFAULT_SIZE) -> Generator[tuple[bytes, np.ndarray] | None, None, None]:
    """Yields ``(jpeg, pixels)`` per frame in decode order, ``None`` for a frame that fails to decode.

    ``pixels`` is the ML-ready ``size`` x ``size`` grayscale frame. A video that is re-encoded is
    decoded and encoded in a thread of its own (see the module docstring): an error there is
    raised here, and the thread has ended once the generator is exhausted, closed or left by an
    exception (an interrupt included).
    """
    # One FFmpeg thread: the encoder threads (or a second worker process) have the other cores.
    cap = cv2.VideoCapture(str(info.path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    try:
        if info.passthrough:
            cap.set(cv2.CAP_PROP_FORMAT, -1)  # raw packets: the JPEG bytes as recorded
            flag = _reduced_flag(info, size)
            while True:
                ok, packet = cap.read()
                if not ok:
                    return
                jpeg = ensure_huffman_tables(packet.tobytes())
                gray = imdecode(jpeg, flag)
                yield None if gray is None else (jpeg, preprocess(gray, size))
        else:
            yield from _reencoded(cap, size, f"{ENCODER_THREAD} {info.path.name}")
    finally:
        cap.release()


def _encode(image: np.ndarray, size: int) -> tuple[bytes, np.ndarray] | None:
    """A decoded frame's JPEG and ML-ready pixels (``None`` if it does not encode)."""
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return (encoded.tobytes(), preprocess(crop_square(image), size, cropped=True)) if ok else None


_END = object()  # the encoder thread's last item, after the last frame
PUT_WAIT_S = 0.05  # how often an encoder thread waiting for room looks whether it should stop


def _reencoded(cap: cv2.VideoCapture, size: int, name: str) -> Generator[tuple[bytes, np.ndarray] | None, None, None]:
    """Passes on, in order, the frames that the encoder thread decodes and encodes from ``cap``."""
    ready: queue.Queue[object] = queue.Queue(maxsize=ENCODE_AHEAD)
    stop = threading.Event()

    def put(item: object) -> None:
        while not stop.is_set():
            try:
                ready.put(item, timeout=PUT_WAIT_S)
                return
            except queue.Full:
                continue

    def encode_all() -> None:
        try:
            while not stop.is_set():
                ok, image = cap.read()
                if not ok:
                    break
                put((_encode(image, size),))  # in a tuple: a frame that does not encode is None
        except BaseException as error:  # noqa: BLE001 - raised in the caller's thread
            put(error)
        else:
            put(_END)

    encoder = threading.Thread(target=encode_all, name=name)
    try:  # from the start: a signal inside start() must not leave the thread running
        encoder.start()
        while (item := ready.get()) is not _END:
            if isinstance(item, BaseException):
                raise item
            assert isinstance(item, tuple)
            yield item[0]
    finally:  # done, failed, closed or interrupted: the encoder stops where it is
        stop.set()  # a thread not yet running sees it first and ends at once
        if encoder.is_alive():
            encoder.join()
