"""The grasp assessment value q of Guo et al.: its properties and its parameters."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tactile_data.assessment import AssessmentParams, grasp_quality

readings = st.floats(min_value=-5.0, max_value=50.0, allow_nan=False)
fingers = st.integers(min_value=1, max_value=5)
params = st.builds(AssessmentParams, t_star=st.floats(0.1, 10.0), s_star=st.floats(0.05, 5.0),
                   k_t=st.one_of(st.none(), st.floats(0.5, 20.0)), k_s=st.one_of(st.none(), st.floats(0.5, 20.0)))


@given(st.data(), fingers, params)
def test_q_is_monotone_in_every_reading(data, n, p):
    t = data.draw(st.lists(readings, min_size=n, max_size=n))
    s = data.draw(st.lists(readings, min_size=n, max_size=n))
    i = data.draw(st.integers(0, n - 1))
    step = data.draw(st.floats(0.0, 10.0))
    q = grasp_quality(t, s, p)
    more_t = [v + step if k == i else v for k, v in enumerate(t)]
    more_s = [v + step if k == i else v for k, v in enumerate(s)]
    assert grasp_quality(more_t, s, p) >= q
    assert grasp_quality(t, more_s, p) >= q


@given(fingers, st.floats(0.1, 10.0), st.floats(0.05, 5.0))
def test_q_is_one_with_every_finger_at_its_thresholds(n, t_star, s_star):
    p = AssessmentParams(t_star=t_star, s_star=s_star)
    assert grasp_quality([t_star] * n, [s_star] * n, p) == pytest.approx(1.0, abs=1e-12)


@given(fingers, params)
def test_q_is_zero_without_load(n, p):
    assert grasp_quality([0.0] * n, [0.0] * n, p) == 0.0


@given(st.lists(st.floats(-100.0, 0.0), min_size=3, max_size=3))
def test_negative_readings_count_as_no_load(negative):
    assert grasp_quality(negative, negative) == 0.0


def test_default_weights_are_two_n():
    p = AssessmentParams()
    assert p.weights(3) == (6.0, 6.0) and p.weights(4) == (8.0, 8.0)
    assert p.used(3) == {"t_star": 2.0, "s_star": 0.5, "k_t": 6.0, "k_s": 6.0, "threshold": 0.6}
    # one finger at the pressure threshold only: 1/k_t of the way
    assert grasp_quality([2.0, 0, 0], [0, 0, 0]) == pytest.approx(1 / 6)
    expected = (math.log(4.0) / math.log(3.0) + math.log(1.25) / math.log(1.5)) / 6
    assert grasp_quality([3.0, 0, 0], [0.25, 0, 0]) == pytest.approx(expected)


def test_stability_is_q_above_the_threshold():
    p = AssessmentParams()
    assert p.stable(0.61) and not p.stable(0.6)


def test_overrides_set_parameters_and_reject_unknown_ones():
    p = AssessmentParams.from_overrides({"t_star": 3, "k_s": 4.0, "threshold": "0.7"})
    assert (p.t_star, p.s_star, p.k_t, p.k_s, p.threshold) == (3.0, 0.5, None, 4.0, 0.7)
    with pytest.raises(ValueError, match=r"^unknown assessment parameter 'kt' \(known: t_star, s_star, k_t, k_s, "
                                         r"threshold\)$"):
        AssessmentParams.from_overrides({"kt": 1.0})
    with pytest.raises(ValueError, match="^assessment parameter s_star must be a positive number"):
        AssessmentParams.from_overrides({"s_star": 0})
    with pytest.raises(ValueError, match="^assessment parameter k_t must be a number, not 'x'"):
        AssessmentParams.from_overrides({"k_t": "x"})


def test_q_needs_one_reading_per_finger():
    with pytest.raises(ValueError, match="one t_max and one strain per finger"):
        grasp_quality([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        grasp_quality([math.nan], [1.0])


def test_a_stable_grasp_is_above_the_threshold_at_the_closing_and_still_at_the_end():
    p = AssessmentParams()
    assert p.stable_grasp(0.9, 0.7)
    assert not p.stable_grasp(0.9, 0.5)  # slipped in the lift-and-swing
    assert not p.stable_grasp(0.5, 0.9)  # weak when the closing ended: not *still* above
    assert not p.stable_grasp(0.6, 0.9)  # at the threshold is not above it
    assert p.stable_grasp(None, 0.7) and not p.stable_grasp(None, 0.5)  # no closing found: q_final decides
    assert p.stable_grasp(math.nan, 0.7) and not p.stable_grasp(math.nan, 0.5)  # NaN: not found either
