"""The dataset card, ``dataset/README.md``: what the tables are and how to read each one.

A ``dataset/`` folder holds several tables, so readers pointed at the folder itself
(``pd.read_parquet("dataset")``, ``pyarrow.dataset``) would mix them. The card's front matter is
the Hugging Face ``configs:`` list, one config per table (``episodes`` the default), so that
``datasets.load_dataset("dataset", "imu")`` reads one table; its text says how to read each
table with pandas, pyarrow, DuckDB and ``tactile_data``, how times are stored, and every column.

The card is generated from the episodes' rows and ``schemas/tables``: written atomically, only
when its text changes (a resumed conversion touches nothing), and ``validate`` checks it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from tactile_data.atomic import atomic_path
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


def card_configs(tables: Sequence[str]) -> str:
    """The YAML front matter (between ``---`` lines) with one Hugging Face config per table."""
    lines = ["---", "pretty_name: Tactile grasp episodes", "tags:", "- robotics", "- tactile", "configs:"]
    for table in tables:
        lines += [f"- config_name: {table}", f"  data_files: {files_of(table)}"]
        if table == "episodes":
            lines.append("  default: true")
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
streams = pd.read_parquet("dataset/streams.parquet")    # which streams each episode has
imu = pd.read_parquet("dataset/imu")                    # every episode's rows of one table
one = pd.read_parquet("dataset/imu/trial_000.parquet")  # one episode's
```

```python
import pyarrow.dataset as pads
imu = pads.dataset("dataset/imu", format="parquet").to_table()
```

```sql
-- DuckDB
SELECT * FROM 'dataset/imu/*.parquet' WHERE episode_id = 'trial_000' ORDER BY t_ns;
SELECT e.episode_id, e.label, s.stream, s.count, s.rate_hz
FROM 'dataset/episodes.parquet' e JOIN 'dataset/streams.parquet' s USING (episode_id);
```

```python
from datasets import load_dataset                 # Hugging Face: one config per table
imu = load_dataset("dataset", "imu", split="train")
episodes = load_dataset("dataset", split="train")  # the default config: episodes
```

```python
import tactile_data as td                         # episodes with their streams as DataFrames
ds = td.open_dataset("dataset")
episode = ds.episode(ds.episodes["episode_id"][0])
frames = episode.stream("tactip_0")               # t_ns, frame, image (decoded on use)
```

A frame's `image` is `height` x `width` uint8 grayscale pixels, row-major:
`np.frombuffer(row.image, np.uint8).reshape(row.height, row.width)`. The `frames` table holds
every camera of an episode; its `stream` column says which (`tactip_<k>`).

## Times

Every `*_ns` column is an int64 count of nanoseconds since the Unix epoch (UTC, the recording
host's clock), stored exactly as plain int64 rather than as a Parquet timestamp: every reader
keeps all nine digits (Spark's timestamps keep microseconds only) and durations are integer
differences. To see them as times: pandas `pd.to_datetime(df["t_ns"], utc=True)`, pyarrow
`pc.cast(table["t_ns"], pa.timestamp("ns", "UTC"))`, DuckDB `make_timestamp(t_ns // 1000)`.
"""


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


def card_text(rows: Iterable[dict[str, Any]]) -> str:
    """The card of a dataset of these episode rows (as :func:`~tactile_data.formats.parquet_dataset.episode_row`
    gives them, with their ``streams``)."""
    rows = sorted(rows, key=lambda r: r["episode_id"])
    tables = card_tables(rows)
    lines = [
        card_configs(tables), "",
        "# Tactile grasp episodes", "",
        "Written by `tactile-data convert` (and `annotate`), which rewrite this card whenever the dataset "
        "changes: edits here are lost.", "",
        *_summary(rows), "",
        "| table (config) | files | rows | key |", "|---|---|---|---|",
        *(f"| {t} | `{files_of(t)}` | {_about(t)[0]} | {_about(t)[1]} |" for t in tables), "",
        READING,
        "## Columns", "",
    ]
    for table in tables:
        lines += _columns(table)
    return "\n".join(lines).rstrip("\n") + "\n"


def write_card(dataset: Path, rows: Iterable[dict[str, Any]]) -> Path:
    """Writes ``dataset/README.md`` atomically unless it already holds exactly that text; returns its path."""
    path = dataset / CARD_FILE
    text = card_text(rows).encode()
    try:
        same = path.read_bytes() == text
    except OSError:
        same = False
    if not same:
        with atomic_path(path) as tmp:
            tmp.write_bytes(text)
    return path
