"""Phase segmentation on signals with known onsets, its signal cleaning, and manual phases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.episode import PHASES, Note
from tactile_data.phases import (
    HOLD_REST_NS,
    SETTLE_S,
    Signals,
    clean_signals,
    closing,
    lift_onset,
    load_onset,
    merge_phases,
    needs_segmentation,
    resolve_phases,
    segment_phases,
)

T0 = 1_000_000_000_000
RATE = 100.0


def min_jerk(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    s = np.clip((t - t0) / duration, 0, 1)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def signals(closing_at: float, lift_at: float, *, seed: int = 0, n_s: float = 6.0, height: float = 0.15,
            lift_s: float = 1.2) -> tuple[tuple, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    t = np.arange(0, n_s, 1 / RATE)
    opening = 0.085 - 0.03 * min_jerk(t, closing_at, 0.7) + rng.normal(0, 5e-5, t.size)
    # vertical acceleration of a minimum-jerk lift by ``height`` over ``lift_s``
    s = np.clip((t - lift_at) / lift_s, 0, 1)
    accel_z = height / lift_s**2 * (60 * s - 180 * s**2 + 120 * s**3) * ((t >= lift_at) & (t <= lift_at + lift_s))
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
    assert any("no lift in the IMU" in n.text for n in notes)


def test_without_displacement_the_grasp_starts_at_tactile_contact():
    t = T0 + np.arange(180, dtype=np.int64) * 33_333_333
    change = 6.0 * min_jerk((t - T0) / 1e9, 2.0, 0.5) + np.random.default_rng(1).normal(0, 0.05, t.size)
    _, imu = signals(1.5, 3.5)
    phases, notes = segment_phases(Signals(T0, int(t[-1]), None, imu, (t, change)))
    assert abs(phases["grasp"][0] - (T0 + 2.0e9)) < 100e6
    assert abs(phases["lift"][0] - (T0 + 3.5e9)) < 67e6
    assert any("tactile contact" in n.text for n in notes)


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
    assert notes == [Note("phases: no IMU; lift onset from the finger load (strain gauges)")]
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, None, None, finger_load(None, 0.0)))
    assert phases["lift"][0] == closing(displacement)[1] + int(SETTLE_S * 1e9)
    assert notes == [Note(f"phases: no lift in the IMU or the finger load; lift onset = closing stopped + {SETTLE_S} "
                          "s")]


def test_a_small_closing_is_found_at_its_onset():
    """A 7 mm closing (81 -> 74 mm, a 75 mm mug) at 0.05 mm noise, quantised to 0.01 mm: a margin
    from a short rest's smoothed spread alone (too small) made some start 1.5 s early."""
    t = np.arange(0, 6, 1 / RATE)
    t_ns = T0 + (t * 1e9).astype(np.int64)
    for seed in range(60, 80):
        mm = 81.3 - 7.0 * min_jerk(t, 2.0, 0.5) + np.random.default_rng(seed).normal(0, 0.05, t.size)
        onset, _ = closing((t_ns, np.round(mm, 2) / 1000))
        assert abs(onset - (T0 + 2.0e9)) < 100e6, seed


def test_the_gentlest_lift_is_found():
    """10 cm in 1.5 s peaks at 0.26 m/s^2 of upward acceleration."""
    displacement, imu = signals(1.5, 3.0, height=0.10, lift_s=1.5)
    phases, notes = segment_phases(Signals(T0, T0 + 6 * 10**9, displacement, imu))
    assert abs(phases["lift"][0] - (T0 + 3.0e9)) < 67e6 and notes == []


# --- cleaning ---------------------------------------------------------------------------------

SPAN = (T0, T0 + 6 * 10**9)
APERTURE = "phases: aperture (displacement or finger joints)"


def clean_phases() -> dict[str, tuple[int, int]]:
    return segment_phases(Signals(*SPAN, *signals(1.5, 3.0)))[0]


def assert_close(phases: dict[str, tuple[int, int]], reference: dict[str, tuple[int, int]], tol_ns: float = 3e6):
    assert phases.keys() == reference.keys()
    assert all(abs(a - b) <= tol_ns for p in PHASES for a, b in zip(phases[p], reference[p])), (phases, reference)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("at_s", [0.1, 1.6, 3.5])  # at rest, in the closing, in the lift
