"""Robotiq 3-finger trials: pads.json, bags and robotiq.csv, the NaN layout of missing cells, joints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tactile_data as td
from bagtools import T0, joint_state, stamp, write_bag
from tactile_data.convert import convert
from tactile_data.converters import detect_source
from tactile_data.converters.robotiq import ROBOTIQ, Pad, read_pads
from tactile_data.converters.trial import Trial
from tactile_data.errors import TrialError
from tactile_data.phases import segment_phases
from tactile_data.ros.typestore import typestore

RATE_HZ = 50.0
JOINTS = ["finger_1_joint_1", "finger_2_joint_1", "finger_middle_joint_1", "palm_finger_1_joint"]
DISTAL = [[r, c] for r in range(3) for c in range(4) if (r, c) not in ((0, 0), (0, 3))]  # 10 cells
PADS = [
    *({"name": f"f{k}_distal", "rows": 3, "cols": 4, "cells": DISTAL, "fingertip": True} for k in (1, 2, 3)),
    *({"name": f"f{k}_proximal", "rows": 3, "cols": 3, "cells": [[r, c] for r in range(3) for c in range(3)]}
      for k in (1, 2, 3)),
    {"name": "palm", "rows": 4, "cols": 3, "cells": [[r, c] for r in range(4) for c in range(3)][:11],
     "fingertip": False},
]


def grids(n: int = 120) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Times, each pad's grid [n, rows * cols] (NaN off the cells) and joint positions [n, 4]."""
    t = T0 + (np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)
    s = np.arange(n) / RATE_HZ
    closure = np.clip((s - 1.0) / 0.6, 0, 1)
    load = np.clip((s - 1.3) / 0.3, 0, 1)
    values = []
    for k, pad in enumerate(PADS):
        grid = np.full((n, pad["rows"] * pad["cols"]), np.nan, np.float32)
        for m, (r, c) in enumerate(pad["cells"]):
            grid[:, r * pad["cols"] + c] = load * (1 + k + 0.1 * m)
        values.append(grid)
    position = np.stack([closure, closure * 0.9, closure * 1.1, np.full(n, 0.2)], axis=1)
    return t, values, position


def write_pads(trial: Path, pads: object = None) -> None:
    trial.mkdir(parents=True, exist_ok=True)
    (trial / "pads.json").write_text(json.dumps({"pads": PADS} if pads is None else pads))


def bag_trial(root: Path, kind: str = "ros1", name: str = "trial_000", values: list[np.ndarray] | None = None) -> Path:
    trial = root / name
    write_pads(trial)
    t, default, position = grids()
    values = default if values is None else values
    types = typestore().types
    records = []
    for i, ti in enumerate(t):
        pads = [types["tactile_msgs/msg/TaxelPad"](name=p["name"], rows=p["rows"], cols=p["cols"], values=v[i])
                for p, v in zip(PADS, values)]
        records.append(("/taxels", "tactile_msgs/msg/TaxelArray", int(ti),
                        types["tactile_msgs/msg/TaxelArray"](header=stamp(int(ti)), pads=pads)))
        records.append(("/joint_states", "sensor_msgs/msg/JointState", int(ti),
                        joint_state(int(ti), JOINTS, position[i])))
    write_bag(trial / {"ros1": "grasp.bag", "bare-mcap": "grasp.mcap"}.get(kind, "grasp"), kind, records)
    return trial


def csv_trial(root: Path, name: str = "trial_000") -> Path:
    trial = root / name
    write_pads(trial)
    t, values, position = grids()
    columns: dict[str, np.ndarray] = {"t_ns": t}
    for pad, grid in zip(PADS, values):
        columns |= {f"{pad['name']}_{r}_{c}": grid[:, r * pad["cols"] + c] for r, c in pad["cells"]}
    columns |= {f"pos_{j}": position[:, k] for k, j in enumerate(JOINTS)}
    pd.DataFrame(columns).to_csv(trial / "robotiq.csv", index=False)
    return trial


def failure(summary, out: Path) -> str:
    assert [r.status for r in summary.results] == ["failed"]
    assert not (out / "episodes" / "trial_000.mcap").exists()
    return summary.results[0].error


