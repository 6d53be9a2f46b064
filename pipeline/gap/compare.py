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
   of :func:`metanav.sim.phases.phase_timing` in each segment (before / after the change), the rule
   of the replications' summary: the delay of MF's takeover on the robot, with a bootstrap CI over
   runs.
3. Dynamics — every (s, a) of the trials against the exploration table
   (:func:`metanav.pipeline.gap.stats.compare_dynamics`), and the state occupancy of the real runs
   against the simulated ones (:func:`metanav.pipeline.gap.stats.compare_visitation`).

Steps that cannot be compared are left out and counted: the reset after a paid arrival (the
agent is carried back to a start state, SPEC "World and task"), steps without a recorded action,
and states whose exploration row encodes a reset rather than dynamics (``reset_rows``).

Partial logs (the public implementation's own log files record no action; a robot may record no
inference time or no winner): every section runs on what the trials hold, and a section whose
column is null throughout is left out with its reason in ``metrics["not_compared"]`` and in the
report's headline — the reward and the occupancy need only states and rewards; the cost needs
``cost_ns``, the selection ``winner``, the dynamics ``action``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats

from metanav.core.provenance import InputFile, Provenance, read_provenance
from metanav.core.schemas import TRANSITIONS
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.pipeline.gap.entry import STEPS_FILE, entry_effects, read_exploration_steps
from metanav.pipeline.gap.heldout import heldout_folds
from metanav.pipeline.gap.inputs import (
    RECORDED,
    GapInputs,
    GapOptions,
    Runs,
    load_inputs,
    traces_path,
)
from metanav.pipeline.gap.predict import prediction_metrics, reward_ratio
from metanav.pipeline.gap.stats import (
    DynamicsComparison,
    VisitationComparison,
    bootstrap_difference,
    compare_dynamics,
    compare_visitation,
    mean_band,
)
from metanav.sim.phases import THRESHOLD, Phases, phase_timing, rule_text

__all__ = ["GapInputs", "GapOptions", "GapResult", "Runs", "compute_gap", "load_inputs"]


@dataclass(frozen=True)
class GapResult:
    """Everything the report shows: ``metrics`` (as in metrics.json) and the arrays behind it."""

    metrics: dict[str, Any]
    real: Runs
    sim: Runs
    #: None where the trials hold no (state, action) pair to compare (no action recorded)
    dynamics: DynamicsComparison | None
    visitation: VisitationComparison
    bands: dict[str, dict[str, NDArray[np.float64]]]
    #: per divergent pair, outcomes against the exploration pooled and by entry side
    #: (:mod:`metanav.pipeline.gap.entry`); None without the exploration's steps or the trials'
    # actions
    entry: pd.DataFrame | None
    change: int | None
    options: GapOptions
    provenance: Provenance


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
    np.add.at(counts, (runs.grid.row, runs.frame["state"].to_numpy(np.int64)), 1)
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
            "ratio": reward_ratio(r, s, options.level, options.seed),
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
) -> list[Phases]:
    return [
        phase_timing(winner_mb[:, a:b], start=a, window=options.window, hold=options.hold)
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
        "rule": rule_text(options.window, THRESHOLD, options.hold),
        "segments": segments,
        "paper_delay": 300,
    }


def _dynamics_metrics(
    inputs: GapInputs,
    kept: pd.DataFrame,
    dropped: dict[str, int],
    dynamics: DynamicsComparison | None,
    options: GapOptions,
) -> dict[str, Any]:
    base: dict[str, Any] = {
        "trial_steps": len(inputs.trials),
        "steps_used": len(kept),
        "steps_left_out": dropped,
    }
    if dynamics is None:
        note = (
            "the trials record no action (the action column is null), so no (state, action) "
            "pair can be set against the exploration table"
            if inputs.trials["action"].isna().all()
            else "no trial step is a transition of the dynamics (every one is a reset)"
        )
        return {"recorded": False, "note": note, **base}
    pairs = dynamics.pairs
    flagged = pairs[pairs["flagged"]]
    return {
        "recorded": True,
        **base,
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
            ["state", "action", "n_trial", "n_explored", "tv", "js", "p", "q", "explore_more"]
        ].to_dict("records"),
        "options": asdict(options.dynamics),
    }


def _entry(
    inputs: GapInputs, dynamics: DynamicsComparison | None, options: GapOptions
) -> tuple[pd.DataFrame | None, dict[str, Any]]:
    """The most divergent tested pairs, by entry side (:mod:`metanav.pipeline.gap.entry`)."""
    if dynamics is None:
        return None, {"recorded": False, "note": "the trials record no action"}
    exploration = read_exploration_steps(inputs.paths[2])
    if exploration is None:
        note = f"no exploration {STEPS_FILE} beside the table: the entry sides are unknown"
        return None, {"recorded": False, "note": note}
    tested = dynamics.pairs[dynamics.pairs["tested"]].head(options.top)
    effects = entry_effects(inputs.trials, exploration, tested, inputs.table.n_states)
    weights = effects["n_trial"].to_numpy(np.float64)
    matched = effects["tv_entry"].fillna(effects["tv_pooled"]).to_numpy(np.float64)
    return effects, {
        "recorded": True,
        "pairs": effects.to_dict("records"),
        "weighted_tv_pooled": float(np.average(effects["tv_pooled"], weights=weights))
        if len(effects)
        else None,
        "weighted_tv_entry": float(np.average(matched, weights=weights)) if len(effects) else None,
    }


