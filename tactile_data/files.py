"""Opening files that someone may have replaced: regular files only, of a bounded size.

A FIFO named like an episode (``episodes/evil.mcap``) or a manifest blocks ``open()`` until a
writer comes, and the blocked call ignores SIGTERM; a device never ends. Readers open regular
files only, without waiting on anything else, and read small files up to a bound.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

__all__ = ["SPECIAL_FILES", "FileTooLarge", "NotRegularFile", "not_regular", "open_regular", "read_regular_bytes",
           "regular_descriptor", "special_file"]

SPECIAL_FILES = {stat.S_IFIFO: "a FIFO", stat.S_IFSOCK: "a socket", stat.S_IFCHR: "a character device",
                 stat.S_IFBLK: "a block device", stat.S_IFDIR: "a folder"}


def special_file(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words (``"a FIFO"``), for one that is not regular."""
    return SPECIAL_FILES.get(stat.S_IFMT(mode), "a special file")


def _refusal(mode: int) -> str:
    return f"not a regular file ({special_file(mode)}); only regular files are read"


def not_regular(mode: int) -> str | None:
    """What keeps a file of this ``st_mode`` from being read, without its path (``None``: a
    regular file, nothing)."""
    return None if stat.S_ISREG(mode) else _refusal(mode)


class NotRegularFile(OSError):
    """A path that is not a regular file (links followed).

    Attributes:
        problem: What it is, without the path (also the ``strerror``).
    """

    def __init__(self, path: Path, mode: int) -> None:
        self.problem = _refusal(mode)
        super().__init__(errno.EINVAL, self.problem, str(path))


class FileTooLarge(OSError):
    """A file larger than its readers' bound.

    Attributes:
        problem: Its size and the bound, without the path (also the ``strerror``).
    """

    def __init__(self, path: Path, size: int, max_bytes: int) -> None:
        self.problem = f"{size:,} bytes, more than the {max_bytes:,} read of such a file"
        super().__init__(errno.EFBIG, self.problem, str(path))


def _open_descriptor(path: Path) -> int:
    """A descriptor of a regular file opened for reading (see :func:`open_regular`)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        mode = os.fstat(fd).st_mode
        if not_regular(mode) is not None:
            raise NotRegularFile(path, mode)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def open_regular(path: Path) -> BinaryIO:
    """Opens a regular file for reading in binary mode, without blocking on anything else (a
    FIFO opens at once with ``O_NONBLOCK``, and is then refused).

    Raises:
        NotRegularFile: ``path`` is a FIFO, socket, device or folder.
        OSError: It cannot be opened.
    """
    return os.fdopen(_open_descriptor(path), "rb")


@contextmanager
def regular_descriptor(path: Path) -> Iterator[str]:
    """Opens a regular file as :func:`open_regular` does and yields a name of the very file opened
    (``/proc/self/fd/N``), for libraries that open files by name (pyarrow's native files: a
    Python file object handed to pyarrow is read from its threads, and can abort the process);
    the descriptor is closed on leaving the block.

    Raises:
        NotRegularFile: ``path`` is a FIFO, socket, device or folder.
        OSError: It cannot be opened.
    """
    fd = _open_descriptor(path)
    try:
        yield f"/proc/self/fd/{fd}"
    finally:
        os.close(fd)


def read_regular_bytes(path: Path, max_bytes: int) -> bytes:
    """Reads a whole regular file of at most ``max_bytes`` (one that grows while read is cut at
    the bound, and refused).

    Raises:
        NotRegularFile: ``path`` is a FIFO, socket, device or folder.
        FileTooLarge: It holds more than ``max_bytes``.
        OSError: It cannot be read.
    """
    with open_regular(path) as file:
        size = os.fstat(file.fileno()).st_size
        data = file.read(max_bytes + 1) if size <= max_bytes else b""
    if size > max_bytes or len(data) > max_bytes:
        raise FileTooLarge(path, max(size, len(data)), max_bytes)
    return data
