"""The topological map on disk, ``states.parquet`` (schema :data:`metanav.core.schemas.STATES`):
its one writer and its one reader.

One row per state: ``state`` (0 .. n - 1), the centre ``x``, ``y`` in the map's frame, and
``samples``, the poses that fell nearest to it. The frame and how the map was made live in the
provenance (:mod:`metanav.pipeline.transitions.topology` builds maps; the stand-in writes its own
centres in the same schema). :func:`read_states` refuses another schema or a newer version, a
file without these columns, a map without states, and states not numbered 0 .. n - 1 once each.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.core.atomic import write_parquet_atomic
from metanav.core.errors import StatesError
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import STATES

__all__ = ["STATES_FILE", "States", "read_states", "states_file", "write_states"]

STATES_FILE = "states.parquet"


@dataclass(frozen=True)
class States:
    """A map read back: the centres (state ``i`` at row ``i``), the poses counted in each state,
    and the file's provenance."""

    centres: NDArray[np.float64]
    """(n, 2): x, y of each state's centre."""
    samples: NDArray[np.int64]
    provenance: Provenance
    path: Path

    @property
    def n_states(self) -> int:
        return len(self.centres)


def states_file(path: Path) -> Path:
    """``path`` itself, or the ``states.parquet`` inside a folder."""
    path = Path(path)
    return path / STATES_FILE if path.is_dir() else path


def write_states(
    path: Path, centres: NDArray[np.float64], samples: NDArray[np.int64], provenance: Provenance
) -> Path:
    """Write the map ``centres`` (state ``i`` at row ``i``) with their ``samples`` to the file
    ``path``, atomically; returns ``path``."""
    provenance.schema, provenance.schema_version = STATES.name, STATES.version
    n = len(centres)
    table = pa.table(
        {
            "state": np.arange(n, dtype=np.int32),
            "x": centres[:, 0],
            "y": centres[:, 1],
            "samples": samples,
        },
        schema=STATES.arrow,
    )
    path = Path(path)
    write_parquet_atomic(table, path, provenance)
    return path


def read_states(path: Path) -> States:
    """Read a ``states.parquet`` (or the one in a folder), checked; see the module docstring."""
    path = states_file(path)
    if not path.exists():
        msg = f"no map at {str(path)!r}; give the states.parquet of `metanav transitions`"
        raise StatesError(msg)
    provenance = read_provenance(path, STATES.name, STATES.version)
    source = pq.ParquetFile(path)
    missing = [c for c in STATES.arrow.names if c not in source.schema_arrow.names]
    if missing:
        msg = (
            f"the map {str(path)!r} lacks the states columns {', '.join(missing)}; give the "
            "states.parquet of `metanav transitions`"
        )
        raise StatesError(msg)
    table = source.read(columns=STATES.arrow.names)
    if table.num_rows == 0:
        msg = f"the map {str(path)!r} has no states; build one with `metanav map POSES -o DIR`"
        raise StatesError(msg)
    state = table.column("state").to_numpy()
    if not np.array_equal(np.sort(state), np.arange(len(state))):
        msg = f"the map {str(path)!r} must number its states 0..{len(state) - 1}, once each"
        raise StatesError(msg)
    order = np.argsort(state)
    centres = np.column_stack(
        [table.column("x").to_numpy()[order], table.column("y").to_numpy()[order]]
    ).astype(np.float64)
    samples = table.column("samples").to_numpy().astype(np.int64)[order]
    return States(centres, samples, provenance, path)
