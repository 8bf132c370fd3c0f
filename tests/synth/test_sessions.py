"""The one session writer of every synthesiser (tactile_data.synth.sessions)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from tactile_data.synth import SYNTHESISERS
from tactile_data.synth.sessions import check_arguments, clear_outputs, write_session

SMALL = {"exo": {"width": 32, "height": 18, "duration_s": 1.5}, "barrett": {"duration_s": 2.0, "rate_hz": 20.0},
         "robotiq": {"duration_s": 2.0, "rate_hz": 20.0}}


@dataclass
class Plan:
    name: str
    labelled: bool


def test_write_session_writes_trials_labels_and_ground_truth(tmp_path: Path) -> None:
    def trial(trial_dir: Path, plan: Plan) -> tuple[dict[str, Any], dict[str, Any]]:
        (trial_dir / "data.csv").write_text("t_ns\n1\n")
        meta = {"object": "cup", **({"label": "stable"} if plan.labelled else {})}
        return {"object": "cup", "label": "stable", "label_in_trial_json": plan.labelled}, meta

    gt = write_session(tmp_path / "out", source="fake", seed=3, parameters={"episodes": 2, "physics": {"g": 9.8}},
                       plans=[Plan("trial_000", True), Plan("trial_001", False)], trial=trial)
    out = tmp_path / "out"
    assert json.loads((out / "ground_truth.json").read_text()) == gt
    assert list(gt) == ["source", "seed", "parameters", "trials"] and gt["parameters"]["physics"] == {"g": 9.8}
    assert (out / "labels.csv").read_text() == "trial,object,label\ntrial_000,cup,stable\ntrial_001,cup,\n"
    assert json.loads((out / "trial_001" / "trial.json").read_text()) == {"object": "cup"}
    assert (out / "trial_000" / "data.csv").is_file()


@pytest.mark.parametrize("source", sorted(SYNTHESISERS))
def test_every_source_writes_the_same_session_layout(tmp_path: Path, source: str) -> None:
    gt = SYNTHESISERS[source](tmp_path, episodes=2, seed=5, **SMALL[source])
    assert list(gt) == ["source", "seed", "parameters", "trials"] and gt["source"] == source
    assert json.loads((tmp_path / "ground_truth.json").read_text()) == gt
    assert {"episodes": 2, "seed": 5}.items() <= gt["parameters"].items()
    labels = pd.read_csv(tmp_path / "labels.csv", keep_default_na=False)
    assert list(labels.columns) == ["trial", "object", "label"]
    assert list(labels["trial"]) == list(gt["trials"]) == sorted(p.name for p in tmp_path.glob("trial_*"))
    for _, row in labels.iterrows():
        truth = gt["trials"][row["trial"]]
        meta = json.loads((tmp_path / row["trial"] / "trial.json").read_text())
        assert meta["object"] == row["object"] == truth["object"]
        assert meta.get("label", "") == row["label"] in {truth["label"], ""}
        assert meta["start_time_ns"] == truth["start_time_ns"] == truth["phases"]["approach"][0]


def test_arguments_every_synthesiser_checks(tmp_path: Path) -> None:
    check_arguments(episodes=1, storage="csv", storages=("csv",))
    with pytest.raises(ValueError, match="storage must be one of csv, mcap, not 'bag'"):
        check_arguments(episodes=1, storage="bag", storages=("csv", "mcap"))
    for source in SYNTHESISERS:
        with pytest.raises(ValueError, match="episodes must be at least 1, not 0"):
            SYNTHESISERS[source](tmp_path, episodes=0)


def test_clear_outputs_removes_files_and_folders(tmp_path: Path) -> None:
    (tmp_path / "grasp").mkdir()
    (tmp_path / "grasp" / "grasp.mcap").write_bytes(b"")
    (tmp_path / "barrett.csv").write_text("")
    (tmp_path / "trial.json").write_text("{}")
    clear_outputs(tmp_path, ["grasp", "barrett.csv", "grasp.bag"])
    assert [p.name for p in tmp_path.iterdir()] == ["trial.json"]
