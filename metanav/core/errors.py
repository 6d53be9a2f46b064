"""The root of every error metanav raises on purpose, and the errors of the shared artefacts.

Each package (``pipeline``, ``sim``, ``standin``, ...) has its own ``errors.py`` whose classes
derive from :class:`MetanavError`. The command line prints such an error as one line,
``error: <message>``, and exits non-zero; anything else is a bug and says so. A message names the
bad value with ``!r`` and says what to do about it.

A message names a function's argument or an option record's field as Python does, ``infer_by=``
(``infer_by='x' must be one of auto, pauses, state-changes``, ``pass salvage=True``), never as a
command-line flag: the command line shows these names as its flags (:mod:`metanav.cli._flags`).
"""

from __future__ import annotations

__all__ = [
    "ArtefactError",
    "EventsError",
    "MetanavError",
    "MetanavWarning",
    "ModelError",
    "OptionError",
    "OutputError",
    "PosesError",
    "SchemaError",
    "StatesError",
    "TableError",
    "TracesError",
]


class MetanavError(Exception):
    """An error meant for the user: its message is the whole explanation."""


class MetanavWarning(UserWarning):
    """A warning meant for the user, which the command line prints as one line,
    ``warning: <message>``."""


class OptionError(MetanavError, ValueError):
    """A value that an option record's field, or a function's argument, cannot take.

    Also a :class:`ValueError`, as scikit-learn's ``InvalidParameterError`` is: a Python user's
    ``except ValueError`` catches a refused value whichever library refused it (issue 22).

    ``argument`` is its Python name (``infer_by``); the message names it so, with the value:
    ``infer_by='x' must be one of auto, pauses, state-changes``. Each package derives its own
    (``metanav.pipeline.errors.StepsOptionError`` is an OptionError and a StepsError), so that
    ``except OptionError`` catches them all.
    """

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(message)
        self.argument = argument

    def __reduce__(self) -> tuple[type[OptionError], tuple[str, str]]:
        # raised in a worker process, it is pickled back to the parent with both arguments
        return type(self), (self.argument, str(self))


class SchemaError(MetanavError):
    """A metanav file of another schema, or of a newer version than this metanav knows."""


class OutputError(MetanavError):
    """An output could not be written."""


class ArtefactError(MetanavError):
    """A file passed between stages (poses, events, states, table, traces) that is missing,
    unreadable or malformed."""


class PosesError(ArtefactError):
    """A poses file (ingest's ``poses.parquet``) that cannot be read as poses."""


class EventsError(ArtefactError):
    """An events file (ingest's ``events.parquet``) that cannot be read as events."""


class StatesError(ArtefactError):
    """A map (``states.parquet``) that is missing, malformed, or has no states."""


class TableError(ArtefactError):
    """A transition table that is malformed, or missing."""


class ModelError(ArtefactError):
    """A transition model (``model.parquet``) that is malformed, missing, or not the table's."""


class TracesError(ArtefactError):
    """Traces (``metanav replicate``'s or ``metanav trials``'s) that are missing or unreadable."""
