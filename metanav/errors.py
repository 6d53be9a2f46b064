"""The root of every error metanav raises on purpose.

Each package (``pipeline``, ``sim``, ...) has its own ``errors.py`` whose classes derive from
:class:`MetanavError`. The command line prints such an error as one line, ``error: <message>``,
and exits non-zero; anything else is a bug and says so. A message names the bad value with ``!r``
and says what to do about it.
"""

from __future__ import annotations

__all__ = ["MetanavError", "OutputError", "SchemaError"]


class MetanavError(Exception):
    """An error meant for the user: its message is the whole explanation."""


class SchemaError(MetanavError):
    """A metanav file of another schema, or of a newer version than this metanav knows."""


class OutputError(MetanavError):
    """An output could not be written."""
