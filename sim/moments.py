"""Mean and spread over runs, per step, taken in a chunk of runs at a time.

A replication's curves are (runs, steps) arrays; what its summary and figures draw of them is
mostly per step over runs: the mean cumulative reward and its sd, the mean cumulative cost, the
mean probability of selecting MB, the share of steps MB won. :class:`StepMoments` computes those
from chunks of runs, so that only one chunk is held at once whatever the number of runs, and
is the one place where this is done (:mod:`metanav.sim.summary`, :mod:`metanav.sim.figure_curves`).

How it relates to the whole-array numpy result, ``values.mean(axis=0)`` and
``values.std(axis=0, ddof=ddof)`` of all runs at once (NaN-free values; with NaN, the
``nanmean`` / ``nanstd`` counterparts):

* the sum per step is accumulated one run after the other, in run order, in float64: the same
  additions in the same order as numpy's reduction over axis 0 of a C-ordered array (a running
  sum per column; numpy's pairwise summation applies only along the contiguous axis), so the sum
  and the mean (sum / count) are bit for bit numpy's. Where the values are whole numbers (0/1
  winners, counted backups, nanoseconds, unit rewards) the sums are exact below 2**53 in any order.
* the sum of squared deviations per step is merged chunk by chunk with Chan, Golub and LeVeque's
  parallel formula (1979): within a chunk, two passes around the chunk's own mean; between the
  running total (count ``n_a``, mean ``m_a``) and a chunk (``n_b``, ``m_b``),
  ``M2 = M2_a + M2_b + (m_b - m_a)**2 * n_a * n_b / (n_a + n_b)``, on the values less the first
  chunk's mean (a shift leaves the deviations as they are, and keeps the means that the formula
  subtracts small where the values are large against their spread: a cumulative cost of 1e6
  varying by 1). Numpy's two passes around the global mean and this agree to rounding
  (relative differences ~1e-15 on the figures' curves; the tests require 1e-12); neither
  cancels catastrophically as the one-pass sum of squares does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["StepMoments"]


class StepMoments:
    """Per step, the count, sum and sum of squared deviations of the values taken in so far.

    :meth:`add` takes a (runs, steps) chunk; NaN values are not counted (a step's count is its
    number of non-NaN values). Every chunk must have the same number of steps.
    """

    def __init__(self) -> None:
        self.count: NDArray[np.int64] | None = None
        """Per step, how many values were taken in (NaN ones not counted)."""
        self.total: NDArray[np.float64] | None = None
        """Per step, the sum of the values, added one run after the other."""
        self._m2: NDArray[np.float64] | None = None
        self._shift: NDArray[np.float64] | None = None  # the first chunk's mean
        self._shifted_total: NDArray[np.float64] | None = None  # the sum of the shifted values

    @property
    def n_steps(self) -> int:
        return 0 if self.count is None else len(self.count)

    def add(self, values: NDArray[np.float64]) -> None:
        """Take in the runs of ``values`` (shape (runs, steps)), after those taken in before."""
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2:
            msg = f"values must be a (runs, steps) array; got shape {values.shape!r}"
            raise ValueError(msg)
        if self.count is not None and values.shape[1] != len(self.count):
            msg = (
                f"values must have {len(self.count)} steps like the runs before; "
                f"got {values.shape[1]}"
            )
            raise ValueError(msg)
        present = ~np.isnan(values)
        filled = np.where(present, values, 0.0)
        n_b = present.sum(axis=0)
        if self._shift is None:
            self._shift = filled.sum(axis=0) / np.maximum(n_b, 1)
        shifted = np.where(present, filled - self._shift, 0.0)
        s_b = shifted.sum(axis=0)
        m_b = s_b / np.maximum(n_b, 1)
        m2_b = np.where(present, (shifted - m_b) ** 2, 0.0).sum(axis=0)
        if self.count is None or self._m2 is None or self._shifted_total is None:
            self.count, self._m2, self._shifted_total = n_b, m2_b, s_b
            self.total = np.zeros(values.shape[1])
        else:
            n_a = self.count
            m_a = self._shifted_total / np.maximum(n_a, 1)
            n = n_a + n_b
            weight = np.where(n > 0, n_a * n_b / np.maximum(n, 1), 0.0)
            self._m2 = self._m2 + m2_b + (m_b - m_a) ** 2 * weight
            self.count, self._shifted_total = n, self._shifted_total + s_b
        assert self.total is not None
        for row in filled:  # run after run: numpy's own order of additions over axis 0
            self.total += row

    def mean(self) -> NDArray[np.float64]:
        """Per step, the mean of the values; NaN at a step without any."""
        count, total = self._taken()
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / count, np.nan)

    def sd(self, ddof: int = 1) -> NDArray[np.float64]:
        """Per step, the standard deviation (``ddof`` 1: the sample sd); NaN where the count is
        not above ``ddof``."""
        count, _ = self._taken()
        assert self._m2 is not None
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > ddof, np.sqrt(self._m2 / (count - ddof)), np.nan)

    def _taken(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        if self.count is None or self.total is None:
            msg = "no runs taken in yet; call add() first"
            raise ValueError(msg)
        return self.count, self.total
