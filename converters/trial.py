"""What every source shares: a trial folder, its trial.json, labels, manual phases, input hashes."""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.episode import LABELS, PHASES, REPAIR

__all__ = [
    "ConvertOptions",
    "Trial",
    "TrialError",
    "hash_inputs",
    "read_labels_csv",
    "read_csv",
    "read_manual_phases",
    "read_times",
]

HASH_CHUNK = 1 << 20


class TrialError(ValueError):
    """A trial cannot be converted; the message is one line naming the file and the problem."""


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


@dataclass
class Trial:
    """One trial folder and what is known about it before its streams are read.

    Attributes:
        path: The trial folder.
        meta: trial.json as given (empty without one).
        session_entry: This trial's row of the session's labels.csv, if any.
    """

    path: Path
    meta: dict[str, Any] = field(default_factory=dict)
    session_entry: dict[str, str] = field(default_factory=dict)

    @classmethod
    def open(cls, path: Path, session_entry: dict[str, str] | None = None) -> Trial:
        """Reads ``trial.json`` (optional) of a trial folder.

        Raises:
            TrialError: trial.json is not a JSON object.
        """
        meta: dict[str, Any] = {}
        meta_path = path / "trial.json"
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as error:
                raise TrialError(f"{path.name}/trial.json: not valid JSON ({error})") from None
            if not isinstance(meta, dict):
                raise TrialError(f"{path.name}/trial.json: must hold a JSON object")
        return cls(path, meta, session_entry or {})

    @property
    def episode_id(self) -> str:
        return self.path.name

    def rel(self, name: str) -> str:
        """A file of the trial as errors name it: ``trial_007/imu.bin``."""
        return f"{self.path.name}/{name}"

    @property
    def start_time_ns(self) -> int | None:
        value = self.meta.get("start_time_ns")
        return None if value is None else int(value)

    @property
    def interrupted(self) -> bool:
        return bool(self.meta.get("interrupted", False))

    @property
    def object(self) -> str | None:
        return self.meta.get("object") or self.session_entry.get("object") or None

    @property
    def label(self) -> str | None:
        """The label from trial.json, else labels.csv; ``None`` if neither gives one.

        Raises:
            TrialError: A label that is neither stable nor unstable.
        """
        given = ((self.rel("trial.json"), self.meta.get("label")),
                 (f"labels.csv (row {self.episode_id})", self.session_entry.get("label")))
        where, label = next(((w, v) for w, v in given if v), ("", None))
        if label is not None and label not in LABELS:
            raise TrialError(f"{where}: label must be stable or unstable, not {label!r}")
        return label


    def conflicts(self) -> list[str]:
        """Report lines where trial.json and labels.csv give the same field different values
        (trial.json's is kept)."""
        return [f"trial.json {key} {self.meta[key]!r}, labels.csv row {self.session_entry[key]!r}: trial.json's kept "
                f"{REPAIR}" for key in ("object", "label")
                if self.meta.get(key) and self.session_entry.get(key) and str(self.meta[key]) != self.session_entry[key]]


def read_labels_csv(session: Path) -> dict[str, dict[str, str]]:
    """Returns the session's ``labels.csv`` (``trial,object,label``) keyed by trial, or ``{}``.

    Raises:
        TrialError: The file lacks the ``trial`` column.
    """
    path = session / "labels.csv"
    if not path.exists():
        return {}
    with path.open(newline="", encoding="utf-8-sig") as f:  # Excel writes a byte order mark
        reader = csv.DictReader(f)
        if "trial" not in (reader.fieldnames or []):
            raise TrialError(f"{path}: needs a 'trial' column (has {reader.fieldnames})")
        rows = list(reader)
    # fields beyond the header (an unquoted comma in a note) land under the key None: not ours
    return {row["trial"]: {k: (v or "").strip() for k, v in row.items() if k not in ("trial", None)} for row in rows}


def read_manual_phases(trial: Trial) -> dict[str, tuple[int, int]] | None:
    """Returns the manual annotation of ``phases.json``, or ``None`` without one.

    Raises:
        TrialError: The file is malformed (unknown phase, bounds not ``[start_ns, end_ns]``).
    """
    path = trial.path / "phases.json"
    if not path.exists():
        return None
    try:
        return parse_phases(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError) as error:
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
        raise ValueError(f"unknown phases {sorted(unknown)} (known: {', '.join(PHASES)})")
    phases = {}
    for name in PHASES:
        if name not in data:
            continue
        bounds = data[name]
        if not (isinstance(bounds, list | tuple) and len(bounds) == 2 and all(isinstance(b, int) for b in bounds)):
            raise ValueError(f"{name} must be [start_ns, end_ns] in integer ns, not {bounds!r}")
        if bounds[0] > bounds[1]:
            raise ValueError(f"{name} ends before it starts ({bounds[0]} > {bounds[1]})")
        phases[name] = (int(bounds[0]), int(bounds[1]))
    return phases


def read_csv(path: Path, rel: str) -> pd.DataFrame | None:
    """Reads a CSV table of a trial; ``None`` for an empty file.

    Raises:
        TrialError: The file is not a readable CSV table.
    """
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
    if values.dtype.kind in "iu":
        return values.to_numpy(np.int64)  # integer ns stay exact
    return values.to_numpy(float).round().astype(np.int64)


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
