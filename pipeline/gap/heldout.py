"""Trials folded into the simulator, evaluated honestly: k-fold over the trials.

A simulator fitted on the exploration and some trials (``metanav transitions --fold-trials``)
cannot be judged against those same trials: it has seen them. Here the trials are cut into k
folds (whole trials, in run order); for each fold the replication's model (its kind and
smoothing, or first order) is fitted on the exploration and the *other* folds' trials, the
replication's agent is run in it (its task, preset and cost model, fresh seeds), and its
final cumulative reward is set against the held-out fold's. Every trial is held out once, so
the pooled ratio mean(real) / mean(simulated) uses every trial, none against a simulator that
saw it (:func:`metanav.pipeline.gap.predict.reward_ratio`: a 95 % BCa interval, the groups resampled
apart).

The same is done for the first-order table, so the report shows what folding gives each model.
Runs are ``runs`` per fold (default the replication's own count).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from metanav.core.model import LatentModel
from metanav.core.progress import progress_bar
from metanav.core.table import TransitionTable
from metanav.pipeline.gap.entry import STEPS_FILE
from metanav.pipeline.gap.inputs import GapInputs
from metanav.pipeline.gap.predict import BLOCKS, reward_ratio
from metanav.pipeline.transitions.choose import exploration_chains
from metanav.pipeline.transitions.models import (
    CONTEXTS,
    Chains,
    Context,
    chains_from_trials,
    fit,
    latent_counts,
)
from metanav.sim.loop import run_agent
from metanav.sim.task import load_task

__all__ = ["heldout_folds", "heldout_lines"]


def _final_rewards(frame: pd.DataFrame, steps: int) -> pd.Series:
    kept = frame[frame["step"] < steps]
    return kept.groupby("run")["reward"].sum()


def heldout_folds(
    inputs: GapInputs,
    folds: int = 4,
    runs: int | None = None,
    seed: int = 0,
    progress: bool | None = False,
) -> dict[str, Any]:
    """Per model (the replication's and first order): the held-out reward ratio over k folds."""
    params = inputs.sim_parameters
    note = None
    table_dir = inputs.paths[2] if inputs.paths[2].is_dir() else inputs.paths[2].parent
    run_ids = np.sort(inputs.trials["run"].unique())
    if folds < 2:
        return {"recorded": False, "note": "not asked for (--folds below 2)"}
    if len(run_ids) < folds:
        note = f"{len(run_ids)} trials cannot make {folds} folds of at least one trial"
    elif not (table_dir / STEPS_FILE).exists():
        note = f"no exploration {STEPS_FILE} beside the table: no model can be fitted"
    elif inputs.trials["action"].isna().all():
        note = "the trials record no action: they cannot be folded into a model"
    elif params.get("preset") not in ("paper", "public-code") or not params.get("task"):
        note = "the replication's preset or task is not a named one this report can rerun"
    if note is not None:
        return {"recorded": False, "note": note}
    task = load_task(params["task"])
    steps = min(int(task.steps), int(inputs.trials.groupby("run")["step"].max().min()) + 1)
    table = inputs.table
    exploration, partition = exploration_chains(table_dir, BLOCKS)
    kind = str(params.get("model", "first"))
    settings = params.get("model_settings") or {}
    models = [(kind, int(settings.get("kappa", 0)), int(settings.get("beta", 0)))]
    if kind != "first":
        models.append(("first", 0, 0))
    fold_of = {int(r): (i * folds) // len(run_ids) for i, r in enumerate(run_ids)}
    real_final = _final_rewards(inputs.trials, steps)
    per_run = int(runs or params.get("runs") or 100)
    cost = str(params.get("cost", "ops"))

    def simulate(
        chains: Chains, name: Context, kappa: int, beta: int, key: int
    ) -> NDArray[np.float64]:
        """Rewards (runs, steps) of ``per_run`` runs in the model of ``chains`` (seeds apart
        by ``key``)."""
        fitted = fit(chains, name, table.n_states, table.n_actions, kappa=kappa, beta=beta)
        if partition is not None:  # fine: a reset leaves the robot in its centre's cell
            fitted = replace(fitted, centre_cell=partition.centre_cell)
        folded = TransitionTable(fitted.n1, table.reset_rows)
        latent = None
        if name != "first":
            counts, observe, context = latent_counts(fitted)
            latent = LatentModel(
                name, TransitionTable(counts), observe, context, table.n_states, kappa, beta
            )
        return np.asarray([
            run_agent(
                folded, task, inputs.agent, preset=params["preset"], cost=cost,
                seed=np.random.SeedSequence(seed, spawn_key=(key, i)), steps=steps,
                model=latent,
            )["reward"]
            for i in range(per_run)
        ], dtype=np.float64)  # fmt: skip

    results = []
    with progress_bar(progress) as bar:
        task_id = bar.add_task("folding the trials", total=len(models) * (folds + 1))
        for name, kappa, beta in models:
            if name in CONTEXTS:
                kind = CONTEXTS[CONTEXTS.index(name)]
                results.append(
                    _one_model(
                        (kind, kappa, beta),
                        inputs.trials,
                        fold_of,
                        real_final,
                        exploration,
                        simulate=simulate,
                        advance=lambda: bar.advance(task_id),
                        seed=seed,
                    )
                )
    return {
        "recorded": True,
        "folds": folds,
        "runs_per_fold": per_run,
        "steps": steps,
        "agent": inputs.agent,
        "cost": params.get("cost"),
        "models": results,
    }


def _one_model(
    model: tuple[Context, int, int],
    trials: pd.DataFrame,
    fold_of: dict[int, int],
    real_final: pd.Series,
    exploration: Chains,
    *,
    simulate: Callable[[Chains, Context, int, int, int], NDArray[np.float64]],
    advance: Callable[[], None],
    seed: int,
) -> dict[str, Any]:
    """One model's runs: fitted on the exploration alone, then once per fold held out."""
    kind, kappa, beta = model
    alone_rewards = simulate(exploration, kind, kappa, beta, 0)
    advance()
    real_all: list[float] = []
    sim_all: list[float] = []
    by_fold = []
    folded_curves = []
    for f in range(max(fold_of.values()) + 1):
        held = [r for r, k in fold_of.items() if k == f]
        train = trials[~trials["run"].isin(held)]
        rewards = simulate(exploration.then(chains_from_trials(train)), kind, kappa, beta, 1 + f)
        advance()
        folded_curves.append(np.cumsum(rewards, axis=1).mean(axis=0))
        sim = rewards.sum(axis=1).tolist()
        real = [float(real_final[r]) for r in held]
        by_fold.append(
            {
                "fold": f,
                "held_out_trials": [int(r) for r in held],
                "real_mean": float(np.mean(real)),
                "sim_mean": float(np.mean(sim)),
                "ratio": reward_ratio(np.asarray(real), np.asarray(sim), seed=seed),
            }
        )
        real_all += real
        sim_all += sim
    alone = alone_rewards.sum(axis=1)
    return {
        "model": kind,
        "kappa": kappa,
        "beta": beta,
        "real_mean": float(np.mean(real_all)),
        "sim_mean": float(np.mean(sim_all)),
        "ratio": reward_ratio(np.asarray(real_all), np.asarray(sim_all), seed=seed),
        "folds": by_fold,
        # fitted on the exploration alone, against every trial (nothing folded)
        "exploration_only": {
            "sim_mean": float(np.mean(alone)),
            "ratio": reward_ratio(np.asarray(real_all), np.asarray(alone), seed=seed),
        },
        # mean cumulative reward per step: the figure's (compute_gap moves them to bands)
        "curves": {
            "exploration_only": np.cumsum(alone_rewards, axis=1).mean(axis=0),
            "folded": np.mean(folded_curves, axis=0),
        },
    }


def heldout_lines(metrics: dict[str, Any]) -> list[str]:
    """The report's section on folding the trials, evaluated on trials the simulator never saw."""
    lines = ["## Trials folded into the simulator, judged on held-out trials", ""]
    if not metrics.get("recorded"):
        return [*lines, f"Not evaluated: {metrics['note']}.", ""]
    lines += [
        f"{metrics['folds']}-fold over the trials (whole trials, in run order): each fold's "
        f"simulator is fitted on the exploration and the other folds' trials, and "
        f"{metrics['runs_per_fold']} simulated runs of {metrics['agent']} in it "
        f"({metrics['steps']} actions, cost {metrics['cost']}) are set against the fold's "
        "trials, which it never saw. Ratio: mean final reward real / simulated, every trial "
        "held out once (95 % BCa bootstrap). The exploration-alone column is its own "
        f"{metrics['runs_per_fold']} runs on other seeds than the replication's, so it differs "
        "from the headline's ratio by that sampling alone.",
        "",
        "![the robot against each model](models_reward.png)",
        "",
        "| model | real mean | exploration alone: sim mean, ratio [95 % CI] | trials folded: "
        "sim mean, held-out ratio [95 % CI] | per fold |",
        "|---|---|---|---|---|",
    ]
    for m in metrics["models"]:
        r = m["ratio"]
        folds = "; ".join(
            f"{f['ratio']['estimate']:.2f}" if f["ratio"]["estimate"] is not None else "—"
            for f in m["folds"]
        )
        alone = m["exploration_only"]
        lines.append(
            f"| {m['model']} | {m['real_mean']:.2f} | {alone['sim_mean']:.2f}, "
            f"{_interval(alone['ratio'])} | {m['sim_mean']:.2f}, {_interval(r)} | {folds} |"
        )
    return [*lines, ""]


def _interval(ratio: dict[str, Any]) -> str:
    if ratio["estimate"] is None:
        return "—"
    return f"{ratio['estimate']:.3f} [{_num(ratio['low'])}, {_num(ratio['high'])}]"


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def heldout_figure(
    metrics: dict[str, Any],
    bands: dict[str, dict[str, NDArray[np.float64]]],
    real_curve: NDArray[np.float64],
    path: Any,
) -> None:
    """The robot's mean cumulative reward against each model's simulation, fitted on the
    exploration alone (dashed) and with the other folds' trials (solid): models_reward.png."""
    # the report's backend (Agg) is set by metanav.pipeline.gap.report
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    steps = np.arange(1, len(real_curve) + 1)
    ax.plot(steps, real_curve, color="tab:red", linewidth=2.2, label="robot (real mean)")
    for m, color in zip(metrics["models"], ("tab:blue", "tab:gray", "tab:green"), strict=False):
        curves = bands[f"model:{m['model']}"]
        n = min(len(real_curve), len(curves["folded"]))
        ax.plot(steps[:n], curves["exploration_only"][:n], color=color, linestyle="--",
                label=f"{m['model']}: exploration alone")  # fmt: skip
        ax.plot(steps[:n], curves["folded"][:n], color=color,
                label=f"{m['model']}: other folds' trials folded in")  # fmt: skip
    ax.set_xlabel("action")
    ax.set_ylabel("mean cumulative reward")
    ax.set_title(
        f"{metrics['agent']}: the robot against each model's simulation "
        f"({metrics['folds']}-fold over the trials, {metrics['runs_per_fold']} runs per fold)",
        fontsize=9,
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
