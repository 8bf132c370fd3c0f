"""Tabular grasp datasets (``taxel-csv``): one grasp per row of a CSV file.

E.g. the BioTac SP stability set of Zapata-Impata et al. (``object, slipped, ff_biotac_1..24,
mf_biotac_1..24, th_biotac_1..24``). Every row becomes an episode with one ``taxels`` snapshot at
``t_ns`` 0: one pad per ``--pad NAME=PREFIX`` (the columns ``PREFIX1..PREFIXn``, a non-matrix
sensor stored as 1 row of n values, as recorded). The label is text: ``--unstable-when VALUE``
matches the label cell's stripped text exactly (``1`` matches ``1``, ``1.0`` does not); an empty
cell gives no label.

The file is read once with every cell as text (no NA guessing), and the taxel blocks are built
with numpy, not cell by cell.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.converters.trial import ConvertOptions
from tactile_data.converters.trial import RowError as FailedRow
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.features import MAX_PAD_CELLS

__all__ = ["SOURCE", "RowError", "TableError", "detect_file", "read_table"]

SOURCE = "taxel-csv"
ID_DIGITS = 5
# The CSV files of the raw trial layout (§3): never a tabular grasp set.
RAW_CSV_NAMES = frozenset({"barrett.csv", "robotiq.csv", "displacement.csv", "imu.csv", "labels.csv",
                           "imu.bin.times.csv"})
RAW_CSV_PATTERN = re.compile(r"tactip_\d+\.frames\.csv")
TIME_COLUMNS = ("t_ns", "t_s")


class TableError(TrialError):
    """A tabular grasp set cannot be converted; one line, starting with the file's name."""


def detect_file(path: Path) -> bool:
    """Tells whether a file is a tabular grasp set: a ``.csv`` file that is not one of a raw
    trial's CSV files (by name, or by a ``t_ns``/``t_s`` time column)."""
    path = Path(path)
    if not path.is_file() or path.suffix.lower() != ".csv":
        return False
    name = path.name.lower()
    if name in RAW_CSV_NAMES or RAW_CSV_PATTERN.fullmatch(name):
        return False
    try:
        with path.open(newline="", encoding="utf-8-sig", errors="replace") as f:
            header = next(csv.reader(f), [])
    except OSError:
        return False
    return not any(column.strip() in TIME_COLUMNS for column in header)


class RowError(TableError, FailedRow):
    """One row of a table cannot become an episode (the others still do)."""


