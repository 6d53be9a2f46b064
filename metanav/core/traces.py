"""Traces: a row per step of every run (schema :data:`metanav.core.schemas.TRACES`), the one
reader and writer of what ``metanav replicate`` and ``metanav trials`` write.

A replication's ``traces.parquet`` is a directory that pyarrow reads as one dataset,
hive-partitioned by agent (``agent=MB/part-0.parquet``, one row group per run, in run order), so
reading one agent's curves reads only its file; the ``agent`` column lives in the directory name.
It is written by :func:`replication_writer`, staged beside its place and swapped in whole.
Real trials are a single file of the same schema (:func:`write_traces`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa

from metanav.core.atomic import ParquetStream, staged_folder, write_parquet_atomic
from metanav.core.errors import TracesError
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import TRACES

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow.dataset as ds

# pyarrow.dataset (which imports pandas) and pandas are imported by the readers that need them:
# writing a replication and summarising it (metanav.sim.curves reads the partition files directly)
# do without both, ~0.5 s of a short run's start.

__all__ = [
    "FILE_SCHEMA",
    "PARTITION_SCHEMA",
    "PART_FILE",
    "TRACES_DIR",
    "read_traces",
    "read_traces_provenance",
    "read_traces_table",
    "replication_staging",
    "replication_writer",
    "traces_dataset",
    "traces_files",
    "write_traces",
]

TRACES_DIR = "traces.parquet"
#: The file of one agent's partition, ``agent=NAME/part-0.parquet``.
PART_FILE = "part-0.parquet"
#: The columns of one partition's file: all but ``agent``, which the partition's name holds.
FILE_SCHEMA = pa.schema([f for f in TRACES.arrow if f.name != "agent"])
#: The partition key of a replication's directory, ``agent=NAME`` (hive flavour).
PARTITION_SCHEMA = pa.schema([("agent", pa.string())])


def traces_dataset(path: Path) -> ds.Dataset:
    """The traces at ``path`` (a replication's directory or a single file) as a dataset."""
    import pyarrow.dataset as ds

    path = Path(path)
    if not path.exists():
        msg = f"no traces at {str(path)!r}; run `metanav replicate` first"
        raise TracesError(msg)
    if path.is_dir():
        partitioning = ds.partitioning(PARTITION_SCHEMA, flavor="hive")
        return ds.dataset(path, format="parquet", partitioning=partitioning)
    return ds.dataset(path, format="parquet")


def read_traces_table(
    path: Path,
    *,
    agents: Sequence[str] | None = None,
    runs: Sequence[int] | None = None,
    columns: Sequence[str] | None = None,
) -> pa.Table:
    """Traces as an Arrow table in the TRACES column order; ``agents``/``runs`` filter before
    reading (a filter on agents reads only their partitions).

    ``path`` is a replication's ``traces.parquet`` directory (or a single traces file, as real
    trials write).
    """
    import pyarrow.dataset as ds

    dataset = traces_dataset(path)
    wanted = [c for c in TRACES.arrow.names if columns is None or c in columns]
    condition = None
    if agents is not None:
        condition = ds.field("agent").isin(list(agents))
    if runs is not None:
        by_run = ds.field("run").isin([int(r) for r in runs])
        condition = by_run if condition is None else condition & by_run
    return dataset.to_table(columns=wanted, filter=condition)


def read_traces(
    path: Path,
    *,
    agents: Sequence[str] | None = None,
    runs: Sequence[int] | None = None,
    columns: Sequence[str] | None = None,
) -> pd.DataFrame:
    """:func:`read_traces_table` as a pandas frame."""
    table = read_traces_table(path, agents=agents, runs=runs, columns=columns)
    frame: pd.DataFrame = table.to_pandas()
    return frame


def traces_files(path: Path) -> list[Path]:
    """The Parquet files of the traces at ``path`` (a replication's directory, or one file)."""
    return sorted(path.glob("agent=*/*.parquet")) if path.is_dir() else [path]


def read_traces_provenance(path: Path) -> Provenance:
    """The provenance of a replication's traces (checked: schema ``traces``, known version)."""
    path = Path(path)
    if not path.exists():
        msg = f"no traces at {str(path)!r}; run `metanav replicate` into that folder first"
        raise TracesError(msg)
    files = traces_files(path)
    if not files:
        msg = f"{str(path)!r} holds no traces files; run `metanav replicate` first"
        raise TracesError(msg)
    return read_provenance(files[0], TRACES.name, TRACES.version)


# ------------------------------------------------------------------------------------ writing


@contextlib.contextmanager
def replication_writer(
    out_dir: Path, agents: Sequence[str], provenance: Provenance
) -> Iterator[dict[str, ParquetStream]]:
    """Write ``out_dir/traces.parquet``: one stream per agent (its partition's file, schema
    :data:`FILE_SCHEMA`), each :meth:`~ParquetStream.write` a row group.

    ``provenance`` goes into every file when the block ends, so a summary added to it inside the
    block is kept. The directory is built beside its place and swapped in whole at the end: a
    failed replication leaves the old traces as they were.
    """
    with replication_staging(out_dir, agents, provenance) as (streams, _scratch):
        yield streams


@contextlib.contextmanager
def replication_staging(
    out_dir: Path, agents: Sequence[str], provenance: Provenance
) -> Iterator[tuple[dict[str, ParquetStream], Path]]:
    """:func:`replication_writer`, and a scratch folder beside the staged traces (on the same
    file system, outside ``traces.parquet``), deleted with the staging whatever happens: where
    workers leave their runs for the streams to take up."""
    provenance.schema, provenance.schema_version = TRACES.name, TRACES.version
    with staged_folder(Path(out_dir) / TRACES_DIR) as staging, contextlib.ExitStack() as files:
        streams: dict[str, ParquetStream] = {}
        for agent in agents:
            path = staging / f"agent={agent}" / PART_FILE
            path.parent.mkdir()
            streams[agent] = files.enter_context(ParquetStream(path, FILE_SCHEMA, provenance))
        scratch = staging.parent / "runs"
        scratch.mkdir()
        yield streams, scratch


def write_traces(table: pa.Table, path: Path, provenance: Provenance) -> Path:
    """Write ``table`` (schema TRACES, ``agent`` included) as one traces file, atomically."""
    provenance.schema, provenance.schema_version = TRACES.name, TRACES.version
    path = Path(path)
    write_parquet_atomic(table.cast(TRACES.arrow), path, provenance)
    return path
