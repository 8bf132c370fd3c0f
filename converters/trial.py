"""What every source shares: a trial folder, its trial.json, labels, manual phases, input hashes,
and the errors of trials, table rows and detection."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import stat
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.converters import SynthSpec  # re-exported: the sources import it from here
from tactile_data.episode import LABELS, PHASES, Episode, Note
from tactile_data.errors import FileError, TrialError, reason, shown
from tactile_data.files import not_regular
from tactile_data.jsonfile import load_json_file
from tactile_data.phases import Signals, resolve_phases
from tactile_data.stamps import MAX_JUMP_NS, jump_outliers

__all__ = [
    "MAX_DATA_BYTES",
    "MAX_META_BYTES",
    "ConvertOptions",
    "RowError",
    "SynthSpec",
    "Trial",
    "TrialError",
    "Unclaimed",
    "apply_phases",
    "check_file",
    "hash_inputs",
    "read_labels_csv",
    "read_csv",
    "read_json",
    "read_manual_phases",
    "read_times",
    "set_phases",
    "time_outliers",
]

HASH_CHUNK = 1 << 20
# Files read whole into memory are refused above these sizes (streamed videos and bags are not).
MAX_META_BYTES = 16 << 20  # trial.json, phases.json, labels.csv: a few kB in practice
MAX_DATA_BYTES = 2 << 30  # a recording read whole (CSV tables, imu.bin, IMU text exports): days of it
INT64_MAX = 2**63 - 1
INT32_MAX = 2**31 - 1


class RowError(TrialError):
    """One row of a tabular grasp set cannot become an episode (the others still do)."""

    def __init__(self, episode_id: str, message: str) -> None:
        super().__init__(message)
        self.episode_id = episode_id


class Unclaimed(TrialError):
    """What a source's ``detect`` found in a folder it does not claim: a file of the kind it reads
    (a bag) holding nothing of its own. It surfaces only when no source claims the folder; the
    findings of several sources on one file become one line (:meth:`merge`):
    ``trial_004/grasp.bag: no topic of type A (barrett) or B (robotiq); has /joint_states (...)``.

    Attributes:
        file: The file as errors name it.
        wanted: What the source looks for in it, naming the source: ``A (barrett)``.
        held: What the file holds instead.
    """

    def __init__(self, file: str, wanted: str, held: str, what: str = "topic of type") -> None:
        super().__init__(f"{file}: no {what} {wanted}; has {held}")
        self.file, self.wanted, self.held, self.what = file, wanted, held, what

    @staticmethod
    def merge(findings: Sequence[Unclaimed]) -> TrialError:
        """One error from the findings of several sources (the first one's file, when they name
        different files or look for different kinds of thing)."""
        first = findings[0]
        if any((f.file, f.what) != (first.file, first.what) for f in findings):
            return first
        wanted = " or ".join(dict.fromkeys(f.wanted for f in findings))
        return Unclaimed(first.file, wanted, first.held, first.what)


@dataclass(frozen=True)
class ConvertOptions:
    """What a user may set for a conversion beyond the files (each source reads what it needs).

    Attributes:
        topics: Stream name -> bag topic, overriding a source's defaults (``--topic NAME=TOPIC``).
        assessment: Grasp assessment parameters (``t_star``, ``s_star``, ``k_t``, ``k_s``,
            ``threshold``) overriding the defaults.
        label_column: Tabular sets: the column holding the label.
        unstable_when: Tabular sets: the label cell's text (stripped) that means unstable.
        object_column: Tabular sets: the column naming the object.
        pads: Tabular sets: pad name -> column prefix (columns ``PREFIX1..PREFIXn``).
    """

    topics: dict[str, str] = field(default_factory=dict)
    assessment: dict[str, float] = field(default_factory=dict)
    label_column: str | None = None
    unstable_when: str | None = None
    object_column: str | None = None
    pads: dict[str, str] = field(default_factory=dict)

    def digest(self) -> str:
        """SHA-256 of the options: a change of options converts again."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()


def check_file(path: Path, rel: str, max_bytes: int | None = None) -> bool:
    """Tells whether an input is there (``False``: no such entry), once it is known to be a
    regular file (links followed) of at most ``max_bytes`` (``None``: any size).

    Only stats the entry, so a FIFO or device is refused without being opened.

    Raises:
        TrialError: It is not a regular file, cannot be stat'ed, or is larger than ``max_bytes``.
    """
    if not (path.exists() or path.is_symlink()):
        return False
    try:
        info = path.stat()
    except OSError as error:
        raise TrialError(f"{rel}: cannot be read ({error.strerror or error})") from None
    if stat.S_ISDIR(info.st_mode):
        raise TrialError(f"{rel}: is a folder, a file was expected")
    if (problem := not_regular(info.st_mode)) is not None:
        raise TrialError(f"{rel}: {problem}")
    if max_bytes is not None and info.st_size > max_bytes:
        raise TrialError(f"{rel}: {info.st_size:,} bytes, larger than any plausible recording (limit {max_bytes:,})")
    return True


