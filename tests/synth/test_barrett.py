"""Tests of the synthetic Barrett hand session (tactile_data.synth.barrett)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.highlevel import AnyReader

from synthtools import assert_deterministic, row_at
from tactile_data import assessment
from tactile_data.ros.typestore import typestore
from tactile_data.synth import barrett
from tactile_data.synth.barrett import (
    BARRETT_CHAIN,
    BARRETT_STAGES,
    FINGER_POINTS,
    JOINT_NAMES,
    Block,
    Section,
    cell_subsamples,
    close_finger,
    patch_cells,
    synth_barrett_session,
)

EPISODES, SEED = 40, 0
DURATION, RATE = 3.0, 50.0
N_SAMPLES = round(DURATION * RATE)
FINGERS = ("finger1", "finger2", "finger3")


pytestmark = pytest.mark.xdist_group("synth/test_barrett")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, int]:
    out = tmp_path_factory.mktemp("barrett")
    counted: list[int] = []
    gt = synth_barrett_session(out, episodes=EPISODES, seed=SEED, duration_s=DURATION, rate_hz=RATE, storage="csv",
                               progress=counted.append)
    return out, gt, sum(counted)


def _table(out: Path, name: str) -> pd.DataFrame:
    return pd.read_csv(out / name / "barrett.csv")


def _finger_max(row: pd.Series, finger: str) -> float:
    return float(max(row[f"{finger}_{k}"] for k in range(24)))


def _hold(truth: dict) -> int:
    """A moment with the hand closed, before the lift."""
    return (truth["closing_end_ns"] + truth["phases"]["lift"][0]) // 2


def test_deterministic(tmp_path: Path) -> None:
    for storage in ("csv", "ros1"):
        assert_deterministic(synth_barrett_session, tmp_path / storage, (".bag", ".csv"), episodes=2, duration_s=2.5,
                             rate_hz=40.0, storage=storage)


@pytest.mark.parametrize("storage", ["ros1", "ros2", "mcap"])
def test_bags_read_back(tmp_path: Path, storage: str) -> None:
    gt = synth_barrett_session(tmp_path, episodes=2, seed=3, duration_s=2.5, rate_hz=40.0, storage=storage)
    n = round(2.5 * 40.0)
    for name, truth in gt["trials"].items():
        trial = tmp_path / name
        bag = trial / ("grasp.bag" if storage == "ros1" else "grasp")
        assert bag.is_file() if storage == "ros1" else (bag / "metadata.yaml").is_file()
        if storage == "mcap":
            assert (bag / "grasp.mcap").is_file()
        assert not (trial / "barrett.csv").exists()
        with AnyReader([bag], default_typestore=typestore()) as reader:
            found = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
            assert found == {"/bhand_node/tact_array": ("bhand_controller/msg/TactileArray", n),
                             "/joint_states": ("sensor_msgs/msg/JointState", n)}
            stamps: dict[str, list[int]] = {"/bhand_node/tact_array": [], "/joint_states": []}
            strain_max = np.zeros(3)
            for connection, bag_time, raw in reader.messages():
                msg = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                assert 0 <= bag_time - stamp < 5_000_000  # recorded shortly after the stamp
                stamps[connection.topic].append(stamp)
                if connection.topic == "/joint_states":
                    assert list(msg.name) == list(JOINT_NAMES)
                    assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 8
                    effort = np.asarray(msg.effort)
                    assert np.all(effort[[0, 2, 3, 5, 7]] == 0.0)  # strain only on bh_j<i>2_joint
                    strain_max = np.maximum(strain_max, effort[[1, 4, 6]])
                else:
                    for cells in (msg.finger1, msg.finger2, msg.finger3, msg.palm):
                        assert len(cells) == 24 and np.all(np.asarray(cells) >= 0)
            assert np.all(strain_max > 0.1), "every finger's strain gauge sees the grasp"
            for t in stamps.values():
                t = np.asarray(t)
                assert (np.diff(t) > 0).all()
                assert truth["start_time_ns"] <= t[0] and t[-1] <= truth["end_time_ns"]


def test_layout(session: tuple[Path, dict, int]) -> None:
    out, gt, progressed = session
    assert json.loads((out / "ground_truth.json").read_text()) == gt
    assert gt["source"] == "barrett" and gt["seed"] == SEED
    assert progressed == EPISODES * N_SAMPLES
    labels = pd.read_csv(out / "labels.csv", keep_default_na=False)
    assert list(labels.columns) == ["trial", "object", "label"]
    assert (labels["object"].value_counts() >= 2).all(), "every object occurs in several trials"
    labelled = 0
    for _, row in labels.iterrows():
        truth = gt["trials"][row["trial"]]
        meta = json.loads((out / row["trial"] / "trial.json").read_text())
        assert meta["object"] == row["object"] == truth["object"]
        assert {"operator", "start_time_ns", "grasp"} <= meta.keys()
        assert meta["grasp"]["angle_deg"] % 10 == 0 and 0 <= meta["grasp"]["angle_deg"] < 180
        assert 0 < meta["grasp"]["x"] < 640 and 0 < meta["grasp"]["y"] < 480
        if truth["label_in_trial_json"]:
            assert meta["label"] == row["label"] == truth["label"]
            labelled += 1
        else:
            assert "label" not in meta and row["label"] == ""
        df = _table(out, row["trial"])
        expected = (["t_ns"] + [f"{p}_{k}" for p in (*FINGERS, "palm") for k in range(24)]
                    + [f"strain_{k}" for k in range(3)] + [f"pos_{j}" for j in JOINT_NAMES])
        assert list(df.columns) == expected
        assert len(df) == N_SAMPLES and (np.diff(df["t_ns"]) > 0).all()
        phases = truth["phases"]
        assert phases["approach"][0] == meta["start_time_ns"] == truth["start_time_ns"]
        assert phases["approach"][1] == phases["grasp"][0] < truth["closing_end_ns"] < phases["grasp"][1]
        assert phases["grasp"][1] == phases["lift"][0] < truth["lift_end_ns"] < truth["swing_ns"][0]
        assert truth["swing_ns"][1] <= phases["lift"][1] == truth["end_time_ns"]
    assert 0.3 * EPISODES < labelled < 0.7 * EPISODES, "about half the trials carry their label"


def test_label_balance(session: tuple[Path, dict, int]) -> None:
    _, gt, _ = session
    labels = [t["label"] for t in gt["trials"].values()]
    assert labels.count("stable") >= 12 and labels.count("unstable") >= 12
    for truth in gt["trials"].values():  # the label is the friction rule's outcome
        assert (truth["label"] == "stable") == (truth["grip_params"]["stable_margin"] >= 0)


def test_q_assessment_separates_the_labels(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    unlabelled = {n: t for n, t in gt["trials"].items() if not t["label_in_trial_json"]}
    assert len(unlabelled) >= 10
    agree = [(t["q_final"] > 0.6) == (t["label"] == "stable") for t in unlabelled.values()]
    assert np.mean(agree) >= 0.85
    everyone = [t["q_agrees"] for t in gt["trials"].values()]
    assert np.mean(everyone) >= 0.85
    for name, truth in list(gt["trials"].items())[:6]:  # q of the ground truth is the one of the data
        last = _table(out, name).iloc[-1]
        q = assessment.grasp_quality(np.array([_finger_max(last, f) for f in FINGERS]),
                                     np.array([last[f"strain_{k}"] for k in range(3)]))
        assert q == pytest.approx(truth["q_final"], abs=2e-3)
        assert truth["q_closed"] > 0.6, "a closed grasp presses on every fingertip"


def test_q_is_the_assessment_of_tactile_data_with_its_defaults(session: tuple[Path, dict, int]) -> None:
    _, gt, _ = session
    assert barrett.grasp_quality is assessment.grasp_quality, "one implementation of q: tactile_data.assessment"
    assert gt["parameters"]["assessment"] == assessment.AssessmentParams().used(3)
    for truth in gt["trials"].values():
        assert truth["q_label"] == barrett.q_label(truth["q_closed"], truth["q_final"])
        assert truth["q_agrees"] == (truth["q_label"] == truth["label"])


def test_q_clips_negative_readings_as_the_assessment_does() -> None:
    # An offset strain gauge can read below 0: no load, not ln(1 + s) of a negative s.
    def block(strain: list[float]) -> Block:
        taxels = np.zeros((1, 4, 24), np.float32)
        taxels[0, :3, 5] = [3.0, 2.5, 4.0]
        return Block(np.zeros(1, np.int64), np.zeros(1, np.int64), taxels, np.array([strain]), np.zeros((1, 8)),
                     np.zeros((1, 8)), np.zeros((1, 8)))

    q = barrett.assess(block([-0.2, 0.4, 0.6]), 0)
    assert q == barrett.assess(block([0.0, 0.4, 0.6]), 0)
    assert q == assessment.grasp_quality([3.0, 2.5, 4.0], [-0.2, 0.4, 0.6])


def test_contact_patch_grows_with_force() -> None:
    centre = np.array([[20.0, 9.0]])
    fine = cell_subsamples(np.array([(r, c) for r in range(60) for c in range(40)]), (1.0, 1.0))  # 1 mm cells
    area, peak, total = [], [], []
    for force in (1.0, 8.0):
        axes = np.array([[3.0, 4.0]]) * force ** (1 / 3)  # Hertz: radius ∝ F^(1/3)
        cells = patch_cells(FINGER_POINTS, centre, axes, 0.3, np.array([force]))[0]
        area.append(int((cells > 1e-3).sum()))
        peak.append(patch_cells(centre[None], centre, axes, 0.3, np.array([force]))[0, 0])
        total.append(patch_cells(fine, centre, axes, 0.3, np.array([force]))[0].sum())
    assert area[1] > area[0]
    assert peak[1] / peak[0] == pytest.approx(2.0)  # peak pressure ∝ F^(1/3)
    assert total == pytest.approx([1.0, 8.0], rel=0.02)  # the patch carries the force


def test_patches_in_the_data_grow_with_grip(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    force, active = [], []
    for name, truth in gt["trials"].items():
        row = row_at(_table(out, name), _hold(truth))
        force.append(truth["grip_params"]["finger_force_n"][2])
        active.append(sum(row[f"finger3_{k}"] > 0.3 for k in range(24)))
    assert pd.Series(force).rank().corr(pd.Series(active).rank()) > 0.5  # Spearman


def test_smaller_objects_close_the_fingers_further(session: tuple[Path, dict, int]) -> None:
    for radius_hi, radius_lo in ((50.0, 33.0), (33.0, 20.0)):
        closures = [close_finger(BARRETT_CHAIN, (0.0, 0.0), BARRETT_STAGES, Section((-75.0, 10.0 + r), (0, 0), r))
                    for r in (radius_hi, radius_lo)]
        assert closures[0].final[0] < closures[1].final[0]
        assert all(c.contacts for c in closures)
    out, gt, _ = session
    rows = []
    for name, truth in gt["trials"].items():
        row = row_at(_table(out, name), _hold(truth))
        obj = truth["object_params"]
        flexion = np.mean([row[f"pos_bh_j{i}2_joint"] for i in (1, 2, 3)])
        rows.append((obj["shape"], obj["width_mm"], flexion))
    df = pd.DataFrame(rows, columns=["shape", "width", "flexion"])
    for shape in ("sphere", "cylinder"):
        by_size = df[df["shape"] == shape].groupby("width")["flexion"].mean()
        if len(by_size) >= 2:
            assert by_size.iloc[0] > by_size.iloc[-1], shape


def test_failing_grasps_lose_contact_during_the_lift(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    seen = {"stable": 0, "dropped": 0}
    for name, truth in gt["trials"].items():
        df = _table(out, name)
        hold, end = row_at(df, _hold(truth)), df.iloc[-1]
        tax_hold = np.array([_finger_max(hold, f) for f in FINGERS])
        tax_end = np.array([_finger_max(end, f) for f in FINGERS])
        strain_hold = np.array([hold[f"strain_{k}"] for k in range(3)])
        strain_end = np.array([end[f"strain_{k}"] for k in range(3)])
        flex_hold = np.array([hold[f"pos_bh_j{i}2_joint"] for i in (1, 2, 3)])
        flex_end = np.array([end[f"pos_bh_j{i}2_joint"] for i in (1, 2, 3)])
        if truth["dropped"]:
            seen["dropped"] += 1
            assert truth["label"] == "unstable" and truth["slip_mm"] > 5.0
            assert tax_end.max() < 0.5 < tax_hold.min()
            assert strain_end.max() < 0.1 < strain_hold.min()
            assert (flex_end > flex_hold + 0.2).all(), "the fingers close after the object"
        elif truth["label"] == "stable":
            seen["stable"] += 1
            assert truth["slip_mm"] == 0.0
            assert (tax_end > 0.7 * tax_hold).all() and (strain_end > 0.8 * strain_hold).all()
            assert np.abs(flex_end - flex_hold).max() < 0.02
    assert seen["stable"] >= 10 and seen["dropped"] >= 10


def test_approach_has_no_contact(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    for name, truth in list(gt["trials"].items())[:8]:
        df = _table(out, name)
        before = df[df["t_ns"] < truth["phases"]["grasp"][0]]
        assert len(before) > 5
        cells = before[[f"{f}_{k}" for f in (*FINGERS, "palm") for k in range(24)]].to_numpy()
        assert cells.max() < 0.3  # offsets and noise only
        flex = before[[f"pos_bh_j{i}2_joint" for i in (1, 2, 3)]].to_numpy()
        assert np.abs(flex).max() < 0.01


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="storage"):
        synth_barrett_session(tmp_path, storage="bag")
    with pytest.raises(ValueError, match="episodes"):
        synth_barrett_session(tmp_path, episodes=0)
    with pytest.raises(ValueError, match="duration"):
        synth_barrett_session(tmp_path, duration_s=0.5)


def test_rerun_replaces_the_outputs(tmp_path: Path) -> None:
    synth_barrett_session(tmp_path, episodes=1, duration_s=2.5, rate_hz=20.0, storage="csv")
    synth_barrett_session(tmp_path, episodes=1, duration_s=2.5, rate_hz=20.0, storage="ros1")
    assert sorted(p.name for p in (tmp_path / "trial_000").iterdir()) == ["grasp.bag", "trial.json"]
