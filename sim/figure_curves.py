"""What the figures plot of each agent's runs, reduced a chunk of runs at a time.

Panels A to C of the paper's figure 3 are per-step statistics over runs (the mean cumulative
reward and its sd, the mean cumulative cost, the mean probability of selecting each expert),
panel D two single runs, and the map a count per state: :class:`FigureCurves` holds those for
one agent, built by :func:`figure_curves` from its runs in chunks
(:func:`metanav.sim.curves.agent_chunks`), so that drawing the figures holds one chunk of runs at a
time whatever the number of runs. The per-step statistics are
:class:`metanav.sim.moments.StepMoments` (its docstring: the means are those of the whole (runs,
steps) arrays bit for bit, the sd agrees to rounding). :class:`StateVisits` is the map's count, per
segment and state, of the arbiter's decisions and of those MB took.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from metanav.sim.curves import AgentCurves, winner_mb
from metanav.sim.moments import StepMoments

__all__ = ["SINGLE_RUNS", "FigureCurves", "StateVisits", "figure_curves"]

#: Runs kept whole for panel D (the paper shows two).
SINGLE_RUNS = 2


@dataclass(frozen=True)
class FigureCurves:
    """One agent's curves as the figures plot them (per step over runs, and the first runs).

    The cumulative values are per run, as in :mod:`metanav.sim.figures`' panels: NaN (not recorded)
    counts as 0 before the cumulative sum; an unrecorded selection probability or winner counts
    as 0.5 (no preference).
    """

    agent: str
    n_runs: int
    n_steps: int
    reward: StepMoments
    """The cumulative reward."""
    cost_s: StepMoments
    """The cumulative measured cost of the inferences, in seconds."""
    cost_ops: StepMoments
    """The cumulative counted cost, in Bellman backups."""
    mc_s: StepMoments
    """The meta-controller's cumulative own cost (its arbitration), in seconds."""
    p_mb: StepMoments
    """P(select MB) by the criterion."""
    winner_mb: StepMoments
    """1 where MB won the step, 0 where another expert did."""
    cost_measured: bool
    """Whether any step's cost was measured (``cost_ns``): a replication under ``cost wall``."""
    mc_measured: bool
    """Whether any step's arbitration was timed (``mc_ns``)."""
    p_mb_recorded: bool
    """Whether any step recorded the criterion's probability (else panel C shows the winners)."""
    first_runs: AgentCurves
    """The first :data:`SINGLE_RUNS` runs (or fewer), whole, for panel D."""

    @classmethod
    def of(cls, curves: AgentCurves) -> FigureCurves:
        """The figures' curves of runs held whole."""
        return figure_curves([curves])

    def selection(self) -> tuple[NDArray[np.float64], str]:
        """Per step, the mean P(select MB) over runs: the criterion's probability where recorded,
        else the share of steps won; and what it is."""
        if self.p_mb_recorded:
            return self.p_mb.mean(), "criterion's probability"
        return self.winner_mb.mean(), "share of steps won"

    def first_runs_selection(self) -> NDArray[np.float64]:
        """Per step, P(select MB) in each of :attr:`first_runs`, of the same kind as
        :meth:`selection`'s."""
        rows = self.first_runs.p_mb if self.p_mb_recorded else self.first_runs.winner_mb
        return np.nan_to_num(rows, nan=0.5)


