"""Episodes as a Parquet dataset.

Layout under ``dataset/``: ``episodes.parquet`` (one row per episode), ``streams.parquet`` (one
row per stream of each episode: its kind, count, rate, time span and frame id; any number of
cameras), one folder per stream table, ``<table>/<episode_id>.parquet``, each file holding that
episode's rows with its ``episode_id`` column, and the dataset card ``README.md``
(:mod:`tactile_data.formats.dataset_card`). pandas, pyarrow, DuckDB, Spark and Dask read a folder
as one table (``pd.read_parquet("dataset/imu")``); per-episode files let conversions run in
parallel and resume. Column layouts come from ``schemas/tables``; which stream goes to which
table from :mod:`tactile_data.streams`. Every file carries page checksums, verified on every
read; integers (``*_ns`` times above all) are read back exactly, as nullable integers.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from tactile_data.atomic import Stage, atomic_path
from tactile_data.episode import PHASES, Episode, Frame
from tactile_data.errors import EpisodeFileError, reading
from tactile_data.files import NotRegularFile, regular_descriptor
from tactile_data.formats.episode_record import episode_fields, from_values
from tactile_data.formats.tables import row_fields, table_problems, table_schema
from tactile_data.streams import kind_of, sort_streams, table_of_stream

__all__ = [
    "CARD_FILE",
    "EPISODES_FILE",
    "STREAMS_FILE",
    "Dataset",
    "StreamStats",
    "StreamTableWriter",
    "episode_row",
    "open_dataset",
    "read_episode_rows",
    "read_parquet",
    "read_table",
    "table_of_stream",
    "write_episodes_table",
]

EPISODES_FILE = "episodes.parquet"
STREAMS_FILE = "streams.parquet"
CARD_FILE = "README.md"
FRAME_BATCH = 64
# What pyarrow raises on a truncated or corrupt file: a page checksum mismatch is an OSError.
PARQUET_ERRORS = (pa.ArrowException, OSError, ValueError)
EXACT_INTS = {pa.int64(): pd.Int64Dtype(), pa.int32(): pd.Int32Dtype()}  # nullable, never through float64
WRITE_OPTIONS = {"compression": "zstd", "write_page_checksum": True}


def read_parquet(path: Path) -> pa.Table:
    """Reads a whole Parquet file, its page checksums verified; only a regular file is opened.

    Raises:
        EpisodeFileError: The file is truncated or corrupt, or not a regular file (a FIFO).
        OSError: The file cannot be opened.
    """
    with ExitStack() as stack:
        try:
            name = stack.enter_context(regular_descriptor(path))
        except NotRegularFile as error:
            raise EpisodeFileError(path, error.problem) from None
        with reading(path, "a Parquet table", PARQUET_ERRORS), pa.OSFile(name) as file:
            return pq.read_table(file, page_checksum_verification=True)


def read_table(path: Path, name: str) -> pa.Table:
    """Reads one file of a table (``episodes``, ``streams``, ``taxels``, ...) as its layout has
    it: every column of ``schemas/tables/<name>.json`` in its type (columns of another type that
    converts without loss, such as pandas' ``large_string``, are converted), the values that
    readers rely on checked (:func:`table_problems`). Columns beyond the layout are kept.

    Raises:
        EpisodeFileError: Naming the file and the first problem (a missing column, a column of
            the wrong type, a pad whose values disagree with its grid, ...); see :func:`read_parquet`.
        OSError: The file cannot be opened.
    """
    table, problems = table_problems(read_parquet(path), name)
    if problems:
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        raise EpisodeFileError(path, problems[0] + more)
    return table


def read_episode_rows(dataset: Path) -> list[dict[str, Any]]:
    """Returns the rows of a dataset's ``episodes.parquet`` as dicts of exact Python values, each
    with its ``streams`` (its rows of ``streams.parquet``, without ``episode_id``): the rows as
    :func:`episode_row` gives them and :func:`write_episodes_table` takes them.

    Raises:
        EpisodeFileError: A table is truncated, corrupt or not of its layout (:func:`read_table`).
        OSError: A table cannot be read (``FileNotFoundError``: it is missing).
    """
    rows = read_table(dataset / EPISODES_FILE, "episodes").to_pylist()
    streams = _streams_by_episode(read_table(dataset / STREAMS_FILE, "streams").to_pylist())
    return [{**row, "streams": streams.get(row["episode_id"], [])} for row in rows]


def _streams_by_episode(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    by_episode: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_episode[row["episode_id"]].append({k: v for k, v in row.items() if k != "episode_id"})
    return by_episode


def _list_array(values: pd.Series, kind: pa.ListType) -> pa.ListArray:
    arrays = [np.asarray(v) for v in values]
    offsets = np.concatenate([[0], np.cumsum([len(a) for a in arrays])]).astype(np.int32)
    flat = np.concatenate(arrays) if arrays else np.zeros(0)
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat.astype(kind.value_type.to_pandas_dtype())))


class StreamTableWriter:
    """Writes one episode's rows of one table, in batches, atomically on :meth:`close` (with
    ``stage``, on its commit)."""

    def __init__(self, dataset: Path, table: str, episode_id: str, *, stage: Stage | None = None) -> None:
        self.schema = table_schema(table)
        self.episode_id = episode_id
        self._stack = ExitStack()
        tmp = self._stack.enter_context(atomic_path(dataset / table / f"{episode_id}.parquet", stage))
        self._writer = self._stack.enter_context(pq.ParquetWriter(tmp, self.schema, **WRITE_OPTIONS))
        self._pending: list[dict[str, Any]] = []

    def __enter__(self) -> StreamTableWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        if kind is None:
            self.flush()
        self._stack.__exit__(kind, value, tb)

    def write(self, df: pd.DataFrame) -> None:
        """Writes rows (the table's columns but ``episode_id``)."""
        df = df.assign(episode_id=self.episode_id)[self.schema.names]
        lists = [f.name for f in self.schema if pa.types.is_list(f.type)]
        table = pa.Table.from_pandas(df.drop(columns=lists), schema=pa.schema(
            [f for f in self.schema if f.name not in lists]), preserve_index=False)
        for name in lists:  # one flat buffer and offsets: pyarrow converts arrays one by one otherwise
            field = self.schema.field(name)
            table = table.add_column(self.schema.get_field_index(name), field, _list_array(df[name], field.type))
        self._writer.write_table(table.replace_schema_metadata(self.schema.metadata))

    def append(self, row: dict[str, Any]) -> None:
        """Buffers one row; rows go out in batches of :data:`FRAME_BATCH` (frames are large)."""
        self._pending.append({**row, "episode_id": self.episode_id})
        if len(self._pending) >= FRAME_BATCH:
            self.flush()

    def flush(self) -> None:
        if self._pending:
            self._writer.write_table(pa.Table.from_pylist(self._pending, schema=self.schema))
            self._pending = []

    def close(self) -> None:
        self.__exit__(None, None, None)


@dataclass
class StreamStats:
    """What the writers know of one stream: its sample count, time span and MCAP frame id."""

    count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    frame_id: str | None = None

    def add(self, t_ns: np.ndarray | int) -> None:
        times = np.atleast_1d(np.asarray(t_ns, np.int64))
        if times.size:
            self.count += times.size
            first, last = int(times.min()), int(times.max())
            self.start_ns = first if self.start_ns is None else min(self.start_ns, first)
            self.end_ns = last if self.end_ns is None else max(self.end_ns, last)

    @property
    def first_ns(self) -> int | None:
        """The former name of :attr:`start_ns`."""
        return self.start_ns

    @property
    def last_ns(self) -> int | None:
        """The former name of :attr:`end_ns`."""
        return self.end_ns

    @property
    def rate_hz(self) -> float | None:
        """Mean sample rate (``None`` below two samples or for one instant)."""
        first, last = self.start_ns, self.end_ns  # both None or both set
        if self.count < 2 or first is None or last is None or last == first:
            return None
        return (self.count - 1) * 1e9 / (last - first)

    def row(self, stream: str) -> dict[str, Any]:
        """The stream's entry in its episode's ``streams`` (a ``streams.parquet`` row without
        ``episode_id``)."""
        return {"stream": stream, "kind": kind_of(stream).name, "count": self.count, "rate_hz": self.rate_hz,
                "start_ns": self.start_ns, "end_ns": self.end_ns, "frame_id": self.frame_id or stream}


def episode_row(episode: Episode, *, stats: dict[str, StreamStats], mcap_path: str | None) -> dict[str, Any]:
    """Returns the ``episodes.parquet`` row of an episode, with its ``streams``: a list of
    ``streams.parquet`` rows (without ``episode_id``), in :func:`~tactile_data.streams.sort_streams`
    order.

    Args:
        episode: The episode.
        stats: Stream name -> its count, time span and frame id.
        mcap_path: The episode's MCAP file relative to the convert output, if written.
    """
    fields = {k: json.loads(v) for k, v in episode_fields(episode).items()}
    row: dict[str, Any] = {
        "episode_id": episode.episode_id,
        "source": episode.source,
        "object": episode.object,
        "label": episode.label,
        "prototype": episode.prototype,
        "phases_method": episode.phases_method,
        "mcap_path": mcap_path,
        "content_hash": fields["content_hash"],
        "converter_version": episode.converter_version,
        "meta_json": json.dumps(episode.meta, sort_keys=True),
        "inputs_json": json.dumps(episode.inputs, sort_keys=True),
        "report_json": json.dumps(fields["report"]),
    }
    for phase in PHASES:
        start, end = episode.phases.get(phase, (None, None))
        row[f"{phase}_start_ns"], row[f"{phase}_end_ns"] = start, end
    firsts = [s.start_ns for s in stats.values() if s.start_ns is not None]
    lasts = [s.end_ns for s in stats.values() if s.end_ns is not None]
    row["start_ns"] = min(firsts) if firsts else None
    row["end_ns"] = max(lasts) if lasts else None
    row["duration_s"] = (row["end_ns"] - row["start_ns"]) / 1e9 if firsts else None
    row["streams"] = [stats[stream].row(stream) for stream in sort_streams(stats)]
    return row


def write_episodes_table(dataset: Path, rows: Iterable[dict[str, Any]]) -> Path:
    """Writes the dataset-level files from the episodes' rows (as :func:`episode_row` gives them):
    ``episodes.parquet`` sorted by episode id, ``streams.parquet`` from each row's ``streams``,
    and the dataset card ``README.md``. Each is written atomically, and only when its content
    changes (a file that already holds exactly that is not touched). Returns the path of
    ``episodes.parquet``.

    Rows are taken as Python values (keys not in the table's layout are ignored), so that
    integers stay exact.
    """
    from tactile_data.formats.dataset_card import write_card  # the card reads the table layouts too

    rows = sorted(rows, key=lambda r: r["episode_id"])
    streams = [{"episode_id": r["episode_id"], **s} for r in rows for s in r.get("streams", ())]
    _write_if_changed(dataset / STREAMS_FILE, pa.Table.from_pylist(streams, schema=table_schema("streams")))
    path = dataset / EPISODES_FILE
    _write_if_changed(path, pa.Table.from_pylist(rows, schema=table_schema("episodes")))
    write_card(dataset, rows)
    return path


def _write_if_changed(path: Path, table: pa.Table) -> None:
    if not _holds(path, table):
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp, **WRITE_OPTIONS)


