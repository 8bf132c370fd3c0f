"""Time-stamp outliers: glitches that jump away and back are found, steps and pauses are kept."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.stamps import MAX_JUMP_NS, jump_outliers

T0 = 1_700_000_000_000_000_000
STEP = 10_000_000  # 100 Hz


def regular(n: int) -> np.ndarray:
    return T0 + np.arange(n, dtype=np.int64) * STEP


@settings(deadline=None)
@given(n=st.integers(20, 400), data=st.data())
def test_a_run_of_glitches_anywhere_is_found_and_nothing_else(n, data):
    length = data.draw(st.integers(1, 5))
    start = data.draw(st.integers(0, n - length))
    offset = data.draw(st.sampled_from([MAX_JUMP_NS + 10 * STEP * 400, 10**15, -(10**15), 2**62 - T0]))
    t = regular(n)
    t[start:start + length] += offset
    expected = np.zeros(n, bool)
    expected[start:start + length] = True
    assert np.array_equal(jump_outliers(t), expected)


@settings(deadline=None)
@given(n=st.integers(3, 400), at=st.data())
def test_a_clock_step_or_a_long_pause_is_kept(n, at):
    cut = at.draw(st.integers(1, n - 1))
    t = regular(n)
    t[cut:] += MAX_JUMP_NS * 3  # every later stamp follows the step
    short = min(cut, n - cut)
    short_end = short <= max(5, int(n * 0.05)) and 2 * short < n
    assert jump_outliers(t).any() == short_end  # only a few stamps cut off at an end count as glitches


def test_short_inputs_and_the_limit():
    assert not jump_outliers(regular(2) + np.array([0, 10**15])).any()
    t = regular(50)
    t[20] += 30_000_000_000
    assert not jump_outliers(t).any() and jump_outliers(t, max_jump_ns=10_000_000_000)[20]
