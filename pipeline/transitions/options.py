"""The options of stage 2 that the command line shows in its help, in a module that imports only
the standard library: :class:`SegmentOptions` (how the pose stream is cut into actions,
:mod:`metanav.pipeline.transitions.steps`) and :data:`DEFAULT_SPACING` (the map's,
:mod:`metanav.pipeline.transitions.topology`). Both are re-exported where they are used.

Building ``metanav --help`` imports every command module; were these defaults read from the
modules that use them, the help would import pandas, pyarrow and scipy first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from metanav.pipeline.errors import StepsOptionError

__all__ = ["DEFAULT_SPACING", "INFER_BY", "SegmentOptions"]

#: Metres between centres by default (see :mod:`metanav.pipeline.transitions.topology` for the
# choice).
DEFAULT_SPACING = 0.7
#: What may delimit inferred actions (``SegmentOptions.infer_by``).
INFER_BY = ("auto", "pauses", "state-changes")


@dataclass(frozen=True)
class SegmentOptions:
    """How the pose stream is cut into actions (see :mod:`metanav.pipeline.transitions.steps`)."""

    infer: bool = False
    """Ignore recorded action commands; infer every action from the displacement."""
    smooth: float = 0.5
    """Seconds of the centred moving average of positions on which state changes are found."""
    settle: float = 3.0
    """At most this many seconds before a command are averaged to read the state there."""
    band: float = 0.003
    """Metres: a stop without a bump this close to the boundary ahead has crossed it."""
    dwell: float = 0.5
    """Seconds: without an action topic, a shorter pause does not end an action (and, cut at
    state changes, a shorter stay in a state is not one, unless ``dwell_distance`` says so)."""
    dwell_distance: float = 0.2
    """Metres: cut at state changes, a stay shorter than ``dwell`` is a state all the same if
    the robot travels this far in it (a robot driving through states faster than one per
    ``dwell``); jitter across a boundary travels a few centimetres. 0: ``dwell`` alone."""
    rest_speed: float = 0.02
    """Metres per second under which the base is not driving (inferred actions only)."""
    rest_turn: float = 0.05
    """Radians per second under which the base is not turning (inferred actions only)."""
    infer_from: str = "heading"
    """Inferred direction: "heading" (the base's yaw as it crosses) or "displacement"."""
    infer_by: str = "auto"
    """What delimits an inferred action: "pauses" (the decision layer's), "state-changes", or
    "auto": state changes for a bag whose robot crosses states mostly without pausing."""

    def __post_init__(self) -> None:
        if self.infer_from not in ("heading", "displacement"):
            msg = f"infer_from={self.infer_from!r} must be heading or displacement"
            raise StepsOptionError("infer_from", msg)
        if self.infer_by not in INFER_BY:
            msg = f"infer_by={self.infer_by!r} must be one of {', '.join(INFER_BY)}"
            raise StepsOptionError("infer_by", msg)
        for name in (
            "smooth",
            "settle",
            "band",
            "dwell",
            "dwell_distance",
            "rest_speed",
            "rest_turn",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                msg = f"{name}={value!r} must be a number >= 0"
                raise StepsOptionError(name, msg)
