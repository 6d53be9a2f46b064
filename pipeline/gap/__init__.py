"""The reality gap: trial recordings or logs -> trial traces, set against the simulated
replications in a report."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.pipeline.gap.trials import TrialsOptions, trials_from_bags, trials_from_logs

_EXPORTS = {
    "TrialsOptions": "trials",
    "trials_from_bags": "trials",
    "trials_from_logs": "trials",
}

__all__ = [
    "TrialsOptions",
    "trials_from_bags",
    "trials_from_logs",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