def test_bags_and_csv_give_the_same_episode_with_nan_off_the_cells(tmp_path):
    trials = {kind: bag_trial(tmp_path / kind, kind) for kind in ("ros1", "mcap")}
    trials["csv"] = csv_trial(tmp_path / "csv")
    for trial in trials.values():
        (trial / "trial.json").write_text(json.dumps({"object": "cube", "prototype": 2, "label": "stable"}))
    t, values, position = grids()
    episodes = {}
    for kind, trial in trials.items():
        summary = convert(trial, tmp_path / f"out-{kind}")
        assert summary.count("converted") == 1, summary.results[0].error
        episodes[kind] = td.read_episode(tmp_path / f"out-{kind}" / "episodes" / "trial_000.mcap")
    reference = td.open_dataset(tmp_path / "out-ros1" / "dataset").episode("trial_000")
    taxels = reference.stream("taxels")
    assert taxels["pad"].tolist()[:7] == [p["name"] for p in PADS]
    assert taxels["rows"].tolist()[:7] == [3, 3, 3, 3, 3, 3, 4] and taxels["cols"].tolist()[:7] == [4, 4, 4, 3, 3, 3, 3]
    distal = np.stack(taxels["values"][0::7])
    np.testing.assert_array_equal(distal, values[0])
    assert np.isnan(distal[:, [0, 3]]).all() and not np.isnan(distal[:, 1]).any()  # cells [0,0], [0,3] do not exist
    assert np.isnan(np.stack(taxels["values"][6::7])[:, 11]).all()  # the palm's 12th cell does not exist
    joints = reference.stream("joints")
    np.testing.assert_array_equal(joints[joints["joint"] == "finger_2_joint_1"]["position"], position[:, 1])
    assert reference.meta["pads"] == [{**p, "fingertip": p.get("fingertip", False)} for p in PADS]
    assert ((reference.source, reference.label, reference.prototype, reference.object)
            == ("robotiq", "stable", 2, "cube"))
    assert reference.phases_method == "auto"
    assert abs(reference.phases["grasp"][0] - (T0 + 1_000_000_000)) < 100_000_000  # closing onset from the joints
    for kind, episode in episodes.items():
        # MCAP gives rows and cols back as int64, Parquet as int16
        pd.testing.assert_frame_equal(episode.stream("taxels"), taxels, obj=kind, check_dtype=False)
        pd.testing.assert_frame_equal(episode.stream("joints"), joints, obj=kind, check_dtype=False)
        assert episode.phases == reference.phases and episode.meta == reference.meta


def test_phase_signals_of_the_episode_give_the_converted_phases(tmp_path):
    convert(bag_trial(tmp_path), tmp_path / "out")
    episode = td.read_episode(tmp_path / "out" / "episodes" / "trial_000.mcap")
    assert episode.phases and segment_phases(ROBOTIQ.phase_signals(episode))[0] == episode.phases


def test_label_is_none_without_one_given(tmp_path):
    trial = bag_trial(tmp_path)
    convert(trial, tmp_path / "out")
    episode = td.open_dataset(tmp_path / "out" / "dataset").episode("trial_000")
    assert episode.label is None and "q_final" not in episode.meta


