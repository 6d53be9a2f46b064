"""The one phase rule of expert selection (metanav.sim.phases), on curves whose phases are known."""

from __future__ import annotations

import numpy as np
import pytest

from metanav.sim.phases import (
    HOLD,
    THRESHOLD,
    WINDOW,
    mb_share,
    moving_average,
    phase_timing,
    rule_text,
    smoothed_share,
)


def _one_run(*parts: tuple[float, int]) -> np.ndarray:
    """One run's "MB won" per step, as (value, steps) parts."""
    return np.concatenate([np.full(n, value) for value, n in parts])[None, :]


def test_phase_timing_of_a_three_phase_curve() -> None:
    curve = _one_run((0, 200), (1, 300), (0, 500))
    assert phase_timing(curve, start=1600, window=1, hold=100) == (1800, 2100)
    # a dip shorter than `hold` is not a takeover
    dip = _one_run((0, 100), (1, 100), (0, 20), (1, 100), (0, 200))
    assert phase_timing(dip, window=1, hold=50) == (100, 320)
    assert phase_timing(np.zeros((1, 50))) == (None, None)
    assert phase_timing(np.ones((1, 50)), window=1) == (0, None)  # to the end counts
    assert phase_timing(np.zeros((3, 0))) == (None, None)


def test_a_brief_excursion_is_not_mbs_lead() -> None:
    # While MF explores, MB wins 30 steps in a row; then MF again, then MB for good, then MF.
    curve = _one_run((0, 100), (1, 30), (0, 170), (1, 300), (0, 400))
    leads, takes = phase_timing(curve, window=1, hold=100)
    # A first crossing would put MB's lead at 100 and MF's takeover at 130, in the exploration.
    assert (leads, takes) == (300, 600)
    assert phase_timing(curve, window=1, hold=1) == (100, 130)  # hold=1: the first crossings


def test_the_share_is_over_the_runs_that_recorded_a_winner() -> None:
    winner_mb = np.array([[1.0, 0.0, np.nan, np.nan], [1.0, 1.0, 0.0, np.nan]])
    assert mb_share(winner_mb).tolist() == [1.0, 0.5, 0.0, 0.0]  # none recorded: 0
    # within a segment, a centred moving average whose edges repeat the nearest value
    shares = smoothed_share(np.array([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0]]), window=3)
    assert shares.tolist() == pytest.approx([0, 1 / 3, 2 / 3, 2 / 3, 1 / 3, 0])


def test_the_defaults_and_the_rule_in_words() -> None:
    assert (WINDOW, THRESHOLD, HOLD) == (50, 0.5, 100)
    text = rule_text()
    assert "moving average of 50 steps within each segment" in text
    assert "stays > 0.5 for 100 steps" in text and "stays < 0.5 as long" in text


def test_moving_average_by_hand() -> None:
    # size 3 over [0, 0, 3, 3] with the edges repeated: (0+0+0)/3, (0+0+3)/3, (0+3+3)/3, (3+3+3)/3
    assert moving_average(np.array([0.0, 0.0, 3.0, 3.0]), 3).tolist() == [0.0, 1.0, 2.0, 3.0]
    # an even size leans right of centre as scipy's does: window [i-2, i+1]
    assert moving_average(np.array([4.0, 0.0, 0.0, 0.0, 0.0]), 4).tolist() == [
        3.0,
        2.0,
        1.0,
        0.0,
        0.0,
    ]
