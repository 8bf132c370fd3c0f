"""Hugging Face ``datasets`` reads each config of the card, and what the dataset holds now: never
rows it cached from an earlier state of the folder or from another folder of the same name."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from conftest import T0
from tactile_data.convert import convert as convert_session
from tactile_data.episode import Episode
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.synth.exo import synth_exo_session

datasets = pytest.importorskip("datasets")


@pytest.fixture(autouse=True)
def private_hf_cache(tmp_path, monkeypatch):
    """Each test has its own Hugging Face cache, empty at its start."""
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "hf" / "datasets")


def convert(out: Path, episode: Episode, ids: list[str], rows: list[dict[str, Any]] | None = None
            ) -> list[dict[str, Any]]:
    """Writes episodes of these ids into ``out`` beside ``rows`` (earlier ones), as convert does."""
    rows = [*(rows or []), *(write_episode(dataclasses.replace(episode, episode_id=i), out) for i in ids)]
    write_episodes_table(out / "dataset", rows)
    return rows


def load(dataset: Path, config: str | None = None) -> Any:
    return datasets.load_dataset(str(dataset), config, split="train")


def test_hugging_face_datasets_reads_each_config(tmp_path, episode):
    convert(tmp_path, episode, ["trial_000", "trial_001"])
    dataset = tmp_path / "dataset"
    imu = load(dataset, "imu")
    assert imu.num_rows == 100 and "t_ns" in imu.column_names
    assert sorted(load(dataset)["episode_id"]) == ["trial_000", "trial_001"]
    for config, files in (("streams", "streams.parquet"), ("frames", "frames"), ("displacement", "displacement")):
        assert load(dataset, config).num_rows == len(pd.read_parquet(dataset / files))  # as the card states


def test_more_episodes_in_the_same_output_are_read(tmp_path, episode):
    rows = convert(tmp_path, episode, ["trial_000", "trial_001"])
    assert load(tmp_path / "dataset", "imu").num_rows == 100
    convert(tmp_path, episode, ["trial_002"], rows)
    assert load(tmp_path / "dataset", "imu").num_rows == 150
    assert sorted(load(tmp_path / "dataset")["episode_id"]) == ["trial_000", "trial_001", "trial_002"]


def test_a_second_output_is_read_not_the_first(tmp_path, episode):
    convert(tmp_path / "a", episode, ["trial_000", "trial_001"])
    assert set(load(tmp_path / "a" / "dataset", "imu")["episode_id"]) == {"trial_000", "trial_001"}
    convert(tmp_path / "b", episode, ["grasp_000", "grasp_001"])  # as many rows, other content
    assert set(load(tmp_path / "b" / "dataset", "imu")["episode_id"]) == {"grasp_000", "grasp_001"}


def test_a_hand_dataset_card_names_only_configs_it_has(tmp_path):
    t = T0 + np.arange(4, dtype=np.int64) * 10_000_000
    joints = pd.DataFrame({"t_ns": np.repeat(t, 2), "joint": ["a", "b"] * 4, "position": np.arange(8.0),
                           "velocity": np.zeros(8), "effort": np.ones(8)})
    taxels = pd.DataFrame({"t_ns": t, "pad": "palm", "rows": np.int16(2), "cols": np.int16(2),
                           "values": [np.full(4, i, np.float32) for i in range(4)]})
    hand = Episode(episode_id="grasp_000", source="barrett", sources={"joints": joints, "taxels": taxels})
    convert(tmp_path, hand, ["grasp_000"])
    text = (tmp_path / "dataset" / "README.md").read_text()
    named = set(re.findall(r'load_dataset\("dataset", "(\w+)"', text)) | set(re.findall(r'"dataset/(\w+)"', text))
    assert named == {"joints"}
    assert "dataset/joints/grasp_000.parquet" in text and 'episode.stream("joints")' in text
    assert load(tmp_path / "dataset", "joints").num_rows == 8


def test_frames_converted_again_at_another_size_are_read_afresh(tmp_path):
    """``convert --size`` rewrites the frames alone (the episodes' rows stay): the card's digest,
    of the files' hashes too, still changes, so the frames are not served from the cache."""
    synth_exo_session(tmp_path / "raw", episodes=1, seed=1, width=64, height=36, duration_s=1.2)
    out = tmp_path / "out"
    assert not convert_session(tmp_path / "raw", out, formats=("parquet",), size=16).failed
    assert set(load(out / "dataset", "frames")["height"]) == {16}
    card = (out / "dataset" / "README.md").read_text()
    assert not convert_session(tmp_path / "raw", out, formats=("parquet",), size=8).failed
    assert (out / "dataset" / "README.md").read_text() != card
    assert set(load(out / "dataset", "frames")["height"]) == {8}
