"""Mean and sd over runs per step, streamed: the whole-array numpy figures, chunk by chunk."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metanav.sim.moments import StepMoments


def _streamed(values: np.ndarray, size: int) -> StepMoments:
    moments = StepMoments()
    for first in range(0, len(values), size):
        moments.add(values[first : first + size])
    return moments


def test_a_hand_computed_case_with_a_missing_value() -> None:
    values = np.array([[1.0, 2.0], [3.0, np.nan], [5.0, 6.0]])
    moments = _streamed(values, 1)
    assert list(moments.count) == [3, 2]  # type: ignore[arg-type]
    assert list(moments.mean()) == [3.0, 4.0]
    # step 0: deviations -2, 0, 2 -> M2 8, sd sqrt(8 / 2) = 2; step 1: 2 and 6 -> sqrt(8 / 1)
    assert list(moments.sd(ddof=1)) == pytest.approx([2.0, math.sqrt(8.0)], rel=1e-15)
    assert list(moments.sd(ddof=0)) == pytest.approx([math.sqrt(8 / 3), 2.0], rel=1e-15)


@pytest.mark.parametrize("size", [1, 3, 10, 23])
@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_streamed_statistics_equal_the_whole_array_ones(size: int, offset: float) -> None:
    # cumulative curves like the figures': 23 runs x 50 steps, large against their spread
    rng = np.random.default_rng(7)
    values = offset + np.cumsum(rng.random((23, 50)), axis=1)
    moments = _streamed(values, size)
    # the same additions in the same order as numpy's reduction over axis 0: bit for bit
    np.testing.assert_array_equal(moments.total, values.sum(axis=0))  # type: ignore[arg-type]
    np.testing.assert_array_equal(moments.mean(), values.mean(axis=0))
    for ddof in (0, 1):
        np.testing.assert_allclose(moments.sd(ddof), values.std(axis=0, ddof=ddof), rtol=1e-12)


@pytest.mark.parametrize("size", [1, 4])
def test_missing_values_are_those_nanmean_and_nanstd_leave_out(size: int) -> None:
    rng = np.random.default_rng(3)
    values = rng.normal(5.0, 2.0, size=(17, 30))
    values[rng.random(values.shape) < 0.3] = np.nan
    values[:, 0] = np.nan  # a step no run recorded
    values[1:, 1] = np.nan  # a step one run recorded
    moments = _streamed(values, size)
    assert moments.count is not None
    np.testing.assert_array_equal(moments.count, (~np.isnan(values)).sum(axis=0))
    with pytest.warns(RuntimeWarning):  # numpy's own complaint about the empty step 0
        expected_mean = np.nanmean(values, axis=0)
    np.testing.assert_array_equal(moments.mean(), expected_mean)
    sd = moments.sd(ddof=1)
    assert np.isnan(sd[:2]).all()  # 0 and 1 values: no sample sd
    with pytest.warns(RuntimeWarning):
        expected_sd = np.nanstd(values, axis=0, ddof=1)
    np.testing.assert_allclose(sd[2:], expected_sd[2:], rtol=1e-12)


def test_chunks_must_have_the_same_steps() -> None:
    moments = StepMoments()
    with pytest.raises(ValueError, match=r"no runs taken in yet"):
        moments.mean()
    moments.add(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"must have 5 steps like the runs before; got 4"):
        moments.add(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"\(runs, steps\) array; got shape \(5,\)"):
        moments.add(np.zeros(5))
