"""The package's errors that reach users: one line each, naming the file."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["EpisodeFileError", "TrialError", "reading"]


class TrialError(ValueError):
    """A trial cannot be converted; the message is one line naming the file and the problem."""


class EpisodeFileError(ValueError):
    """An episode file (MCAP or Parquet) that cannot be read: truncated, corrupt, or not ours.

    Attributes:
        path: The file.
        problem: What is wrong with it, without the file name.
    """

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem

    def __reduce__(self) -> tuple[type[EpisodeFileError], tuple[Path, str]]:  # picklable: worker processes
        return type(self), (self.path, self.problem)


def reason(error: BaseException) -> str:
    """Returns an exception's message on one line, or its type's name when it has none."""
    text = " ".join(str(error).split())
    return text or type(error).__name__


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
