"""The package's errors that reach users: one line each, naming the file."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["EpisodeFileError", "FileError", "TrialError", "described", "reading", "reason", "shown", "shown_name"]


class TrialError(ValueError):
    """A trial cannot be converted; the message is one line naming the file and the problem."""


class FileError(ValueError):
    """A file that cannot be read as what it should be; the message is one line naming it.

    Attributes:
        path: The file.
        problem: What is wrong with it, without the file name.
    """

    def __init__(self, path: Path, problem: str, shown: str | None = None) -> None:
        super().__init__(f"{shown if shown is not None else path}: {problem}")
        self.path = path
        self.problem = problem
        self.shown = shown

    def __reduce__(self) -> tuple[type[FileError], tuple[Path, str, str | None]]:  # picklable: worker processes
        return type(self), (self.path, self.problem, self.shown)


class EpisodeFileError(FileError):
    """An episode file (MCAP or Parquet) that cannot be read: truncated, corrupt, or not ours."""


def reason(error: BaseException) -> str:
    """Returns an exception's message on one line (its first line, spaces collapsed; a library's
    long multi-line text says what matters first), or its type's name when it has none."""
    first = next((line for line in str(error).splitlines() if line.strip()), "")
    return " ".join(first.split()) or type(error).__name__


def described(error: BaseException) -> str:
    """Returns ``"TypeName: first line of the message"`` (:func:`reason`), for an unexpected error."""
    text = reason(error)
    return text if text == type(error).__name__ else f"{type(error).__name__}: {text}"


def shown(value: Any) -> str:
    """A decoded value as an error shows it: JSON on one line, escaped where not printable, clipped."""
    text = json.dumps(value, ensure_ascii=False, default=str)
    text = text if text.isprintable() else json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."


def shown_name(name: str) -> str:
    """A name (an episode id, a folder's) as one line shows it: as it is when printable, else escaped."""
    return name if name.isprintable() else ascii(name)


@contextmanager
def reading(path: Path, kind: str, errors: tuple[type[BaseException], ...]) -> Iterator[None]:
    """Turns the ``errors`` raised inside the block into an :class:`EpisodeFileError` naming ``path``.

    Args:
        path: The file being read.
        kind: What it should be, for the message (``"an MCAP episode"``, ``"a Parquet table"``).
        errors: What its readers raise on bad contents.
    """
    try:
        yield
    except EpisodeFileError:
        raise
    except errors as error:
        raise EpisodeFileError(path, f"cannot read as {kind} (truncated or corrupt: {reason(error)})") from error
