"""The time-order rule for pose stamps: isolated outlier stamps go, the stream around them stays.

A damaged stamp (a flipped high bit puts a pose 388 days ahead; a zeroed one puts it at 0)
used to be kept, and every good pose after it dropped as ``out_of_order`` against it. Here a
pose's stamp is compared with the median of the stamps around it, :data:`WINDOW` on each
side: a stamp farther from that median than the gap ``max(MIN_GAP_NS, 4 * WINDOW * dt)``
(``dt`` the median step between stamps) is an outlier, dropped and counted
(``outlier_stamp``). A real jump of the clock (a pause in the recording, bags that follow one
another) is kept: the stamps after it agree with each other, so that each lies near the median
of its own window. Up to :data:`WINDOW` consecutive outliers are caught.

Deviations a reader should know of: the stamps of one batch are judged with the last kept
stamps of the batch before as their left context, but without the next batch, so the last
:data:`WINDOW` poses of a batch are judged on the stamps before them only; a real clock jump
within :data:`WINDOW` poses of the start of a stream or of the end of a batch (1 in 16 384 poses
by default) then drops those few poses as ``outlier_stamp``. They are counted, not lost silently.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

__all__ = ["MIN_GAP_NS", "WINDOW", "StampOutliers"]

#: Neighbours on each side a stamp is compared with.
WINDOW = 5
#: A stamp nearer than this (ns) to the median of its neighbours is never an outlier.
MIN_GAP_NS = 1_000_000_000


class StampOutliers:
    """Flags isolated outlier stamps, batch by batch, keeping the last kept stamps as context."""

    def __init__(self) -> None:
        self.context = np.zeros(0, np.int64)
        self.step_ns: float | None = None

    def flag(self, t: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which of the stamps ``t`` (in arrival order) are outliers."""
        n = len(t)
        out = np.zeros(n, bool)
        full = np.concatenate([self.context, t])
        width = 2 * WINDOW + 1
        if len(full) < width:
            self.context = full[-2 * WINDOW :]
            return out
        steps = np.diff(full)
        steps = steps[steps > 0]
        if len(steps):
            self.step_ns = float(np.median(steps))
        if self.step_ns is None:
            self.context = full[-2 * WINDOW :]
            return out
        gap = max(MIN_GAP_NS, 4 * WINDOW * self.step_ns)
        windows = sliding_window_view(full, width)
        median = np.empty(len(full))
        median[WINDOW : len(full) - WINDOW] = np.median(windows, axis=1)
        median[:WINDOW] = np.median(windows[0])  # the start: the stamps after it
        for i in range(len(full) - WINDOW, len(full)):  # the end: the stamps before it
            median[i] = np.median(full[i - 2 * WINDOW : i + 1])
        outlier = np.abs(full - median) > gap
        outlier[: len(self.context)] = False  # the context was judged with its own batch
        self.context = full[~outlier][-2 * WINDOW :]
        out[:] = outlier[len(full) - n :]
        return out
