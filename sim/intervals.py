"""The interval of a ratio of two means, as the sweep and the reality-gap report give it.

mean(ours) / mean(reference), with a BCa bootstrap interval (:func:`scipy.stats.bootstrap`, the
two groups resampled apart: their runs are not paired). Where BCa's jackknife has no spread (a
group of equal values), the percentile interval instead. A group of fewer than two runs, or a
reference mean of 0, has no interval: NaN.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import stats

__all__ = ["RESAMPLES", "RatioInterval", "ratio_interval"]

#: Bootstrap resamples of every ratio interval.
RESAMPLES = 9999


class RatioInterval(NamedTuple):
    """A ratio of means and its interval; NaN where it is not defined."""

    estimate: float
    low: float
    high: float


def _ratio(x: NDArray[np.float64], y: NDArray[np.float64], axis: int = -1) -> Any:
    return x.mean(axis=axis) / y.mean(axis=axis)


def ratio_interval(
    ours: Sequence[float] | NDArray[np.float64],
    reference: Sequence[float] | NDArray[np.float64],
    *,
    level: float = 0.95,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> RatioInterval:
    """mean(ours) / mean(reference) and its ``level`` interval (see the module docstring)."""
    a = np.asarray(ours, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    nan = float("nan")
    if a.size == 0 or b.size == 0 or b.mean() == 0:
        return RatioInterval(nan, nan, nan)
    estimate = float(a.mean() / b.mean())
    if a.size < 2 or b.size < 2:
        return RatioInterval(estimate, nan, nan)

    def interval(method: Literal["BCa", "percentile"]) -> tuple[float, float]:
        with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("error", stats.DegenerateDataWarning)
            result = stats.bootstrap(
                (a, b), _ratio, vectorized=True, n_resamples=resamples, confidence_level=level,
                method=method, random_state=np.random.default_rng(seed),
            )  # fmt: skip
        return float(result.confidence_interval.low), float(result.confidence_interval.high)

    try:
        low, high = interval("BCa")
    except stats.DegenerateDataWarning:
        low, high = interval("percentile")
    return RatioInterval(estimate, low, high)
