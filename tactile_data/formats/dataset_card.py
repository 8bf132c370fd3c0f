"""The dataset card, ``dataset/README.md``: what the tables are and how to read each one.

A ``dataset/`` folder holds several tables, so readers pointed at the folder itself
(``pd.read_parquet("dataset")``, ``pyarrow.dataset``) would mix them. The card's front matter is
the Hugging Face ``configs:`` list, one config per table (``episodes`` the default), so that
``datasets.load_dataset("dataset", "imu")`` reads one table; its text says how to read each
table with pandas, pyarrow, DuckDB and ``tactile_data``, how times are stored, and every column.

The card is generated from the episodes' rows, the file hashes their manifests record and
``schemas/tables``: written atomically, only when its text changes (a resumed conversion touches
nothing), and ``validate`` checks it.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from tactile_data.atomic import atomic_path
from tactile_data.files import read_regular_bytes
from tactile_data.formats.digest import dataset_digest
from tactile_data.formats.tables import table_schema
from tactile_data.streams import DATASET_TABLES, KINDS, STREAM_TABLES, sort_streams

__all__ = ["CARD_FILE", "card_configs", "card_tables", "card_text", "write_card"]

CARD_FILE = "README.md"
DATASET_ROWS = {"episodes": ("one row per episode", "episode_id"),
                "streams": ("one row per stream of each episode", "episode_id, stream")}


def _about(table: str) -> tuple[str, str]:
    """What a table's rows are, and its key columns."""
    if table in DATASET_ROWS:
        return DATASET_ROWS[table]
    kind = next(k for k in KINDS if k.table == table)
    key = ["episode_id", *(["stream"] if kind.frames else []), "t_ns", *([kind.sample_key] if kind.sample_key else [])]
    return kind.description, ", ".join(key)


def card_tables(rows: Iterable[dict[str, Any]]) -> list[str]:
    """The tables a dataset of these episode rows has: ``episodes``, ``streams``, and the stream
    tables that some episode has rows in, in :data:`~tactile_data.streams.STREAM_TABLES` order."""
    kinds = {kind.name: kind.table for kind in KINDS}
    used = {kinds[s["kind"]] for row in rows for s in row.get("streams", ())}
    return [*DATASET_TABLES, *(t for t in STREAM_TABLES if t in used)]


def files_of(table: str) -> str:
    """The ``data_files`` pattern of a table, relative to the dataset folder."""
    return f"{table}.parquet" if table in DATASET_TABLES else f"{table}/*.parquet"


def card_configs(tables: Sequence[str], digest: str) -> str:
    """The YAML front matter (between ``---`` lines): one Hugging Face config per table, and a
    ``dataset_info`` entry per config naming the dataset's digest
    (:func:`~tactile_data.formats.digest.dataset_digest`). ``datasets``
    (5.x) keys its cache of a local folder on the folder's name, the configs' file patterns and
    these entries, never on the files themselves: the digest makes a changed dataset, or another
    one in a folder of the same name, read afresh."""
    lines = ["---", "pretty_name: Tactile grasp episodes", "tags:", "- robotics", "- tactile", "configs:"]
    for table in tables:
        lines += [f"- config_name: {table}", f"  data_files: {files_of(table)}"]
        if table == "episodes":
            lines.append("  default: true")
    lines.append("dataset_info:")
    for table in tables:
        about = f"Tactile grasp episodes, {table} table; content sha256 {digest}"
        lines += [f"- config_name: {table}", f"  description: {json.dumps(about)}"]
    return "\n".join([*lines, "---"])


def _summary(rows: list[dict[str, Any]]) -> list[str]:
    sources = Counter(r["source"] for r in rows)
    labels = Counter(r["label"] or "unlabelled" for r in rows)
    streams = Counter(s["stream"] for r in rows for s in r.get("streams", ()))
    counted = ", ".join(f"{name} {n}" for name, n in sorted(sources.items())) or "none"
    return [
        f"**{len(rows)} episodes**; sources: {counted}; labels: "
        + (", ".join(f"{name} {n}" for name, n in sorted(labels.items())) or "none") + ".",
        "Streams (episodes that have each): "
        + (", ".join(f"`{name}` {streams[name]}" for name in sort_streams(streams)) or "none") + ".",
    ]


