"""The core every layer shares: errors, provenance and atomic output, progress, the on-disk
schemas, and one reader and writer per artefact. It imports nothing else of the project."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.core.errors import MetanavError
    from metanav.core.poses import read_poses
    from metanav.core.provenance import Provenance
    from metanav.core.table import TransitionTable

_EXPORTS = {
    "MetanavError": "errors",
    "Provenance": "provenance",
    "TransitionTable": "table",
    "read_poses": "poses",
}

__all__ = [
    "MetanavError",
    "Provenance",
    "TransitionTable",
    "read_poses",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
