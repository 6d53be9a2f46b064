"""Atomic output: every file and folder metanav writes appears whole, or not at all.

Two ways in, one rule (build beside the target, then rename into place, on one file system):

- A file (:func:`atomic_output`, and :func:`write_parquet_atomic`, :func:`write_json_atomic`,
  :class:`ParquetStream` on top of it) is written to a temporary file beside its target, which
  ``os.replace`` then puts in the target's place: a reader sees the old file or the new one.
- A folder, or a file that a library insists on creating itself (a bag: a ROS 2 bag is a folder,
  a ROS 1 or mcap one a file), is built in a hidden staging folder beside its place
  (:func:`staged_output`, :func:`staged_folder`; :func:`staged_outputs` for several made
  together) and swapped in. An old target that a rename cannot replace in one step (a folder,
  or a file where a folder goes) is first moved aside into the staging folder, and deleted with
  it only once the new one is in place: a crash in between leaves the old one in the hidden
  ``.NAME.*.tmp`` folder, never neither.

On failure the temporary file or the staging folder goes, and the target is as it was. Their
names carry the process id (``.NAME.PID.*.tmp``), so that those a killed run left are removed
by the next run writing the same output, each named in a :class:`StaleOutputWarning`.
Outputs get the usual mode under the umask (``0o666``/``0o777 & ~umask``), not the ``0600`` of a
temporary file. Nothing is fsynced (as before this module): a failed *run* leaves no partial
output; a power cut right after a rename is left to the file system's journal.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from metanav.core.errors import MetanavWarning, OutputError
from metanav.core.provenance import METADATA_KEY, Provenance

__all__ = [
    "ParquetStream",
    "StaleOutputWarning",
    "atomic_output",
    "staged_folder",
    "staged_output",
    "staged_outputs",
    "write_json_atomic",
    "write_parquet_atomic",
]


class StaleOutputWarning(MetanavWarning):
    """A temporary file or staging folder that a killed run left, removed by this one."""


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"cannot create the output folder {str(folder)!r}: {err.strerror}"
        raise OutputError(msg) from err


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def _remove_stale(parent: Path, name: str) -> None:
    """Remove the temporary files and staging folders of ``name`` that a killed run left.

    Each is named ``.NAME.PID.*.tmp`` after the process that made it, so one whose process is
    gone is nobody's (a live process of that number, even a reused one, keeps it: the safe
    side). Each removal is named in a :class:`StaleOutputWarning`.
    """
    prefix = f".{name}."
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in sorted(entries):
        if not (entry.name.startswith(prefix) and entry.name.endswith(".tmp")):
            continue
        pid = entry.name[len(prefix) :].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        warnings.warn(
            f"removed {str(entry)!r}, left by a run that was killed (pid {pid})",
            StaleOutputWarning,
            stacklevel=3,
        )


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it goes.

    Writing beside the target keeps the final ``os.replace`` on one file system, hence atomic.
    """
    path = Path(path)
    _make_folder(path.parent)
    _remove_stale(path.parent, path.name)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if tmp.is_file():  # mkstemp makes 0600 files; an output gets the usual mode
            tmp.chmod(0o666 & ~_umask())
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def _staging(parent: Path, name: str) -> Iterator[Path]:
    """A hidden folder ``parent/.NAME.*.tmp``, removed at the end whatever happened."""
    _make_folder(parent)
    _remove_stale(parent, name)
    try:
        staging = Path(
            tempfile.mkdtemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmp", dir=parent)
        )
    except OSError as err:
        msg = f"cannot write in the output folder {str(parent)!r}: {err.strerror}"
        raise OutputError(msg) from err
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _put_in_place(made: Path, target: Path, staging: Path) -> None:
    """Move ``made`` to ``target``. A file replaces a file in one rename; any other old target
    is first moved aside into ``staging`` (deleted with it, after the new one is in place)."""
    try:
        if target.is_dir() or (made.is_dir() and target.exists()):
            aside = Path(tempfile.mkdtemp(prefix=".old.", dir=staging))
            target.replace(aside / target.name)
        made.replace(target)
    except OSError as err:
        msg = f"cannot move the new {made.name!r} into place at {str(target)!r}: {err.strerror}"
        raise OutputError(msg) from err


