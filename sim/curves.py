"""A replication's traces per agent, as (runs, steps) arrays: what summaries and figures read.

``traces.parquet`` (schema :data:`metanav.core.schemas.TRACES`) holds one row per step; for an
agent, :class:`AgentCurves` holds each value column as an array of shape (runs, steps), NaN
where a column was null or not recorded. :func:`load_curves` reads a replication's traces one
agent at a time (each read touches that agent's partition only); :func:`curve_chunks` reads one
agent a few runs at a time, so that a reduction over runs (the summary) holds a bounded number
of them whatever their number.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.agents.registry import canonical_order
from metanav.core.arrow_numpy import to_numpy
from metanav.core.traces import PART_FILE, read_traces, read_traces_table
from metanav.sim.errors import SimError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "AgentCurves",
    "CurveChunks",
    "RunChunks",
    "RunGrid",
    "WholeCurves",
    "agent_chunks",
    "curve_chunks",
    "curves_from_frame",
    "curves_from_table",
    "load_curves",
    "traces_agents",
    "winner_mb",
]


@dataclass(frozen=True)
class AgentCurves:
    """One agent's traces as (runs, steps) arrays; NaN where a column was null.

    ``winner_mb`` is 1.0 where MB won the step, 0.0 where another expert did, NaN without a winner.
    """

    agent: str
    runs: NDArray[np.int64]
    reward: NDArray[np.float64]
    winner_mb: NDArray[np.float64]
    p_mb: NDArray[np.float64]
    cost_ns: NDArray[np.float64]
    cost_ops: NDArray[np.float64]
    mc_ns: NDArray[np.float64]
    learn_ns: NDArray[np.float64]
    """The experts' learning, timed apart (the DQN's training steps); NaN where not measured."""
    other_expert: str = "MF"
    """The expert(s) that won where ``winner_mb`` is 0 (MF; DQN for the DQN agent)."""

    @property
    def n_runs(self) -> int:
        return int(self.reward.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.reward.shape[1])


def curves_from_frame(frame: pd.DataFrame) -> dict[str, AgentCurves]:
    """Arrange a traces frame (one row per step, any order) as :class:`AgentCurves` per agent.

    Every run of an agent must have the same steps ``0 .. T - 1``.
    """
    curves: dict[str, AgentCurves] = {}
    for agent, group in frame.groupby("agent", sort=False, observed=True):
        table = pa.Table.from_pandas(group.drop(columns="agent"), preserve_index=False)
        curves[str(agent)] = curves_from_table(str(agent), table)
    return curves


@dataclass(frozen=True)
class RunGrid:
    """Where each row of one agent's traces goes in a (runs, steps) array: the one arrangement of
    traces by run and step, for the curves here and for the reality gap's runs.

    Row ``i`` of the traces lands at ``(row[i], col[i])``: the rank of its run among ``runs``
    (sorted ids) and its step. A cell no row reaches stays NaN.
    """

    runs: NDArray[np.int64]
    n_steps: int
    row: NDArray[np.intp]
    col: NDArray[np.int64]

    @classmethod
    def of(cls, run: NDArray[np.int64], step: NDArray[np.int64], n_steps: int) -> RunGrid:
        """The grid of ``n_steps`` steps per run; every step must lie in ``0 .. n_steps - 1``."""
        runs = np.unique(run)
        return cls(runs, n_steps, np.searchsorted(runs, run), step)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.runs), self.n_steps

    def arrange(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """``values`` (one per row) as a (runs, steps) array, NaN where no row is."""
        out = np.full(self.shape, np.nan)
        out[self.row, self.col] = values
        return out


def winner_mb(winner: pa.ChunkedArray | pa.Array) -> tuple[NDArray[np.float64], list[str]]:
    """Per step, 1.0 where MB won, 0.0 where another expert did, NaN without a winner; and the
    other experts that won, sorted.

    A dictionary-encoded column (what :class:`CurveChunks` reads) is decoded through its
    dictionary; plain strings one by one. Neither loads ``pyarrow.compute`` (~0.1 s).
    """
    chunks = winner.chunks if isinstance(winner, pa.ChunkedArray) else [winner]
    parts: list[NDArray[np.float64]] = []
    seen: set[str] = set()
    for chunk in chunks:
        if pa.types.is_dictionary(chunk.type):
            names = [str(n) for n in chunk.dictionary.to_pylist()]
            index = to_numpy(chunk.indices)  # NaN at a null
            known = ~np.isnan(index) if index.dtype.kind == "f" else np.ones(len(index), bool)
            used = np.unique(index[known].astype(np.int64))
            seen.update(names[i] for i in used)
            is_mb = np.asarray([n == "MB" for n in names], dtype=np.float64)
            part = np.full(len(index), np.nan)
            part[known] = is_mb[index[known].astype(np.int64)]
        else:
            values = chunk.to_pylist()
            seen.update(str(v) for v in values if v is not None)
            part = np.asarray(
                [np.nan if v is None else float(str(v) == "MB") for v in values], dtype=np.float64
            )
        parts.append(part)
    flat = np.concatenate(parts) if parts else np.zeros(0)
    return flat, sorted(seen - {"MB"})


def curves_from_table(agent: str, table: pa.Table) -> AgentCurves:
    """One agent's traces (an Arrow table: run, step and the value columns) as arrays, in any
    row order; every run must have the steps ``0 .. T - 1`` once each."""
    run = to_numpy(table.column("run")).astype(np.int64)
    step = to_numpy(table.column("step")).astype(np.int64)
    runs = np.unique(run)
    if len(runs) == 0 or len(run) % len(runs):
        msg = f"agent {agent!r}: runs of different lengths; give complete traces"
        raise SimError(msg)
    n_steps = len(run) // len(runs)
    grid = RunGrid.of(run, step, n_steps)
    inside = (step >= 0) & (step < n_steps)
    cells = np.bincount(grid.row[inside] * n_steps + step[inside], minlength=len(runs) * n_steps)
    if not (inside.all() and (cells == 1).all()):
        msg = f"agent {agent!r}: each run must have the steps 0..{n_steps - 1} once each"
        raise SimError(msg)

    def column(name: str) -> NDArray[np.float64]:
        if name not in table.column_names:
            return np.full(grid.shape, np.nan)
        return grid.arrange(to_numpy(table.column(name)).astype(np.float64))

    others: list[str] = []
    mb = np.full(grid.shape, np.nan)
    if "winner" in table.column_names:
        flat, others = winner_mb(table.column("winner"))
        mb = grid.arrange(flat)
    return AgentCurves(
        agent=agent,
        runs=runs,
        reward=column("reward"),
        winner_mb=mb,
        p_mb=column("p_mb"),
        cost_ns=column("cost_ns"),
        cost_ops=column("cost_ops"),
        mc_ns=column("mc_ns"),
        learn_ns=column("learn_ns"),
        other_expert="/".join(others) or "MF",
    )


#: The columns that :class:`AgentCurves` are made of.
_CURVE_COLUMNS = [
    "run",
    "step",
    "reward",
    "winner",
    "p_mb",
    "cost_ns",
    "cost_ops",
    "mc_ns",
    "learn_ns",
]


def load_curves(traces: Path, agents: Sequence[str] | None = None) -> dict[str, AgentCurves]:
    """Read a replication's traces one agent at a time (each read touches its partition only)."""

    names = agents if agents is not None else _agents_in(traces)
    columns = _CURVE_COLUMNS
    curves: dict[str, AgentCurves] = {}
    for name in names:
        table = read_traces_table(traces, agents=[name], columns=columns)
        if table.num_rows == 0:
            msg = f"no traces of agent {name!r} in {str(traces)!r}"
            raise SimError(msg)
        curves[name] = curves_from_table(name, table)
    return curves


