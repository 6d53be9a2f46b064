"""Stage 1: recordings of every format -> poses and events (Parquet)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.pipeline.ingest.options import IngestOptions
    from metanav.pipeline.ingest.read import IngestSummary, ingest

_EXPORTS = {
    "IngestOptions": "options",
    "IngestSummary": "read",
    "ingest": "read",
}

__all__ = [
    "IngestOptions",
    "IngestSummary",
    "ingest",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
