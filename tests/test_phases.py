"""Phase segmentation on signals with known onsets."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tactile_data.phases import HOLD_REST_NS, SETTLE_S, Signals, closing, load_onset, lift_onset, segment_phases

T0 = 1_000_000_000_000
RATE = 100.0


def min_jerk(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    s = np.clip((t - t0) / duration, 0, 1)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def signals(closing_at: float, lift_at: float, *, seed: int = 0, n_s: float = 6.0) -> tuple[tuple, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    t = np.arange(0, n_s, 1 / RATE)
    opening = 0.085 - 0.03 * min_jerk(t, closing_at, 0.7) + rng.normal(0, 5e-5, t.size)
    # vertical acceleration of a 15 cm minimum-jerk lift over 1.2 s
    s = np.clip((t - lift_at) / 1.2, 0, 1)
    accel_z = 0.15 / 1.2**2 * (60 * s - 180 * s**2 + 120 * s**3) * ((t >= lift_at) & (t <= lift_at + 1.2))
    t_ns = T0 + (t * 1e9).astype(np.int64)
    displacement = (t_ns, opening)
    imu = pd.DataFrame({"t_ns": t_ns, "linear_acceleration_x": rng.normal(0, 0.02, t.size),
                        "linear_acceleration_y": rng.normal(0, 0.02, t.size),
                        "linear_acceleration_z": 9.80665 + accel_z + rng.normal(0, 0.02, t.size)})
    for axis in "xyz":
        imu[f"orientation_{axis}"] = 0.0
    imu["orientation_w"] = 1.0
    return displacement, imu


@pytest.mark.parametrize("closing_at, lift_at", [(1.2, 2.9), (2.0, 3.6), (1.6, 3.0)])
def test_onsets_found_within_two_frames(closing_at, lift_at):
    displacement, imu = signals(closing_at, lift_at)
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, imu))
    assert abs(phases["grasp"][0] - (T0 + closing_at * 1e9)) < 67e6
    assert abs(phases["lift"][0] - (T0 + lift_at * 1e9)) < 67e6
    assert phases["approach"] == (T0, phases["grasp"][0])
    assert phases["lift"][1] == T0 + 6 * 10**9
    assert notes == []


def test_closing_stop_after_the_motion():
    displacement, _ = signals(1.5, 3.0)
    onset, stop = closing(displacement)
    assert T0 + 1.5e9 <= stop - 0.4e9 and stop <= T0 + 2.4e9


def test_without_imu_the_lift_is_closing_stop_plus_settle():
    displacement, _ = signals(1.5, 3.0)
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, None))
    _, stop = closing(displacement)
    assert phases["lift"][0] == stop + int(SETTLE_S * 1e9)
    assert any("no lift in the IMU" in n for n in notes)


def test_without_displacement_the_grasp_starts_at_tactile_contact():
    t = T0 + np.arange(180, dtype=np.int64) * 33_333_333
    change = 6.0 * min_jerk((t - T0) / 1e9, 2.0, 0.5) + np.random.default_rng(1).normal(0, 0.05, t.size)
    _, imu = signals(1.5, 3.5)
    phases, notes = segment_phases(Signals(T0, int(t[-1]), None, imu, (t, change)))
    assert abs(phases["grasp"][0] - (T0 + 2.0e9)) < 100e6
    assert abs(phases["lift"][0] - (T0 + 3.5e9)) < 67e6
    assert any("tactile contact" in n for n in notes)


def test_no_closing_no_phases():
    t = T0 + np.arange(300, dtype=np.int64) * 10_000_000
    flat = (t, 0.08 + np.random.default_rng(2).normal(0, 5e-5, t.size))
    phases, notes = segment_phases(Signals(T0, int(t[-1]), flat, None))
    assert phases == {} and notes


def test_lift_onset_ignores_motion_before_the_grasp():
    _, imu = signals(1.5, 3.5)
    early = imu["t_ns"] < T0 + 1.0e9
    imu.loc[early, "linear_acceleration_z"] += 1.0  # a bump during the approach
    assert abs(lift_onset(imu, T0 + 2_300_000_000) - (T0 + 3.5e9)) < 67e6


def finger_load(lift_at: float | None, step: float, *, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Summed strain at 100 Hz: the squeeze builds over 1.0-1.6 s, then holds; the lift hands the
    weight to the fingers over 80 ms (``step``: its change, either sign)."""
    t = np.arange(0, 6, 1 / RATE)
    load = 0.8 * min_jerk(t, 1.0, 0.6) + np.random.default_rng(seed).normal(0, 0.007, t.size)
    if lift_at is not None:
        load += step * np.clip((t - lift_at) / 0.08, 0, 1)
    return T0 + (t * 1e9).astype(np.int64), load


@pytest.mark.parametrize("step", [0.1, -0.1, 0.5])
def test_load_onset_finds_the_weight_passing_to_the_fingers(step):
    t, load = finger_load(2.4, step)
    found = load_onset((t, load), T0 + int(1.7e9))
    assert found is not None and abs(found - (T0 + 2.4e9)) < 40e6


def test_load_onset_none_when_the_load_stays_or_the_hold_is_too_short():
    t, load = finger_load(None, 0.0)
    assert load_onset((t, load), T0 + int(1.7e9)) is None
    assert load_onset((t, load), int(t[-1]) - HOLD_REST_NS // 2) is None


def test_without_imu_the_finger_load_gives_the_lift():
    displacement, _ = signals(1.0, 3.0)
    t, load = finger_load(2.6, 0.2)
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, None, None, (t, load)))
    assert abs(phases["lift"][0] - (T0 + 2.6e9)) < 40e6
    assert notes == ["phases: no IMU; lift onset from the finger load (strain gauges)"]
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, None, None, finger_load(None, 0.0)))
    assert phases["lift"][0] == closing(displacement)[1] + int(SETTLE_S * 1e9)
    assert notes == [f"phases: no lift in the IMU or the finger load; lift onset = closing stopped + {SETTLE_S} s"]