class CurveChunks:
    """One agent's runs in a replication's partition file, a few at a time, in run order.

    Made by :func:`curve_chunks` only for a file of one row group per run (what
    :func:`metanav.sim.replicate.replicate` writes), all runs of the same length, read from the
    file's footer: ``n_runs`` and ``n_steps`` are known before any run is read, and the columns it
    has (``names``).
    """

    def __init__(
        self,
        agent: str,
        path: Path,
        groups: list[int],
        n_steps: int,
        size: int,
        *,
        names: list[str],
    ) -> None:
        self.agent, self.path, self.n_steps = agent, path, n_steps
        self.n_runs = len(groups)
        self._groups, self._size, self._names = groups, size, names

    def __iter__(self) -> Iterator[AgentCurves]:
        for table in self.tables(_CURVE_COLUMNS):
            yield curves_from_table(self.agent, table)

    def tables(self, columns: Sequence[str]) -> Iterator[pa.Table]:
        """The same chunks of runs as Arrow tables of ``columns`` (those the file has); the
        winner as a dictionary: a few names, decoded once (:func:`winner_mb`)."""
        present = [c for c in columns if c in self._names]
        dictionary = [c for c in ("winner",) if c in present]
        file = pq.ParquetFile(self.path, read_dictionary=dictionary)
        for first in range(0, len(self._groups), self._size):
            chosen = self._groups[first : first + self._size]
            yield file.read_row_groups(chosen, columns=present)