def read_table(path: Path, options: ConvertOptions) -> tuple[list[Episode | RowError], list[Note]]:
    """Reads a tabular grasp set: one episode per data row.

    Args:
        path: The CSV file.
        options: ``pads`` (name -> column prefix, at least one), ``label_column`` with
            ``unstable_when``, ``object_column``.

    Returns:
        In row order, each row's episode (holding its ``taxels`` stream; an infinite taxel value
        is stored as NaN, with a loss note in its report), or the RowError of a row whose taxel
        cells are not all numbers (that row fails, the others convert); and the file's report
        (one line).

    Raises:
        TableError: A missing column, a pad prefix that matches no column, columns that do not
            run 1..n or more of them than a pad may have
            (:data:`~tactile_data.features.MAX_PAD_CELLS`), or options that do not fit together.
    """
    path = Path(path)
    name = path.name
    _check_options(name, options)
    df = _read(path)
    columns = [str(c) for c in df.columns]
    for option, column in (("--label-column", options.label_column), ("--object-column", options.object_column)):
        if column is not None and column not in df.columns:
            raise TableError(f"{name}: no {option} column {column!r} (has {describe_columns(columns)})")
    pads = {pad: pad_columns(name, pad, prefix, columns) for pad, prefix in options.pads.items()}
    text = df.to_numpy(dtype=object)  # once: iterating pandas' (Arrow) string columns is slow
    index = {c: k for k, c in enumerate(columns)}
    values: dict[str, np.ndarray] = {}
    bad_cells: list[str | None] = [None] * len(df)  # each row's first non-number, as a message
    bad_counts = np.zeros(len(df), np.int64)
    lost_cells: list[str | None] = [None] * len(df)  # each row's first infinite number
    lost_counts = np.zeros(len(df), np.int64)
    for pad, cols in pads.items():
        values[pad], bad = _numbers(text[:, [index[c] for c in cols]])
        infinite = np.isinf(values[pad])
        values[pad][infinite] = np.nan
        for mask, counts, first in ((bad, bad_counts, bad_cells), (infinite, lost_counts, lost_cells)):
            counts += mask.sum(axis=1)
            for row, col in zip(*np.nonzero(mask)):
                if first[row] is None:
                    first[row] = f"column {cols[col]}: {text[row, index[cols[col]]]!r}"

    n = len(df)
    used = {c for cols in pads.values() for c in cols}
    others = [c for c in columns if c not in used]
    cells = [dict(zip(others, row)) for row in text[:, [index[c] for c in others]].tolist()]
    labels = _labels(df, options)
    objects = [None] * n if options.object_column is None else [
        cell or None for cell in df[options.object_column].str.strip()]
    hashes = _row_hashes(text, columns)

    episodes: list[Episode | RowError] = []
    for i in range(n):
        if bad_counts[i]:
            episodes.append(RowError(f"{path.stem}-{i:0{ID_DIGITS}d}", f"{name}: row {i}: {bad_counts[i]} taxel "
                                     f"cells are not numbers (first: {bad_cells[i]})"))
            continue
        episodes.append(Episode(
            episode_id=f"{path.stem}-{i:0{ID_DIGITS}d}",
            source=SOURCE,
            object=objects[i],
            label=labels[i],
            meta={"file": name, "row": i, "columns": cells[i]},
            inputs={f"{name}#{i:0{ID_DIGITS}d}": hashes[i]},
            report=[Note(f"{name}: row {i}: {lost_counts[i]} taxel values are not finite (first: {lost_cells[i]}); "
                         "stored as NaN, no value", "loss")] if lost_counts[i] else [],
            sources={"taxels": partial(_snapshot, values, i)},
        ))
    return episodes, [Note(_summary(name, n, pads, labels if options.label_column is not None else None))]


def pad_columns(name: str, pad: str, prefix: str, columns: list[str]) -> list[str]:
    """Returns a pad's columns ``PREFIX1..PREFIXn`` in numeric order.

    Raises:
        TableError: No column has the prefix, or the numbers do not run 1..n once each.
    """
    pattern = re.compile(re.escape(prefix) + r"(\d+)")
    found = sorted(((int(m.group(1)), c) for c in columns if (m := pattern.fullmatch(c))), key=lambda f: f[0])
    if not found:
        raise TableError(f"{name}: --pad {pad}={prefix} matches no column {prefix}1, {prefix}2, ... "
                         f"(has {describe_columns(columns)})")
    if len(found) > MAX_PAD_CELLS:
        raise TableError(f"{name}: pad {pad}: {len(found):,} columns {prefix}1, {prefix}2, ..., more than the "
                         f"{MAX_PAD_CELLS:,} cells a pad may have")
    numbers = [number for number, _ in found]
    if numbers != list(range(1, len(numbers) + 1)):
        missing = sorted(set(range(1, max(numbers) + 1)) - set(numbers))
        repeated = sorted({x for x in numbers if numbers.count(x) > 1})
        problems = ([f"missing {', '.join(prefix + str(x) for x in missing)}"] if missing else []) + (
            [f"numbered twice: {', '.join(c for x, c in found if x in repeated)}"] if repeated else []) + (
            ["numbered from 0"] if 0 in numbers else [])
        raise TableError(f"{name}: pad {pad}: columns {prefix}1..{prefix}n must run from 1 without gaps "
                         f"({'; '.join(problems)})")
    return [column for _, column in found]


