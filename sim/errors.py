"""Errors of the simulator: tables, tasks, the world and replications."""

from __future__ import annotations

from metanav.errors import MetanavError

__all__ = ["SimError", "TableError", "TaskError", "WorldFileError"]


class SimError(MetanavError):
    """Something the simulator was given cannot be run."""


class TableError(SimError):
    """A transition table that is malformed, or missing."""


class TaskError(SimError):
    """A task file that cannot be run on its table."""


class WorldFileError(TableError):
    """A JSON world file (the public implementation's format) that cannot be read."""
