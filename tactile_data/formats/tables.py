"""The Parquet table layouts (``schemas/tables/<name>.json``) as Arrow schemas, and what a table
read from a file must hold to be read as one of them (:func:`table_problems`): the one source of
the Parquet writer, the reader, the dataset card and ``tactile-data validate``."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from functools import cache
from importlib.resources import files
from importlib.resources.abc import Traversable
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from tactile_data.episode import PHASES
from tactile_data.features import MAX_PAD_CELLS
from tactile_data.formats.episode_record import FieldError, field_problems, load_json
from tactile_data.streams import find_kind

__all__ = ["row_fields", "table_names", "table_problems", "table_schema"]

JSON_FIELDS = ("meta", "inputs", "report")  # the episode fields that the episodes table holds as JSON text

ARROW_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "binary": pa.binary(),
    "bool": pa.bool_(),
    "int16": pa.int16(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "list<float32>": pa.list_(pa.float32()),
}


def _layouts() -> Traversable:
    return files("tactile_data.schemas") / "tables"


def table_names() -> list[str]:
    """Returns the names of the Parquet tables, ``episodes`` first."""
    names = sorted(p.name.removesuffix(".json") for p in _layouts().iterdir() if p.name.endswith(".json"))
    return ["episodes", *(n for n in names if n != "episodes")]


@cache
def table_schema(name: str) -> pa.Schema:
    """Returns the Arrow schema of a Parquet table, units and descriptions as field metadata.

    Raises:
        KeyError: There is no such table.
    """
    path = _layouts() / f"{name}.json"
    if not path.is_file():
        raise KeyError(f"no table layout {name!r} in schemas/tables")
    layout = json.loads(path.read_text())
    fields = []
    for column in layout["columns"]:
        metadata = {k: column[k] for k in ("unit", "description") if column.get(k)}
        fields.append(
            pa.field(column["name"], ARROW_TYPES[column["type"]], column["nullable"], metadata or None)
        )
    return pa.schema(fields, metadata={"table": name, "description": layout["description"]})


# --- what a table read from a file must hold ---------------------------------------------------

def table_problems(table: pa.Table, name: str) -> tuple[pa.Table, list[str]]:
    """Conforms a table read from a file to its layout: returns it with the layout's columns in
    their types, and every problem found (empty: it can be read as ``name``), each one line
    naming the column, without the file.

    The checks: each column is there, of its type or of one that converts without loss (no
    float for an integer of ns, no number for a text), without nulls where the layout has none;
    then the values that readers rely on (:data:`ROW_CHECKS`).
    """
    problems = []
    for field in table_schema(name):
        if field.name not in table.column_names:
            problems.append(f"lacks column {field.name}")
            continue
        column = _converted(table[field.name], field.type)
        if column is None:
            problems.append(f"column {field.name} is {table[field.name].type}, not {field.type}")
        elif not field.nullable and column.null_count:
            problems.append(f"column {field.name} has {column.null_count} empty (null) values")
        else:
            table = table.set_column(table.column_names.index(field.name), field.name, column)
    if not problems and name in ROW_CHECKS:
        problems = ROW_CHECKS[name](table)
    return table, problems


def _converted(column: pa.ChunkedArray, target: pa.DataType) -> pa.ChunkedArray | None:
    """The column in the type ``target`` when it converts without loss (``None`` otherwise)."""
    if column.type.equals(target):
        return column
    if column.null_count == len(column):  # nothing to lose: pandas writes a column of nulls as double
        return pa.chunked_array([pa.nulls(len(column), target)])
    if not _converts(column.type, target):
        return None
    try:
        return column.cast(target, safe=True)  # safe: out of range, truncated or inexact values fail
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None


def _converts(source: pa.DataType, target: pa.DataType) -> bool:
    """Whether values of type ``source`` can stand for ``target`` (the cast then checks each)."""
    types = pa.types
    texts = (types.is_string, types.is_large_string, types.is_string_view)
    binaries = (*texts, types.is_binary, types.is_large_binary, types.is_binary_view)
    lists = (types.is_list, types.is_large_list, types.is_list_view, types.is_large_list_view)
    if types.is_null(source):
        return True
    if any(t(target) for t in texts):
        return any(t(source) for t in texts)
    if any(t(target) for t in binaries):
        return any(t(source) for t in binaries)
    if types.is_integer(target):  # a float is never an exact time in ns: only small integers (prototype)
        return types.is_integer(source) or (types.is_floating(source) and target.bit_width < 64)
    if types.is_floating(target):
        return types.is_integer(source) or types.is_floating(source)
    if any(t(target) for t in lists):
        return any(t(source) for t in lists) and _converts(source.value_type, target.value_type)
    return False


def _first(mask: np.ndarray, describe: Callable[[int], str], what: str) -> list[str]:
    """One problem for the rows where ``mask`` holds: their count and the first, described."""
    bad = np.flatnonzero(mask)
    return [f"{what} in {len(bad)} of {len(mask)} rows (first: {describe(int(bad[0]))})"] if len(bad) else []


def _episodes_problems(table: pa.Table) -> list[str]:
    """Unique ids, and each row's fields as an episode's metadata must be
    (:func:`~tactile_data.formats.episode_record.field_problems`: labels, JSON columns, phases)."""
    ids = table["episode_id"].to_pylist()
    problems = []
    if twice := sorted({i for i, n in Counter(ids).items() if n > 1}):
        problems.append(f"column episode_id holds {twice[0]!r} in {ids.count(twice[0])} rows (ids must be unique)")
    for row in table.select(table_schema("episodes").names).to_pylist():
        values, undecoded = row_fields(row)
        problems += [f"episode {row['episode_id']!r}: {p}" for p in undecoded + field_problems(values)]
    return problems


def row_fields(row: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """An episodes row as the decoded descriptive fields of its episode
    (:func:`~tactile_data.formats.episode_record.from_values` takes them), and a line for each
    JSON column that does not decode."""
    values = {name: row[name] for name in ("episode_id", "source", "object", "label", "phases_method",
                                           "converter_version")}
    values["phases"] = {p: [row[f"{p}_start_ns"], row[f"{p}_end_ns"]] for p in PHASES
                        if row[f"{p}_start_ns"] is not None or row[f"{p}_end_ns"] is not None}
    problems = []
    for name in JSON_FIELDS:
        try:
            values[name] = load_json(row[f"{name}_json"], f"{name}_json")
        except FieldError as error:
            problems.append(str(error))
    return values, problems


def _streams_problems(table: pa.Table) -> list[str]:
    names = table["stream"].to_pylist()
    known = np.array([(k := find_kind(n)) is not None and k.table is not None for n in names], bool)
    counts = table["count"].to_numpy()
    return (_first(~known, lambda i: repr(names[i]), "column stream is not a stream name (tactip_<k>, imu, "
                   "displacement, joints, taxels)")
            + _first(counts < 0, lambda i: f"{names[i]} {counts[i]}", "column count is negative"))


def _taxels_problems(table: pa.Table) -> list[str]:
    """Each pad's grid is 1 to :data:`~tactile_data.features.MAX_PAD_CELLS` cells and holds
    rows x cols values (else the pads after it would be read from the wrong cells)."""
    rows, cols = (table[c].to_numpy().astype(np.int64) for c in ("rows", "cols"))
    counts = pc.list_value_length(table["values"]).to_numpy(zero_copy_only=False)
    pads, times = table["pad"], table["t_ns"]

    def pad(i: int) -> str:
        return f"pad {pads[i]} at t_ns {times[i]}, {rows[i]}x{cols[i]} with {counts[i]} values"

    grids = (rows >= 1) & (cols >= 1) & (rows * cols <= MAX_PAD_CELLS)
    return (_first(~grids, pad, f"columns rows and cols declare a grid of 0 or more than {MAX_PAD_CELLS} cells")
            or _first(counts != rows * cols, pad, "column values does not hold rows x cols values"))


def _frames_problems(table: pa.Table) -> list[str]:
    heights, widths = (table[c].to_numpy().astype(np.int64) for c in ("height", "width"))
    sizes = pc.binary_length(table["image"]).to_numpy(zero_copy_only=False)
    streams, frames = table["stream"], table["frame"]
    return _first((heights < 0) | (widths < 0) | (sizes != heights * widths),
                  lambda i: f"{streams[i]} frame {frames[i]}, {heights[i]}x{widths[i]} with {sizes[i]} bytes",
                  "column image does not hold height x width bytes")


ROW_CHECKS: dict[str, Callable[[pa.Table], list[str]]] = {
    "episodes": _episodes_problems, "streams": _streams_problems, "taxels": _taxels_problems,
    "frames": _frames_problems}
