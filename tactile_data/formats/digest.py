"""What a dataset holds, as SHA-256 digests: the one notion of "the same dataset" that the dataset
card (whose digest keys Hugging Face's cache) and a resumed training (which must find its dataset
unchanged) both ask.

An episode's digest covers its rows of ``episodes.parquet`` and ``streams.parquet``, as those
tables hold them, and, in a convert output, the SHA-256 that its manifest records of each of its
files in the dataset folder: it changes whenever a stream table's file does, even when the rows
do not (``convert --size`` rewrites the frames alone).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa

from tactile_data.formats.tables import table_schema
from tactile_data.manifest import read_manifests

__all__ = ["dataset_digest", "episode_digests"]


def _as_tables(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[list[dict[str, Any]]]]:
    """The rows as ``episodes.parquet`` holds them, and each one's rows of ``streams.parquet``."""
    episodes = pa.Table.from_pylist(rows, schema=table_schema("episodes")).to_pylist()
    schema = table_schema("streams")
    streams = [pa.Table.from_pylist([{"episode_id": r["episode_id"], **s} for s in r.get("streams", ())],
                                    schema=schema).to_pylist() for r in rows]
    return episodes, streams


def episode_digests(dataset: Path, rows: Iterable[dict[str, Any]]) -> dict[str, str]:
    """Each episode's digest, by episode id, of a dataset folder and its episodes' rows (as
    :func:`~tactile_data.formats.parquet_dataset.read_episode_rows` gives them); the manifests are
    those of the folder above ``dataset`` (none: the rows alone)."""
    rows = sorted(rows, key=lambda r: r["episode_id"])
    outputs = {m["episode_id"]: m["outputs"] for m in read_manifests(dataset.parent)}
    prefix = f"{dataset.name}/"
    digests = {}
    for row, streams in zip(*_as_tables(rows), strict=True):
        files = {path: record.get("sha256") for path, record in outputs.get(row["episode_id"], {}).items()
                 if path.startswith(prefix) and isinstance(record, dict)}
        text = json.dumps([row, streams, files], sort_keys=True, default=str)
        digests[str(row["episode_id"])] = hashlib.sha256(text.encode()).hexdigest()
    return digests


def dataset_digest(dataset: Path, rows: Iterable[dict[str, Any]]) -> str:
    """The digest of the whole dataset: of its episodes' digests (:func:`episode_digests`)."""
    return hashlib.sha256(json.dumps(episode_digests(dataset, rows), sort_keys=True).encode()).hexdigest()
