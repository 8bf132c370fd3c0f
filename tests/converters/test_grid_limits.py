"""Hostile numbers in hand and tabular inputs: grids larger than a pad may have are refused before
anything is allocated (checked in a real process under an address-space limit), and non-finite
sensor values are reported by convert as losses, never stored."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_barrett_source import bag_trial as barrett_bag
from test_barrett_source import csv_trial as barrett_csv
from test_barrett_source import grasp
from test_robotiq_source import bag_trial as robotiq_bag
from test_robotiq_source import csv_trial as robotiq_csv
from test_robotiq_source import grids

import tactile_data as td
from conftest import lines
from tactile_data.convert import convert
from tactile_data.converters.taxel_csv import TableError, read_table
from tactile_data.converters.trial import ConvertOptions
from tactile_data.features import MAX_PAD_CELLS

CLI = [sys.executable, "-m", "tactile_data.cli"]


def within_a_gigabyte() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))


def test_a_pads_json_grid_larger_than_a_pad_may_have_is_refused_before_it_is_allocated(tmp_path):
    """1500 x 1500 cells over 120 samples would be 1 GB per pad: refused with one line."""
    trial = robotiq_csv(tmp_path / "session")
    pads = json.loads((trial / "pads.json").read_text())
    pads["pads"][0]["rows"] = pads["pads"][0]["cols"] = 1500
    (trial / "pads.json").write_text(json.dumps(pads))
    done = subprocess.run([*CLI, "convert", str(trial), str(tmp_path / "out"), "--quiet"], capture_output=True,
                          text=True, timeout=120, preexec_fn=within_a_gigabyte)
    assert done.returncode == 1, done.stderr
    assert (f"error: trial_000/pads.json: pad f1_distal declares a 1500x1500 grid (2,250,000 cells), more than "
            f"the {MAX_PAD_CELLS:,} cells a pad may have") in done.stderr.splitlines()


def test_a_tabular_pad_of_more_columns_than_a_pad_may_have_is_refused(tmp_path):
    path = tmp_path / "wide.csv"
    pd.DataFrame([range(MAX_PAD_CELLS + 1)], columns=[f"t{i}" for i in range(1, MAX_PAD_CELLS + 2)]).to_csv(
        path, index=False)
    with pytest.raises(TableError, match=rf"^wide.csv: pad t: {MAX_PAD_CELLS + 1:,} columns t1, t2, \.\.\., more "
                                         rf"than the {MAX_PAD_CELLS:,} cells a pad may have$"):
        read_table(path, ConvertOptions(pads={"t": "t"}))


def converted(trial: Path, out: Path) -> td.Episode:
    summary = convert(trial, out)
    assert summary.count("converted") == 1, summary.results[0].error
    return td.open_dataset(out / "dataset").episode("trial_000"), lines(summary.results[0].report)


def finite(episode: td.Episode) -> bool:
    values = np.concatenate(episode.stream("taxels")["values"].to_list())
    joints = episode.stream("joints")[["position", "effort"]].to_numpy(float)
    return not np.isinf(values).any() and not np.isinf(joints).any()


@pytest.mark.parametrize("column", ["finger2_5", "strain_1", "pos_bh_j12_joint"])
def test_infinite_values_in_barrett_csv_are_dropped_as_a_loss(tmp_path, column):
    trial = barrett_csv(tmp_path, grasp(30))
    df = pd.read_csv(trial / "barrett.csv")
    df[column] = df[column].astype(object)
    df.loc[[4, 9], column] = ["inf", "-1e999"]
    df.to_csv(trial / "barrett.csv", index=False)
    episode, report = converted(trial, tmp_path / "out")
    assert (f"barrett.csv: 2 of 30 samples hold values that are not finite (the first at line 6, column {column}: "
            "inf); dropped (loss)") in report
    assert episode.stream("taxels")["t_ns"].nunique() == 28 and finite(episode)


def test_infinite_values_in_robotiq_csv_are_dropped_as_a_loss(tmp_path):
    trial = robotiq_csv(tmp_path)
    df = pd.read_csv(trial / "robotiq.csv")
    df.loc[7, "f2_distal_1_1"] = np.inf
    df.to_csv(trial / "robotiq.csv", index=False)
    episode, report = converted(trial, tmp_path / "out")
    assert ("robotiq.csv: 1 of 120 samples hold values that are not finite (the first at line 9, column "
            "f2_distal_1_1: inf); dropped (loss)") in report
    assert episode.stream("taxels")["t_ns"].nunique() == 119 and finite(episode)


def test_infinite_taxels_and_strains_in_a_barrett_bag_are_dropped_as_a_loss(tmp_path):
    samples = grasp(50)
    samples.fingers[[5, 7], 2, 3] = np.inf
    samples.strain[11, 0] = -np.inf
    episode, report = converted(barrett_bag(tmp_path, "ros1", samples), tmp_path / "out")
    taxels = [line for line in report if line.startswith("grasp.bag: /bhand_node/tact_array: 2 of 50 samples")]
    assert taxels == [f"grasp.bag: /bhand_node/tact_array: 2 of 50 samples hold values that are not finite (the "
                      f"first at t_ns {samples.t_ns[5]}, pad finger3 cell 3: inf); dropped (loss)"]
    assert any(line.startswith("grasp.bag: /joint_states: 1 of ") and "bh_j12_joint effort: -inf); dropped" in line
               for line in report), report
    assert episode.stream("taxels")["t_ns"].nunique() == 48 and finite(episode)


def test_infinite_taxels_in_a_robotiq_bag_are_dropped_as_a_loss(tmp_path):
    _, values, _ = grids()
    values[0][3, 1] = np.inf
    episode, report = converted(robotiq_bag(tmp_path, values=values), tmp_path / "out")
    assert any(line.startswith("grasp.bag: /taxels: 1 of 120 samples hold values that are not finite")
               and line.endswith("pad f1_distal cell 1: inf); dropped (loss)") for line in report), report
    assert episode.stream("taxels")["t_ns"].nunique() == 119 and finite(episode)


def test_an_infinite_tabular_cell_is_stored_as_nan_with_a_loss_note(tmp_path):
    path = tmp_path / "grasps.csv"
    pd.DataFrame([["1", "inf", "3"], ["4", "5", "6"]], columns=["a1", "a2", "a3"]).to_csv(path, index=False)
    (first, second), _ = read_table(path, ConvertOptions(pads={"a": "a"}))
    assert lines(first.report) == ["grasps.csv: row 0: 1 taxel values are not finite (first: column a2: 'inf'); "
                                   "stored as NaN, no value (loss)"]
    np.testing.assert_array_equal(first.stream("taxels")["values"][0], [1, np.nan, 3])
    assert second.report == []
