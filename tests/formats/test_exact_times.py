"""Every ``*_ns`` column is int64 and comes back exactly; episodes.parquet is rewritten only on change."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tactile_data as td
from conftest import T0
from tactile_data.episode import PHASES, Episode
from tactile_data.formats.episode_writer import mcap_path_of, write_episode
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.formats.tables import table_schema

MCAP_MAX_NS = 2**31 * 10**9 - 1  # builtin_interfaces/Time: int32 seconds (header stamps, GraspPhase)
INT64_MAX = 2**63 - 1


def phases(max_ns: int) -> st.SearchStrategy[dict[str, tuple[int, int]]]:
    """Sorted bounds over [0, max_ns], contiguous or not, for any non-empty subset of the phases."""
    def build(bounds: list[int], contiguous: bool, kept: set[str]) -> dict[str, tuple[int, int]]:
        bounds = sorted(bounds)
        pairs = zip(bounds[:3], bounds[1:4]) if contiguous else zip(bounds[0::2], bounds[1::2])
        return {p: b for p, b in zip(PHASES, pairs) if p in kept}

    times = st.integers(0, max_ns)
    return st.builds(build, st.lists(times, min_size=6, max_size=6), st.booleans(),
                     st.sets(st.sampled_from(PHASES), min_size=1))


def _episode(episode_id: str, bounds: dict[str, tuple[int, int]]) -> Episode:
    displacement = pd.DataFrame({"t_ns": [T0, T0 + 12_500_000], "gripper_opening": [0.085, 0.08]})
    return Episode(episode_id=episode_id, source="exo", phases=bounds, phases_method="manual" if bounds else None,
                   sources={"displacement": displacement})


@pytest.fixture(scope="module")
def unannotated_row(tmp_path_factory) -> dict:
    """The row of an episode without phases: null bounds in the columns that the others fill."""
    return write_episode(_episode("a_plain", {}), tmp_path_factory.mktemp("plain"), ["parquet"])


@settings(deadline=None)
@given(bounds=phases(MCAP_MAX_NS))
def test_phase_bounds_come_back_exactly_from_mcap_and_parquet(bounds, unannotated_row):
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        row = write_episode(_episode("b_annotated", bounds), out)
        write_episodes_table(out / "dataset", [row, unannotated_row])
        assert td.open_dataset(out).episode("b_annotated").phases == bounds
        assert td.read_episode(mcap_path_of(out, "b_annotated")).phases == bounds
        assert td.open_dataset(out).episode("a_plain").phases == {}


@settings(deadline=None)
@given(bounds=phases(INT64_MAX))
def test_parquet_keeps_any_int64_bound_exactly(bounds, unannotated_row):
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        row = write_episode(_episode("b_annotated", bounds), out, ["parquet"])
        write_episodes_table(out / "dataset", [row, unannotated_row])
        dataset = td.open_dataset(out)
        assert dataset.episode("b_annotated").phases == bounds
        ours = dataset.episodes.set_index("episode_id").loc["b_annotated"]
        assert {p: (ours[f"{p}_start_ns"], ours[f"{p}_end_ns"]) for p in bounds} == bounds


def test_every_ns_column_is_stored_and_read_as_int64(tmp_path, episode):
    write_episodes_table(tmp_path / "dataset", [write_episode(episode, tmp_path, ["parquet"])])
    dataset = td.open_dataset(tmp_path)
    for table, read in (("episodes", dataset.episodes), ("streams", dataset.streams)):
        columns = [f.name for f in table_schema(table) if f.name.endswith("_ns")]
        stored = pq.read_schema(tmp_path / "dataset" / f"{table}.parquet")
        assert columns and all(str(stored.field(c).type) == "int64" for c in columns)
        assert all(str(read[c].dtype) == "Int64" for c in columns)
    for table in ("frames", "imu", "displacement", "joints", "taxels"):
        assert [f.type for f in table_schema(table) if f.name.endswith("_ns")] == [pa.int64()]


def test_the_dataset_files_are_rewritten_only_when_their_content_changes(tmp_path, episode, unannotated_row):
    dataset = tmp_path / "dataset"
    row = write_episode(episode, tmp_path, ["parquet"])
    path = write_episodes_table(dataset, [row, unannotated_row])
    files = [path, dataset / "streams.parquet", dataset / "README.md"]
    before = {f.name: f.stat() for f in files}
    assert write_episodes_table(dataset, [unannotated_row, dict(row)]) == path  # same rows, any order
    for f in files:
        after = f.stat()
        assert (after.st_ino, after.st_mtime_ns) == (before[f.name].st_ino, before[f.name].st_mtime_ns), f.name
    write_episodes_table(dataset, [{**row, "label": "stable"}, unannotated_row])
    assert path.stat().st_ino != before[path.name].st_ino
    assert (dataset / "streams.parquet").stat().st_ino == before["streams.parquet"].st_ino  # streams unchanged
    assert (dataset / "README.md").stat().st_ino != before["README.md"].st_ino  # the card counts labels
    assert td.open_dataset(dataset).episode(episode.episode_id).label == "stable"
    assert sorted(p.name for p in dataset.iterdir() if p.is_file()) == [  # no temporaries
        "README.md", "episodes.parquet", "streams.parquet"]


def test_an_unreadable_episodes_table_is_replaced(tmp_path, episode):
    dataset = tmp_path / "dataset"
    row = write_episode(episode, tmp_path, ["parquet"])
    path = write_episodes_table(dataset, [row])
    path.write_bytes(path.read_bytes()[:100])
    write_episodes_table(dataset, [row])
    assert td.open_dataset(dataset).episode(episode.episode_id).phases == episode.phases
