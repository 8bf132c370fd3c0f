"""The Parquet table layouts (``schemas/tables/<name>.json``) as Arrow schemas: the one source of
the Parquet writer, the reader, the dataset card and ``tactile-data validate``."""

from __future__ import annotations

import json
from functools import cache
from importlib.resources import files
from importlib.resources.abc import Traversable

import pyarrow as pa

__all__ = ["table_names", "table_schema"]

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
