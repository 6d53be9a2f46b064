"""Errors of the learned simulator: tasks, world files, the world and replications."""

from __future__ import annotations

from metanav.core.errors import MetanavError, OptionError, TableError

__all__ = ["SimError", "SimOptionError", "TableError", "TaskError", "WorldFileError"]


class SimError(MetanavError):
    """Something the simulator was given cannot be run."""


class SimOptionError(OptionError, SimError):
    """An argument of a run or a replication that cannot be used (``replicate(runs=0)``)."""


class TaskError(SimError):
    """A task file that cannot be run on its table."""


class WorldFileError(TableError):
    """A JSON world file (the public implementation's format) that cannot be read."""