def describe_columns(columns: list[str]) -> str:
    """Lists columns for a message, runs ``x_1, x_2, ..., x_24`` shortened to ``x_1..24``."""
    parts: list[str] = []
    run: tuple[str, int, int] | None = None  # prefix, first, last
    for column in columns:
        m = re.fullmatch(r"(.*?)(\d+)", column)
        if m and run and m.group(1) == run[0] and int(m.group(2)) == run[2] + 1 and not m.group(2).startswith("0"):
            run = (run[0], run[1], run[2] + 1)
            continue
        if run:
            parts.append(_run_text(run))
        run = (m.group(1), int(m.group(2)), int(m.group(2))) if m and not m.group(2).startswith("0") else None
        if run is None:
            parts.append(column)
    if run:
        parts.append(_run_text(run))
    return ", ".join(parts) if parts else "no columns"


def _run_text(run: tuple[str, int, int]) -> str:
    prefix, first, last = run
    return f"{prefix}{first}" if first == last else f"{prefix}{first}..{last}"


def _check_options(name: str, options: ConvertOptions) -> None:
    if not options.pads:
        raise TableError(f"{name}: at least one --pad NAME=PREFIX is needed (the taxel columns PREFIX1..PREFIXn)")
    if options.label_column is not None and options.unstable_when is None:
        raise TableError(f"{name}: --label-column {options.label_column} needs --unstable-when VALUE "
                         "(the label text that means unstable)")
    if options.unstable_when is not None and options.label_column is None:
        raise TableError(f"{name}: --unstable-when needs --label-column COL (the column holding the label)")
    for pad, prefix in options.pads.items():
        if not prefix:
            raise TableError(f"{name}: --pad {pad}= needs a column prefix")


def _read(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False, encoding="utf-8-sig")
    except FileNotFoundError:
        raise TableError(f"{path.name}: no such file") from None
    except pd.errors.EmptyDataError:
        raise TableError(f"{path.name}: empty file (no header)") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError, OSError) as error:
        raise TableError(f"{path.name}: not a readable CSV table ({str(error).splitlines()[0]})") from None


def _numbers(text: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Returns a pad's cells (text, ``[rows, n]``) as float32, read as Python's ``float`` reads
    text (surrounding blanks allowed; ``nan`` is NaN), and the mask of cells that are not
    numbers (an empty cell included; NaN there)."""
    try:
        return text.astype(np.float64).astype(np.float32), np.zeros(text.shape, bool)
    except ValueError:
        pass
    bad = np.vectorize(_not_a_number, otypes=[bool])(text)
    return np.where(bad, "nan", text).astype(np.float64).astype(np.float32), bad


def _not_a_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return True
    return False


def _labels(df: pd.DataFrame, options: ConvertOptions) -> list[str | None]:
    if options.label_column is None:
        return [None] * len(df)
    assert options.unstable_when is not None
    unstable = options.unstable_when.strip()
    return [None if not text else "unstable" if text == unstable else "stable"
            for text in df[options.label_column].str.strip()]


def _row_hashes(text: np.ndarray, columns: list[str]) -> list[str]:
    """SHA-256 of each row's text, cell by cell, with the header: editing one row changes its
    hash only; renaming a column changes them all (the episodes' meta names the columns)."""
    header = json.dumps(columns, ensure_ascii=False)
    return [hashlib.sha256(f"{header}\n{json.dumps(row, ensure_ascii=False)}".encode()).hexdigest()
            for row in text.tolist()]


def _snapshot(values: dict[str, np.ndarray], row: int) -> pd.DataFrame:
    """One row's ``taxels`` stream: one sample at t_ns 0, one row per pad (1 x n values)."""
    return pd.DataFrame({
        "t_ns": np.zeros(len(values), np.int64),
        "pad": list(values),
        "rows": np.ones(len(values), np.int16),
        "cols": np.array([block.shape[1] for block in values.values()], np.int16),
        "values": [block[row].copy() for block in values.values()],
    })


def _summary(name: str, n: int, pads: dict[str, list[str]], labels: list[str | None] | None) -> str:
    line = f"{name}: {n} rows; pads " + ", ".join(f"{pad} {len(cols)}" for pad, cols in pads.items())
    if labels is not None:
        counts = {k: sum(label == k for label in labels) for k in ("unstable", "stable", None)}
        line += f"; labels {counts['unstable']} unstable, {counts['stable']} stable, {counts[None]} none"
    return line
