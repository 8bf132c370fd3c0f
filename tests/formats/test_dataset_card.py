"""dataset/README.md: Hugging Face configs, one per table, each naming files that exist."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest
from ruamel.yaml import YAML

from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.parquet_dataset import read_episode_rows, write_episodes_table
from tactile_data.locate import locate
from tactile_data.validate import validate


def front_matter(card: Path) -> dict:
    text = card.read_text()
    assert text.startswith("---\n")
    return YAML(typ="safe").load(text.split("---\n")[1])


@pytest.fixture
def dataset(tmp_path, episode) -> Path:
    rows = [write_episode(dataclasses.replace(episode, episode_id=i), tmp_path) for i in ("trial_000", "trial_001")]
    write_episodes_table(tmp_path / "dataset", rows)
    return tmp_path / "dataset"


def test_one_config_per_table_each_naming_files_that_exist(dataset):
    configs = {c["config_name"]: c for c in front_matter(dataset / "README.md")["configs"]}
    assert list(configs) == ["episodes", "streams", "frames", "imu", "displacement"]  # the tables this one has
    assert [name for name, c in configs.items() if c.get("default")] == ["episodes"]
    for name, config in configs.items():
        files = sorted(dataset.glob(config["data_files"]))
        assert files, name
        assert all(set(pd.read_parquet(f).columns) >= {"episode_id"} for f in files)
    assert len(pd.read_parquet(dataset / configs["imu"]["data_files"].split("/")[0])) == 100


def test_the_card_says_how_to_read_each_table_and_how_times_are_stored(dataset):
    text = (dataset / "README.md").read_text()
    for needle in ("pd.read_parquet(", "pyarrow.dataset", "DuckDB", "load_dataset(\"dataset\", \"imu\"",
                   "int64", "pd.to_datetime", "### frames", "| `image` |", "**2 episodes**"):
        assert needle in text, needle


def test_a_changed_card_is_found_and_convert_puts_it_back(dataset, episode):
    card = dataset / "README.md"
    good = card.read_text()
    card.write_text(good.replace("imu/*.parquet", "imu/*.csv"))
    assert validate(locate(dataset)) == [
        "README.md: differs from the card of this dataset's tables (changed or corrupt; convert writes it again)"]
    write_episodes_table(dataset, read_episode_rows(dataset))  # what convert and annotate do at the end
    assert card.read_text() == good
    card.unlink()
    assert validate(locate(dataset)) == ["README.md: missing (the dataset card; run convert again)"]


def test_the_card_names_the_content_so_that_caches_key_on_it(dataset):
    """Hugging Face ``datasets`` keys its cache on the card's ``dataset_info`` (tests/formats/test_hugging_face.py)."""
    rows = read_episode_rows(dataset)
    before = front_matter(dataset / "README.md")
    assert [i["config_name"] for i in before["dataset_info"]] == [c["config_name"] for c in before["configs"]]
    assert len({i["description"] for i in before["dataset_info"]}) == len(before["configs"])  # each names its table
    write_episodes_table(dataset, [{**rows[0], "label": "stable"}, rows[1]])  # same files and sizes, one label
    after = front_matter(dataset / "README.md")
    assert after["configs"] == before["configs"]
    assert all(a["description"] != b["description"] for a, b in zip(after["dataset_info"], before["dataset_info"]))
