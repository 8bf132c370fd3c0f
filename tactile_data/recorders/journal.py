"""Append-only files for live data: each append reaches the OS at once, is fsynced at least
every :data:`SYNC_S`, and is whole or absent.

A killed recorder loses nothing it appended (the OS holds it); a power cut or a full disk loses
at most the last :data:`SYNC_S`. An append that does not fit (disk full, file size limit) is
undone, so that a file always ends at the end of a record: a frame log never ends in half a
line, an arrival log never in a truncated time.
"""

from __future__ import annotations

import errno
import os
import time
from pathlib import Path

__all__ = ["SYNC_S", "Journal", "JournalError"]

SYNC_S = 0.5  # fsync at least this often (the issue allows losing the last second)


class JournalError(OSError):
    """An append failed (the disk is full, the file cannot grow); the message names the file."""

    def __str__(self) -> str:
        return str(self.strerror)


class Journal:
    """One append-only file, created new (an existing file is never appended to or replaced).

    Args:
        path: The file; it must not exist.
        header: Written first (a CSV header).
    """

    def __init__(self, path: Path, header: bytes = b"") -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o644)
        self.size = 0
        self._synced_at = time.monotonic()
        self._unsynced = False  # appended since the last fsync
        if header:
            self.append(header)

    def append(self, data: bytes) -> int:
        """Writes ``data`` at the end; returns the offset it starts at.

        Raises:
            JournalError: It did not fit; the file is as it was before the call.
        """
        start, view = self.size, memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as error:
            os.ftruncate(self._fd, start)  # what was written of it goes: the file ends at a record
            reason = "the disk is full" if error.errno in (errno.ENOSPC, errno.EDQUOT) else (
                error.strerror or str(error))
            raise JournalError(error.errno, f"{self.path}: {reason} (the file keeps its first {start} bytes)") from None
        self.size += len(data)
        self._unsynced = True
        return start

    @property
    def due(self) -> bool:
        """Whether something was appended since the last fsync, which is :data:`SYNC_S` old."""
        return self._unsynced and time.monotonic() - self._synced_at >= SYNC_S

    def sync_if_due(self) -> None:
        """fsyncs when it is :attr:`due`."""
        if self.due:
            self.sync()

    def sync(self) -> None:
        os.fsync(self._fd)
        self._synced_at, self._unsynced = time.monotonic(), False

    def close(self) -> None:
        """fsyncs and closes (again: nothing)."""
        if self._fd >= 0:
            try:
                os.fsync(self._fd)
            finally:
                os.close(self._fd)
                self._fd = -1
