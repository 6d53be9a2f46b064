"""Errors of the pipeline: reading recordings, building tables, trial traces and the gap report."""

from __future__ import annotations

from metanav.errors import MetanavError

__all__ = ["GapError", "PipelineError"]


class PipelineError(MetanavError):
    """A recording or table the pipeline was given cannot be processed."""


class GapError(PipelineError):
    """Trials and simulations that cannot be compared (another map, other agents, no overlap)."""
