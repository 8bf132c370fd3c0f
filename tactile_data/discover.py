"""What ``convert SRC`` finds: the trials of a session (or one trial), each with its source or the
one-line reason it cannot be converted, and the input files of a trial.

Detection runs per trial: whatever goes wrong in one folder (a bag of random bytes, a FIFO where a
file should be) becomes that trial's error, never the session's. Only regular files are read, and
none larger than any plausible recording. The output folder and the folders convert writes in it
are never inputs, wherever OUT is (the session itself, or inside a trial).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from tactile_data.converters import FILE_SOURCES, SOURCES, detect_source, expected_files
from tactile_data.converters.trial import MAX_DATA_BYTES, check_file
from tactile_data.errors import TrialError
from tactile_data.manifest import STATE_DIR, is_convert_output

__all__ = ["Discovery", "Found", "InputError", "MAX_STREAMED_BYTES", "find_trials", "input_files", "output_folders"]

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


def output_folders(out: Path | None) -> frozenset[Path]:
    """OUT and the folders convert writes in it (resolved): never an input, never a trial."""
    if out is None:
        return frozenset()
    return frozenset(p.resolve() for p in (out, out / "episodes", out / "dataset", out / STATE_DIR))


def input_files(trial_dir: Path, *, out: Path | None = None) -> list[Path]:
    """Every input file of a trial (bag folders included), hidden names and the output folder
    ``out`` excepted, sorted.

    Raises:
        TrialError: An entry is not a regular file or folder, or is too large (see
            :func:`check_file`).
    """
    files: list[Path] = []
    outputs = output_folders(out)

    def walk(folder: Path, depth: int) -> None:
        for entry in sorted(os.scandir(folder), key=lambda e: e.name):
            if entry.name.startswith("."):
                continue
            path = Path(entry.path)
            if outputs and entry.is_dir() and path.resolve() in outputs:
                continue
            if entry.is_dir():  # follows links: a linked bag folder is read like a folder
                if depth < MAX_DEPTH:
                    walk(path, depth + 1)
                continue
            check_file(path, f"{trial_dir.name}/{path.relative_to(trial_dir).as_posix()}", _limit(path))
            files.append(path)

    walk(trial_dir, 0)
    return files


def _detect(folder: Path, source: str, out: Path | None) -> Found:
    """Detects one folder's source; any failure is that folder's problem."""
    try:
        input_files(folder, out=out)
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
    failed trial, not a silent omission). Hidden folders and other convert outputs inside the
    session are not trials (a note names each); the folders of the convert output (``out``,
    ``src`` itself when a session was converted into itself) are passed over.

    Raises:
        InputError: ``src`` is missing, not a folder, a convert output holding no trials, or
            neither a trial nor a session.
    """
    if not src.exists():
        raise InputError(f"{src}: no such file or folder")
    if not src.is_dir():
        raise InputError(f"{src}: not a folder or a regular file (a FIFO or device is never read)")
    if source in FILE_SOURCES:
        raise InputError(f"{src}: --source {source} takes one .csv file, not a folder")
    if source != "auto" and source not in SOURCES:
        raise InputError(f"unknown source {source!r} (known: auto, {', '.join(SOURCES)})")
    itself = _detect(src, source, out)
    if itself.source:
        return Discovery([itself], src.parent)
    outputs = output_folders(out) | (output_folders(src) if is_convert_output(src) else frozenset())
    folders = [d for d in sorted(src.iterdir()) if d.is_dir() and d.resolve() not in outputs]
    converted = [d.name for d in folders if is_convert_output(d)]
    folders = [d for d in folders if d.name not in converted]
    hidden = [d.name for d in folders if d.name.startswith(".")]
    trials = [_detect(d, source, out) for d in folders if not d.name.startswith(".")]
    if not trials and is_convert_output(src):
        raise InputError(f"{src}: a convert output, not a raw session or trial (convert the raw session it "
                         "came from)")
    if all(t.unknown for t in trials):  # a trial with a problem of its own fails alone instead
        wanted = "any known source" if source == "auto" else f"source {source}"
        reason = expected_files() if itself.unknown or itself.problem is None else itself.problem
        raise InputError(f"{src}: not a session or trial folder of {wanted} ({reason})")
    passed = (("hidden folders", hidden), ("convert outputs", converted))
    notes = [f"{src.name}: {what} are not trials: {', '.join(names)} (not read)" for what, names in passed if names]
    return Discovery(trials, src, notes)
