"""Errors of the pipeline: reading recordings, building tables, trial traces and the gap report.

An option record that refuses a value raises its stage's ``...OptionError``: both an
:class:`~metanav.core.errors.OptionError` (naming the Python argument) and the stage's error.
"""

from __future__ import annotations

from metanav.core.errors import MetanavError, OptionError

__all__ = [
    "BagError",
    "GapError",
    "GapOptionError",
    "IngestError",
    "IngestOptionError",
    "MapError",
    "MapOptionError",
    "ModelOptionError",
    "ModelsError",
    "NoPoseSourceError",
    "PipelineError",
    "StepsError",
    "StepsOptionError",
    "TopicError",
    "TrialsError",
    "UnknownTypeError",
]


class PipelineError(MetanavError):
    """A recording or table the pipeline was given cannot be processed."""


class GapError(PipelineError):
    """Trials and simulations that cannot be compared (another map, other agents, no overlap)."""


class GapOptionError(OptionError, GapError):
    """A setting of the gap report that cannot be used (``DynamicsOptions``)."""


class TrialsError(PipelineError):
    """Trial recordings or logs that cannot be made into trial traces."""


class IngestError(PipelineError):
    """Ingest cannot go on: the message names the input and the cause, and says what to do."""


class IngestOptionError(OptionError, IngestError):
    """An ingest option that cannot be used (``IngestOptions``)."""


class BagError(IngestError):
    """A recording is missing, is not a bag, or is truncated or corrupt."""


class TopicError(IngestError):
    """A topic asked for is not in the recording, or has a type ingest cannot use."""


class NoPoseSourceError(IngestError):
    """No topic or tf chain of the recording gives the robot's pose."""


class UnknownTypeError(IngestError):
    """A message type has no definition in the bag, the typestore or the ``msg_dir`` folder."""


class MapError(PipelineError):
    """A map that cannot be built or used: no poses, no states, a bad spacing, another frame."""


class MapOptionError(OptionError, MapError):
    """A map option that cannot make a map (``MapOptions``, the map builders)."""


class StepsError(PipelineError):
    """Poses and events that give no completed action, or events that cannot be segmented."""


class StepsOptionError(OptionError, StepsError):
    """A segmentation option that cannot be used (``SegmentOptions``)."""


class ModelsError(PipelineError):
    """Recordings that cannot fit or score a transition model, or a model that cannot be used."""


class ModelOptionError(OptionError, ModelsError):
    """A model option that cannot be used (folds, blocks, a model name)."""
