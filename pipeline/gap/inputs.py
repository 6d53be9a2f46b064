"""The reality-gap report's inputs: the real trials, the replications and the exploration
table, read and checked against each other (:mod:`metanav.pipeline.gap.compare` computes the report
from them).

The trials and the replications are traces (schema :data:`metanav.core.schemas.TRACES`): a file, or
a replication folder. The agent compared is the trials' only one (or ``--agent``), the change
step the replications' task's (or ``--change``); the trials must have been mapped onto the
exploration's own map (its ``states.parquet``), or their states would not be the table's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from numpy.typing import NDArray

from metanav.core.provenance import InputFile, Provenance
from metanav.core.states import STATES_FILE
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.core.traces import read_traces_provenance, traces_dataset, traces_files
from metanav.pipeline.errors import GapError, GapOptionError
from metanav.pipeline.gap.stats import DynamicsOptions
from metanav.pipeline.transitions.fold import same_centres
from metanav.sim.curves import RunGrid, winner_mb
from metanav.sim.phases import HOLD, WINDOW

__all__ = ["RECORDED", "GapInputs", "GapOptions", "Runs", "load_inputs", "traces_path"]

TRACES_NAME = "traces.parquet"
TRIALS_NAME = "trials.parquet"
RECORDED = ("winner", "p_mb", "h_mf", "h_mb", "cost_ns", "cost_ops", "mc_ns")


@dataclass(frozen=True)
class GapOptions:
    """Settings of the report; every one goes into metrics.json."""

    agent: str | None = None  #: the agent compared (default: the trials' only agent)
    change: int | None = None  #: the change step (default: the replications' task)
    dynamics: DynamicsOptions = field(default_factory=DynamicsOptions)
    resamples: int = 10000  #: bootstrap resamples for the differences
    band_resamples: int = 2000  #: resamples for the band of the mean of n simulated runs
    selection_resamples: int = 1000  #: bootstrap resamples for the takeover delay
    level: float = 0.95
    window: int = WINDOW  #: moving average of the MB share, steps (metanav.sim.phases)
    hold: int = HOLD  #: steps a selection phase must last (metanav.sim.phases)
    visitation_resamples: int = 9999
    seed: int = 0
    top: int = 20  #: pairs listed in the report
    #: k of the k-fold over the trials that judges folding them into the simulator (0: none)
    folds: int = 4
    fold_runs: int | None = None  #: simulated runs per fold (default: the replication's)

    def __post_init__(self) -> None:
        if self.change is not None and (
            isinstance(self.change, bool) or not isinstance(self.change, int) or self.change < 1
        ):
            msg = f"change={self.change!r} must be a step >= 1 (the task's change), or left out"
            raise GapOptionError("change", msg)
        if isinstance(self.folds, bool) or not isinstance(self.folds, int) or self.folds < 0:
            msg = f"folds={self.folds!r} must be 0 (no folded evaluation) or an integer >= 2"
            raise GapOptionError("folds", msg)
        if self.folds == 1:
            msg = "folds=1 holds out nothing: give 0 (no folded evaluation) or at least 2"
            raise GapOptionError("folds", msg)
        if self.fold_runs is not None and (
            isinstance(self.fold_runs, bool) or not isinstance(self.fold_runs, int)
            or self.fold_runs < 2
        ):  # fmt: skip
            msg = f"fold_runs={self.fold_runs!r} must be an integer >= 2 (simulated runs per fold)"
            raise GapOptionError("fold_runs", msg)


class Runs:
    """One agent's traces as (runs, steps) arrays over the first ``steps`` steps of every run
    (:class:`metanav.sim.curves.RunGrid`, as the replications' curves); NaN where a run lacks a
    step."""

    def __init__(self, frame: pd.DataFrame, steps: int) -> None:
        frame = frame[frame["step"] < steps].sort_values(["run", "step"], kind="stable")
        self.grid = RunGrid.of(
            frame["run"].to_numpy(np.int64), frame["step"].to_numpy(np.int64), steps
        )
        self.ids = self.grid.runs
        self.steps = steps
        self.frame = frame

    def matrix(self, column: str) -> NDArray[np.float64]:
        """Values of ``column`` as (runs, steps), NaN where null or absent."""
        if column == "winner_mb":
            winner = pa.array(self.frame["winner"].astype("string"), type=pa.string())
            return self.grid.arrange(winner_mb(winner)[0])
        values = pd.to_numeric(self.frame[column], errors="coerce").to_numpy(
            np.float64, na_value=np.nan
        )
        return self.grid.arrange(values)

    def recorded(self, column: str) -> float:
        """The fraction of steps where ``column`` is not null."""
        return float(self.frame[column].notna().mean()) if len(self.frame) else 0.0

    @property
    def n_runs(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class GapInputs:
    """The three inputs, read and checked against each other."""

    trials: pd.DataFrame
    sim: pd.DataFrame
    table: TransitionTable
    agent: str
    change: int | None
    paths: tuple[Path, Path, Path]
    trial_parameters: Mapping[str, Any]
    #: the replications' parameters (their world model among them)
    sim_parameters: Mapping[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------ input


def traces_path(path: Path) -> Path:
    """A traces file or dataset: ``path`` itself, or the trials/traces inside a folder."""
    path = Path(path)
    for name in (TRIALS_NAME, TRACES_NAME):
        if path.is_dir() and (path / name).exists():
            return path / name
    return path


def _read_traces(path: Path, what: str) -> tuple[pd.DataFrame, Provenance]:
    path = traces_path(path)
    if not (path.exists() and traces_files(path)):
        fix = "`metanav trials`" if what == "trials" else "`metanav replicate`"
        msg = f"no {what} traces at {str(path)!r}; make them with {fix}"
        raise GapError(msg)
    provenance = read_traces_provenance(path)
    frame = traces_dataset(path).to_table().to_pandas()
    missing = {"run", "agent", "step", "state", "next_state", "reward"} - set(frame)
    if missing:
        msg = (
            f"{str(path)!r} lacks the traces columns {sorted(missing)!r}, which every section of "
            "the report needs; give a traces file of `metanav trials` or `metanav replicate`"
        )
        raise GapError(msg)
    frame["agent"] = frame["agent"].astype(str)
    for column in (*RECORDED, "action"):  # what a log may lack: the report leaves out its part
        if column not in frame:
            frame[column] = pd.NA
    return frame, provenance


def _check_map(
    trial_parameters: Mapping[str, Any], table: TransitionTable, table_dir: Path
) -> None:
    trial_map = trial_parameters.get("map") or {}
    n_states = trial_map.get("n_states")
    if n_states is not None and int(n_states) != table.n_states:
        msg = (
            f"the trials were mapped on a map of {n_states!r} states, the table has "
            f"{table.n_states}: another map; map the trials with the exploration's "
            "states.parquet"
        )
        raise GapError(msg)
    states = table_dir / STATES_FILE if table_dir.is_dir() else table_dir.parent / STATES_FILE
    sha = trial_map.get("sha256")
    if (
        sha
        and states.exists()
        and InputFile.of(states).sha256 != sha
        and not same_centres(trial_map.get("path"), states)  # the map rewritten, same states
    ):
        msg = (
            f"the trials were mapped on {trial_map.get('path')!r}, not on the exploration's "
            f"map {str(states)!r}: another map; map the trials with that one"
        )
        raise GapError(msg)


def load_inputs(
    trials_path: Path, sim_dir: Path, table_dir: Path, options: GapOptions | None = None
) -> GapInputs:
    """Read and cross-check the trials, the replications and the exploration table."""
    options = options or GapOptions()
    table = TransitionTable.read(Path(table_dir))
    trials, trial_prov = _read_traces(Path(trials_path), "trials")
    sim, sim_prov = _read_traces(Path(sim_dir), "simulated")
    n_trials = int(trials["run"].nunique())
    if options.folds > n_trials:
        msg = (
            f"folds={options.folds!r} cannot cut {n_trials} trials into folds of at least one: "
            f"give at most {n_trials}, or 0 to skip the folded evaluation"
        )
        raise GapOptionError("folds", msg)
    real_agents = sorted(trials["agent"].unique())
    agent = options.agent
    if agent is None:
        if len(real_agents) != 1:
            msg = f"the trials hold the agents {real_agents!r}; choose one with agent=NAME"
            raise GapError(msg)
        agent = real_agents[0]
    elif agent not in real_agents:
        msg = f"the trials have no agent {agent!r}; they hold {real_agents!r}"
        raise GapError(msg)
    sim_agents = sorted(sim["agent"].unique())
    if agent not in sim_agents:
        msg = (
            f"the simulated replications have no agent {agent!r} (they hold {sim_agents!r}); "
            f"replicate {agent!r} on the table too"
        )
        raise GapError(msg)
    highest = int(max(trials["state"].max(), trials["next_state"].max()))
    if highest >= table.n_states:
        msg = (
            f"the trials visit state {highest!r}, the table has states 0..{table.n_states - 1}: "
            "the trials were mapped on another map; map them with the exploration's states.parquet"
        )
        raise GapError(msg)
    _check_map(trial_prov.parameters, table, Path(table_dir))
    sim_table = next((i for i in sim_prov.inputs if i.path.endswith(TABLE_FILE)), None)
    table_file = Path(table_dir) / TABLE_FILE if Path(table_dir).is_dir() else Path(table_dir)
    if sim_table is not None and InputFile.of(table_file).sha256 != sim_table.sha256:
        msg = (
            f"the replications ran on the table {sim_table.path!r}, not on {str(table_file)!r}; "
            "give the table they ran on, or replicate on this one"
        )
        raise GapError(msg)
    change = options.change
    if change is None:
        changes = sim_prov.parameters.get("change_steps") or []
        change = int(changes[0]) if changes else None
    steps = sim_prov.parameters.get("steps")
    if options.change is not None and isinstance(steps, int) and options.change >= steps:
        msg = (
            f"change={options.change!r} is not within the replications' {steps} steps: give the "
            "step of the task's change (the replications' own by default)"
        )
        raise GapOptionError("change", msg)
    return GapInputs(
        trials=trials[trials["agent"] == agent],
        sim=sim[sim["agent"] == agent],
        table=table,
        agent=agent,
        change=change,
        paths=(Path(trials_path), Path(sim_dir), Path(table_dir)),
        trial_parameters=trial_prov.parameters,
        sim_parameters=sim_prov.parameters,
    )


# ----------------------------------------------------------------------------- comparisons
