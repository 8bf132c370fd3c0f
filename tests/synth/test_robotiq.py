"""Tests of the synthetic Robotiq 3-finger session (tactile_data.synth.robotiq)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.highlevel import AnyReader

from synthtools import assert_deterministic, row_at
from tactile_data.ros.typestore import typestore
from tactile_data.synth.robotiq import JOINT_NAMES, PADS, PROTOTYPES, synth_robotiq_session

EPISODES, SEED = 160, 1
DURATION, RATE = 2.5, 20.0
N_SAMPLES = round(DURATION * RATE)
INFORMATIVE_JOINTS = ("finger_1_joint_1", "finger_2_joint_1", "finger_middle_joint_1", "palm_finger_1_joint")


pytestmark = pytest.mark.xdist_group("synth/test_robotiq")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, int]:
    out = tmp_path_factory.mktemp("robotiq")
    counted: list[int] = []
    gt = synth_robotiq_session(out, episodes=EPISODES, seed=SEED, duration_s=DURATION, rate_hz=RATE,
                               progress=counted.append)
    return out, gt, sum(counted)


@pytest.fixture(scope="module")
def tables(session: tuple[Path, dict, int]) -> dict[str, pd.DataFrame]:
    out, gt, _ = session
    return {name: pd.read_csv(out / name / "robotiq.csv") for name in gt["trials"]}


def _closed(truth: dict) -> int:
    """The moment the hand has closed, before the lift."""
    return (truth["closing_end_ns"] + truth["phases"]["lift"][0]) // 2


def _m00(row: pd.Series, pad) -> float:
    return float(sum(row[f"{pad.name}_{r}_{c}"] for r, c in pad.cells))


def moment_features(row: pd.Series) -> list[float]:
    """The paper's 17 features: m00 of every pad, m10/m01 of the fingertips, 4 joint values."""
    features = []
    for pad in PADS:
        values = np.array([row[f"{pad.name}_{r}_{c}"] for r, c in pad.cells])
        rows, cols = np.array(pad.cells).T
        features.append(values.sum())
        if pad.fingertip:
            features += [(rows * values).sum(), (cols * values).sum()]
    return features + [row[f"pos_{j}"] for j in INFORMATIVE_JOINTS]


def _klr(x_train: np.ndarray, y: np.ndarray, x_test: np.ndarray, *, c: float, sigma: float) -> np.ndarray:
    """Kernel logistic regression (Gaussian kernel, σ the variance), Newton's method."""
    def kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.exp(-((a[:, None] - b[None]) ** 2).sum(-1) / (2 * sigma))

    k = kernel(x_train, x_train)
    v = np.zeros(len(y))
    for _ in range(25):
        p = 1 / (1 + np.exp(-(k @ v)))
        gradient = k @ (p - y) + 2 * c * k @ v
        hessian = k @ ((p * (1 - p))[:, None] * k) + 2 * c * k + 1e-8 * np.eye(len(y))
        v -= np.linalg.solve(hessian, gradient)
    return kernel(x_test, x_train) @ v > 0


def test_deterministic(tmp_path: Path) -> None:
    for storage in ("csv", "mcap"):
        assert_deterministic(synth_robotiq_session, tmp_path / storage, (".mcap", "robotiq.csv"), episodes=3,
                             duration_s=2.5, rate_hz=20.0, storage=storage)


