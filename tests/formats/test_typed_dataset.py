"""Typed read-back of the Parquet dataset: a table edited or written by another tool is read as its
layout says or refused with one line naming the file and the field, by every reader (the API,
info, the torch datasets) and by validate; readers open regular files only."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import tactile_data as td
from conftest import T0
from tactile_data.episode import Episode
from tactile_data.errors import EpisodeFileError
from tactile_data.features import MAX_PAD_CELLS
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.parquet_dataset import read_episode_rows, write_episodes_table
from tactile_data.validate import validate_dataset


def taxel_episode(episode_id: str, samples: int = 4) -> Episode:
    """A hand-like episode: pads ``a`` (2 x 3) and ``b`` (1 x 2) over a few samples."""
    rows = []
    for k in range(samples):
        rows.append((T0 + k * 10_000_000, "a", 2, 3, np.arange(6, dtype=np.float32) + k))
        rows.append((T0 + k * 10_000_000, "b", 1, 2, np.array([100.0, 200.0], np.float32)))
    taxels = pd.DataFrame(rows, columns=["t_ns", "pad", "rows", "cols", "values"]).astype(
        {"rows": np.int16, "cols": np.int16})
    return Episode(episode_id=episode_id, source="robotiq", object="cup", label="stable",
                   meta={"closed_ns": T0}, sources={"taxels": taxels})


@pytest.fixture
def dataset(tmp_path) -> Path:
    rows = [write_episode(taxel_episode(e), tmp_path) for e in ("g_000", "g_001")]
    write_episodes_table(tmp_path / "dataset", rows)
    return tmp_path / "dataset"


def replace_column(path: Path, name: str, values: pa.Array | list) -> None:
    """Rewrites one column of a Parquet file, as another tool would."""
    table = pq.read_table(path)
    array = values if isinstance(values, pa.Array) else pa.array(values)
    pq.write_table(table.set_column(table.column_names.index(name), name, array), path)


def refused(dataset: Path, path: Path, problem: str) -> None:
    """Every reader and validate name the file and the problem."""
    with pytest.raises(EpisodeFileError, match=rf"^{path}: {problem}"):
        td.open_dataset(dataset)
    with pytest.raises(EpisodeFileError, match=rf"^{path}: {problem}"):
        read_episode_rows(dataset)  # info and annotate
    assert any(p.startswith(f"{path.relative_to(dataset)}: {problem.replace(chr(92), '')}")
               for p in validate_dataset(dataset)), validate_dataset(dataset)


@pytest.mark.parametrize(("column", "values", "problem"), [
    ("grasp_start_ns", ["1", "2"], r"column grasp_start_ns is string, not int64"),
    ("grasp_start_ns", [1.0, 2.0], r"column grasp_start_ns is double, not int64"),
    ("label", [1, 0], r"column label is int64, not string"),
    ("episode_id", [42, 43], r"column episode_id is int64, not string"),
    ("episode_id", ["g_000", "g_000"], r"column episode_id holds 'g_000' in 2 rows"),
    ("label", ["stable", "maybe"], r"episode 'g_001': field label is \"maybe\", not stable, unstable or null"),
    ("meta_json", ["{}", "{not json"], r"episode 'g_001': field meta_json is not JSON"),
    ("meta_json", ["[]", "{}"], r"episode 'g_000': field meta is \[\], not an object"),
    ("meta_json", ["{}", "[" * 50_000 + "]" * 50_000], r"episode 'g_001': field meta_json nests deeper than 64"),
    ("grasp_start_ns", [None, 5], r"episode 'g_001': field phases is"),
])
def test_a_wrong_typed_episodes_column_names_the_file_and_the_field(dataset, column, values, problem):
    path = dataset / "episodes.parquet"
    replace_column(path, column, values)
    refused(dataset, path, problem)


def test_a_rate_as_text_in_the_streams_table_names_the_file_and_the_field(dataset):
    path = dataset / "streams.parquet"
    replace_column(path, "rate_hz", ["100.0", None])
    refused(dataset, path, r"column rate_hz is string, not double")


def test_columns_of_a_type_that_converts_without_loss_are_read_as_the_layout_has_them(dataset):
    """What pandas writes back (large_string, double for an all-null int32): read, and typed."""
    pd.read_parquet(dataset / "episodes.parquet").to_parquet(dataset / "episodes.parquet")
    ds = td.open_dataset(dataset)
    assert pq.read_schema(dataset / "episodes.parquet").field("episode_id").type == pa.large_string()
    assert ds.episodes["grasp_start_ns"].dtype == pd.Int64Dtype()
    assert ds.episode("g_001").label == "stable"
    assert validate_dataset(dataset) == []


def set_grid(path: Path, rows: int, cols: int) -> None:
    """Declares another grid for pad ``a`` in every sample of a taxels file (its values left as they are)."""
    table = pq.read_table(path)
    is_a = np.array(table["pad"].to_pylist()) == "a"
    for name, value in (("rows", rows), ("cols", cols)):
        replace_column(path, name, pa.array(np.where(is_a, value, table[name].to_numpy()), pa.int16()))


def test_a_pad_whose_grid_disagrees_with_its_values_is_refused_by_every_reader(dataset):
    """Read as it is, pad a's 3 x 3 grid would take pad b's cells for its own."""
    path = dataset / "taxels" / "g_001.parquet"
    set_grid(path, 3, 3)
    problem = rf"column values does not hold rows x cols values in 4 of 8 rows \(first: pad a at t_ns {T0}, 3x3 with 6 "
    episode = td.open_dataset(dataset).episode("g_001")
    with pytest.raises(EpisodeFileError, match=rf"^{path}: {problem}"):
        episode.stream("taxels")
    assert any(p.startswith("taxels/g_001.parquet: column values does not hold") for p in validate_dataset(dataset))
    from tactile_data.torch import MomentFeatureDataset  # the moment features read the same table
    with pytest.raises(EpisodeFileError, match=rf"^{path}: {problem}"):
        MomentFeatureDataset(dataset, standardize=False, progress=False)


@contextmanager
def address_space(extra: int) -> Iterator[None]:
    """Limits this process to ``extra`` bytes of address space more than it has now."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    size = next(int(line.split()[1]) << 10 for line in open("/proc/self/status") if line.startswith("VmSize"))
    resource.setrlimit(resource.RLIMIT_AS, (size + extra, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def test_a_huge_declared_grid_is_refused_before_it_is_allocated(dataset):
    """rows = cols = 32767 once made the torch datasets allocate 8 GiB: with 1 GiB of address
    space to spare, they answer with one line."""
    from tactile_data.torch import MomentFeatureDataset, TaxelSequenceDataset
    path = dataset / "taxels" / "g_001.parquet"
    set_grid(path, 32767, 32767)
    problem = (f"{path}: columns rows and cols declare a grid of 0 or more than {MAX_PAD_CELLS} cells in 4 of 8 "
               f"rows (first: pad a at t_ns {T0}, 32767x32767 with 6 values)")
    for reader in (MomentFeatureDataset, TaxelSequenceDataset):
        with address_space(1 << 30), pytest.raises(EpisodeFileError) as error:
            reader(dataset, window="all", progress=False) if reader is TaxelSequenceDataset else reader(
                dataset, standardize=False, progress=False)
        assert str(error.value) == problem
    assert any(p.startswith("taxels/g_001.parquet: columns rows and cols declare a grid") for p in
               validate_dataset(dataset))


def test_an_empty_stream_is_an_empty_table_with_its_columns(tmp_path):
    episode = taxel_episode("g_000", samples=0)
    write_episodes_table(tmp_path / "dataset", [write_episode(episode, tmp_path)])
    for written in (True, False):  # its file of no rows, or none (the streams table lists 0 samples)
        if not written:
            (tmp_path / "dataset" / "taxels" / "g_000.parquet").unlink()
        taxels = td.open_dataset(tmp_path).episode("g_000").stream("taxels")
        assert taxels.empty and list(taxels.columns) == ["t_ns", "pad", "rows", "cols", "values"]


def test_a_fifo_in_place_of_a_table_is_refused_at_once(dataset):
    """In a real process: the stuck open() of a FIFO would ignore SIGTERM."""
    path = dataset / "taxels" / "g_001.parquet"
    path.unlink()
    os.mkfifo(path)
    script = textwrap.dedent(f"""
        import tactile_data as td
        from tactile_data.errors import EpisodeFileError
        try:
            td.open_dataset({str(dataset)!r}).episode("g_001").stream("taxels")
        except EpisodeFileError as error:
            print(error)
    """)
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == f"{path}: not a regular file (a FIFO); only regular files are read"
    assert time.monotonic() - started < 30
    assert "taxels/g_001.parquet: not a regular file (a FIFO); only regular files are read" in validate_dataset(dataset)

