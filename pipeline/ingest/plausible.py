"""Pose plausibility: a pose reached from the one before it faster than a ground robot can move.

A bit flip that changes a value but not the message count (x doubled, a coordinate's exponent
hit) leaves a well-formed message and a stamp in order; no checksum of ROS 1, sqlite3 or MCAP
catches it. What does is the motion it implies: to stand there, the robot would have had to jump.
:class:`JumpCheck` compares each pose with the previous one of the same bag and flags a jump
when the distance exceeds ``max_speed`` × the time between them plus :data:`TOLERANCE` (position
noise, and the few centimetres a SLAM correction moves a tf-composed pose). Flagged jumps are
counted (``IngestSummary.jumps``, and a warning); with ``drop=True`` the jumping poses are dropped
(counted under ``dropped["implausible_jump"]``) and each later pose is compared with the last one
kept, so one bad pose costs one pose, not the stream after it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.pipeline.ingest.options import DEFAULT_MAX_SPEED  # re-exported: was defined here

__all__ = ["DEFAULT_MAX_SPEED", "TOLERANCE", "JumpCheck"]

#: m: a jump must exceed this on top of ``max_speed`` × dt.
TOLERANCE = 0.1

_NS = 1e-9


@dataclass
class JumpCheck:
    """Flags (or drops) poses that jump; keeps the last pose of each bag across batches."""

    max_speed: float = DEFAULT_MAX_SPEED
    drop: bool = False
    flagged: int = 0
    _last: dict[int, tuple[int, float, float]] = field(default_factory=dict)

    def check(
        self,
        t: NDArray[np.int64],
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        bag: NDArray[np.integer],
    ) -> NDArray[np.bool_]:
        """The poses to drop (all False unless ``drop``); rows are time-ordered within a bag."""
        dropped = np.zeros(len(t), dtype=bool)
        for code in np.unique(bag).tolist():
            rows = np.flatnonzero(bag == code)
            bad = self._bag(int(code), t[rows], x[rows], y[rows])
            if self.drop:
                dropped[rows[bad]] = True
        return dropped

    def _bag(
        self, code: int, t: NDArray[np.int64], x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        # a bag's first pose is its own reference
        last = self._last.get(code, (int(t[0]), float(x[0]), float(y[0])))
        tt = np.concatenate([[last[0]], t])
        xx = np.concatenate([[last[1]], x])
        yy = np.concatenate([[last[2]], y])
        # pose i against the one before it (the previous batch's last for pose 0)
        fast = np.hypot(np.diff(xx), np.diff(yy)) > self._reach(np.diff(tt))
        bad = np.zeros(len(t), dtype=bool)
        if not self.drop or not fast.any():  # flagging, or the usual case: nothing to resolve
            self.flagged += int(fast.sum())
            self._last[code] = (int(t[-1]), float(x[-1]), float(y[-1]))
            return bad
        # Dropping: each pose from the first jump on against the last one kept.
        first = int(np.argmax(fast))
        kept_t, kept_x, kept_y = int(tt[first]), float(xx[first]), float(yy[first])
        for i in range(first, len(t)):
            if math.hypot(x[i] - kept_x, y[i] - kept_y) > self._reach(int(t[i]) - kept_t):
                bad[i] = True
            else:
                kept_t, kept_x, kept_y = int(t[i]), float(x[i]), float(y[i])
        self.flagged += int(bad.sum())
        self._last[code] = (kept_t, kept_x, kept_y)
        return bad

    def _reach(self, dt_ns: Any) -> Any:
        """How far the robot can move in ``dt_ns`` (an array or a number of ns), noise included."""
        return self.max_speed * np.maximum(dt_ns, 0) * _NS + TOLERANCE
