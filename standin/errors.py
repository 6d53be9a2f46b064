"""Errors of the robot stand-in: its arena, robot, recordings and trials."""

from __future__ import annotations

from metanav.core.errors import MetanavError

__all__ = ["StandinError"]


class StandinError(MetanavError):
    """A stand-in arena, robot, exploration or trial that cannot be set up as asked."""
