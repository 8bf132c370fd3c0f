"""OpenCV, imported quietly: our stderr carries only our own lines.

OpenCV's and FFmpeg's logging are switched off here; libjpeg, which OpenCV decodes JPEGs with,
prints its warnings on a damaged image ("Corrupt JPEG data: ...", "Premature end of JPEG file")
to file descriptor 2 itself, from C: :func:`imdecode` keeps those off stderr.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

# FFmpeg reads its level when a capture opens; -8 is AV_LOG_QUIET.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")

import cv2  # noqa: E402

cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)

__all__ = ["LIBJPEG_WARNINGS", "cv2", "imdecode"]

# libjpeg(-turbo)'s warnings (jerror.h, JWRN_*), each printed as one line.
LIBJPEG_WARNINGS = re.compile(
    rb"(Corrupt JPEG data: [^\n]*|Premature end of JPEG file|Invalid SOS parameters for sequential JPEG"
    rb"|Inconsistent progression sequence for component [^\n]*|Unknown Adobe color transform code [^\n]*"
    rb"|Warning: unknown JFIF revision number [^\n]*|Application transferred too many scanlines)\n")
_LOCK = threading.Lock()
_spool: tuple[int, int] | None = None  # (process id, file descriptor) where fd 2 points during a decode


def imdecode(data: bytes | memoryview | np.ndarray, flags: int) -> np.ndarray | None:
    """``cv2.imdecode`` of encoded image bytes, without libjpeg's warnings on stderr (``None``
    where the bytes do not decode)."""
    with _LOCK, _without_libjpeg_warnings():
        return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


def _spool_fd() -> int:
    """An unnamed temporary file of this process (a forked child makes its own: the parent's
    file offset would be shared). A bare descriptor: nothing to close at exit."""
    global _spool
    if _spool is None or _spool[0] != os.getpid():
        if _spool is not None:
            os.close(_spool[1])  # the parent's, inherited
        fd, name = tempfile.mkstemp(prefix=".~td-stderr-")
        os.unlink(name)
        _spool = (os.getpid(), fd)
    return _spool[1]


@contextmanager
def _without_libjpeg_warnings() -> Iterator[None]:
    """Points fd 2 at a memory file for the block, then passes on what was written there but
    libjpeg's warnings (a line another thread wrote meanwhile comes out late, never lost)."""
    sys.stderr.flush()
    try:
        spool, saved = _spool_fd(), os.dup(2)
    except OSError:  # no stderr at all (fd 2 closed), or no temporary folder: decode as is
        yield
        return
    os.dup2(spool, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        if os.fstat(spool).st_size:
            written = os.pread(spool, os.fstat(spool).st_size, 0)
            os.ftruncate(spool, 0)
            os.lseek(spool, 0, os.SEEK_SET)
            rest = LIBJPEG_WARNINGS.sub(b"", written)
            if rest:
                os.write(2, rest)
