"""Ingest's ``events.parquet`` (schema :data:`metanav.core.schemas.EVENTS`): its one writer and
its one reader.

An event is what a recording says besides the poses, one row each: an action command, a bumper
press or release, the robot's own state label, a reward, the winning expert, an inference time
(``kind``), with its ``value``, its log time ``t`` (ns), its ``bag`` and its ``topic``. Ingest
streams them out (:func:`events_stream`); the segmentation reads them back as arrays
(:func:`read_events`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.core.atomic import ParquetStream
from metanav.core.errors import EventsError
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import EVENTS

__all__ = ["EVENTS_FILE", "Events", "events_stream", "read_events"]

EVENTS_FILE = "events.parquet"
_READ = ("t", "kind", "value", "bag")  # the columns the segmentation uses


@dataclass(frozen=True)
class Events:
    """Events of ingest: time, kind, value and bag (as names), time-ordered within a bag."""

    t: NDArray[np.int64]
    kind: NDArray[np.str_]
    value: NDArray[np.float64]
    bag: NDArray[np.str_]

    @classmethod
    def empty(cls) -> Events:
        return cls(
            np.zeros(0, np.int64), np.zeros(0, "U1"), np.zeros(0, np.float64), np.zeros(0, "U1")
        )

    def select(self, kind: str, bag: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Times and values of one kind in one bag, sorted by time (stable)."""
        mask = (self.kind == kind) & (self.bag == bag)
        t, v = self.t[mask], self.value[mask]
        order = np.argsort(t, kind="stable")
        return t[order], v[order]


def events_stream(path: Path, provenance: Provenance) -> ParquetStream:
    """A :class:`ParquetStream` of events to ``path`` (use it as a ``with`` block): rows go out
    a row group at a time, the file appears whole at the end with ``provenance``."""
    provenance.schema, provenance.schema_version = EVENTS.name, EVENTS.version
    return ParquetStream(path, EVENTS.arrow, provenance)


def read_events(path: Path) -> Events:
    """Read an ``events.parquet`` of ingest (refuses other schemas and newer versions)."""
    path = Path(path)
    read_provenance(path, EVENTS.name, EVENTS.version)
    source = pq.ParquetFile(path)
    missing = [c for c in _READ if c not in source.schema_arrow.names]
    if missing:
        msg = f"{str(path)!r} lacks the events columns {', '.join(missing)}; re-run ingest"
        raise EventsError(msg)
    table = source.read(columns=list(_READ))
    return Events(
        t=table.column("t").to_numpy().astype(np.int64, copy=False),
        kind=np.asarray(table.column("kind").to_pylist(), dtype=str),
        value=table.column("value").to_numpy().astype(np.float64, copy=False),
        bag=np.asarray(table.column("bag").to_pylist(), dtype=str),
    )