def test_a_repeated_stamp_is_merged(at_s):
    """Unmerged, its infinite rate hid the closing's stop: the lift shrank to nothing at the end."""
    (t, x), imu = signals(1.5, 3.0)
    k = int(at_s * RATE)
    phases, notes = segment_phases(Signals(*SPAN, (np.insert(t, k, t[k]), np.insert(x, k, x[k] + 2e-4)), imu))
    assert_close(phases, clean_phases())
    assert notes == [Note(f"{APERTURE}: 1 repeated time stamp(s) (2 samples) merged into their mean", "repair")]


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("value", [np.inf, -np.inf, np.nan])
@pytest.mark.parametrize("at_s", [0.1, 1.3, 2.5])  # at rest, before the closing, in the hold
def test_a_non_finite_value_is_dropped(value, at_s):
    """Kept, it spread through the smoothing (a numpy warning, a shifted onset or no phases)."""
    (t, x), imu = signals(1.5, 3.0)
    x[int(at_s * RATE)] = value
    phases, notes = segment_phases(Signals(*SPAN, (t, x), imu))
    assert_close(phases, clean_phases())
    assert notes == [Note(f"{APERTURE}: 1 non-finite value(s) dropped", "repair")]


def test_a_stamp_far_from_both_neighbours_is_dropped_and_the_limit_is_configurable():
    (t, x), imu = signals(1.5, 3.0)
    t[250] += 10**15  # 10^6 s late
    phases, notes = segment_phases(Signals(*SPAN, (t, x), imu))
    assert_close(phases, clean_phases())
    assert notes == [Note(f"{APERTURE}: 1 time stamp(s) more than 60 s from both neighbours dropped", "repair")]
    _, notes = segment_phases(Signals(*SPAN, (t, x), imu), max_jump_ns=2 * 10**15)
    assert notes == [Note(f"{APERTURE}: time stamps were not in order; sorted", "repair")]


def test_unsorted_samples_are_sorted():
    (t, x), imu = signals(1.5, 3.0)
    order = np.arange(len(t))
    order[[160, 161]] = order[[161, 160]]
    shuffled = imu.sample(frac=1.0, random_state=0)
    phases, notes = segment_phases(Signals(*SPAN, (t[order], x[order]), shuffled))
    assert phases == clean_phases()
    assert notes == [Note(f"{APERTURE}: time stamps were not in order; sorted", "repair"),
                     Note("phases: imu: time stamps were not in order; sorted", "repair")]


@pytest.mark.filterwarnings("error")
def test_imu_repeats_merged_and_infinite_values_absent():
    displacement, imu = signals(1.5, 3.0)
    imu = pd.concat([imu, imu.iloc[[320, 330]]]).sort_values("t_ns", kind="stable").reset_index(drop=True)
    imu.loc[100, "linear_acceleration_z"] = np.inf
    phases, notes = segment_phases(Signals(*SPAN, displacement, imu))
    assert_close(phases, clean_phases())
    assert notes == [Note("phases: imu: 1 infinite value(s) dropped", "repair"),
                     Note("phases: imu: 2 repeated time stamp(s) (4 samples) merged into their mean", "repair")]


def test_cleaning_merges_into_the_mean_and_leaves_clean_signals_alone():
    t = T0 + np.array([0, 10, 10, 10, 20, 30], np.int64)
    cleaned, notes = clean_signals(Signals(T0, T0 + 30, load=(t, np.array([1.0, 2.0, 4.0, 6.0, np.nan, 5.0]))))
    np.testing.assert_array_equal(cleaned.load[0], T0 + np.array([0, 10, 30]))
    np.testing.assert_array_equal(cleaned.load[1], [1.0, 4.0, 5.0])
    assert notes == [Note("phases: finger load (strain gauges): 1 non-finite value(s) dropped", "repair"),
                     Note("phases: finger load (strain gauges): 1 repeated time stamp(s) (3 samples) merged into "
                          "their mean", "repair")]
    displacement, imu = signals(1.5, 3.0)
    cleaned, notes = clean_signals(Signals(*SPAN, displacement, imu))
    assert notes == [] and cleaned.imu.equals(imu)
    np.testing.assert_array_equal(cleaned.aperture[1], displacement[1])


