"""The reality-gap report: real trials against the exploration table and the replications.

``metanav gap --trials TRIALS --sim SIM_DIR --table TABLE_DIR -o REPORT_DIR`` (SPEC,
"Replications, figures, reality gap"; the paper's figure 4 sets 10 real runs of MC-EC against
100 simulated ones: lower reward and higher cost on the robot, the same shape, and MF's takeover
about 300 actions later). Three comparisons, each saying how many runs and steps it rests on:

1. Performance and cost — cumulative reward and inference cost per run, the real mean against the
   simulated mean and two 95 % bands (where 95 % of single simulated runs lie, and where the mean
   of as many simulated runs as there are real ones lies: the right reference for a real mean);
   the real-minus-simulated difference at the change and at the end with a bootstrap CI; a
   Mann–Whitney rank test across runs; the fraction of steps at which the real mean lies in
   each band.
2. Expert selection — the real and simulated probability that MB wins a step, and the phases
   of :func:`pipeline.gap_stats.phase_timing` in each segment (before / after the change): the
   delay of MF's takeover on the robot, with a bootstrap CI over runs.
3. Dynamics — every (s, a) of the trials against the exploration table
   (:func:`pipeline.gap_stats.compare_dynamics`), and the state occupancy of the real runs
   against the simulated ones (:func:`pipeline.gap_stats.compare_visitation`).

Steps that cannot be compared are left out and counted: the reset after a paid arrival (the
agent is carried back to a start state, SPEC "World and task"), steps without a recorded action,
and states whose exploration row encodes a reset rather than dynamics (``reset_rows``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
from numpy.typing import NDArray
from scipy import stats

from metanav.provenance import InputFile, Provenance, read_provenance
from metanav.schemas import TRACES
from pipeline.errors import GapError
from pipeline.gap_stats import (
    DynamicsComparison,
    DynamicsOptions,
    VisitationComparison,
    bootstrap_difference,
    compare_dynamics,
    compare_visitation,
    mean_band,
    phase_timing,
)
from sim.table import TABLE_FILE, TransitionTable

__all__ = ["GapInputs", "GapOptions", "GapResult", "Runs", "compute_gap", "load_inputs"]

TRACES_NAME = "traces.parquet"
TRIALS_NAME = "trials.parquet"
STATES_FILE = "states.parquet"
_RECORDED = ("winner", "p_mb", "h_mf", "h_mb", "cost_ns", "cost_ops", "mc_ns")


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
    window: int = 50  #: moving average of P(MB), steps
    hold: int = 100  #: steps P(MB) must stay under 0.5 for MF's takeover
    visitation_resamples: int = 9999
    seed: int = 0
    top: int = 20  #: pairs listed in the report


class Runs:
    """One agent's traces as (runs, steps) arrays over the first ``steps`` steps of every run."""

    def __init__(self, frame: pd.DataFrame, steps: int) -> None:
        frame = frame[frame["step"] < steps].sort_values(["run", "step"], kind="stable")
        self.ids = np.unique(frame["run"].to_numpy(np.int64))
        self.steps = steps
        row = np.searchsorted(self.ids, frame["run"].to_numpy(np.int64))
        col = frame["step"].to_numpy(np.int64)
        self._row, self._col = row, col
        self.frame = frame

    def matrix(self, column: str) -> NDArray[np.float64]:
        """Values of ``column`` as (runs, steps), NaN where null or absent."""
        out = np.full((len(self.ids), self.steps), np.nan)
        if column == "winner_mb":
            winner = self.frame["winner"].astype("string")
            values = np.where(winner.isna(), np.nan, (winner == "MB").fillna(False)).astype(float)
        else:
            values = pd.to_numeric(self.frame[column], errors="coerce").to_numpy(
                np.float64, na_value=np.nan
            )
        out[self._row, self._col] = values
        return out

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
    sim_parameters: Mapping[str, Any]


@dataclass(frozen=True)
class GapResult:
    """Everything the report shows: ``metrics`` (as in metrics.json) and the arrays behind it."""

    metrics: dict[str, Any]
    real: Runs
    sim: Runs
    dynamics: DynamicsComparison
    visitation: VisitationComparison
    bands: dict[str, dict[str, NDArray[np.float64]]]
    change: int | None
    options: GapOptions
    provenance: Provenance


# ------------------------------------------------------------------------------------ input


def _traces_path(path: Path) -> Path:
    """A traces file or dataset: ``path`` itself, or the trials/traces inside a folder."""
    path = Path(path)
    for name in (TRIALS_NAME, TRACES_NAME):
        if path.is_dir() and (path / name).exists():
            return path / name
    return path


