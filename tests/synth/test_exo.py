"""Tests of the synthetic exoskeleton session (tactile_data.synth.exo)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from synthtools import assert_deterministic
from tactile_data.converters import witmotion
from tactile_data.converters.trial import Trial
from tactile_data.synth.exo import synth_exo_session

W, H, FPS = 320, 180, 30.0
DURATION = 3.5
N_FRAMES = round(DURATION * FPS)
SEED = 4  # a session of 4 trials with both labels


def _frames(path: Path, *, crop: bool = False) -> np.ndarray:
    """Grayscale frames; with ``crop`` only the centred square of side 680/720 of the height."""
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32))
    cap.release()
    frames = np.stack(out)
    if crop:
        h, w = frames.shape[1:]
        side = round(h * 680 / 720)
        y0, x0 = (h - side) // 2, (w - side) // 2
        frames = frames[:, y0 : y0 + side, x0 : x0 + side]
    return frames


pytestmark = pytest.mark.xdist_group("synth/test_exo")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, int]:
    out = tmp_path_factory.mktemp("exo")
    counted: list[int] = []
    gt = synth_exo_session(out, episodes=4, seed=SEED, width=W, height=H, fps=FPS, duration_s=DURATION,
                           progress=counted.append)
    return out, gt, sum(counted)


def test_deterministic(tmp_path: Path) -> None:
    assert_deterministic(synth_exo_session, tmp_path, (".avi", ".bin", "displacement.csv"), episodes=2, width=W,
                         height=H, duration_s=2.5)


def test_layout(session: tuple[Path, dict, int]) -> None:
    out, gt, progressed = session
    assert json.loads((out / "ground_truth.json").read_text()) == gt
    assert gt["source"] == "exo" and gt["seed"] == SEED
    assert set(gt["trials"]) == {f"trial_{i:03d}" for i in range(4)}
    labels = pd.read_csv(out / "labels.csv")
    assert list(labels.columns) == ["trial", "object", "label"]
    assert progressed == 4 * 2 * N_FRAMES
    objects = labels["object"].value_counts()
    assert (objects >= 2).all(), "every object occurs in several trials"
    for _, row in labels.iterrows():
        trial = out / row["trial"]
        truth = gt["trials"][row["trial"]]
        meta = json.loads((trial / "trial.json").read_text())
        assert Trial.open(trial).meta == meta  # every field of the type CONTRACT §3 gives
        assert meta["label"] == row["label"] == truth["label"] in {"stable", "unstable"}
        assert meta["object"] == row["object"] == truth["object"]
        assert {"operator", "start_time_ns", "imu_rate_hz", "notes"} <= meta.keys()
        for name in ("imu.bin", "imu.bin.times.csv", "displacement.csv"):
            assert (trial / name).is_file(), name
        for k in (0, 1):
            log = pd.read_csv(trial / f"tactip_{k}.frames.csv")
            assert list(log.columns) == ["frame", "t_ns"]
            assert len(log) == N_FRAMES
            assert (log["frame"] == np.arange(N_FRAMES)).all()
            nominal = meta["start_time_ns"] + np.round(np.arange(N_FRAMES) / FPS * 1e9)
            assert np.abs(log["t_ns"] - nominal).max() < 4e6  # jitter of a couple of ms
            assert (np.diff(log["t_ns"]) > 0).all()
            frames = _frames(trial / f"tactip_{k}.avi")
            assert frames.shape == (N_FRAMES, H, W)
        times = pd.read_csv(trial / "imu.bin.times.csv")
        assert list(times.columns) == ["offset", "t_ns"]
        assert (np.diff(times["offset"]) > 0).all() and (np.diff(times["t_ns"]) > 0).all()
        disp = pd.read_csv(trial / "displacement.csv")
        assert list(disp.columns) == ["t_ns", "mm"]
        phases = truth["phases"]
        assert phases["approach"][0] == meta["start_time_ns"]
        assert phases["approach"][1] == phases["grasp"][0] < phases["grasp"][1] == phases["lift"][0]
        assert phases["lift"][0] < phases["lift"][1] == meta["start_time_ns"] + round(DURATION * 1e9)
        assert phases["grasp"][0] < truth["closing_end_ns"] < phases["lift"][0]


def test_mp4v(tmp_path: Path) -> None:
    synth_exo_session(tmp_path, episodes=1, width=W, height=H, duration_s=2.0, codec="mp4v")
    assert _frames(tmp_path / "trial_000" / "tactip_0.mp4").shape == (60, H, W)
    assert not list(tmp_path.rglob("*.avi"))
    with pytest.raises(ValueError, match="codec"):
        synth_exo_session(tmp_path, codec="h265")


def test_displacement_closes_after_onset(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    for name, truth in gt["trials"].items():
        disp = pd.read_csv(out / name / "displacement.csv")
        t, mm = disp["t_ns"].to_numpy(), disp["mm"].to_numpy()
        onset, closed = truth["phases"]["grasp"][0], truth["closing_end_ns"]
        before = mm[t < onset]
        assert np.ptp(before) < 1.0 and abs(before.mean() - truth["open_width_mm"]) < 0.3
        held = mm[(t > closed) & (t < truth["phases"]["lift"][0])]
        assert abs(np.median(held) - truth["closed_width_mm"]) < 0.5
        assert truth["closed_width_mm"] < truth["object_width_mm"]
        assert np.allclose(mm, np.round(mm, 2))


def _frame_times(out: Path, name: str) -> np.ndarray:
    return pd.read_csv(out / name / "tactip_0.frames.csv")["t_ns"].to_numpy()


def test_pins_move_in_grasp(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    for name, truth in gt["trials"].items():
        for k in (0, 1):
            frames, t = _frames(out / name / f"tactip_{k}.avi", crop=True), _frame_times(out, name)
            change = np.abs(frames - frames[0]).mean(axis=(1, 2))
            approach = change[1:][t[1:] < truth["phases"]["grasp"][0]]  # noise and flicker only
            grasp = change[(t > truth["closing_end_ns"]) & (t < truth["phases"]["lift"][0])]
            assert grasp.min() > approach.max(), (name, k)
            assert grasp.mean() > 1.5 * approach.mean(), (name, k)


def test_unstable_grasps_drift_during_lift(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    drift: dict[str, list[float]] = {"stable": [], "unstable": []}
    for name, truth in gt["trials"].items():
        frames, t = _frames(out / name / "tactip_0.avi", crop=True), _frame_times(out, name)
        lift0, end = truth["phases"]["lift"]
        i0 = int(np.searchsorted(t, lift0))
        late = t > lift0 + 0.6 * (end - lift0)
        drift[truth["label"]].append(float(np.abs(frames[late] - frames[i0]).mean()))
        if truth["label"] == "unstable":
            assert truth["slip_mm"] > 1.0
        else:
            assert truth["slip_mm"] == 0.0
    assert drift["stable"] and drift["unstable"], "the fixture session needs both labels"
    assert min(drift["unstable"]) > max(drift["stable"])


def test_imu_shows_lift(session: tuple[Path, dict, int]) -> None:
    out, gt, _ = session
    for name, truth in gt["trials"].items():
        trial = out / name
        samples, report = witmotion.parse_imu_bin(
            (trial / "imu.bin").read_bytes(), offset_times=witmotion.read_times_csv(trial / "imu.bin.times.csv"))
        assert report.bad_checksum == truth["imu_corrupted_packets"]
        assert abs(len(samples) - 100 * DURATION) <= 2
        t = samples["t_ns"].to_numpy()
        az = samples["linear_acceleration_z"].to_numpy()
        lift0, lift_end = truth["phases"]["lift"][0], truth["lift_end_ns"]
        hold = az[(t > truth["closing_end_ns"]) & (t < lift0)]
        rising = az[(t > lift0) & (t < lift0 + 0.4 * (lift_end - lift0))]
        assert np.nanmean(rising) > np.nanmean(hold) + 0.2, name
        assert np.nanmax(rising) > 9.80665 + 0.3, name
        q = samples[["orientation_x", "orientation_y", "orientation_z", "orientation_w"]].to_numpy()
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=2e-3)
        assert samples["temperature_c"].dropna().between(29.0, 37.0).all()


def test_imu_corruption_counted(tmp_path: Path) -> None:
    gt = synth_exo_session(tmp_path, episodes=1, width=32, height=18, duration_s=3.0, imu_corruption=0.05)
    truth = gt["trials"]["trial_000"]
    _, report = witmotion.parse_imu_bin((tmp_path / "trial_000" / "imu.bin").read_bytes(), rate_hz=100.0,
                                        start_time_ns=truth["start_time_ns"])
    assert truth["imu_corrupted_packets"] > 20
    assert report.bad_checksum == truth["imu_corrupted_packets"]
    assert report.skipped_bytes > 0


def test_label_balance_and_rule(tmp_path: Path) -> None:
    gt = synth_exo_session(tmp_path, episodes=20, seed=0, width=32, height=18, duration_s=3.0)
    trials = pd.DataFrame(gt["trials"]).T
    assert set(trials["label"]) == {"stable", "unstable"}
    assert trials["object"].nunique() >= 5
    margin = trials["stable_margin"].astype(float)
    assert ((margin >= 0) == (trials["label"] == "stable")).all()
    # Observable proxy: grip force × nominal friction / mass. Higher → more often stable.
    proxy = (trials["grip_force_n"] * trials["friction_nominal"] / trials["mass_kg"]).astype(float)
    high = proxy >= proxy.median()
    stable = trials["label"] == "stable"
    assert stable[high].mean() > stable[~high].mean()
    assert (trials.loc[~stable, "slip_mm"].astype(float) > 0).all()