READING = """\
## Reading

This folder holds several tables: read each one on its own (`pd.read_parquet("dataset")` or
`pyarrow.dataset.dataset("dataset")` on the folder itself would mix them). A stream table is a
folder with one file per episode, each holding that episode's rows with its `episode_id`.

```python
import pandas as pd
episodes = pd.read_parquet("dataset/episodes.parquet")
streams = pd.read_parquet("dataset/streams.parquet")  # which streams each episode has
{pandas}```
{pyarrow}
```sql
-- DuckDB
{duckdb}SELECT e.episode_id, e.label, s.stream, s.count, s.rate_hz
FROM 'dataset/episodes.parquet' e JOIN 'dataset/streams.parquet' s USING (episode_id);
```

```python
from datasets import load_dataset  # Hugging Face: one config per table
episodes = load_dataset("dataset", split="train")  # the default config: episodes
{hugging_face}```

Hugging Face `datasets` caches each config it reads under a key made of this folder's name,
the configs and the `dataset_info` above, which holds the dataset's content digest: a changed
dataset, or another one in a folder of the same name, is read afresh. Edited the tables by hand?
Pass `download_mode="force_redownload"`.

```python
import tactile_data as td  # episodes with their streams as DataFrames
ds = td.open_dataset("dataset")
episode = ds.episode(ds.episodes["episode_id"][0])
{tactile_data}```
{frames}
## Times

Every `*_ns` column is an int64 count of nanoseconds since the Unix epoch (UTC, the recording
host's clock), stored exactly as plain int64 rather than as a Parquet timestamp: every reader
keeps all nine digits (Spark's timestamps keep microseconds only) and durations are integer
differences. To see them as times: pandas `pd.to_datetime(df["t_ns"], utc=True)`, pyarrow
`pc.cast(table["t_ns"], pa.timestamp("ns", "UTC"))`, DuckDB `make_timestamp(t_ns // 1000)`.
"""
FRAMES_NOTE = """
A frame's `image` is `height` x `width` uint8 grayscale pixels, row-major:
`np.frombuffer(row.image, np.uint8).reshape(row.height, row.width)`. The `frames` table holds
every camera of an episode; its `stream` column says which (`tactip_<k>`).
"""


def _example(tables: Sequence[str], rows: Sequence[dict[str, Any]]) -> tuple[str, str, str] | None:
    """The stream table the reading examples use (one without images if there is one), with an
    episode that has rows in it and that episode's stream; ``None`` for a dataset without streams."""
    kinds = {kind.table: kind.name for kind in KINDS}
    stream_tables = [t for t in tables if t not in DATASET_TABLES]
    for table in sorted(stream_tables, key=lambda t: t == "frames"):
        for row in rows:
            stream = next((s["stream"] for s in row.get("streams", ()) if s["kind"] == kinds[table]), None)
            if stream is not None:
                return table, row["episode_id"], stream
    return None


def _reading(tables: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    """The card's reading examples, naming a table, an episode and a stream this dataset has."""
    example = _example(tables, rows)
    if example is None:
        parts = dict.fromkeys(("pandas", "pyarrow", "duckdb", "hugging_face", "tactile_data"), "")
    else:
        table, episode, stream = example
        parts = {
            "pandas": f"{table} = pd.read_parquet(\"dataset/{table}\")  # every episode's rows of one table\n"
                      f"one = pd.read_parquet(\"dataset/{table}/{episode}.parquet\")  # one episode's\n",
            "pyarrow": f"\n```python\nimport pyarrow.dataset as pads\n"
                       f"{table} = pads.dataset(\"dataset/{table}\", format=\"parquet\").to_table()\n```\n",
            "duckdb": f"SELECT * FROM 'dataset/{table}/*.parquet' WHERE episode_id = '{episode}' ORDER BY t_ns;\n",
            "hugging_face": f"{table} = load_dataset(\"dataset\", \"{table}\", split=\"train\")\n",
            "tactile_data": f"rows = episode.stream(\"{stream}\")  # one stream of it\n",
        }
    return READING.format(**parts, frames=FRAMES_NOTE if "frames" in tables else "")


def _columns(table: str) -> list[str]:
    schema = table_schema(table)
    lines = [f"### {table}", "", f"`{files_of(table)}`: {schema.metadata[b'description'].decode()} "
                                 f"Key: {_about(table)[1]}.", "",
             "| column | type | unit | description |", "|---|---|---|---|"]
    for field in schema:
        meta = {k.decode(): v.decode() for k, v in (field.metadata or {}).items()}
        nullable = "" if field.nullable else ", not null"
        lines.append(f"| `{field.name}` | {field.type}{nullable} | {meta.get('unit', '')} | "
                     f"{meta.get('description', '')} |")
    return [*lines, ""]


def card_text(rows: Iterable[dict[str, Any]], dataset: Path) -> str:
    """The card of the dataset folder ``dataset`` of these episode rows (as
    :func:`~tactile_data.formats.parquet_dataset.episode_row` gives them, with their ``streams``)."""
    rows = sorted(rows, key=lambda r: r["episode_id"])
    tables = card_tables(rows)
    lines = [
        card_configs(tables, dataset_digest(dataset, rows)), "",
        "# Tactile grasp episodes", "",
        "Written by `tactile-data convert` (and `annotate`), which rewrite this card whenever the dataset "
        "changes: edits here are lost.", "",
        *_summary(rows), "",
        "| table (config) | files | rows | key |", "|---|---|---|---|",
        *(f"| {t} | `{files_of(t)}` | {_about(t)[0]} | {_about(t)[1]} |" for t in tables), "",
        _reading(tables, rows),
        "## Columns", "",
    ]
    for table in tables:
        lines += _columns(table)
    return "\n".join(lines).rstrip("\n") + "\n"


def write_card(dataset: Path, rows: Iterable[dict[str, Any]]) -> Path:
    """Writes ``dataset/README.md`` atomically unless it already holds exactly that text; returns its path."""
    path = dataset / CARD_FILE
    text = card_text(rows, dataset).encode()
    try:
        same = read_regular_bytes(path, len(text)) == text
    except OSError:  # absent, larger, or not a regular file (a FIFO): replaced
        same = False
    if not same:
        with atomic_path(path) as tmp:
            tmp.write_bytes(text)
    return path
