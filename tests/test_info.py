"""info: an unreadable episodes table is an error naming it; one unreadable MCAP is reported alone."""

from __future__ import annotations

import dataclasses

import pytest

from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.info import describe
from tactile_data.locate import locate


@pytest.fixture
def out(tmp_path, episode):
    rows = [write_episode(dataclasses.replace(episode, episode_id=i), tmp_path) for i in ("trial_000", "trial_001")]
    write_episodes_table(tmp_path / "dataset", rows)
    return tmp_path


def test_a_truncated_episodes_table_raises_naming_it(out):
    path = out / "dataset" / "episodes.parquet"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(EpisodeFileError, match=rf"^{path}: cannot read as a Parquet table"):
        describe(locate(out))


def test_one_unreadable_mcap_is_reported_and_the_others_summarised(out):
    path = out / "episodes" / "trial_001.mcap"
    path.write_bytes(path.read_bytes()[:-100])
    lines, problems = describe(locate(out / "episodes"))
    assert lines[0].startswith("1 episodes") and any(line.startswith("trial_000  source=exo") for line in lines)
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: cannot read as an MCAP episode (truncated or corrupt")


def test_a_corrupt_chunk_is_reported_not_summarised(out):
    path = out / "episodes" / "trial_001.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x01  # inside the chunk: only its CRC tells
    path.write_bytes(bytes(data))
    lines, problems = describe(locate(out / "episodes"))
    assert lines[0].startswith("1 episodes")
    assert len(problems) == 1 and problems[0].startswith(f"{path}: ")
