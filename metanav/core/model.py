"""A learned simulator with a hidden state: ``model.parquet``, its writer and its reader.

The paper's simulator steps on the map's states (:class:`metanav.core.table.TransitionTable`).
A richer model (:mod:`metanav.pipeline.transitions.models`) steps on hidden states h = (context,
state) and shows the agent only h's state, as the robot shows only where it is on the map. On disk
it is a long table of the hidden transitions with integer weights (schema
:data:`metanav.core.schemas.MODEL`); hidden states ``0 .. S-1`` are the map's states with no
context, where a run starts and where a reset puts the robot.

A model belongs to one table: it lies beside ``transitions.parquet`` and its provenance holds
that table's sha256, which :func:`read_model` checks, so a model and a table of different runs
are refused rather than mixed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.core.atomic import write_parquet_atomic
from metanav.core.errors import ModelError
from metanav.core.provenance import InputFile, Provenance, read_provenance
from metanav.core.schemas import MODEL
from metanav.core.table import TABLE_FILE, TransitionTable

__all__ = ["MODEL_FILE", "LatentModel", "read_model"]

MODEL_FILE = "model.parquet"


@dataclass(frozen=True)
class LatentModel:
    """Weights over hidden states and what each hidden state shows.

    ``hidden`` holds the weights w(h, a, h') as a count table over the hidden states (an
    untried hidden pair leaves the robot where it is, as in the paper's table); ``observe[h]``
    is the map's state h shows, ``context[h]`` its context (-1: none). ``kind`` names the model
    (``prev-state``, ``entry``, ...), ``kappa`` and ``beta`` its smoothing.
    """

    kind: str
    hidden: TransitionTable
    observe: NDArray[np.int64]
    context: NDArray[np.int64]
    n_states: int
    kappa: int = 0
    beta: int = 0
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        observe = np.asarray(self.observe, dtype=np.int64)
        n_hidden = self.hidden.n_states
        if observe.shape != (n_hidden,) or np.asarray(self.context).shape != (n_hidden,):
            msg = f"a model of {n_hidden} hidden states needs a state and a context for each"
            raise ModelError(msg)
        if n_hidden < self.n_states or not np.array_equal(
            observe[: self.n_states], np.arange(self.n_states)
        ):
            msg = f"a model's first {self.n_states} hidden states must be the map's states"
            raise ModelError(msg)
        if observe.min(initial=0) < 0 or observe.max(initial=0) >= self.n_states:
            msg = f"a model's hidden states must show states 0..{self.n_states - 1}"
            raise ModelError(msg)
        object.__setattr__(self, "observe", observe)
        object.__setattr__(self, "context", np.asarray(self.context, dtype=np.int64))

    @property
    def n_hidden(self) -> int:
        return self.hidden.n_states

    @property
    def n_actions(self) -> int:
        return self.hidden.n_actions

    def write(self, directory: Path, provenance: Provenance) -> Path:
        """Write ``directory/model.parquet`` atomically; returns its path."""
        provenance.schema, provenance.schema_version = MODEL.name, MODEL.version
        provenance.summary.update(
            {
                "model": self.kind,
                "kappa": self.kappa,
                "beta": self.beta,
                "n_states": self.n_states,
                "n_actions": self.n_actions,
                "n_hidden": self.n_hidden,
                "observe": self.observe.tolist(),
                "context": self.context.tolist(),
            }
        )
        if self.extra:
            provenance.parameters.setdefault("model_extra", dict(self.extra))
        counts = self.hidden.counts
        h, a, h2 = np.nonzero(counts)
        weights = counts[h, a, h2]
        totals = counts.sum(axis=2)[h, a]
        rows = pa.table(
            {
                "hidden": pa.array(h, pa.int32()),
                "context": pa.array(self.context[h], pa.int32()),
                "state": pa.array(self.observe[h], pa.int32()),
                "action": pa.array(a, pa.int8()),
                "next_hidden": pa.array(h2, pa.int32()),
                "next_state": pa.array(self.observe[h2], pa.int32()),
                "weight": pa.array(weights, pa.int64()),
                "probability": pa.array(weights / totals, pa.float64()),
            },
            schema=MODEL.arrow,
        )
        path = Path(directory) / MODEL_FILE
        write_parquet_atomic(rows, path, provenance)
        return path


def _integer(summary: Mapping[str, Any], key: str, path: Path, low: int = 0) -> int:
    value = summary.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        msg = f"{str(path)!r}: its metadata gives {key} {value!r}; expected an integer >= {low}"
        raise ModelError(msg)
    return value


def read_model(path: Path, table_path: Path | None = None) -> LatentModel:
    """Read ``model.parquet`` (or the one in a folder), checked against the table it belongs to
    (``table_path``, default the ``transitions.parquet`` beside it)."""
    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.exists():
        msg = (
            f"no model at {str(path)!r}; make one with `metanav transitions --model auto` "
            "(or name another model)"
        )
        raise ModelError(msg)
    provenance = read_provenance(path, MODEL.name, MODEL.version)
    summary = provenance.summary
    n_states = _integer(summary, "n_states", path, 1)
    n_actions = _integer(summary, "n_actions", path, 1)
    n_hidden = _integer(summary, "n_hidden", path, n_states)
    observe = np.asarray(summary.get("observe", []), dtype=np.int64)
    context = np.asarray(summary.get("context", []), dtype=np.int64)
    with pq.ParquetFile(path) as file:
        rows = file.read()
    if rows.schema.remove_metadata() != MODEL.arrow:
        msg = f"{str(path)!r} is not a model file: its columns are {rows.schema.names!r}"
        raise ModelError(msg)
    h = rows["hidden"].to_numpy().astype(np.int64)
    a = rows["action"].to_numpy().astype(np.int64)
    h2 = rows["next_hidden"].to_numpy().astype(np.int64)
    w = rows["weight"].to_numpy().astype(np.int64)
    if len(h) and (
        min(h.min(), h2.min()) < 0 or max(h.max(), h2.max()) >= n_hidden
        or a.min() < 0 or a.max() >= n_actions or w.min() <= 0
    ):  # fmt: skip
        msg = f"{str(path)!r}: a row lies outside its {n_hidden} hidden states or has no weight"
        raise ModelError(msg)
    counts = np.zeros((n_hidden, n_actions, n_hidden), dtype=np.int64)
    np.add.at(counts, (h, a, h2), w)
    model = LatentModel(
        str(summary.get("model", "?")),
        TransitionTable(counts),
        observe,
        context,
        n_states,
        kappa=_integer(summary, "kappa", path),
        beta=_integer(summary, "beta", path),
        extra=provenance.parameters.get("model_extra", {}),
    )
    if len(h) and not np.array_equal(rows["state"].to_numpy(), model.observe[h]):
        msg = f"{str(path)!r}: its rows' states disagree with its hidden states"
        raise ModelError(msg)
    table_file = Path(table_path) if table_path is not None else path.parent / TABLE_FILE
    if table_file.is_dir():
        table_file = table_file / TABLE_FILE
    _check_table(path, provenance, table_file)
    return model


def _check_table(path: Path, provenance: Provenance, table_file: Path) -> None:
    """Refuse a model made beside another table than ``table_file``."""
    recorded = [i for i in provenance.inputs if Path(i.path).name == TABLE_FILE]
    if not recorded:
        return
    if not table_file.exists():
        msg = f"{str(path)!r} belongs to a table, and there is none at {str(table_file)!r}"
        raise ModelError(msg)
    actual = InputFile.of(table_file).sha256
    if actual != recorded[0].sha256:
        msg = (
            f"{str(path)!r} was made with another table than {str(table_file)!r} (sha256 "
            f"{recorded[0].sha256[:12]}, not {actual[:12]}): run `metanav transitions "
            "--model ...` again on this folder"
        )
        raise ModelError(msg)