class RunChunks(Protocol):
    """One agent's curves in chunks of runs, in run order, and their number of steps."""

    @property
    def n_steps(self) -> int: ...

    def __iter__(self) -> Iterator[AgentCurves]: ...


class WholeCurves:
    """An agent's curves held whole: one chunk."""

    def __init__(self, curves: AgentCurves) -> None:
        self.curves, self.n_steps = curves, curves.n_steps

    def __iter__(self) -> Iterator[AgentCurves]:
        yield self.curves


def agent_chunks(traces: Path, agent: str, runs_per_chunk: int = 10) -> CurveChunks | WholeCurves:
    """``agent``'s curves ``runs_per_chunk`` runs at a time (:func:`curve_chunks`), or whole
    (:func:`load_curves`) where the traces are not laid out for it."""
    chunks = curve_chunks(traces, agent, runs_per_chunk)
    return chunks if chunks is not None else WholeCurves(load_curves(traces, [agent])[agent])


def curve_chunks(traces: Path, agent: str, runs_per_chunk: int = 10) -> CurveChunks | None:
    """``agent``'s curves ``runs_per_chunk`` runs at a time, or None where the traces are not
    laid out for it (a single traces file, a row group that is not one whole run, runs of
    different lengths): :func:`load_curves` reads those whole."""
    path = Path(traces) / f"agent={agent}" / PART_FILE
    if not path.is_file():
        return None
    metadata = pq.ParquetFile(path).metadata
    names = metadata.schema.names
    if "run" not in names or metadata.num_row_groups == 0:
        return None
    column = names.index("run")
    by_run: dict[int, int] = {}
    lengths = set()
    for i in range(metadata.num_row_groups):
        group = metadata.row_group(i)
        stats = group.column(column).statistics
        if stats is None or not stats.has_min_max or stats.min != stats.max or stats.min in by_run:
            return None
        by_run[int(stats.min)] = i
        lengths.add(group.num_rows)
    if len(lengths) != 1:
        return None
    groups = [by_run[run] for run in sorted(by_run)]
    return CurveChunks(
        agent, path, groups, lengths.pop(), max(1, runs_per_chunk), names=list(names)
    )


def traces_agents(traces: Path) -> list[str]:
    """The agents of a replication's traces (or of a single traces file), in the canonical
    order."""
    return _agents_in(traces)


def _agents_in(traces: Path) -> list[str]:
    """The agents of a traces directory (from its partitions), or of a single traces file, in the
    canonical order."""
    traces = Path(traces)
    if traces.is_dir():
        found = sorted(p.name.removeprefix("agent=") for p in traces.glob("agent=*"))
        return canonical_order(found)

    return canonical_order(read_traces(traces, columns=["agent"])["agent"].unique().tolist())
