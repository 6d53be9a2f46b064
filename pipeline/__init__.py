"""Recordings to tables, one subpackage per stage of the data flow.

- :mod:`metanav.pipeline.ingest`: bags of every format, pose sources and tf chains -> poses and
  events;
- :mod:`metanav.pipeline.transitions`: the map of states, the segmentation into actions and the
  estimate of the transition table;
- :mod:`metanav.pipeline.gap`: trial recordings or logs -> trial traces, and the reality-gap report.

The stages' functions live in their modules (``metanav.pipeline.ingest.read.ingest``,
``metanav.pipeline.transitions.segment.segment``, ...): a package attribute of the same name would
hide the module.
"""

from __future__ import annotations

__all__: list[str] = []