def test_pads_json(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    for name in list(gt["trials"])[:5]:
        pads = json.loads((out / name / "pads.json").read_text())["pads"]
        assert len(pads) == 7
        assert sum(p["fingertip"] for p in pads) == 3
        assert all(p["name"].endswith("_distal") == p["fingertip"] for p in pads)
        assert sum(p["name"].endswith("_intermediate") for p in pads) == 3
        assert sum(p["name"] == "palm" for p in pads) == 1
        assert len({p["name"] for p in pads}) == 7
        for pad in pads:
            cells = [tuple(c) for c in pad["cells"]]
            assert 8 <= len(cells) <= 12 and len(set(cells)) == len(cells)
            assert all(0 <= r < pad["rows"] and 0 <= c < pad["cols"] for r, c in cells)
            assert len(cells) < pad["rows"] * pad["cols"], "pad outlines are irregular"


def test_layout(session: tuple[Path, dict, int], tables: dict[str, pd.DataFrame]) -> None:
    out, gt, progressed = session
    assert json.loads((out / "ground_truth.json").read_text()) == gt
    assert gt["source"] == "robotiq" and progressed == EPISODES * N_SAMPLES
    labels = pd.read_csv(out / "labels.csv")
    assert list(labels.columns) == ["trial", "object", "label"]
    assert (labels["object"].value_counts() >= 3).all(), "every object occurs in several trials"
    assert labels["object"].nunique() == 20
    pads = json.loads((out / "trial_000" / "pads.json").read_text())["pads"]
    columns = (["t_ns"] + [f"{p['name']}_{r}_{c}" for p in pads for r, c in p["cells"]]
               + [f"pos_{j}" for j in JOINT_NAMES])
    for _, row in labels.iterrows():
        truth = gt["trials"][row["trial"]]
        meta = json.loads((out / row["trial"] / "trial.json").read_text())
        assert meta["label"] == row["label"] == truth["label"] in {"stable", "unstable"}
        assert meta["object"] == row["object"] == truth["object"]
        assert meta["prototype"] == truth["prototype"] in range(len(PROTOTYPES))
        assert {"operator", "start_time_ns"} <= meta.keys()
        df = tables[row["trial"]]
        assert list(df.columns) == columns
        assert len(df) == N_SAMPLES and (np.diff(df["t_ns"]) > 0).all()
        phases = truth["phases"]
        assert phases["approach"][0] == meta["start_time_ns"]
        assert phases["approach"][1] == phases["grasp"][0] < truth["closing_end_ns"] < phases["grasp"][1]
        assert phases["grasp"][1] == phases["lift"][0] < truth["lift_end_ns"] < phases["lift"][1]
        assert df["pos_palm_finger_1_joint"].std() < 0.01  # the scissor is set before the trial
        assert np.allclose(df["pos_palm_finger_2_joint"], -df["pos_palm_finger_1_joint"], atol=0.02)


def test_mcap_matches_csv(tmp_path: Path) -> None:
    kwargs = dict(episodes=2, seed=4, duration_s=2.5, rate_hz=20.0)
    synth_robotiq_session(tmp_path / "csv", **kwargs)
    gt = synth_robotiq_session(tmp_path / "mcap", storage="mcap", **kwargs)
    for name in gt["trials"]:
        trial = tmp_path / "mcap" / name
        assert (trial / "pads.json").is_file() and (trial / "grasp" / "grasp.mcap").is_file()
        assert not (trial / "robotiq.csv").exists()
        pads = json.loads((trial / "pads.json").read_text())["pads"]
        df = pd.read_csv(tmp_path / "csv" / name / "robotiq.csv")
        with AnyReader([trial / "grasp"], default_typestore=typestore()) as reader:
            found = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
            assert found == {"/joint_states": ("sensor_msgs/msg/JointState", len(df)),
                             "/taxels": ("tactile_msgs/msg/TaxelArray", len(df))}
            i = {"/joint_states": 0, "/taxels": 0}
            for connection, bag_time, raw in reader.messages():
                msg = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                row = df.iloc[i[connection.topic]]
                i[connection.topic] += 1
                assert stamp == bag_time == row["t_ns"]
                if connection.topic == "/joint_states":
                    assert list(msg.name) == list(JOINT_NAMES)
                    assert np.allclose(msg.position, [row[f"pos_{j}"] for j in JOINT_NAMES], atol=1e-4)
                    continue
                assert [p.name for p in msg.pads] == [p["name"] for p in pads]
                for pad, spec in zip(msg.pads, pads):
                    assert (pad.rows, pad.cols) == (spec["rows"], spec["cols"])
                    grid = np.asarray(pad.values).reshape(pad.rows, pad.cols)
                    exists = np.zeros_like(grid, bool)
                    exists[tuple(np.array(spec["cells"]).T)] = True
                    assert np.isnan(grid[~exists]).all() and not np.isnan(grid[exists]).any()
                    csv = [row[f"{spec['name']}_{r}_{c}"] for r, c in spec["cells"]]
                    assert np.allclose(grid[exists], csv, atol=1e-4)
            assert i == {"/joint_states": len(df), "/taxels": len(df)}


def test_label_balance(session: tuple[Path, dict, int]) -> None:
    _, gt, _ = session
    trials = pd.DataFrame(gt["trials"]).T
    counts = trials["label"].value_counts()
    assert counts["stable"] >= 0.3 * EPISODES and counts["unstable"] >= 0.3 * EPISODES
    for prototype, group in trials.groupby("prototype"):
        assert 0.2 <= (group["label"] == "stable").mean() <= 0.8, PROTOTYPES[prototype]
    for truth in gt["trials"].values():
        assert (truth["label"] == "stable") == (truth["grip_params"]["stable_margin"] >= 0)


def test_stability_is_learnable_per_prototype(session: tuple[Path, dict, int],
                                              tables: dict[str, pd.DataFrame]) -> None:
    """Per-prototype KLR on the 17 moment features predicts objects it has not seen."""
    _, gt, _ = session
    rows = [(t["prototype"], t["object"], int(t["label"] == "stable"), moment_features(row_at(tables[n], _closed(t))))
            for n, t in gt["trials"].items()]
    accuracy, majority = [], []
    for prototype in range(len(PROTOTYPES)):
        sub = [r for r in rows if r[0] == prototype]
        objects = np.array([r[1] for r in sub])
        y = np.array([r[2] for r in sub], float)
        x = np.array([r[3] for r in sub], float)
        hits = []
        for held_out in np.unique(objects):
            train = objects != held_out
            mean, sd = x[train].mean(0), x[train].std(0) + 1e-9  # training statistics only
            predicted = _klr((x[train] - mean) / sd, y[train], (x[~train] - mean) / sd, c=0.1, sigma=16.0)
            hits += list(predicted == y[~train].astype(bool))
        accuracy.append(np.mean(hits))
        majority.append(max(y.mean(), 1 - y.mean()))
    assert np.mean(accuracy) >= 0.62 and np.mean(accuracy) >= np.mean(majority) + 0.06, (accuracy, majority)
    assert min(accuracy) >= 0.45, accuracy


def test_smaller_objects_close_the_fingers_further(session: tuple[Path, dict, int],
                                                   tables: dict[str, pd.DataFrame]) -> None:
    _, gt, _ = session
    rows = []
    for name, truth in gt["trials"].items():
        row = row_at(tables[name], _closed(truth))
        flexion = np.mean([row[f"pos_{j}"] for j in INFORMATIVE_JOINTS[:3]])
        rows.append((truth["prototype"], truth["object_params"]["width_mm"], truth["grip_params"]["standoff_mm"],
                     flexion))
    df = pd.DataFrame(rows, columns=["prototype", "width", "standoff", "flexion"])
    for prototype in (1, 2):  # cylinders, spheres: compare the smallest and the largest part
        sub = df[df["prototype"] == prototype]
        small = sub[sub["width"] == sub["width"].min()]
        large = sub[sub["width"] == sub["width"].max()]
        assert small["flexion"].mean() > large["flexion"].mean() + 0.05, PROTOTYPES[prototype]


def test_patches_grow_with_the_force_setting(session: tuple[Path, dict, int],
                                             tables: dict[str, pd.DataFrame]) -> None:
    _, gt, _ = session
    force, pressure = [], []
    for name, truth in gt["trials"].items():
        row = row_at(tables[name], _closed(truth))
        force.append(truth["grip_params"]["force_setting_n"])
        pressure.append(sum(_m00(row, pad) for pad in PADS))
    assert pd.Series(force).rank().corr(pd.Series(pressure).rank()) > 0.6  # Spearman


def test_failing_grasps_lose_contact_during_the_lift(session: tuple[Path, dict, int],
                                                     tables: dict[str, pd.DataFrame]) -> None:
    _, gt, _ = session
    seen = {"stable": 0, "dropped": 0}
    for name, truth in gt["trials"].items():
        df = tables[name]
        closed, end = row_at(df, _closed(truth)), df.iloc[-1]
        cells = [f"{p.name}_{r}_{c}" for p in PADS for r, c in p.cells]
        total = df[cells].sum(axis=1)  # m00 of all pads; averaged over 5 samples against the noise
        i = int(np.searchsorted(df["t_ns"].to_numpy(), _closed(truth)))
        rest = total.iloc[:5].mean()
        contact_closed = total.iloc[max(i - 2, 0):i + 3].mean() - rest
        contact_end = total.iloc[-5:].mean() - rest
        flexion = [f"pos_{j}" for j in JOINT_NAMES[:9]]
        flex_closed, flex_end = closed[flexion].to_numpy(float), end[flexion].to_numpy(float)
        if contact_closed < 30.0:  # a gentle grasp, or one on the unsensed proximal phalanges
            continue
        if truth["dropped"]:
            seen["dropped"] += 1
            assert truth["label"] == "unstable"
            assert contact_end < 0.2 * contact_closed
            assert flex_end.sum() > flex_closed.sum() + 0.1, "the fingers close after the object"
            assert (flex_end > flex_closed - 0.02).all()
        elif truth["label"] == "stable":
            seen["stable"] += 1
            assert truth["slip_mm"] == 0.0
            assert contact_end > 0.7 * contact_closed
    assert seen["stable"] >= 20 and seen["dropped"] >= 20


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="storage"):
        synth_robotiq_session(tmp_path, storage="ros1")
    with pytest.raises(ValueError, match="episodes"):
        synth_robotiq_session(tmp_path, episodes=0)
