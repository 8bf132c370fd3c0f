"""Truncated or corrupt episode files raise EpisodeFileError naming the file; CRCs are written."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import CRCValidationError, StreamReader

import tactile_data as td
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_writer import mcap_path_of, write_episode
from tactile_data.formats.parquet_dataset import write_episodes_table


@pytest.fixture
def out(tmp_path, episode):
    write_episodes_table(tmp_path / "dataset", [write_episode(episode, tmp_path)])
    return tmp_path


def _flip(path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x04
    path.write_bytes(bytes(data))


def test_the_mcap_writer_computes_the_data_section_crc(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    with open(path, "rb") as f:
        metadata = make_reader(f).get_summary().metadata_indexes[0]
        f.seek(0)
        data_end = next(r for r in StreamReader(f, validate_crcs=True).records if isinstance(r, DataEnd))
    assert data_end.data_section_crc != 0
    _flip(path, metadata.offset + metadata.length // 2)  # in the metadata record, outside every chunk
    with open(path, "rb") as f, pytest.raises(CRCValidationError):
        list(StreamReader(f, validate_crcs=True).records)


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.99])
def test_a_truncated_mcap_names_the_file(out, episode, keep):
    path = mcap_path_of(out, episode.episode_id)
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * keep)])
    with pytest.raises(EpisodeFileError, match=rf"^{path}: cannot read as an MCAP episode \(truncated or corrupt"):
        td.read_episode(path).stream("imu")


def test_a_tiny_or_empty_mcap_names_the_file(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    for size in (0, 12):
        path.write_bytes(b"\x89MCAP0\r\n\0\0\0\0"[:size])
        with pytest.raises(EpisodeFileError, match=str(path)):
            td.read_episode(path)


def test_a_corrupt_chunk_fails_its_stream_with_the_file_named(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    _flip(path, chunk.chunk_start_offset + chunk.chunk_length // 2)
    back = td.read_episode(path)  # the metadata record and summary are intact
    assert back.phases == episode.phases
    with pytest.raises(EpisodeFileError, match=rf"^{path}: cannot read as an MCAP episode"):
        back.stream("imu")
    assert issubclass(EpisodeFileError, ValueError)  # callers that catch ValueError keep working


def test_the_error_survives_a_trip_to_another_process():
    path = Path("episodes/x.mcap")
    error = pickle.loads(pickle.dumps(EpisodeFileError(path, "truncated")))
    assert (str(error), error.path, error.problem) == ("episodes/x.mcap: truncated", path, "truncated")


def test_a_truncated_episodes_table_names_the_file(out):
    path = out / "dataset" / "episodes.parquet"
    path.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(EpisodeFileError, match=rf"^{path}: cannot read as a Parquet table \(truncated or corrupt"):
        td.open_dataset(out)


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_stream_table_names_the_file(out, episode, damage):
    path = out / "dataset" / "imu" / f"{episode.episode_id}.parquet"
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        _flip(path, path.stat().st_size // 3)  # inside a data page: only its checksum tells
    back = td.open_dataset(out).episode(episode.episode_id)
    with pytest.raises(EpisodeFileError, match=rf"^{path}: cannot read as a Parquet table"):
        back.stream("imu")
    assert len(back.stream("displacement")) == 40  # the other tables still read
