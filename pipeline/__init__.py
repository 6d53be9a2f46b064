"""Recordings to tables: bags, pose sources and tf chains, ingest, the map, segmentation,
estimation, trial traces and the reality-gap report.

The stages' functions live in their modules (``pipeline.ingest.ingest``,
``pipeline.segment.segment``, ...): a package attribute of the same name would hide the module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.lazy import lazy_exports

if TYPE_CHECKING:
    from pipeline.estimate import MapOptions, build_tables, transitions_from_bags
    from pipeline.ingest import IngestOptions, IngestSummary
    from pipeline.segment import SegmentOptions
    from pipeline.topology import StateMap
    from pipeline.trials import TrialsOptions, trials_from_bags, trials_from_logs

_EXPORTS = {
    "IngestOptions": "ingest",
    "IngestSummary": "ingest",
    "MapOptions": "estimate",
    "SegmentOptions": "segment",
    "StateMap": "topology",
    "TrialsOptions": "trials",
    "build_tables": "estimate",
    "transitions_from_bags": "estimate",
    "trials_from_bags": "trials",
    "trials_from_logs": "trials",
}

__all__: list[str] = [
    "IngestOptions",
    "IngestSummary",
    "MapOptions",
    "SegmentOptions",
    "StateMap",
    "TrialsOptions",
    "build_tables",
    "transitions_from_bags",
    "trials_from_bags",
    "trials_from_logs",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
