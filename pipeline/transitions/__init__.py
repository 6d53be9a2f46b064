"""Stage 2: poses and events -> the map of states, the completed actions and the transition
table."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.pipeline.transitions.estimate import (
        MapOptions,
        build_tables,
        transitions_from_bags,
    )
    from metanav.pipeline.transitions.steps import SegmentOptions
    from metanav.pipeline.transitions.topology import StateMap

_EXPORTS = {
    "MapOptions": "estimate",
    "SegmentOptions": "steps",
    "StateMap": "topology",
    "build_tables": "estimate",
    "transitions_from_bags": "estimate",
}

__all__ = [
    "MapOptions",
    "SegmentOptions",
    "StateMap",
    "build_tables",
    "transitions_from_bags",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
