"""Errors of the robot stand-in: its arena, robot, recordings and trials."""

from __future__ import annotations

from metanav.core.errors import MetanavError, OptionError

__all__ = ["StandinError", "StandinOptionError"]


class StandinError(MetanavError):
    """A stand-in arena, robot, exploration or trial that cannot be set up as asked."""


class StandinOptionError(OptionError, StandinError):
    """A setting of the stand-in that cannot be used (``ExploreConfig``, ``RobotParams``, ...)."""