@contextlib.contextmanager
def staged_output(path: Path) -> Iterator[Path]:
    """Yield a fresh path (it does not exist) in a staging folder beside ``path``; on success
    what the caller made there, a file or a folder, takes ``path``'s place.

    For writers that create their output themselves, such as rosbags' bag writers. The folder
    that holds the fresh path is the caller's scratch space too: all of it goes at the end.
    """
    path = Path(path)
    with _staging(path.parent, path.name) as staging:
        made = staging / path.name
        yield made
        if not (made.exists() or made.is_symlink()):
            msg = f"nothing was written for {str(path)!r}; the writer made no output"
            raise OutputError(msg)
        _put_in_place(made, path, staging)


@contextlib.contextmanager
def staged_folder(path: Path) -> Iterator[Path]:
    """Yield an empty folder in a staging folder beside ``path``; on success it becomes
    ``path`` (an old ``path`` is replaced whole)."""
    with staged_output(path) as made:
        made.mkdir(mode=0o777)  # the usual mode under the umask, not mkdtemp's 0700
        yield made


@contextlib.contextmanager
def staged_outputs(folder: Path) -> Iterator[Path]:
    """Yield a staging folder inside ``folder``; on success everything made in it takes the place
    of its namesake in ``folder``.

    For a stage that makes several outputs whose names it learns as it goes. On failure
    ``folder`` is as it was; where this made ``folder`` and it stayed empty, it goes too.
    """
    folder = Path(folder)
    made_folder = not folder.exists()
    try:
        with _staging(folder, "staging") as staging:
            yield staging
            made = sorted(staging.iterdir())  # before anything is moved aside into staging
            for entry in made:
                _put_in_place(entry, folder / entry.name, staging)
    except BaseException:
        if made_folder and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # a failed run leaves no trace, not even the folder it made
        raise


def write_parquet_atomic(
    table: pa.Table, path: Path, provenance: Provenance, row_group_size: int | None = None
) -> None:
    """Write ``table`` to ``path`` with ``provenance`` as its metadata, atomically."""
    table = table.replace_schema_metadata(provenance.with_schema(table.schema).metadata)
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp, row_group_size=row_group_size, compression="zstd")


def write_json_atomic(payload: Any, path: Path) -> None:
    """Write ``payload`` as indented JSON, atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=2, sort_keys=True, default=str) + "\n")


class ParquetStream:
    """A Parquet file written one row group at a time, so memory stays bounded; atomic on close.

    The provenance is written at the end, so a run's summary (rows dropped, time ranges lost) can
    go in it::

        with ParquetStream(out, schema, provenance) as stream:
            for batch in batches:
                stream.write(batch)
            provenance.summary["rows"] = stream.rows
    """

    def __init__(self, path: Path, schema: pa.Schema, provenance: Provenance) -> None:
        self.path = Path(path)
        self.schema = schema
        self.provenance = provenance
        self.rows = 0
        self._context = atomic_output(self.path)
        self._writer: pq.ParquetWriter | None = None

    def __enter__(self) -> ParquetStream:
        tmp = self._context.__enter__()
        self._writer = pq.ParquetWriter(tmp, self.schema, compression="zstd")
        return self

    def write(self, batch: pa.RecordBatch | pa.Table) -> None:
        """Append rows; an empty batch is skipped."""
        assert self._writer is not None, "ParquetStream used outside its `with` block"
        if batch.num_rows == 0:
            return
        if isinstance(batch, pa.RecordBatch):
            batch = pa.Table.from_batches([batch])
        if not batch.schema.equals(self.schema):  # a cast loads pyarrow.compute (~0.1 s)
            batch = batch.cast(self.schema)
        self._writer.write_table(batch)
        self.rows += batch.num_rows

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        assert self._writer is not None
        try:
            if exc_type is None:
                self._writer.add_key_value_metadata({METADATA_KEY: self.provenance.to_json()})
            self._writer.close()
        finally:
            self._context.__exit__(exc_type, exc, tb)
