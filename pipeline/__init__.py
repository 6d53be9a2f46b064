"""Recordings to tables: bags, pose sources and tf chains, ingest, the map, segmentation,
estimation, trial traces and the reality-gap report.

The stages' functions live in their modules (``pipeline.ingest.read.ingest``,
``pipeline.transitions.segment.segment``, ...): a package attribute of the same name would
hide the module.
"""

from __future__ import annotations

__all__: list[str] = []