# --- manual phases ----------------------------------------------------------------------------

S = 10**9


def recording(failed: bool = False) -> Signals:
    """6 s: closing at 1.5 s, lift at 3.0 s; ``failed``: the hand never closes (no phases)."""
    (t, x), imu = signals(1.5, 3.0)
    return Signals(*SPAN, (t, np.full_like(x, x[0]) if failed else x), None if failed else imu)


def test_no_manual_phases_is_segmentation():
    for failed in (False, True):
        phases, notes = segment_phases(recording(failed))
        assert resolve_phases(None, recording(failed)) == (phases, None if failed else "auto", notes)
    assert resolve_phases({}, recording())[1] == "auto"


def test_all_manual_phases_are_kept_as_given_gaps_included():
    manual = {"approach": (T0, T0 + S), "grasp": (T0 + 2 * S, T0 + 3 * S), "lift": (T0 + 3 * S, T0 + 5 * S)}
    assert resolve_phases(manual, recording(failed=True)) == (manual, "manual", [])


@pytest.mark.parametrize("failed", [False, True])
def test_a_manual_grasp_alone_bounds_the_others(failed):
    phases, method, notes = resolve_phases({"grasp": (T0 + 2 * S, T0 + 4 * S)}, recording(failed))
    assert phases == {"approach": (T0, T0 + 2 * S), "grasp": (T0 + 2 * S, T0 + 4 * S), "lift": (T0 + 4 * S, SPAN[1])}
    assert method == "manual" and notes == [Note("phases: grasp manual; approach, lift filled automatically")]


def test_a_manual_approach_ends_where_the_grasp_starts_and_the_automatic_lift_ends_it():
    lift = clean_phases()["lift"][0]
    phases, method, notes = resolve_phases({"approach": (T0, T0 + 2 * S)}, recording())
    assert phases == {"approach": (T0, T0 + 2 * S), "grasp": (T0 + 2 * S, lift), "lift": (lift, SPAN[1])}
    assert notes == [Note("phases: approach manual; grasp, lift filled automatically")]


def test_a_manual_approach_past_the_automatic_lift_leaves_an_empty_grasp():
    lift = clean_phases()["lift"][0]
    phases, _, notes = resolve_phases({"approach": (T0, T0 + 4 * S)}, recording())
    assert phases == {"approach": (T0, T0 + 4 * S), "grasp": (T0 + 4 * S, T0 + 4 * S), "lift": (T0 + 4 * S, SPAN[1])}
    assert notes[0] == Note(f"phases: the automatic lift onset {lift} lies outside [{T0 + 4 * S}, {SPAN[1]}], left "
                            f"by the manual phases; moved to {T0 + 4 * S}")


def test_a_manual_lift_alone_splits_at_the_automatic_grasp_onset():
    grasp = clean_phases()["grasp"][0]
    phases, _, _ = resolve_phases({"lift": (T0 + 4 * S, SPAN[1])}, recording())
    assert phases == {"approach": (T0, grasp), "grasp": (grasp, T0 + 4 * S), "lift": (T0 + 4 * S, SPAN[1])}


def test_without_automatic_phases_two_missing_phases_are_left_out():
    phases, method, notes = resolve_phases({"approach": (T0, T0 + 2 * S)}, recording(failed=True))
    assert phases == {"approach": (T0, T0 + 2 * S)} and method == "manual"
    assert notes[-1] == Note("phases: grasp and lift not filled: no automatic phases to split them", "warning")


def test_given_automatic_phases_fill_as_segmented_ones_do_and_a_missing_onset_leaves_a_gap():
    """What convert uses to re-apply the manual phases of annotate to a new conversion."""
    manual = {"lift": (T0 + 4 * S, SPAN[1])}
    auto, notes = segment_phases(recording())
    assert needs_segmentation(manual) and not needs_segmentation({"grasp": manual["lift"]})
    assert merge_phases(manual, *SPAN, auto, notes) == resolve_phases(manual, recording())
    phases, method, notes = merge_phases(manual, *SPAN, {"approach": auto["approach"]})  # no grasp onset
    assert phases == manual and method == "manual"
    assert notes == [Note("phases: approach and grasp not filled: no automatic phases to split them", "warning")]