def _is_int(value: Any, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= high


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


# trial.json (CONTRACT §3): field (``grasp.x``: inside grasp) -> (valid, what it must be). null
# counts as not given; other fields are kept as given.
FIELDS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "object": (lambda v: isinstance(v, str), "a string"),
    "label": (lambda v: v in ("", *LABELS), '"stable" or "unstable"'),
    "operator": (lambda v: isinstance(v, str), "a string"),
    "prototype": (lambda v: _is_int(v, INT32_MAX), f"an integer from 0 to {INT32_MAX}"),
    "grasp": (lambda v: isinstance(v, dict), 'an object {"x": px, "y": px, "angle_deg": degrees}'),
    **{f"grasp.{k}": (_is_number, "a number") for k in ("x", "y", "angle_deg")},
    "notes": (lambda v: isinstance(v, str), "a string"),
    "start_time_ns": (lambda v: _is_int(v, INT64_MAX), "an integer of ns from 0 to 2**63 - 1"),
    "imu_rate_hz": (lambda v: _is_number(v) and v > 0, "a positive number of Hz"),
    "interrupted": (lambda v: isinstance(v, bool), "true or false"),
}


def _field(meta: dict[str, Any], name: str) -> Any:
    """The value of a (dotted) field, ``None`` where it or its parent object is not given."""
    value: Any = meta
    for part in name.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def check_meta(meta: dict[str, Any], rel: str) -> None:
    """Checks the types of the trial.json fields.

    Raises:
        TrialError: The first field of the wrong type, e.g.
            ``trial_003/trial.json: "interrupted" must be true or false, not "no"``.
    """
    for name, (valid, wanted) in FIELDS.items():
        value = _field(meta, name)
        if value is not None and not valid(value):
            raise TrialError(f'{rel}: "{name}" must be {wanted}, not {shown(value)}')


def read_json(path: Path, rel: str) -> Any:
    """Reads a small JSON input (``None`` without one).

    Raises:
        TrialError: Not a regular file, too large, or not UTF-8 JSON.
    """
    if not check_file(path, rel, MAX_META_BYTES):
        return None
    try:
        return load_json_file(path, MAX_META_BYTES, name=rel)
    except (OSError, FileError) as error:  # removed or replaced since it was checked, or not JSON
        raise TrialError(str(error) if isinstance(error, FileError) else f"{rel}: {reason(error)}") from None


@dataclass
class Trial:
    """One trial folder and what is known about it before its streams are read.

    Attributes:
        path: The trial folder.
        meta: trial.json as given (empty without one), its fields' types checked.
        session_entry: This trial's row of the session's labels.csv, if any.

    Raises:
        TrialError: A trial.json field of the wrong type, or a label in labels.csv that is
            neither stable nor unstable.
    """

    path: Path
    meta: dict[str, Any] = field(default_factory=dict)
    session_entry: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_meta(self.meta, self.rel("trial.json"))
        label = self.session_entry.get("label")
        if label and label not in LABELS:
            raise TrialError(f"labels.csv (row {self.episode_id}): label must be stable or unstable, not {label!r}")

    @classmethod
    def open(cls, path: Path, session_entry: dict[str, str] | None = None) -> Trial:
        """Reads ``trial.json`` (optional) of a trial folder.

        Raises:
            TrialError: trial.json is not a file holding a JSON object, or a field has the wrong
                type.
        """
        meta = read_json(path / "trial.json", f"{path.name}/trial.json")
        if meta is not None and not isinstance(meta, dict):
            raise TrialError(f"{path.name}/trial.json: must hold a JSON object")
        return cls(path, meta or {}, session_entry or {})

    @property
    def episode_id(self) -> str:
        return self.path.name

    def rel(self, name: str) -> str:
        """A file of the trial as errors name it: ``trial_007/imu.bin``."""
        return f"{self.path.name}/{name}"

    def find(self, name: str, max_bytes: int | None = MAX_DATA_BYTES) -> Path | None:
        """Returns an input of the trial, ``None`` without one.

        Raises:
            TrialError: It is not a regular file, or larger than ``max_bytes`` (``None``: any
                size, for inputs that are streamed).
        """
        path = self.path / name
        return path if check_file(path, self.rel(name), max_bytes) else None

    def find_one(self, names: Sequence[str], role: str, max_bytes: int | None = MAX_DATA_BYTES) -> Path | None:
        """Returns the one input of a role that may be any of ``names``, ``None`` without one.

        Raises:
            TrialError: Two or more of them are there (the error names each), or see :meth:`find`.
        """
        found = [path for name in names if (path := self.find(name, max_bytes))]
        if len(found) > 1:
            raise TrialError(f"{' and '.join(self.rel(p.name) for p in found)}: two files for {role} (keep one)")
        return found[0] if found else None

    @property
    def start_time_ns(self) -> int | None:
        return self.meta.get("start_time_ns")

    @property
    def imu_rate_hz(self) -> float | None:
        rate = self.meta.get("imu_rate_hz")
        return None if rate is None else float(rate)

    @property
    def interrupted(self) -> bool:
        return self.meta.get("interrupted") is True

    @property
    def object(self) -> str | None:
        return self.meta.get("object") or self.session_entry.get("object") or None

    @property
    def label(self) -> str | None:
        """The label from trial.json, else labels.csv; ``None`` if neither gives one."""
        return self.meta.get("label") or self.session_entry.get("label") or None

    def conflicts(self) -> list[Note]:
        """Report lines where trial.json and labels.csv give the same field different values
        (trial.json's is kept)."""
        return [Note(f"trial.json {key} {self.meta[key]!r}, labels.csv row {self.session_entry[key]!r}: trial.json's "
                     "kept", "warning") for key in ("object", "label")
                if self.meta.get(key) and self.session_entry.get(key)
                and str(self.meta[key]) != self.session_entry[key]]


