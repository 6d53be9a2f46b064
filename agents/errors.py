"""The agents' errors: a parameter, a preset or an agent's name that they refuse.

:class:`AgentOptionError` is the project's :class:`~metanav.core.errors.OptionError` (so the
command line prints it as one ``error: ...`` line) and a :class:`ValueError` (so a Python user's
``except ValueError`` catches it too). ``argument`` is the Python name it refuses (``preset``,
``agents``, a parameter record's field). The agents import nothing else of metanav but this
module's base classes.
"""

from __future__ import annotations

from metanav.core.errors import OptionError

__all__ = ["AgentOptionError"]


class AgentOptionError(OptionError):
    """A value the agents cannot take: an unknown name, or a parameter out of its domain."""
