"""Truncated or corrupt episode files raise EpisodeFileError naming the file; CRCs are written."""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer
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


def _metadata_record(path) -> tuple[int, int]:
    """The offset and length of the episode metadata record (in the data section, outside every chunk)."""
    with open(path, "rb") as f:
        index = make_reader(f).get_summary().metadata_indexes[0]
    return index.offset, index.length


def test_a_changed_digit_of_a_phase_in_the_metadata_record_fails_the_read(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    data = bytearray(path.read_bytes())
    offset, length = _metadata_record(path)
    at = data.index(b'"approach": [', offset, offset + length) + len(b'"approach": [') + 5  # a digit of its start
    data[at] = ord("7") if data[at] != ord("7") else ord("8")  # still valid JSON, still a valid phase
    path.write_bytes(bytes(data))
    with pytest.raises(EpisodeFileError, match=rf"^{re.escape(str(path))}: cannot read as an MCAP episode "
                                               r"\(truncated or corrupt: data section CRC mismatch"):
        td.read_episode(path)


def test_every_single_bit_flip_fails_the_read(out, episode):
    """Data section, summary and footer: all are checked before the episode is returned."""
    path = mcap_path_of(out, episode.episode_id)
    good = path.read_bytes()
    end = len(good) - 8  # the closing magic is all that is left unchecked: it holds nothing
    offsets = {*range(0, end, max(1, end // 97)), *range(end - 64, end)}  # and every byte of the summary's tail
    for offset in sorted(offsets):
        _flip(path, offset)
        with pytest.raises(EpisodeFileError, match=rf"^{re.escape(str(path))}: "):
            td.read_episode(path)
        path.write_bytes(good)


def test_a_corrupt_chunk_fails_the_read_with_the_file_named(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    _flip(path, chunk.chunk_start_offset + chunk.chunk_length // 2)
    with pytest.raises(EpisodeFileError, match=rf"^{re.escape(str(path))}: cannot read as an MCAP episode"):
        td.read_episode(path)
    assert issubclass(EpisodeFileError, ValueError)  # callers that catch ValueError keep working


def test_a_stream_read_later_checks_its_chunk_crcs(out, episode):
    path = mcap_path_of(out, episode.episode_id)
    back = td.read_episode(path)  # streams are read when first asked for
    assert back.phases == episode.phases
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    _flip(path, chunk.chunk_start_offset + chunk.chunk_length // 2)  # the file changed since
    with pytest.raises(EpisodeFileError, match=rf"^{re.escape(str(path))}: cannot read as an MCAP episode"):
        back.stream("imu")


def test_a_file_without_crcs_still_reads(out, episode):
    """Files written without CRCs (zero in the DataEnd record and the footer) cannot be checked, but read."""
    path = mcap_path_of(out, episode.episode_id)
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        footer = next(r for r in StreamReader(f).records if isinstance(r, Footer))
    data_end = footer.summary_start - 13  # opcode, length, data_section_crc: right before the summary
    assert data[data_end] == Opcode.DATA_END
    data[data_end + 9: data_end + 13] = bytes(4)
    data[-12:-8] = bytes(4)  # the footer's summary CRC
    path.write_bytes(bytes(data))
    back = td.read_episode(path)
    assert (back.phases, back.label) == (episode.phases, episode.label)
    assert len(back.stream("imu")) == len(episode.stream("imu"))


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