def read_labels_csv(session: Path) -> dict[str, dict[str, str]]:
    """Returns the session's ``labels.csv`` (``trial,object,label``, UTF-8 with or without a byte
    order mark) keyed by trial, or ``{}``. Exact repeats of a row are one row.

    Raises:
        TrialError: The file is not a UTF-8 CSV table with a ``trial`` column, or two rows for one
            trial disagree.
    """
    path = session / "labels.csv"
    if not check_file(path, str(path), MAX_META_BYTES):
        return {}
    try:
        text = path.read_bytes().decode("utf-8-sig")  # Excel writes a byte order mark
    except UnicodeDecodeError as error:
        raise TrialError(f"{path}: not UTF-8 (byte 0x{error.object[error.start]:02x} at offset {error.start}); "
                         "save it as UTF-8") from None
    rows: dict[str, tuple[int, dict[str, str]]] = {}
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if "trial" not in (reader.fieldnames or []):
            raise TrialError(f"{path}: needs a 'trial' column (has {reader.fieldnames})")
        for row in reader:
            # fields beyond the header (an unquoted comma in a note) land under the key None: not ours
            name = (row["trial"] or "").strip()
            entry = {k: (v or "").strip() for k, v in row.items() if k not in ("trial", None)}
            if name in rows and rows[name][1] != entry:
                raise TrialError(f"{path}: {_disagreement(name, rows[name], (reader.line_num, entry))}")
            rows.setdefault(name, (reader.line_num, entry))
    except csv.Error as error:
        raise TrialError(f"{path}: not a readable CSV table ({error})") from None
    return {name: entry for name, (_, entry) in rows.items()}


def _disagreement(name: str, first: tuple[int, dict[str, str]], second: tuple[int, dict[str, str]]) -> str:
    """``rows for trial_003 disagree (line 2: label 'stable'; line 5: label 'unstable')``, from
    two (line, row) pairs."""
    keys = sorted(k for k in first[1].keys() | second[1].keys() if first[1].get(k) != second[1].get(k))
    shown = "; ".join(f"line {line}: " + ", ".join(f"{k} {row.get(k)!r}" for k in keys)
                      for line, row in (first, second))
    return f"rows for {name} disagree ({shown})"


def read_manual_phases(trial: Trial) -> dict[str, tuple[int, int]] | None:
    """Returns the manual annotation of ``phases.json``, or ``None`` without one.

    Raises:
        TrialError: The file is malformed (unknown phase, bounds not ``[start_ns, end_ns]``).
    """
    data = read_json(trial.path / "phases.json", trial.rel("phases.json"))
    if data is None:
        return None
    try:
        return parse_phases(data)
    except (ValueError, TypeError) as error:
        raise TrialError(f"{trial.rel('phases.json')}: {error}") from None


