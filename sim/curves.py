"""A replication's traces per agent, as (runs, steps) arrays: what summaries and figures read.

``traces.parquet`` (schema :data:`metanav.core.schemas.TRACES`) holds one row per step; for an
agent, :class:`AgentCurves` holds each value column as an array of shape (runs, steps), NaN
where a column was null or not recorded. :func:`load_curves` reads a replication's traces one
agent at a time (each read touches that agent's partition only).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from agents.registry import canonical_order
from metanav.core.traces import read_traces, read_traces_table
from sim.errors import SimError

__all__ = ["AgentCurves", "curves_from_frame", "curves_from_table", "load_curves"]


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


def curves_from_table(agent: str, table: pa.Table) -> AgentCurves:
    """One agent's traces (an Arrow table: run, step and the value columns) as arrays.

    Straight from Arrow to numpy: a replication's files are already in (run, step) order, so
    this is a reshape; any other order is sorted first.
    """
    run = table.column("run").to_numpy().astype(np.int64)
    step = table.column("step").to_numpy().astype(np.int64)
    n_steps = int(step.max()) + 1 if len(step) else 0
    order = None
    if len(run) > 1 and not (np.diff(run * n_steps + step) > 0).all():
        order = np.lexsort((step, run))
        run, step = run[order], step[order]
    runs = np.unique(run)
    if len(runs) == 0 or len(run) % len(runs):
        msg = f"agent {agent!r}: runs of different lengths; give complete traces"
        raise SimError(msg)
    shape = (len(runs), len(run) // len(runs))
    if not (step.reshape(shape) == np.arange(shape[1])).all():
        msg = f"agent {agent!r}: each run must have the steps 0..{shape[1] - 1} once each"
        raise SimError(msg)

    def column(name: str) -> NDArray[np.float64]:
        if name not in table.column_names:
            return np.full(shape, np.nan)
        values = table.column(name).cast(pa.float64()).to_numpy(zero_copy_only=False)
        values = np.asarray(values, dtype=np.float64)
        return (values if order is None else values[order]).reshape(shape)

    others: list[str] = []
    winner_mb = np.full(shape, np.nan)
    if "winner" in table.column_names:
        winner = table.column("winner").cast(pa.string())
        others = sorted({w for w in pc.unique(winner).to_pylist() if w is not None} - {"MB"})
        is_mb = pc.fill_null(pc.equal(winner, "MB"), False).to_numpy(zero_copy_only=False)
        missing = pc.is_null(winner).to_numpy(zero_copy_only=False)
        flat = np.where(missing, np.nan, is_mb.astype(np.float64))
        winner_mb = (flat if order is None else flat[order]).reshape(shape)
    return AgentCurves(
        agent=agent,
        runs=runs,
        reward=column("reward"),
        winner_mb=winner_mb,
        p_mb=column("p_mb"),
        cost_ns=column("cost_ns"),
        cost_ops=column("cost_ops"),
        mc_ns=column("mc_ns"),
        learn_ns=column("learn_ns"),
        other_expert="/".join(others) or "MF",
    )


def load_curves(traces: Path, agents: Sequence[str] | None = None) -> dict[str, AgentCurves]:
    """Read a replication's traces one agent at a time (each read touches its partition only)."""

    names = agents if agents is not None else _agents_in(traces)
    columns = [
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
    curves: dict[str, AgentCurves] = {}
    for name in names:
        table = read_traces_table(traces, agents=[name], columns=columns)
        if table.num_rows == 0:
            msg = f"no traces of agent {name!r} in {str(traces)!r}"
            raise SimError(msg)
        curves[name] = curves_from_table(name, table)
    return curves


def _agents_in(traces: Path) -> list[str]:
    """The agents of a traces directory (from its partitions), or of a single traces file, in the
    canonical order."""
    traces = Path(traces)
    if traces.is_dir():
        found = sorted(p.name.removeprefix("agent=") for p in traces.glob("agent=*"))
        return canonical_order(found)

    return canonical_order(read_traces(traces, columns=["agent"])["agent"].unique().tolist())
