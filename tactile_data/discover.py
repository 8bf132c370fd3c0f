"""What ``convert SRC`` finds: the trials of a session (or one trial), each with its source or the
one-line reason it cannot be converted, and the input files of a trial.

Detection runs per trial: whatever goes wrong in one folder (a bag of random bytes, a FIFO where a
file should be) becomes that trial's error, never the session's. Only regular files are read, and
none larger than any plausible recording.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from tactile_data.converters import FILE_SOURCES, SOURCES, detect_source, expected_files
from tactile_data.converters.trial import MAX_DATA_BYTES, check_file
from tactile_data.errors import TrialError
from tactile_data.manifest import STATE_DIR

__all__ = ["Discovery", "Found", "InputError", "MAX_STREAMED_BYTES", "find_trials", "input_files"]

READ_WHOLE = {".csv", ".txt", ".json", ".bin", ".yaml", ".yml", ".msg"}  # inputs parsed in memory
MAX_STREAMED_BYTES = 16 << 30  # videos and bags, read as a stream: an hour of 1280x720 MJPEG
MAX_DEPTH = 4  # bag folders nest; nothing of ours nests deeper


class InputError(ValueError):
    """The named input cannot be read at all (exit code 2)."""


@dataclass(frozen=True)
class Found:
    """A folder of the session: its source, or why it cannot be converted."""

    path: Path
    source: str | None = None
    problem: str | None = None
    unknown: bool = False  # no source recognises it (the problem is the generic hint)


@dataclass
class Discovery:
    """The trials found under SRC, the session folder, and notes on what was passed over."""

    trials: list[Found]
    session: Path
    notes: list[str] = field(default_factory=list)


def _limit(path: Path) -> int:
    return MAX_DATA_BYTES if path.suffix.lower() in READ_WHOLE else MAX_STREAMED_BYTES


def input_files(trial_dir: Path) -> list[Path]:
    """Every input file of a trial (bag folders included), hidden names excepted, sorted.

    Raises:
        TrialError: An entry is not a regular file or folder, or is too large (see
            :func:`check_file`).
    """
    files: list[Path] = []

    def walk(folder: Path, depth: int) -> None:
        for entry in sorted(os.scandir(folder), key=lambda e: e.name):
            if entry.name.startswith("."):
                continue
            path = Path(entry.path)
            if entry.is_dir():  # follows links: a linked bag folder is read like a folder
                if depth < MAX_DEPTH:
                    walk(path, depth + 1)
                continue
            check_file(path, f"{trial_dir.name}/{path.relative_to(trial_dir).as_posix()}", _limit(path))
            files.append(path)

    walk(trial_dir, 0)
    return files


def _detect(folder: Path, source: str) -> Found:
    """Detects one folder's source; any failure is that folder's problem."""
    try:
        input_files(folder)
        found = detect_source(folder, None if source == "auto" else [source])
    except TrialError as error:
        return Found(folder, problem=str(error))
    except Exception as error:  # noqa: BLE001 - a detection crash fails this trial only
        return Found(folder, problem=f"{folder.name}: {type(error).__name__}: {str(error).splitlines()[0]}")
    wanted = "any known source" if source == "auto" else f"source {source}"
    if found:
        return Found(folder, found)
    return Found(folder, problem=f"{folder.name}: not a trial of {wanted} ({expected_files()})", unknown=True)


def find_trials(src: Path, source: str = "auto", *, out: Path | None = None) -> Discovery:
    """Finds the trial folder ``src``, or the trials of the session folder ``src``.

    A session's sub-folder that no source recognises comes back with its problem (it becomes a
    failed trial, not a silent omission). Hidden folders are not trials (a note says so); the
    output folder ``out`` and any other convert output inside the session are passed over.

    Raises:
        InputError: ``src`` is missing, not a folder, or neither a trial nor a session.
    """
    if not src.exists():
        raise InputError(f"{src}: no such file or folder")
    if not src.is_dir():
        raise InputError(f"{src}: not a folder or a regular file (a FIFO or device is never read)")
    if source in FILE_SOURCES:
        raise InputError(f"{src}: --source {source} takes one .csv file, not a folder")
    if source != "auto" and source not in SOURCES:
        raise InputError(f"unknown source {source!r} (known: auto, {', '.join(SOURCES)})")
    itself = _detect(src, source)
    if itself.source:
        return Discovery([itself], src.parent)
    skip = out.resolve() if out is not None else None
    folders = [d for d in sorted(src.iterdir())
               if d.is_dir() and d.resolve() != skip and not (d / STATE_DIR).is_dir()]  # convert outputs
    hidden = [d.name for d in folders if d.name.startswith(".")]
    trials = [_detect(d, source) for d in folders if not d.name.startswith(".")]
    if all(t.unknown for t in trials):  # a trial with a problem of its own fails alone instead
        wanted = "any known source" if source == "auto" else f"source {source}"
        reason = expected_files() if itself.unknown or itself.problem is None else itself.problem
        raise InputError(f"{src}: not a session or trial folder of {wanted} ({reason})")
    notes = [f"{src.name}: hidden folders are not trials: {', '.join(hidden)} (not read)"] if hidden else []
    return Discovery(trials, src, notes)