@pytest.mark.parametrize("manual, message", [
    ({"grasp": (T0 + 3 * S, T0 + 2 * S)}, f"grasp [{T0 + 3 * S}, {T0 + 2 * S}] ends before it starts"),
    ({"lift": (T0 + 5 * S, T0 + 7 * S)}, f"lift [{T0 + 5 * S}, {T0 + 7 * S}] lies outside the recording "
                                         f"[{T0}, {T0 + 6 * S}]"),
    ({"approach": (T0 - 1, T0 + S)}, f"approach [{T0 - 1}, {T0 + S}] lies outside the recording"),
    ({"approach": (T0, T0 + 2 * S), "lift": (T0 + S, T0 + 3 * S)},
     f"approach [{T0}, {T0 + 2 * S}] and lift [{T0 + S}, {T0 + 3 * S}] overlap or are out of order"),
    ({"approach": (T0 + 3 * S, T0 + 4 * S), "grasp": (T0, T0 + S)}, "approach [")  # out of order
])
def test_invalid_manual_phases_raise_one_line(manual, message):
    with pytest.raises(ValueError) as error:
        resolve_phases(manual, recording())
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


def random_manual(draw, start: int, end: int) -> dict[str, tuple[int, int]]:
    """A valid manual subset: six ordered points in the recording (adjacent ones equal or not)."""
    points = sorted(draw(st.lists(st.integers(start, end), min_size=6, max_size=6)))
    if draw(st.booleans()):
        points[2], points[4] = points[1], points[3]
    names = draw(st.sets(st.sampled_from(PHASES)))
    return {p: (points[2 * i], points[2 * i + 1]) for i, p in enumerate(PHASES) if p in names}


@st.composite
def recordings_with_manual(draw) -> tuple[Signals, dict[str, tuple[int, int]]]:
    closing_at = draw(st.floats(1.0, 2.5))
    (t, x), imu = signals(closing_at, closing_at + draw(st.floats(1.2, 2.0)), seed=draw(st.integers(0, 3)))
    failed = draw(st.booleans())
    start = int(t[0]) - draw(st.integers(0, S))
    end = int(t[-1]) + draw(st.integers(0, S))
    rec = Signals(start, end, (t, np.full_like(x, x[0]) if failed else x), None if failed else imu)
    return rec, random_manual(draw, start, end)


@settings(deadline=None)
@given(recordings_with_manual())
def test_resolved_phases_are_ordered_inside_contiguous_and_keep_manual_bounds(case):
    rec, manual = case
    phases, method, _ = resolve_phases(manual, rec)
    assert all(phases[p] == b for p, b in manual.items())
    assert method == ("manual" if manual else "auto" if phases else None)
    assert list(phases) == [p for p in PHASES if p in phases]
    assert all(rec.start_ns <= s <= e <= rec.end_ns for s, e in phases.values())
    for a, b in zip(PHASES, PHASES[1:]):
        if a in phases and b in phases:
            assert phases[a][1] <= phases[b][0]
            assert phases[a][1] == phases[b][0] or (a in manual and b in manual)
    assert len(phases) == 3 or not segment_phases(rec)[0]


@settings(deadline=None)
@given(recordings_with_manual(), st.sampled_from(["reversed", "before", "after", "overlap"]), st.data())
def test_invalid_manual_phases_always_raise(case, fault, data):
    rec, manual = case
    phase = data.draw(st.sampled_from(PHASES))
    start, end = manual.get(phase, (rec.start_ns, rec.start_ns))
    shift = data.draw(st.integers(1, S))
    if fault == "overlap":  # ``phase`` and the next one (after the lift: the approach) share 1 ns
        named = {phase, PHASES[(PHASES.index(phase) + 1) % 3]}
        first, second = sorted(named, key=PHASES.index)
        bad = {**manual, first: (rec.start_ns, rec.start_ns + shift + 1), second: (rec.start_ns + shift, rec.end_ns)}
    else:
        named = {phase}
        bad = {**manual, phase: {"reversed": (end + shift, end), "before": (rec.start_ns - shift, end),
                                 "after": (start, rec.end_ns + shift)}[fault]}
    with pytest.raises(ValueError) as error:
        resolve_phases(bad, rec)
    assert any(p in str(error.value) for p in named) and "\n" not in str(error.value)
