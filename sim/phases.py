"""The phases of expert selection — when MB leads, when MF takes over: one rule for every report.

Dromnelle et al. (2020), section 4.1 (SPEC, "What the paper found"): expert selection shows three
phases, again after the change — MF while exploring before the first reward, MB leading once the
reward is found, MF taking over (towards action 800) once it has learned from MB's
demonstrations. The replication summary (:mod:`metanav.sim.summary`) and the reality-gap report
(:mod:`metanav.pipeline.gap.compare`) both time them with :func:`phase_timing`, with the same
defaults.

The rule, in one segment of a run (from the start or a change to the next change or the end):

- the *MB share* at step t is the across-run mean of "MB won step t", over the runs that
  recorded a winner there (0 where none did) — :func:`mb_share`;
- it is smoothed with a centred moving average of ``window`` steps (:data:`WINDOW`) computed
  inside the segment only, the edges repeating the nearest value, so that no smoothing crosses a
  change — :func:`smoothed_share`;
- *MB leads* from the first step from which the smoothed share stays above ``threshold``
  (:data:`THRESHOLD`) for ``hold`` steps (:data:`HOLD`; or to the segment's end, if nearer);
- *MF takes over* from the first later step from which it stays below ``threshold`` as long.

Both phases must last ``hold`` steps: a phase is a stretch of the run, and a brief excursion of
the mean curve (a few runs at once) is not one. Were MB's lead the first crossing instead, an
excursion above the threshold while MF explores would start the MB phase, and the exploration
that follows would be timed as MF's takeover. ``hold=1`` gives the first crossings. A phase that
never happens is ``None``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import uniform_filter1d

from metanav.sim.phase_options import HOLD, THRESHOLD, WINDOW, check_phase_options  # re-exported

__all__ = [
    "HOLD",
    "THRESHOLD",
    "WINDOW",
    "Phases",
    "check_phase_options",
    "mb_share",
    "moving_average",
    "phase_timing",
    "rule_text",
    "smoothed_share",
]


class Phases(NamedTuple):
    """The steps (absolute) where MB's lead and MF's takeover begin; ``None``: never."""

    mb_leads: int | None
    mf_takes_over: int | None


def mb_share(winner_mb: ArrayLike) -> NDArray[np.float64]:
    """Per step, the across-run mean of ``winner_mb``, (runs, steps): 1.0 where MB won, 0.0 where
    another expert did, NaN where no winner was recorded (a 1-D array is one run); 0 where no run
    recorded one."""
    values = np.atleast_2d(np.asarray(winner_mb, dtype=np.float64))
    recorded = (~np.isnan(values)).sum(axis=0)
    total = np.nansum(values, axis=0)
    return np.asarray(np.where(recorded > 0, total / np.maximum(recorded, 1), 0.0))


def smoothed_share(winner_mb: ArrayLike, window: int = WINDOW) -> NDArray[np.float64]:
    """The MB share of one segment (:func:`mb_share`), centred moving average of ``window``
    steps; the edges repeat the nearest value."""
    share = mb_share(winner_mb)
    if share.size == 0:
        return share
    return moving_average(share, max(1, window))


def moving_average(values: NDArray[np.float64], size: int) -> NDArray[np.float64]:
    """Centred moving average of ``size`` points along the last axis, the edges extended with
    the nearest value (``scipy.ndimage.uniform_filter1d``, ``mode="nearest"``)."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] == 0:
        return values.copy()
    return np.asarray(uniform_filter1d(values, size, axis=-1, mode="nearest"))


def _first_sustained(condition: NDArray[np.bool_], hold: int) -> int | None:
    """The first index from which ``condition`` holds for ``hold`` steps (or to the end)."""
    n = len(condition)
    failures = np.concatenate([[0], np.cumsum(~condition)])
    ends = np.minimum(np.arange(n) + max(1, hold), n)
    ok = condition & (failures[ends] - failures[:n] == 0)
    found = np.flatnonzero(ok)
    return int(found[0]) if len(found) else None


def phase_timing(
    winner_mb: ArrayLike,
    start: int = 0,
    *,
    window: int = WINDOW,
    threshold: float = THRESHOLD,
    hold: int = HOLD,
) -> Phases:
    """MB's lead and MF's takeover in one segment (see the module docstring for the rule).

    ``winner_mb`` is the segment's (runs, steps) "MB won" of :func:`mb_share`; ``start`` is the
    segment's first step, added to the results.
    """
    smooth = smoothed_share(winner_mb, window)
    leads = _first_sustained(smooth > threshold, hold)
    if leads is None:
        return Phases(None, None)
    takes = _first_sustained(smooth[leads:] < threshold, hold)
    return Phases(start + leads, None if takes is None else start + leads + takes)


def rule_text(window: int = WINDOW, threshold: float = THRESHOLD, hold: int = HOLD) -> str:
    """The rule in a sentence, for the reports."""
    return (
        f"MB share = across-run mean of winner == MB, centred moving average of {window} steps "
        f"within each segment; MB leads = first step from which the share stays > {threshold} "
        f"for {hold} steps, MF takes over = first later step from which it stays < {threshold} "
        "as long"
    )
