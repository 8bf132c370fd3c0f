"""Tactile frames: the ML-ready form (centred square crop, grayscale, resize) and JPEG repair."""

from __future__ import annotations

from functools import cache

import numpy as np

from tactile_data.opencv import cv2

__all__ = ["CROP_FRACTION", "DEFAULT_SIZE", "crop_square", "ensure_huffman_tables", "preprocess"]

# The paper crops 680x680 out of 1280x720: the centred square, scaled to other resolutions.
CROP_FRACTION = 680 / 720
DEFAULT_SIZE = 256


def crop_square(image: np.ndarray, fraction: float = CROP_FRACTION) -> np.ndarray:
    """Returns the centred square of side ``fraction`` x the shorter image side (a view)."""
    height, width = image.shape[:2]
    side = max(1, round(min(height, width) * fraction))
    y0, x0 = (height - side) // 2, (width - side) // 2
    return image[y0 : y0 + side, x0 : x0 + side]


def preprocess(image: np.ndarray, size: int = DEFAULT_SIZE, *, cropped: bool = False) -> np.ndarray:
    """Returns the ML-ready frame: centred square crop, grayscale, ``size`` x ``size`` uint8.

    The square is first reduced by the largest integer factor that keeps it at least ``size``
    (pixel-area averaging, OpenCV's fast integer path), then resampled linearly to ``size``: the
    same anti-aliasing as one INTER_AREA resize (mean difference ~0.15 grey levels at 680 -> 256)
    at a seventh of its cost.

    Args:
        image: A BGR or grayscale frame.
        size: Output side in pixels.
        cropped: ``image`` is already the centred square.
    """
    square = image if cropped else crop_square(image)
    if square.ndim == 3:
        square = cv2.cvtColor(square, cv2.COLOR_BGR2GRAY)
    factor = square.shape[0] // size
    if factor >= 2:
        side = square.shape[0] // factor
        square = cv2.resize(square[: side * factor, : side * factor], (side, side), interpolation=cv2.INTER_AREA)
    if square.shape[0] == size:
        return np.ascontiguousarray(square)
    return cv2.resize(square, (size, size), interpolation=cv2.INTER_LINEAR)


@cache
def _standard_huffman_segments() -> bytes:
    """The DHT segments of the JPEG standard's tables (Annex K.3), as libjpeg writes them."""
    encoded = cv2.imencode(".jpg", np.zeros((16, 16, 3), np.uint8))[1].tobytes()
    return b"".join(encoded[start : start + 2 + length]
                    for marker, start, length in _segments(encoded) if marker == 0xC4)


def _segments(jpeg: bytes) -> list[tuple[int, int, int]]:
    """Returns (marker, offset, length) of each header segment up to and including SOS."""
    segments, pos = [], 2
    while pos + 4 <= len(jpeg) and jpeg[pos] == 0xFF:
        marker, length = jpeg[pos + 1], int.from_bytes(jpeg[pos + 2 : pos + 4], "big")
        segments.append((marker, pos, length))
        if marker == 0xDA:
            break
        pos += 2 + length
    return segments


def ensure_huffman_tables(jpeg: bytes) -> bytes:
    """Returns the JPEG with the standard Huffman tables inserted if it has none.

    UVC cameras stream MJPEG frames without DHT segments (the decoder is expected to know the
    standard tables); stored alone, such a frame is not a valid JPEG file.
    """
    segments = _segments(jpeg)
    if not jpeg.startswith(b"\xff\xd8") or any(m == 0xC4 for m, _, _ in segments):
        return jpeg
    sos = next((offset for m, offset, _ in segments if m == 0xDA), None)
    if sos is None:
        return jpeg
    return jpeg[:sos] + _standard_huffman_segments() + jpeg[sos:]