def _traces_files(path: Path) -> list[Path]:
    return sorted(path.rglob("*.parquet")) if path.is_dir() else [path]


def _read_traces(path: Path, what: str) -> tuple[pd.DataFrame, Provenance]:
    path = _traces_path(path)
    files = _traces_files(path) if path.exists() else []
    if not files:
        fix = "`metanav trials`" if what == "trials" else "`metanav replicate`"
        msg = f"no {what} traces at {str(path)!r}; make them with {fix}"
        raise GapError(msg)
    provenance = read_provenance(files[0], TRACES.name, TRACES.version)
    partitioning = "hive" if path.is_dir() else None
    frame = ds.dataset(path, format="parquet", partitioning=partitioning).to_table().to_pandas()
    missing = {"run", "agent", "step", "state", "action", "next_state", "reward"} - set(frame)
    if missing:
        msg = f"{str(path)!r} lacks the traces columns {sorted(missing)!r}; give a traces file"
        raise GapError(msg)
    frame["agent"] = frame["agent"].astype(str)
    for column in _RECORDED:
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
            f"{table.n_states}: another map; run `metanav trials --map` with the exploration's "
            "states.parquet"
        )
        raise GapError(msg)
    states = table_dir / STATES_FILE if table_dir.is_dir() else table_dir.parent / STATES_FILE
    sha = trial_map.get("sha256")
    if sha and states.exists() and InputFile.of(states).sha256 != sha:
        msg = (
            f"the trials were mapped on {trial_map.get('path')!r}, not on the exploration's "
            f"map {str(states)!r}: another map; run `metanav trials --map {states}`"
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
    real_agents = sorted(trials["agent"].unique())
    agent = options.agent
    if agent is None:
        if len(real_agents) != 1:
            msg = f"the trials hold the agents {real_agents!r}; choose one with --agent"
            raise GapError(msg)
        agent = real_agents[0]
    elif agent not in real_agents:
        msg = f"the trials have no agent {agent!r}; they hold {real_agents!r}"
        raise GapError(msg)
    sim_agents = sorted(sim["agent"].unique())
    if agent not in sim_agents:
        msg = (
            f"the simulated replications have no agent {agent!r} (they hold {sim_agents!r}); "
            f"run `metanav replicate --agents {agent}`"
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


def _horizon(frame: pd.DataFrame) -> int:
    lengths = frame.groupby("run")["step"].max() + 1
    return int(lengths.min())


def dynamics_steps(
    frame: pd.DataFrame, table: TransitionTable
) -> tuple[pd.DataFrame, dict[str, int]]:
    """The steps whose transitions are real dynamics, and how many were left out and why."""
    frame = frame.sort_values(["run", "step"], kind="stable")
    paid_before = frame.groupby("run")["reward"].shift(1).fillna(0.0) > 0
    no_action = frame["action"].isna()
    reset_row = frame["state"].isin(list(table.reset_rows))
    keep = ~(paid_before | no_action | reset_row)
    dropped = {
        "reset_after_reward": int(paid_before.sum()),
        "no_action_recorded": int((no_action & ~paid_before).sum()),
        "reset_row_in_table": int((reset_row & ~paid_before & ~no_action).sum()),
    }
    return frame[keep], dropped


def transition_counts(frame: pd.DataFrame, n_states: int, n_actions: int) -> NDArray[np.int64]:
    """n(s, a, s') of the steps of ``frame``, shape (S, A, S)."""
    counts = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
    np.add.at(
        counts,
        (
            frame["state"].to_numpy(np.int64),
            frame["action"].to_numpy(np.int64),
            frame["next_state"].to_numpy(np.int64),
        ),
        1,
    )
    return counts


def _visits(runs: Runs, n_states: int) -> NDArray[np.int64]:
    counts = np.zeros((runs.n_runs, n_states), dtype=np.int64)
    np.add.at(counts, (runs._row, runs.frame["state"].to_numpy(np.int64)), 1)
    return counts


def _at(curves: NDArray[np.float64], step: int) -> NDArray[np.float64]:
    """Per run, the cumulative value after the first ``step`` actions."""
    return np.asarray(curves[:, step - 1])


def _curve_metrics(
    name: str,
    real: NDArray[np.float64],
    sim: NDArray[np.float64],
    change: int | None,
    options: GapOptions,
) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
    steps = real.shape[1]
    tail = (1 - options.level) / 2 * 100
    runs_low, runs_high = np.percentile(sim, [tail, 100 - tail], axis=0)
    grid = np.unique(np.linspace(0, steps - 1, min(steps, 400)).astype(np.int64))
    mean_low, mean_high = mean_band(
        sim[:, grid], len(real), options.band_resamples, options.level, options.seed
    )
    real_mean, sim_mean = real.mean(axis=0), sim.mean(axis=0)
    inside_runs = (real_mean >= runs_low) & (real_mean <= runs_high)
    inside_mean = (real_mean[grid] >= mean_low) & (real_mean[grid] <= mean_high)
    points: dict[str, Any] = {}
    marks = {"change": change, "end": steps} if change and change < steps else {"end": steps}
    for label, step in marks.items():
        assert step is not None
        r, s = _at(real, step), _at(sim, step)
        interval = bootstrap_difference(r, s, options.resamples, options.level, options.seed)
        test = stats.mannwhitneyu(r, s, alternative="two-sided")
        points[label] = {
            "step": int(step),
            "real_mean": float(r.mean()),
            "sim_mean": float(s.mean()),
            "difference": interval._asdict(),
            "mann_whitney_u": float(test.statistic),
            "mann_whitney_p": float(test.pvalue),
        }
    metrics = {
        "quantity": name,
        "real_runs": len(real),
        "sim_runs": len(sim),
        "steps": steps,
        "points": points,
        "fraction_inside_band_of_runs": float(inside_runs.mean()),
        "fraction_inside_band_of_mean": float(inside_mean.mean()),
        "band_of_mean_grid_points": len(grid),
    }
    curves = {
        "real_mean": real_mean,
        "sim_mean": sim_mean,
        "runs_low": runs_low,
        "runs_high": runs_high,
        "grid": grid.astype(np.float64),
        "mean_low": mean_low,
        "mean_high": mean_high,
        "real_runs": real,
    }
    return metrics, curves


def _segments(steps: int, change: int | None) -> list[tuple[int, int]]:
    if change and 0 < change < steps:
        return [(0, change), (change, steps)]
    return [(0, steps)]


def _takeovers(
    winner_mb: NDArray[np.float64], change: int | None, options: GapOptions
) -> list[Any]:
    mean = np.nanmean(winner_mb, axis=0)
    return [
        phase_timing(mean[a:b], start=a, window=options.window, hold=options.hold)
        for a, b in _segments(winner_mb.shape[1], change)
    ]


def _selection(real: Runs, sim: Runs, change: int | None, options: GapOptions) -> dict[str, Any]:
    if real.recorded("winner") == 0.0:
        return {"recorded": False, "note": "the robot did not record the winning expert"}
    if sim.recorded("winner") == 0.0:
        return {"recorded": False, "note": "the replications have no winner for this agent"}
    real_mb, sim_mb = real.matrix("winner_mb"), sim.matrix("winner_mb")
    real_phases, sim_phases = (
        _takeovers(real_mb, change, options),
        _takeovers(sim_mb, change, options),
    )
    rng = np.random.default_rng(np.random.SeedSequence(options.seed, spawn_key=(3,)))
    delays: list[list[float]] = [[] for _ in real_phases]
    real_filled, sim_filled = np.nan_to_num(real_mb), np.nan_to_num(sim_mb)
    for _ in range(options.selection_resamples):
        r = real_filled[rng.integers(0, real.n_runs, real.n_runs)]
        s = sim_filled[rng.integers(0, sim.n_runs, sim.n_runs)]
        for i, (rp, sp) in enumerate(
            zip(_takeovers(r, change, options), _takeovers(s, change, options), strict=True)
        ):
            if rp[1] is not None and sp[1] is not None:
                delays[i].append(rp[1] - sp[1])
    segments = []
    tail = (1 - options.level) / 2 * 100
    for (a, b), rp, sp, boot in zip(
        _segments(real.steps, change), real_phases, sim_phases, delays, strict=True
    ):
        delay = rp[1] - sp[1] if rp[1] is not None and sp[1] is not None else None
        # A CI only where there is an estimate: without a takeover in the real or the simulated
        # mean curve, resamples that happen to have one do not describe a delay.
        ci = (
            np.percentile(boot, [tail, 100 - tail]).tolist()
            if boot and delay is not None
            else [None, None]
        )
        segments.append(
            {
                "from": a,
                "to": b,
                "real": {"mb_leads": rp[0], "mf_takes_over": rp[1]},
                "sim": {"mb_leads": sp[0], "mf_takes_over": sp[1]},
                "takeover_delay": delay,
                "takeover_delay_ci": ci,
                "bootstrap_resamples_with_both_takeovers": len(boot),
                "real_p_mb_mean": float(np.nanmean(real_mb[:, a:b])),
                "sim_p_mb_mean": float(np.nanmean(sim_mb[:, a:b])),
            }
        )
    return {
        "recorded": True,
        "recorded_fraction": real.recorded("winner"),
        "real_runs": real.n_runs,
        "sim_runs": sim.n_runs,
        "steps": real.steps,
        "rule": (
            f"P(MB) = across-run share of steps won by MB, moving average of {options.window} "
            f"steps; MB leads when it first exceeds 0.5; MF takes over when it then falls below "
            f"0.5 and stays there {options.hold} steps"
        ),
        "segments": segments,
        "paper_delay": 300,
    }


def compute_gap(inputs: GapInputs, options: GapOptions | None = None) -> GapResult:
    """All three comparisons on checked inputs."""
    options = options or GapOptions()
    table = inputs.table
    steps = min(_horizon(inputs.trials), _horizon(inputs.sim))
    real, sim = Runs(inputs.trials, steps), Runs(inputs.sim, steps)
    change = inputs.change if inputs.change and inputs.change < steps else None
    # Dynamics use every trial step, not just the common horizon: more counts, same question.
    kept, dropped = dynamics_steps(inputs.trials, table)
    counts = transition_counts(kept, table.n_states, table.n_actions)
    explored = table.counts.copy()
    explored[list(table.reset_rows)] = 0
    dynamics = compare_dynamics(counts, explored, options.dynamics)
    visitation = compare_visitation(
        _visits(real, table.n_states),
        _visits(sim, table.n_states),
        options.visitation_resamples,
        options.seed,
    )
    performance, bands = {}, {}
    reward_metrics, bands["reward"] = _curve_metrics(
        "cumulative reward",
        np.cumsum(np.nan_to_num(real.matrix("reward")), axis=1),
        np.cumsum(np.nan_to_num(sim.matrix("reward")), axis=1),
        change,
        options,
    )
    performance["reward"] = reward_metrics
    if real.recorded("cost_ns") > 0 and sim.recorded("cost_ns") > 0:
        cost_metrics, bands["cost"] = _curve_metrics(
            "cumulative inference cost (s)",
            np.cumsum(np.nan_to_num(real.matrix("cost_ns")), axis=1) * 1e-9,
            np.cumsum(np.nan_to_num(sim.matrix("cost_ns")), axis=1) * 1e-9,
            change,
            options,
        )
        cost_metrics["recorded_fraction"] = real.recorded("cost_ns")
        performance["cost"] = cost_metrics
    else:
        performance["cost"] = {"recorded": False, "note": "the robot did not record inference time"}
    pairs = dynamics.pairs
    flagged = pairs[pairs["flagged"]]
    metrics: dict[str, Any] = {
        "agent": inputs.agent,
        "real_runs": real.n_runs,
        "sim_runs": sim.n_runs,
        "steps_compared": steps,
        "change": change,
        "not_recorded": [c for c in _RECORDED if real.recorded(c) == 0.0],
        "performance": performance,
        "selection": _selection(real, sim, change, options),
        "dynamics": {
            "trial_steps": len(inputs.trials),
            "steps_used": len(kept),
            "steps_left_out": dropped,
            "pairs_seen": int(len(pairs) + len(dynamics.unexplored)),
            "pairs_compared": len(pairs),
            "pairs_tested": dynamics.tested,
            "pairs_flagged": dynamics.flagged,
            "resamples_per_pair": dynamics.resamples,
            "flagged_rate": dynamics.flagged / dynamics.tested if dynamics.tested else None,
            "pairs_unexplored": dynamics.unexplored.to_dict("records"),
            "novel_next_states": dynamics.novel.to_dict("records"),
            "mean_tv": float(pairs["tv"].mean()),
            "mean_js": float(pairs["js"].mean()),
            "weighted_tv": float(np.average(pairs["tv"], weights=pairs["n_trial"])),
            "flagged": flagged[
                ["state", "action", "n_trial", "n_explored", "tv", "js", "p", "q"]
            ].to_dict("records"),
            "options": asdict(options.dynamics),
        },
        "visitation": {
            "real_runs": real.n_runs,
            "sim_runs": sim.n_runs,
            "steps": steps,
            "tv": visitation.tv,
            "js": visitation.js,
            "permutation_p": visitation.p,
            "resamples": visitation.resamples,
        },
    }
    provenance = Provenance(
        "gap",
        1,
        inputs=[
            InputFile.of(_traces_path(inputs.paths[0])),
            InputFile.of(_traces_path(inputs.paths[1])),
            InputFile.of(
                inputs.paths[2] / TABLE_FILE if inputs.paths[2].is_dir() else inputs.paths[2]
            ),
        ],
        parameters={**_plain_options(options), "trial_parameters": dict(inputs.trial_parameters)},
    )
    return GapResult(metrics, real, sim, dynamics, visitation, bands, change, options, provenance)


def _plain_options(options: GapOptions) -> dict[str, Any]:
    return asdict(options)