def compute_gap(
    inputs: GapInputs, options: GapOptions | None = None, *, progress: bool | None = False
) -> GapResult:
    """All three comparisons on checked inputs. ``progress``: a bar (or lines) while the
    folded evaluation runs its simulations (None: a bar on a terminal, lines elsewhere)."""
    options = options or GapOptions()
    table = inputs.table
    steps = min(_horizon(inputs.trials), _horizon(inputs.sim))
    real, sim = Runs(inputs.trials, steps), Runs(inputs.sim, steps)
    change = inputs.change if inputs.change and inputs.change < steps else None
    # Dynamics use every trial step, not just the common horizon: more counts, same question.
    kept, dropped = dynamics_steps(inputs.trials, table)
    dynamics = None
    if len(kept):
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
    # Cost in counted backups where both sides counted them: the agent's work, whatever the
    # machine; wall time beside it, which measures the machine as much as the agent.
    for key, column, quantity, scale in (
        ("cost", "cost_ops", "cumulative inference cost (Bellman backups)", 1.0),
        ("cost_wall", "cost_ns", "cumulative inference time (s; machine-dependent)", 1e-9),
    ):
        if real.recorded(column) > 0 and sim.recorded(column) > 0:
            cost_metrics, bands[key] = _curve_metrics(
                quantity,
                np.cumsum(np.nan_to_num(real.matrix(column)), axis=1) * scale,
                np.cumsum(np.nan_to_num(sim.matrix(column)), axis=1) * scale,
                change,
                options,
            )
            cost_metrics["recorded_fraction"] = real.recorded(column)
            performance[key] = cost_metrics
        else:
            what = "counted backups" if column == "cost_ops" else "inference time"
            performance[key] = {
                "recorded": False,
                "note": f"the robot or the replications did not record {what} ({column})",
            }
    if performance["cost"].get("recorded") is False and "cost_wall" in bands:
        # an older robot log times its inferences only: that is the cost compared
        performance["cost"], bands["cost"] = performance.pop("cost_wall"), bands.pop("cost_wall")
        performance["cost_wall"] = {"recorded": False, "note": "the cost above is the wall time"}
    selection = _selection(real, sim, change, options)
    prediction = prediction_metrics(inputs, options.seed)
    heldout = heldout_folds(inputs, options.folds, options.fold_runs, options.seed, progress)
    for entry in heldout.get("models", []):  # the figure's curves, kept out of metrics.json
        bands[f"model:{entry['model']}"] = entry.pop("curves")
    entry, entry_metrics = _entry(inputs, dynamics, options)
    dynamics_metrics = _dynamics_metrics(inputs, kept, dropped, dynamics, options)
    sections = {
        "cost": performance["cost"],
        "selection": selection,
        "dynamics": dynamics_metrics,
    }
    trial_cost = "wall" if real.recorded("cost_ns") > 0 else "ops"
    table_file = inputs.paths[2] / TABLE_FILE if inputs.paths[2].is_dir() else inputs.paths[2]
    trials_sha = InputFile.of(traces_path(inputs.paths[0])).sha256
    table_inputs = read_provenance(table_file, TRANSITIONS.name, TRANSITIONS.version).inputs
    seen_by_table = any(i.sha256 == trials_sha for i in table_inputs)
    cost_modes = {"trials": trial_cost, "sim": inputs.sim_parameters.get("cost")}
    metrics: dict[str, Any] = {
        "agent": inputs.agent,
        # the MC's criterion reads the cost: under different modes the two sides differ in it
        "cost_modes": cost_modes,
        # the table was made with these very trials folded in: the simulation has seen them
        "trials_folded_into_table": seen_by_table,
        "real_runs": real.n_runs,
        "sim_runs": sim.n_runs,
        "steps_compared": steps,
        "change": change,
        "not_recorded": [c for c in (*RECORDED, "action") if real.recorded(c) == 0.0],
        # the sections the logs could not feed, and why (the report's headline names them)
        "not_compared": [
            {"section": name, "reason": section["note"]}
            for name, section in sections.items()
            if section.get("recorded") is False
        ],
        "performance": performance,
        "selection": selection,
        "dynamics": dynamics_metrics,
        "entry": entry_metrics,
        "prediction": prediction,
        "heldout": heldout,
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
            InputFile.of(traces_path(inputs.paths[0])),
            InputFile.of(traces_path(inputs.paths[1])),
            InputFile.of(
                inputs.paths[2] / TABLE_FILE if inputs.paths[2].is_dir() else inputs.paths[2]
            ),
        ],
        parameters={**asdict(options), "trial_parameters": dict(inputs.trial_parameters)},
    )
    return GapResult(
        metrics, real, sim, dynamics, visitation, bands, entry, change, options, provenance
    )
