"""The exclusive lock of a convert output: one ``convert`` or ``annotate`` at a time."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tactile_data.manifest import STATE_DIR

__all__ = ["LOCK_NAME", "OutputError", "OutputInUse", "output_lock"]

LOCK_NAME = "lock"


class OutputError(RuntimeError):
    """The output folder cannot be used: not writable, or its state folder is not ours (exit 2)."""


class OutputInUse(OutputError):
    """Another process holds the output's lock (exit code 2)."""


@contextmanager
def output_lock(out: Path) -> Iterator[None]:
    """Holds the exclusive lock of ``out`` (``OUT/.tactile-data/lock``) for the block.

    The lock is the kernel's (``flock``): it goes with the process that holds it, a killed run
    leaves nothing to clean up. The file holds the holder's pid, for the message.

    Raises:
        OutputInUse: Another process holds it; the message names its pid.
        OutputError: The lock cannot be made (a read-only folder, a folder or link in its place).
    """
    state = out / STATE_DIR
    path = state / LOCK_NAME
    try:
        state.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)  # a link could point anywhere
    except OSError as error:
        raise OutputError(f"{path}: cannot be used as the output's lock ({error.strerror or error})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise OutputInUse(f"{out} is in use by tactile-data pid {holder}") from None
        os.set_inheritable(fd, False)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
