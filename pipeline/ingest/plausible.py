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

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["DEFAULT_MAX_SPEED", "TOLERANCE", "JumpCheck"]

#: m/s: faster than any ground robot this is meant for (a TurtleBot 2 drives at 0.7, a Jackal
#: at 2, a Husky at 1).
DEFAULT_MAX_SPEED = 5.0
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
        last = self._last.get(code)
        tt = np.concatenate([[last[0]], t]) if last else t
        xx = np.concatenate([[last[1]], x]) if last else x
        yy = np.concatenate([[last[2]], y]) if last else y
        fast = self._fast(np.diff(tt), np.diff(xx), np.diff(yy))
        if not last:
            fast = np.concatenate([[False], fast])
        bad = np.zeros(len(t), dtype=bool)
        if not fast.any():  # the usual case: nothing to resolve pose by pose
            self._last[code] = (int(t[-1]), float(x[-1]), float(y[-1]))
            return bad
        if not self.drop:
            self.flagged += int(fast.sum())
            self._last[code] = (int(t[-1]), float(x[-1]), float(y[-1]))
            return bad
        # Dropping: each pose against the last one kept, from the first jump on.
        first = int(np.argmax(fast))
        kept = (int(tt[first]), float(xx[first]), float(yy[first])) if last else None
        if not last:
            kept = (int(t[first - 1]), float(x[first - 1]), float(y[first - 1]))
        for i in range(first, len(t)):
            assert kept is not None
            jump = self._fast(
                np.array([t[i] - kept[0]]), np.array([x[i] - kept[1]]), np.array([y[i] - kept[2]])
            )[0]
            if jump:
                bad[i] = True
            else:
                kept = (int(t[i]), float(x[i]), float(y[i]))
        self.flagged += int(bad.sum())
        assert kept is not None
        self._last[code] = kept
        return bad

    def _fast(
        self, dt: NDArray[np.int64], dx: NDArray[np.float64], dy: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        reach = self.max_speed * np.maximum(dt, 0) * _NS + TOLERANCE
        fast: NDArray[np.bool_] = np.hypot(dx, dy) > reach
        return fast