def test_detect(tmp_path):
    assert detect_source(bag_trial(tmp_path, name="bag")) == "robotiq"
    assert detect_source(csv_trial(tmp_path, name="csv")) == "robotiq"
    write_pads(tmp_path / "pads_only")
    assert detect_source(tmp_path / "pads_only") is None
    (tmp_path / "pads_only" / "broken.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(TrialError, match=r"^pads_only/broken.bag: cannot read the bag \(not a readable ROS1 bag: "):
        ROBOTIQ.detect(tmp_path / "pads_only")


def test_detect_says_what_a_bag_lacks(tmp_path):
    trial = bag_trial(tmp_path, name="trial_004")
    (trial / "pads.json").unlink()
    with pytest.raises(TrialError) as error:
        detect_source(trial)
    assert str(error.value) == ("trial_004/grasp.bag: topic /taxels is tactile_msgs/msg/TaxelArray, a robotiq bag, "
                                "which needs pads.json beside it")
    write_pads(trial)
    (trial / "grasp.bag").unlink()
    text = typestore().types["std_msgs/msg/String"](data="hello")
    write_bag(trial / "grasp.bag", "ros1", [("/taxels", "std_msgs/msg/String", T0, text)])
    with pytest.raises(TrialError) as error:
        ROBOTIQ.detect(trial)
    assert str(error.value) == ("trial_004/grasp.bag: topic /taxels is std_msgs/msg/String, robotiq expects "
                                "tactile_msgs/msg/TaxelArray")


def test_detection_scores_pads_json_and_only_robotiq_reads_it(tmp_path):
    from tactile_data.converters.barrett import BARRETT

    trial = bag_trial(tmp_path)
    assert ROBOTIQ.detect(trial) == 2  # pads.json and a TaxelArray bag: two marks
    csv = csv_trial(tmp_path, name="csv")
    assert ROBOTIQ.detect(csv) == 2 and BARRETT.detect(csv) == 0
    (csv / "pads.json").unlink()
    with pytest.raises(TrialError, match=r"^csv/robotiq.csv: a robotiq table, which needs pads.json beside it$"):
        detect_source(csv)
    several = bag_trial(tmp_path, name="several")
    (several / "other.bag").write_bytes((several / "grasp.bag").read_bytes())
    assert (ROBOTIQ.detect(several), BARRETT.detect(several)) == (2, 1)  # claimed, so that converting names them
    assert detect_source(several) == "robotiq"
    (several / "pads.json").unlink()
    assert detect_source(several) == "barrett"


# --- pads.json ------------------------------------------------------------------------------------

def pads_error(tmp_path: Path, pads: object) -> str:
    trial = tmp_path / "trial_004"
    write_pads(trial, pads)
    with pytest.raises(TrialError) as error:
        read_pads(Trial(trial))
    return str(error.value)


def test_pads_json_is_read_and_any_cell_count_is_fine(tmp_path):
    small = {"pads": [{"name": "tip", "rows": 2, "cols": 2, "cells": [[0, 0], [1, 1]], "fingertip": True}]}
    write_pads(tmp_path / "t", small)
    assert read_pads(Trial(tmp_path / "t")) == [Pad("tip", 2, 2, ((0, 0), (1, 1)), True)]


def test_pads_json_errors(tmp_path):
    one = {"name": "f1_distal", "rows": 3, "cols": 4, "cells": [[0, 1], [2, 3]]}
    assert pads_error(tmp_path, {"pads": [{**one, "cells": [[0, 1], [3, 0]]}]}) == (
        "trial_004/pads.json: pad f1_distal: cell [3, 0] is outside its 3x4 grid")
    assert pads_error(tmp_path, {"pads": [{**one, "cells": [[0, 1], [0, 1]]}]}) == (
        "trial_004/pads.json: pad f1_distal: cell [0, 1] is listed twice")
    assert pads_error(tmp_path, {"pads": [one, one]}) == "trial_004/pads.json: pad name f1_distal is used twice"
    assert pads_error(tmp_path, {"pads": [{**one, "rows": 0}]}).startswith(
        "trial_004/pads.json: pad f1_distal: rows and cols must be positive integers")
    assert pads_error(tmp_path, {"pads": [{**one, "cells": [[0, "1"]]}]}) == (
        "trial_004/pads.json: pad f1_distal: cell [0, '1'] is not [row, col]")
    assert pads_error(tmp_path, {"pads": []}) == 'trial_004/pads.json: must hold {"pads": [...]} with at least one pad'
    assert pads_error(tmp_path, {"pads": [{"rows": 1}]}) == "trial_004/pads.json: pad 0 needs a name"
    (tmp_path / "trial_004" / "pads.json").write_text("{")
    with pytest.raises(TrialError, match=r"^trial_004/pads.json: not valid JSON"):
        read_pads(Trial(tmp_path / "trial_004"))


def test_bad_pads_json_fails_the_trial(tmp_path):
    trial = csv_trial(tmp_path)
    write_pads(trial, {"pads": [{**PADS[0], "cells": [[5, 5]]}]})
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/pads.json: pad f1_distal: cell [5, 5] is outside its 3x4 grid")


# --- CSV and bag cells against pads.json ------------------------------------------------------------

def test_csv_column_for_a_cell_that_does_not_exist(tmp_path):
    trial = csv_trial(tmp_path)
    df = pd.read_csv(trial / "robotiq.csv")
    df.assign(f1_distal_0_0=1.0).to_csv(trial / "robotiq.csv", index=False)
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/robotiq.csv: columns that are no cell of pads.json (nor t_ns or pos_<joint>): f1_distal_0_0")


def test_csv_missing_column_for_a_cell(tmp_path):
    trial = csv_trial(tmp_path)
    pd.read_csv(trial / "robotiq.csv").drop(columns=["palm_2_1"]).to_csv(trial / "robotiq.csv", index=False)
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/robotiq.csv: missing columns palm_2_1 (cells that pads.json lists)")


def test_bag_values_off_the_cells_and_nan_on_them_are_errors(tmp_path):
    _, values, _ = grids()
    values[0][[3, 4], 0] = 1.0  # cell [0, 0] of f1_distal does not exist
    trial = bag_trial(tmp_path / "a", values=values)
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/grasp.bag: f1_distal has 2 values at cells that pads.json does not list in 2 of 120 messages")
    _, values, _ = grids()
    values[4][7, :2] = np.nan
    trial = bag_trial(tmp_path / "b", values=values)
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/grasp.bag: f2_proximal has 2 NaN values at its cells in 1 of 120 messages")


def test_bag_pads_that_differ_from_pads_json(tmp_path):
    trial = bag_trial(tmp_path)
    write_pads(trial, {"pads": [*PADS[:6], {**PADS[6], "name": "palm_pad"}]})
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out").startswith(
        "trial_000/grasp.bag: 120 of 120 messages hold the pads f1_distal, f2_distal, f3_distal, f1_proximal, "
        "f2_proximal, f3_proximal, palm; pads.json lists")
    write_pads(trial, {"pads": [*PADS[:6], {**PADS[6], "rows": 3, "cols": 4, "cells": DISTAL}]})
    assert failure(convert(trial, tmp_path / "out"), tmp_path / "out") == (
        "trial_000/grasp.bag: pad palm is 4x3 with 12 values in 120 of 120 messages; pads.json says 3x4")


def test_pads_in_another_order_than_pads_json_are_matched_by_name(tmp_path):
    trial = bag_trial(tmp_path)
    write_pads(trial, {"pads": PADS[::-1]})
    convert(trial, tmp_path / "out")
    taxels = td.open_dataset(tmp_path / "out" / "dataset").episode("trial_000").stream("taxels")
    assert taxels["pad"].tolist()[:7] == [p["name"] for p in PADS[::-1]]
    np.testing.assert_array_equal(np.stack(taxels["values"][6::7]), grids()[1][0])
