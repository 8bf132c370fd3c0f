"""Tactile videos, streamed frame by frame: JPEG for MCAP and the ML-ready frame for Parquet.

Motion-JPEG sources (what UVC cameras record) pass their packets through unchanged (with the
standard Huffman tables added where missing) and are decoded at reduced scale in the DCT
domain; every other codec is decoded and re-encoded as JPEG.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactile_data.frames import CROP_FRACTION, DEFAULT_SIZE, crop_square, ensure_huffman_tables, preprocess
from tactile_data.opencv import cv2

__all__ = ["JPEG_QUALITY", "VIDEO_SUFFIXES", "VideoError", "VideoInfo", "is_video_name", "iter_frames", "probe",
           "video_names"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")  # in any case: tactip_0.AVI is a video too
JPEG_QUALITY = 90
# Containers whose frame count OpenCV reads from the file rather than estimating it.
EXACT_COUNT_SUFFIXES = (".mp4", ".avi", ".mov")
REDUCED_GRAYSCALE = ((8, cv2.IMREAD_REDUCED_GRAYSCALE_8), (4, cv2.IMREAD_REDUCED_GRAYSCALE_4),
                     (2, cv2.IMREAD_REDUCED_GRAYSCALE_2))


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


def iter_frames(info: VideoInfo, *, size: int = DEFAULT_SIZE) -> Iterator[tuple[bytes, np.ndarray] | None]:
    """Yields ``(jpeg, pixels)`` per frame in decode order, ``None`` for a frame that fails to decode.

    ``pixels`` is the ML-ready ``size`` x ``size`` grayscale frame.
    """
    cap = cv2.VideoCapture(str(info.path), cv2.CAP_FFMPEG)
    try:
        if info.passthrough:
            cap.set(cv2.CAP_PROP_FORMAT, -1)  # raw packets: the JPEG bytes as recorded
            flag = _reduced_flag(info, size)
            while True:
                ok, packet = cap.read()
                if not ok:
                    return
                jpeg = ensure_huffman_tables(packet.tobytes())
                gray = cv2.imdecode(np.frombuffer(jpeg, np.uint8), flag)
                yield None if gray is None else (jpeg, preprocess(gray, size))
        else:
            while True:
                ok, image = cap.read()
                if not ok:
                    return
                ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                yield (encoded.tobytes(), preprocess(crop_square(image), size, cropped=True)) if ok else None
    finally:
        cap.release()