def _holds(path: Path, table: pa.Table) -> bool:
    """Tells whether a Parquet file holds exactly ``table`` (``False`` when absent or unreadable)."""
    try:
        return read_parquet(path).equals(table, check_metadata=True)
    except (OSError, ValueError):
        return False


class Dataset:
    """A converted Parquet dataset.

    Attributes:
        root: The ``dataset/`` folder.
        episodes: ``episodes.parquet``, one row per episode (integers as nullable ``Int64``/``Int32``).
        streams: ``streams.parquet``, one row per stream of each episode (``episode_id``,
            ``stream``, ``kind``, ``count``, ``rate_hz``, ``start_ns``, ``end_ns``, ``frame_id``).

    Raises:
        FileNotFoundError: ``root`` holds no ``episodes.parquet`` or no ``streams.parquet``.
        EpisodeFileError: One of them is truncated, corrupt or not of its layout (:func:`read_table`).
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        for name in (EPISODES_FILE, STREAMS_FILE):
            if not (root / name).exists():
                raise FileNotFoundError(f"{root}: no {name}: not a tactile-data dataset"
                                        + (" (or one of an earlier version: convert again)" if name == STREAMS_FILE
                                           else ""))
        table = read_table(root / EPISODES_FILE, "episodes")
        streams = read_table(root / STREAMS_FILE, "streams")
        self.episodes: pd.DataFrame = table.to_pandas(types_mapper=EXACT_INTS.get)
        self.streams: pd.DataFrame = streams.to_pandas(types_mapper=EXACT_INTS.get)
        self._rows = {row["episode_id"]: row for row in table.to_pylist()}
        self._streams = _streams_by_episode(streams.to_pylist())

    def __len__(self) -> int:
        return len(self.episodes)

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, {len(self)} episodes)"

    def table(self, name: str, episode_id: str) -> pd.DataFrame | None:
        """Returns one episode's rows of a table without ``episode_id`` (``None`` if absent).

        Raises:
            EpisodeFileError: The table's file is truncated or corrupt.
        """
        data = self.arrow(name, episode_id)
        return None if data is None else data.to_pandas()

    def arrow(self, name: str, episode_id: str) -> pa.Table | None:
        """:meth:`table` as an Arrow table (no conversion to pandas).

        Raises:
            EpisodeFileError: The table's file is truncated, corrupt or not of its layout
                (:func:`read_table`: a pad whose values disagree with its grid, ...).
        """
        path = self.root / name / f"{episode_id}.parquet"
        if not (path.exists() or path.is_symlink()):
            return None
        return read_table(path, name).drop_columns("episode_id")

    def episode(self, episode_id: str) -> Episode:
        """Returns one episode; its streams are read when first asked for.

        Raises:
            KeyError: No episode has that id.
        """
        if episode_id not in self._rows:
            raise KeyError(f"{self.root}: no episode {episode_id!r}")
        values, _ = row_fields(self._rows[episode_id])  # the reader checked them
        streams = {s["stream"]: s for s in self._streams.get(episode_id, [])}
        sources = {name: (lambda s=streams[name]: self._stream(episode_id, s)) for name in sort_streams(streams)}
        return from_values(values, sources=sources)

    def _stream(self, episode_id: str, entry: dict[str, Any]) -> pd.DataFrame:
        stream, kind = entry["stream"], kind_of(entry["stream"])
        assert kind.table is not None  # streams.parquet lists sample streams only
        data = self.arrow(kind.table, episode_id)
        if data is None and not entry["count"]:  # an empty stream: an empty table of its columns
            data = table_schema(kind.table).empty_table().drop_columns("episode_id")
        if data is None:
            raise FileNotFoundError(f"{self.root}: stream {stream} of {episode_id} is missing "
                                    f"({kind.table}/{episode_id}.parquet)")
        if kind.frames:
            frames = data.filter(pc.equal(data["stream"], stream))
            images = [Frame(image, "mono8", (h, w)) for image, h, w in zip(
                frames["image"].to_pylist(), frames["height"].to_pylist(), frames["width"].to_pylist())]
            df = pd.DataFrame({"t_ns": frames["t_ns"].to_numpy().astype(np.int64),
                               "frame": frames["frame"].to_numpy().astype(np.int32), "image": images})
        else:
            df = data.to_pandas()
        df.attrs["frame_id"] = entry["frame_id"]
        return df


def open_dataset(root: str | Path) -> Dataset:
    """Opens a Parquet dataset (a ``dataset/`` folder, or a convert output holding one); raises
    as :class:`Dataset` does."""
    root = Path(root)
    if not (root / EPISODES_FILE).exists() and (root / "dataset" / EPISODES_FILE).exists():
        root = root / "dataset"
    return Dataset(root)
