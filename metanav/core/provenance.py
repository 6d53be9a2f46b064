"""Provenance: every file metanav writes says what made it (writing it atomically is
:mod:`metanav.core.atomic`'s part).

A Parquet output carries one file-level key/value entry, ``metanav``, holding JSON::

    {"schema": "transitions", "schema_version": 1, "metanav_version": "0.1.0",
     "created": "2026-12-12T10:00:00+00:00",
     "inputs": [{"path": "...", "size": 123, "sha256": "..."}],
     "parameters": {...}, "summary": {...}}

``schema`` and ``schema_version`` are checked on reading (:func:`read_provenance`): a file of
another schema, or of a newer version than this metanav knows, is refused with a clear message.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from metanav import __version__
from metanav.core.errors import SchemaError

__all__ = [
    "METADATA_KEY",
    "InputFile",
    "Provenance",
    "describe_inputs",
    "json_safe",
    "read_provenance",
    "sibling",
    "unmatched_siblings",
]

METADATA_KEY = b"metanav"
_CHUNK = 1 << 20


@dataclass(frozen=True)
class InputFile:
    """One input of a run, pinned by size and content hash."""

    path: str
    size: int
    sha256: str

    @classmethod
    def of(cls, path: Path) -> InputFile:
        """Hash a file, or every file below a directory (a ROS 2 bag is a folder)."""
        digest = hashlib.sha256()
        size = 0
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in files:
            if path.is_dir():
                digest.update(str(file.relative_to(path)).encode())
            with file.open("rb") as stream:
                while chunk := stream.read(_CHUNK):
                    digest.update(chunk)
                    size += len(chunk)
        return cls(path=str(path), size=size, sha256=digest.hexdigest())


def describe_inputs(paths: Sequence[Path]) -> list[InputFile]:
    """The provenance entries of several inputs, in the order given."""
    return [InputFile.of(Path(p)) for p in paths]


def sibling(path: Path) -> InputFile:
    """The entry of an input that lies beside the output it made (the map and the steps of a
    table): recorded by its bare name, so that :func:`unmatched_siblings` finds it beside the
    output wherever the folder goes."""
    made = InputFile.of(Path(path))
    return InputFile(Path(path).name, made.size, made.sha256)


def unmatched_siblings(path: Path, provenance: Provenance) -> list[tuple[str, str, str]]:
    """The inputs recorded by :func:`sibling` whose namesake beside ``path`` is another file:
    (name, recorded sha256, actual sha256). A sibling that is not there is not checked (a table
    copied alone is still a table)."""
    found = []
    for entry in provenance.inputs:
        if Path(entry.path).name != entry.path:  # a path elsewhere: an ordinary input
            continue
        beside = Path(path).parent / entry.path
        if beside == Path(path) or not beside.exists():
            continue
        if beside.stat().st_size != entry.size:
            found.append((entry.path, entry.sha256, "(another size)"))
            continue
        actual = InputFile.of(beside).sha256
        if actual != entry.sha256:
            found.append((entry.path, entry.sha256, actual))
    return found


@dataclass
class Provenance:
    """What made an output: its schema, the inputs, every parameter, and a summary of the run."""

    schema: str
    schema_version: int
    inputs: list[InputFile] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    metanav_version: str = __version__
    created: str = field(
        default_factory=lambda: _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    )

    def to_json(self) -> str:
        return json.dumps(
            {
                "schema": self.schema,
                "schema_version": self.schema_version,
                "metanav_version": self.metanav_version,
                "created": self.created,
                "inputs": [vars(i) for i in self.inputs],
                "parameters": self.parameters,
                "summary": self.summary,
            },
            sort_keys=True,
            default=str,
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> Provenance:
        raw = json.loads(text)
        return cls(
            schema=raw["schema"],
            schema_version=int(raw["schema_version"]),
            inputs=[InputFile(**i) for i in raw.get("inputs", [])],
            parameters=dict(raw.get("parameters", {})),
            summary=dict(raw.get("summary", {})),
            metanav_version=raw.get("metanav_version", "unknown"),
            created=raw.get("created", ""),
        )

    def with_schema(self, schema: pa.Schema) -> pa.Schema:
        """``schema`` with this provenance as its file-level metadata."""
        metadata = dict(schema.metadata or {})
        metadata[METADATA_KEY] = self.to_json().encode()
        return schema.with_metadata(metadata)


def read_provenance(path: Path, schema: str, max_version: int, min_version: int = 1) -> Provenance:
    """The provenance of a metanav Parquet file, checked against the schema the caller expects:
    its name, and a version from ``min_version`` (the oldest this metanav reads) to
    ``max_version``."""
    path = Path(path)
    try:
        metadata = pq.read_metadata(path).metadata or {}  # file-level key/value pairs
    except FileNotFoundError as err:
        msg = f"{str(path)!r} does not exist"
        raise SchemaError(msg) from err
    except (OSError, pa.ArrowInvalid) as err:
        msg = f"{str(path)!r} is not a Parquet file ({err}); give a file metanav wrote"
        raise SchemaError(msg) from err
    if METADATA_KEY not in metadata:
        msg = (
            f"{str(path)!r} has no metanav metadata: it was not written by metanav; "
            f"give the {schema} file of a metanav run"
        )
        raise SchemaError(msg)
    try:
        provenance = Provenance.from_json(metadata[METADATA_KEY])
    except (ValueError, KeyError, TypeError) as err:
        msg = (
            f"{str(path)!r} has damaged metanav metadata (no valid {err}); re-run the metanav "
            f"stage that wrote this {schema} file"
        )
        raise SchemaError(msg) from err
    if provenance.schema != schema:
        msg = (
            f"{str(path)!r} is a {provenance.schema!r} file, not a {schema!r} file; "
            f"give the {schema} output of metanav"
        )
        raise SchemaError(msg)
    if provenance.schema_version > max_version:
        msg = (
            f"{str(path)!r} has {schema} schema version {provenance.schema_version}, newer than "
            f"the {max_version} this metanav {__version__} knows; upgrade metanav"
        )
        raise SchemaError(msg)
    if provenance.schema_version < min_version:
        msg = (
            f"{str(path)!r} has {schema} schema version {provenance.schema_version}, older than "
            f"the {min_version} this metanav {__version__} reads; re-run the metanav stage that "
            "wrote it"
        )
        raise SchemaError(msg)
    return provenance


def json_safe(value: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``value`` that ``json.dumps`` takes (paths and numpy scalars as plain values)."""
    plain: dict[str, Any] = json.loads(json.dumps(dict(value), default=_plain))
    return plain


def _plain(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
