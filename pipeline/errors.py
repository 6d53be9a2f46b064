"""Errors of the pipeline: reading recordings, building tables, trial traces and the gap report."""

from __future__ import annotations

from metanav.core.errors import MetanavError

__all__ = [
    "BagError",
    "GapError",
    "IngestError",
    "MapError",
    "NoPoseSourceError",
    "PipelineError",
    "StepsError",
    "TopicError",
    "TrialsError",
    "UnknownTypeError",
]


class PipelineError(MetanavError):
    """A recording or table the pipeline was given cannot be processed."""


class GapError(PipelineError):
    """Trials and simulations that cannot be compared (another map, other agents, no overlap)."""


class TrialsError(PipelineError):
    """Trial recordings or logs that cannot be made into trial traces."""


class IngestError(PipelineError):
    """Ingest cannot go on: the message names the input and the cause, and says what to do."""


class BagError(IngestError):
    """A recording is missing, is not a bag, or is truncated or corrupt."""


class TopicError(IngestError):
    """A topic asked for is not in the recording, or has a type ingest cannot use."""


class NoPoseSourceError(IngestError):
    """No topic or tf chain of the recording gives the robot's pose."""


class UnknownTypeError(IngestError):
    """A message type has no definition in the bag, the typestore or the --msg-dir folder."""


class MapError(PipelineError):
    """A map that cannot be built or used: no poses, no states, a bad spacing, another frame."""


class StepsError(PipelineError):
    """Poses and events that give no completed action, or events that cannot be segmented."""