def _cumulative(values: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.cumsum(np.nan_to_num(values), axis=1)


def figure_curves(chunks: Iterable[AgentCurves]) -> FigureCurves:
    """Reduce one agent's runs, given in chunks in run order, to what the figures plot."""
    moments = {key: StepMoments() for key in ("reward", "cost_s", "cost_ops", "mc_s", "p", "won")}
    agent, n_runs, n_steps = "", 0, 0
    cost_measured = mc_measured = p_recorded = False
    kept: list[AgentCurves] = []
    for c in chunks:
        agent, n_steps = c.agent, c.n_steps
        n_runs += c.n_runs
        # the same operations on each run's row as on the whole (runs, steps) arrays
        moments["reward"].add(_cumulative(c.reward))
        moments["cost_s"].add(_cumulative(c.cost_ns / 1e9))
        moments["cost_ops"].add(_cumulative(c.cost_ops))
        moments["mc_s"].add(_cumulative(c.mc_ns / 1e9))
        moments["p"].add(np.nan_to_num(c.p_mb, nan=0.5))
        moments["won"].add(np.nan_to_num(c.winner_mb, nan=0.5))
        cost_measured |= not np.isnan(c.cost_ns).all()
        mc_measured |= not np.isnan(c.mc_ns).all()
        p_recorded |= not np.isnan(c.p_mb).all()
        wanted = SINGLE_RUNS - sum(k.n_runs for k in kept)
        if wanted > 0:
            kept.append(_runs_of(c, wanted))  # copies: not the whole chunk kept alive
    if not kept:
        msg = "no runs to draw; give at least one chunk of runs"
        raise ValueError(msg)
    return FigureCurves(
        agent=agent,
        n_runs=n_runs,
        n_steps=n_steps,
        reward=moments["reward"],
        cost_s=moments["cost_s"],
        cost_ops=moments["cost_ops"],
        mc_s=moments["mc_s"],
        p_mb=moments["p"],
        winner_mb=moments["won"],
        cost_measured=cost_measured,
        mc_measured=mc_measured,
        p_mb_recorded=p_recorded,
        first_runs=_first_runs(kept),
    )


_RUN_ARRAYS = ("runs", "reward", "winner_mb", "p_mb", "cost_ns", "cost_ops", "mc_ns", "learn_ns")


def _runs_of(c: AgentCurves, n: int) -> AgentCurves:
    """The first ``n`` runs of ``c``, copied."""
    rows = {name: getattr(c, name)[:n].copy() for name in _RUN_ARRAYS}
    return AgentCurves(agent=c.agent, other_expert=c.other_expert, **rows)


def _first_runs(kept: Sequence[AgentCurves]) -> AgentCurves:
    rows = {name: np.concatenate([getattr(c, name) for c in kept]) for name in _RUN_ARRAYS}
    return AgentCurves(agent=kept[0].agent, other_expert=kept[0].other_expert, **rows)


class StateVisits:
    """Per segment of the run (between changes) and per state, how many of the arbiter's
    decisions were taken there and how many of them MB took; taken in a chunk of rows at a time.
    """

    def __init__(self, bounds: Sequence[int], n_states: int) -> None:
        self.bounds = list(bounds)
        segments = len(self.bounds) - 1
        self.decisions = np.zeros((segments, n_states), dtype=np.int64)
        self.by_mb = np.zeros((segments, n_states), dtype=np.float64)

    def add(
        self, step: NDArray[np.int64], state: NDArray[np.int64], mb: NDArray[np.float64]
    ) -> None:
        """Take in decisions: the step and state of each, and 1.0 where MB took it (0.0 where
        another expert did)."""
        step, state = np.asarray(step, dtype=np.int64), np.asarray(state, dtype=np.int64)
        mb = np.asarray(mb, dtype=np.float64)
        width = max(self.decisions.shape[1], int(state.max(initial=-1)) + 1)
        if width > self.decisions.shape[1]:  # a state past the ones announced: widen
            extra = width - self.decisions.shape[1]
            self.decisions = np.pad(self.decisions, ((0, 0), (0, extra)))
            self.by_mb = np.pad(self.by_mb, ((0, 0), (0, extra)))
        segment = np.searchsorted(self.bounds, step, side="right") - 1
        inside = (segment >= 0) & (segment < len(self.bounds) - 1)
        cell = segment[inside] * width + state[inside]
        size = self.decisions.size
        self.decisions += np.bincount(cell, minlength=size).reshape(self.decisions.shape)
        self.by_mb += np.bincount(cell, weights=mb[inside], minlength=size).reshape(
            self.by_mb.shape
        )

    def share(self, segment: int, states: NDArray[np.int64]) -> tuple[Any, Any]:
        """For ``states``, in segment ``segment``: the number of decisions taken there and the
        share of them MB took (NaN where none was)."""
        width = self.decisions.shape[1]
        inside = (states >= 0) & (states < width)
        decisions = np.zeros(len(states), dtype=np.int64)
        by_mb = np.zeros(len(states))
        decisions[inside] = self.decisions[segment, states[inside]]
        by_mb[inside] = self.by_mb[segment, states[inside]]
        with np.errstate(invalid="ignore", divide="ignore"):
            return decisions, np.where(decisions > 0, by_mb / decisions, np.nan)

    def add_table(self, table: pa.Table) -> None:
        """Take in a chunk of the arbiter's traces (columns step, state, winner)."""
        mb, _ = winner_mb(table.column("winner"))
        self.add(
            table.column("step").to_numpy().astype(np.int64),
            table.column("state").to_numpy().astype(np.int64),
            np.nan_to_num(mb, nan=0.0),
        )
