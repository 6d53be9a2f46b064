"""Recordings to tables: bags, pose sources and tf chains, ingest, the map, segmentation,
estimation, trial traces and the reality-gap report."""

from __future__ import annotations

from pipeline.ingest import IngestOptions, IngestSummary, ingest
from pipeline.trials import TrialsOptions, trials_from_bags, trials_from_logs

__all__: list[str] = [
    "IngestOptions",
    "IngestSummary",
    "TrialsOptions",
    "ingest",
    "trials_from_bags",
    "trials_from_logs",
]
