"""Errors of the learned simulator: tasks, world files, the world and replications."""

from __future__ import annotations

from metanav.core.errors import MetanavError, TableError

__all__ = ["SimError", "TableError", "TaskError", "WorldFileError"]


class SimError(MetanavError):
    """Something the simulator was given cannot be run."""


class TaskError(SimError):
    """A task file that cannot be run on its table."""


class WorldFileError(TableError):
    """A JSON world file (the public implementation's format) that cannot be read."""
