"""Motion profiles, draws and the stick-slip the synthesisers share (tactile_data.synth.motion)."""

from __future__ import annotations

import numpy as np
import pytest

from tactile_data.synth.motion import (
    DENSE_DT_S,
    MIN_JERK_PEAK_ACCEL,
    log_uniform,
    min_jerk,
    min_jerk_peak_accel,
    min_jerk_pos,
    stick_slip,
    time_of_travel,
    travel_at,
    uniform,
)


def test_min_jerk_goes_from_rest_to_rest() -> None:
    t = np.linspace(0.0, 3.0, 30001)
    pos, vel, acc = min_jerk(t, 1.0, 1.5)
    assert pos[t <= 1.0].max() == 0.0 and pos[t >= 2.5].min() == 1.0
    assert np.all(np.diff(pos) >= 0) and vel[[0, -1]].tolist() == [0.0, 0.0]
    assert np.trapezoid(vel, t) == pytest.approx(1.0, abs=1e-6)
    assert acc.max() == pytest.approx(MIN_JERK_PEAK_ACCEL / 1.5**2, rel=1e-6)
    assert min_jerk_peak_accel(0.2, 1.5) == pytest.approx(0.2 * acc.max(), rel=1e-6)
    assert min_jerk_pos(np.array([0.999, 1.0, 1.001]), 1.0, 0.0).tolist() == [0.0, 0.0, 1.0]  # a step


@pytest.mark.parametrize("travel", [0.0, 0.01, 0.05, 0.3, 2.0])
def test_time_of_travel_inverts_travel_at(travel: float) -> None:
    t = time_of_travel(travel, 0.6, 1.8, 0.08)
    assert float(travel_at(np.array([t]), 0.6, 1.8, 0.08)[0]) == pytest.approx(travel, abs=1e-12)
    assert travel_at(np.array([0.0, 0.6]), 0.6, 1.8, 0.08).tolist() == [0.0, 0.0]


def test_draws_stay_in_their_bounds() -> None:
    rng = np.random.default_rng(0)
    drawn = [log_uniform(rng, [2.0, 14.0]) for _ in range(2000)]
    assert 2.0 <= min(drawn) and max(drawn) <= 14.0
    assert np.median(drawn) == pytest.approx(np.sqrt(2.0 * 14.0), rel=0.1)  # the geometric mean
    assert 3.0 <= uniform(rng, [1.0, 2.0], 3.0) <= 6.0


def ramp(peak_n: float, n: int = 2000) -> np.ndarray:
    return np.minimum(np.arange(n) * DENSE_DT_S / 0.1, 1.0) * peak_n


def test_a_demand_within_static_friction_holds() -> None:
    demand = ramp(4.0)
    held = stick_slip(demand, 5.0, mass_kg=0.4, slide_length_mm=20.0, kinetic_ratio=0.85, damping_per_s=40.0)
    assert held.drop_index is None and not held.slip_mm.any()
    assert np.array_equal(held.tangential_n, demand) and np.all(held.load == 1.0)


def test_a_demand_beyond_static_friction_slides_and_drops() -> None:
    held = stick_slip(ramp(8.0), 5.0, mass_kg=0.8, slide_length_mm=20.0, kinetic_ratio=0.85, damping_per_s=40.0)
    assert held.drop_index is not None
    slip = held.slip_mm
    assert np.all(np.diff(slip) >= 0) and slip[-1] == 20.0 and slip[held.drop_index] == 20.0
    sliding = (slip > 0) & (np.arange(len(slip)) < held.drop_index)
    assert np.all(np.diff(held.load[sliding]) <= 0)  # the contacts run off the pads
    assert np.allclose(held.load[sliding], np.sqrt(1.0 - slip[sliding] / 20.0))
    assert np.all(held.load[held.drop_index:] == 0) and np.all(held.tangential_n[held.drop_index + 1:] == 0)


def test_without_contact_loss_friction_follows_the_capacity() -> None:
    capacity = np.full(2000, 5.0)
    capacity[300:] = 9.0  # the grip tightens: the slide stops
    held = stick_slip(ramp(6.0), capacity, mass_kg=0.6, slide_length_mm=50.0, kinetic_ratio=0.9,
                      damping_per_s=40.0, contact_loss=False)
    assert held.drop_index is None and 0 < held.slip_mm[400] == held.slip_mm[-1] < 50.0
    assert np.all(held.load == 1.0)