def apply_phases(episode: Episode, manual: Mapping[str, tuple[int, int]] | None, signals: Signals,
                 start_time_ns: int | None) -> None:
    """Sets an episode's phases, the one place where manual phases win over segmentation (both
    ``convert`` and ``annotate`` come here): the ``manual`` ones are kept, the others segmented
    from ``signals`` (:func:`tactile_data.phases.resolve_phases`), the recording starting at
    ``start_time_ns`` (trial.json's) when that is before its first sample. The report's
    ``phases:`` lines are replaced by the new ones.

    Raises:
        ValueError: The manual phases overlap, are reversed or leave the recording.
    """
    episode.phases, episode.phases_method, notes = resolve_phases(manual, signals.started_at(start_time_ns))
    episode.report = [note for note in episode.report if not note.text.startswith("phases:")] + notes


def set_phases(episode: Episode, trial: Trial, signals: Signals) -> None:
    """Sets a converted episode's phases (:func:`apply_phases`): those of the trial's
    ``phases.json`` win, the others are segmented from ``signals``.

    Raises:
        TrialError: phases.json is malformed, or its phases overlap or leave the recording.
    """
    manual = read_manual_phases(trial)
    try:
        apply_phases(episode, manual, signals, trial.start_time_ns)
    except ValueError as error:
        raise TrialError(f"{trial.rel('phases.json')}: {error}") from None


def parse_phases(data: Any) -> dict[str, tuple[int, int]]:
    """Validates a phases mapping ``{"approach": [start_ns, end_ns], ...}``.

    Raises:
        ValueError: Unknown phases, or bounds that are not two ordered integers.
    """
    if not isinstance(data, dict):
        raise ValueError("phases must be an object {phase: [start_ns, end_ns]}")
    unknown = set(data) - set(PHASES)
    if unknown:
        raise ValueError(f"unknown phases {shown(sorted(unknown))} (known: {', '.join(PHASES)})")
    phases = {}
    for name in PHASES:
        if name not in data:
            continue
        bounds = data[name]
        if not (isinstance(bounds, list | tuple) and len(bounds) == 2
                and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)):
            raise ValueError(f"{name} must be [start_ns, end_ns] in integer ns, not {shown(bounds)}")
        if bounds[0] > bounds[1]:
            raise ValueError(f"{name} ends before it starts ({bounds[0]} > {bounds[1]})")
        phases[name] = (int(bounds[0]), int(bounds[1]))
    return phases


def read_csv(path: Path, rel: str) -> pd.DataFrame | None:
    """Reads a CSV table of a trial; ``None`` for an empty file.

    Raises:
        TrialError: The file is not a regular file, too large, or not a readable CSV table.
    """
    check_file(path, rel, MAX_DATA_BYTES)
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as error:
        raise TrialError(f"{rel}: not a readable CSV table ({str(error).splitlines()[0]})") from None


def read_times(df: pd.DataFrame, rel: str) -> np.ndarray:
    """Returns the sample times of a CSV table: ``t_ns`` (int ns) or ``t_s`` (float s).

    Raises:
        TrialError: Neither column, or values that are not numbers.
    """
    if "t_ns" in df:
        values = pd.to_numeric(df["t_ns"], errors="coerce")
    elif "t_s" in df:
        values = pd.to_numeric(df["t_s"], errors="coerce") * 1e9
    else:
        raise TrialError(f"{rel}: no t_ns or t_s column (has {', '.join(map(str, df.columns))})")
    bad = int(values.isna().sum())
    if bad:
        raise TrialError(f"{rel}: {bad} of {len(values)} time stamps are not numbers")
    if values.dtype.kind == "i":
        return values.to_numpy(np.int64)  # integer ns stay exact
    ns = values.to_numpy(float).round()
    outside = int((~(np.abs(ns) < 2.0**63)).sum())  # inf, or beyond int64 ns
    if outside:
        raise TrialError(f"{rel}: {outside} of {len(values)} time stamps are not finite int64 ns")
    return ns.astype(np.int64)


def time_outliers(t_ns: np.ndarray, name: str) -> tuple[np.ndarray, list[Note]]:
    """Returns the mask of a CSV table's stamps (in file order) that jump far from both neighbours,
    and the report line on dropping them (none without)."""
    outliers = jump_outliers(t_ns)
    if not outliers.any():
        return outliers, []
    line = int(np.argmax(outliers)) + 2  # 1-based, after the header
    return outliers, [Note(f"{name}: {int(outliers.sum())} time stamps more than {MAX_JUMP_NS / 1e9:g} s from both "
                      f"neighbours (the first on line {line}); dropped", "repair")]


def hash_inputs(paths: list[Path], root: Path) -> dict[str, str]:
    """Returns ``{name relative to root: SHA-256}`` of every input file."""
    hashes = {}
    for path in sorted(paths):
        digest = hashlib.sha256()
        with path.open("rb") as f:
            while chunk := f.read(HASH_CHUNK):
                digest.update(chunk)
        hashes[path.relative_to(root).as_posix()] = digest.hexdigest()
    return hashes
