"""Recordings to tables: bags, pose sources and tf chains, ingest, the map, segmentation,
estimation, trial traces and the reality-gap report."""

from __future__ import annotations

from pipeline.estimate import MapOptions, build_tables, transitions_from_bags
from pipeline.ingest import IngestOptions, IngestSummary, ingest
from pipeline.segment import SegmentOptions
from pipeline.topology import StateMap
from pipeline.trials import TrialsOptions, trials_from_bags, trials_from_logs

__all__: list[str] = [
    "IngestOptions",
    "IngestSummary",
    "MapOptions",
    "SegmentOptions",
    "StateMap",
    "TrialsOptions",
    "build_tables",
    "ingest",
    "transitions_from_bags",
    "trials_from_bags",
    "trials_from_logs",
]
