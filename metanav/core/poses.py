"""Ingest's ``poses.parquet`` (schema :data:`metanav.core.schemas.POSES`): its one writer, and
its reader into arrays, what the map and the segmentation work on.

Ingest streams poses out a row group at a time (:func:`poses_stream`). :func:`read_poses`
checks the file's schema and version, refuses poses of mixed frames (one pose source per map),
and reads the columns row group by row group into arrays made once.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.core.atomic import ParquetStream
from metanav.core.errors import PosesError
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import POSES

__all__ = ["POSES_FILE", "Poses", "poses_stream", "read_poses"]

POSES_FILE = "poses.parquet"

_CHUNK = 1 << 17  # rows read at a time


@dataclass(frozen=True)
class Poses:
    """A pose stream in one frame, time-ordered within each bag; ``bag`` indexes ``bags``."""

    t: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    bag: NDArray[np.int32]
    bags: tuple[str, ...]
    frame: str
    source: Path | None = None
    yaw: NDArray[np.float64] | None = None  #: heading (rad), where the source gives it
    sessions: tuple[tuple[str, ...], ...] = ()  #: ingest's sessions (bags segmented as one)

    def __len__(self) -> int:
        return len(self.t)

    @cached_property
    def xy(self) -> NDArray[np.float64]:
        """Positions as one (N, 2) array, made once."""
        return np.column_stack([self.x, self.y])


def poses_stream(path: Path, provenance: Provenance) -> ParquetStream:
    """A :class:`ParquetStream` of poses to ``path`` (use it as a ``with`` block): rows go out a
    row group at a time, the file appears whole at the end with ``provenance``."""
    provenance.schema, provenance.schema_version = POSES.name, POSES.version
    return ParquetStream(path, POSES.arrow, provenance)


def read_poses(path: Path) -> Poses:
    """Read a ``poses.parquet`` of ingest; refuses other schemas, versions and mixed frames."""
    path = Path(path)
    provenance = read_provenance(path, POSES.name, POSES.version)
    names = ["t", "x", "y", "yaw", "frame", "bag"]
    try:
        source = pq.ParquetFile(path, read_dictionary=["frame", "bag"])
        missing = sorted(set(names) - set(source.schema_arrow.names))
        if missing:
            raise KeyError(", ".join(missing))
        n = source.metadata.num_rows
        t, yaw = np.empty(n, np.int64), np.empty(n, np.float64)
        xy = np.empty((n, 2), np.float64)
        frame_parts, bag_parts = [], []
        at = 0
        # row group by row group into arrays made once: no second copy of the whole table
        for batch in source.iter_batches(batch_size=_CHUNK, columns=names):
            m = batch.num_rows
            t[at : at + m] = batch.column("t").to_numpy()
            xy[at : at + m, 0] = batch.column("x").to_numpy()
            xy[at : at + m, 1] = batch.column("y").to_numpy()
            yaw[at : at + m] = batch.column("yaw").to_numpy()
            frame_parts.append(batch.column("frame"))
            bag_parts.append(batch.column("bag"))
            at += m
    except (pa.ArrowInvalid, KeyError) as err:
        msg = (
            f"{str(path)!r} lacks the poses columns t, x, y, yaw, frame, bag ({err}); re-run ingest"
        )
        raise PosesError(msg) from err
    frames = _dictionary(
        pa.chunked_array(frame_parts, type=source.schema_arrow.field("frame").type)
    )
    if len(frames[1]) > 1:
        msg = (
            f"{str(path)!r} mixes poses of the frames {frames[1]!r}; ingest one pose source "
            "so that all poses share one frame"
        )
        raise PosesError(msg)
    bag_codes, bags = _dictionary(
        pa.chunked_array(bag_parts, type=source.schema_arrow.field("bag").type)
    )
    poses = Poses(
        t=t,
        x=xy[:, 0],
        y=xy[:, 1],
        bag=bag_codes,
        bags=bags,
        frame=frames[1][0] if frames[1] else "",
        source=path,
        yaw=yaw,
        sessions=tuple(tuple(group) for group in provenance.summary.get("sessions", ())),
    )
    poses.__dict__["xy"] = xy  # the cached (N, 2) positions are the arrays read
    return poses


def _dictionary(column: pa.ChunkedArray) -> tuple[NDArray[np.int32], tuple[str, ...]]:
    """Codes into the sorted values that rows use, whatever the chunks' own dictionaries."""
    values = sorted({v for chunk in column.chunks for v in chunk.dictionary.to_pylist()})
    index = {v: i for i, v in enumerate(values)}
    parts = []
    for chunk in column.chunks:
        remap = np.array([index[v] for v in chunk.dictionary.to_pylist()], dtype=np.int32)
        parts.append(remap[chunk.indices.to_numpy(zero_copy_only=False)])
    codes = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int32)
    used = np.unique(codes)
    renumber = np.zeros(len(values), dtype=np.int32)
    renumber[used] = np.arange(len(used), dtype=np.int32)
    return renumber[codes], tuple(values[i] for i in used.tolist())
