"""Atomic file writes: temporaries beside their targets, fsynced, then renamed over them together.

A :class:`Stage` holds the files of one unit (an episode's MCAP, tables and manifest): nothing
moves into place until every one is complete and on disk, and the renames are not interrupted by
SIGINT or SIGTERM. Temporary names are short (a long final name still fits), hidden (Parquet
readers skip them) and match :data:`TEMPORARY` exactly, so that clean-up removes only our own.
"""

from __future__ import annotations

import errno
import itertools
import os
import re
import shutil
import signal
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["DiskFull", "Stage", "TEMPORARY", "atomic_path", "fsync_folder", "remove_stale_temporaries"]

TEMPORARY = re.compile(r"\.~td\.\d+\.\d+\.tmp")
SIGNALS = {signal.SIGINT, signal.SIGTERM}
_counter = itertools.count()


class DiskFull(OSError):
    """The disk filled while writing an output; the message names the file and the space."""

    def __str__(self) -> str:
        return str(self.strerror)


def temporary_name(path: Path) -> Path:
    """Returns a new hidden temporary sibling of ``path`` for this process."""
    return path.with_name(f".~td.{os.getpid()}.{next(_counter)}.tmp")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _unlink(path: Path) -> bool:
    """Removes a file; tells whether there was one."""
    try:
        path.unlink()
    except FileNotFoundError:
        return False
    return True


def fsync_folder(folder: Path) -> None:
    """Makes a rename or removal in ``folder`` durable."""
    _fsync(folder)


def _megabytes(n: float) -> str:
    return f"{n / 1e6:.1f} MB"


def _out_of_space(error: OSError, target: Path, tmp: Path) -> OSError:
    """A full disk as a :class:`DiskFull` naming ``target``, what was written of it and the free
    space; any other error as it is."""
    if isinstance(error, DiskFull) or error.errno not in (errno.ENOSPC, errno.EDQUOT):
        return error
    written, previous = _size(tmp), _size(target)
    free = shutil.disk_usage(target.parent).free
    need = (f"it needs about {_megabytes(previous)}, the size of its previous version" if previous > written
            else "it needs more than that")
    return DiskFull(errno.ENOSPC, f"out of disk space writing {target} ({_megabytes(written)} written of it, "
                                  f"{_megabytes(free)} free; {need})")


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Holds SIGINT and SIGTERM back for the block, then acts on the first that came (in the
    main thread; elsewhere Python cannot change handlers, and signals reach the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        if received:
            signal.raise_signal(received[0])


class Stage:
    """Files of one unit, written to temporaries and put in place together by :meth:`commit`;
    :meth:`discard` (or a commit that fails) leaves every target as it was."""

    def __init__(self) -> None:
        self.files: dict[Path, Path] = {}  # target -> its temporary
        self._removals: list[Path] = []

    def temporary(self, target: Path) -> Path:
        """Returns the temporary to write for ``target`` (its folder is created)."""
        target.parent.mkdir(parents=True, exist_ok=True)
        self.files[target] = tmp = temporary_name(target)
        return tmp

    def write_bytes(self, target: Path, data: bytes) -> None:
        tmp = self.temporary(target)
        try:
            tmp.write_bytes(data)
        except OSError as error:
            raise _out_of_space(error, target, tmp) from None

    def remove(self, paths: Iterable[Path]) -> None:
        """Removes these files at commit, before the renames."""
        self._removals += paths

    def commit(self) -> None:
        """Fsyncs every temporary, removes what :meth:`remove` named, renames the temporaries over
        their targets in the order they were added (a manifest added last moves last), and
        fsyncs the folders.

        Raises:
            DiskFull: The disk filled before anything moved.
        """
        for target, tmp in self.files.items():
            try:
                _fsync(tmp)
            except OSError as error:
                raise _out_of_space(error, target, tmp) from None
        with signals_deferred():  # a few renames: never half of them
            removed = [p for p in self._removals if _unlink(p)]
            for target, tmp in self.files.items():
                os.replace(tmp, target)
            for folder in {p.parent for p in [*self.files, *removed]}:
                fsync_folder(folder)
            self.files, self._removals = {}, []

    def discard(self) -> None:
        """Removes the temporaries not yet committed."""
        for tmp in self.files.values():
            tmp.unlink(missing_ok=True)
        self.files = {}


@contextmanager
def atomic_path(path: Path, stage: Stage | None = None) -> Iterator[Path]:
    """Yields a temporary path to write for ``path``.

    Without ``stage`` the file is fsynced and renamed to ``path`` when the block succeeds; with
    one, the stage's :meth:`Stage.commit` puts it in place. On an exception the temporary file
    is removed and ``path`` keeps its previous content.

    Raises:
        DiskFull: The disk filled while writing (a one-line message naming ``path``).
    """
    own = stage is None
    stage = Stage() if stage is None else stage
    tmp = stage.temporary(path)
    try:
        try:
            yield tmp
        except OSError as error:
            raise _out_of_space(error, path, tmp) from None
        if own:
            stage.commit()
    except BaseException:
        tmp.unlink(missing_ok=True)
        stage.files.pop(path, None)
        raise
    finally:
        if own:
            stage.discard()


def remove_stale_temporaries(folders: Iterable[Path]) -> int:
    """Removes the temporaries of :func:`atomic_path` that an interrupted run left directly in
    ``folders`` (never anything else, never deeper); returns how many. Call it only while
    holding the output's lock."""
    removed = 0
    for folder in folders:
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            if TEMPORARY.fullmatch(path.name) and path.is_file() and not path.is_symlink():
                path.unlink(missing_ok=True)
                removed += 1
    return removed
