"""Trials folded into the simulator, evaluated honestly: k-fold over the trials.

A simulator fitted on the exploration and some trials (``metanav transitions --fold-trials``)
cannot be judged against those same trials: it has seen them. Here the trials are cut into k
folds (whole trials, in run order); for each fold the replication's model (its kind and
smoothing, or first order) is fitted on the exploration and the *other* folds' trials, the
replication's agent is run in it (its task, preset and cost model, fresh seeds), and its
final cumulative reward is set against the held-out fold's. Every trial is held out once, so
the pooled ratio mean(real) / mean(simulated) uses every trial, none against a simulator that
saw it (:func:`pipeline.gap.predict.reward_ratio`: a 95 % BCa interval, the groups resampled
apart).

The same is done for the first-order table, so the report shows what folding gives each model.
Runs are ``runs`` per fold (default the replication's own count).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from metanav.core.model import LatentModel
from metanav.core.table import TransitionTable
from pipeline.gap.entry import STEPS_FILE
from pipeline.gap.inputs import GapInputs
from pipeline.gap.predict import BLOCKS, reward_ratio
from pipeline.transitions.models import (
    CONTEXTS,
    chains_from_steps,
    chains_from_trials,
    fit,
    latent_counts,
)
from sim.loop import run_agent
from sim.task import load_task

__all__ = ["heldout_folds", "heldout_lines"]


def _final_rewards(frame: pd.DataFrame, steps: int) -> pd.Series:
    kept = frame[frame["step"] < steps]
    return kept.groupby("run")["reward"].sum()


def heldout_folds(
    inputs: GapInputs, folds: int = 2, runs: int | None = None, seed: int = 0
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
    exploration = chains_from_steps(
        pd.read_parquet(
            table_dir / STEPS_FILE, columns=["t_start", "state", "action", "next_state", "bag"]
        ),
        BLOCKS,
    )
    kind = str(params.get("model", "first"))
    settings = params.get("model_settings") or {}
    models = [(kind, int(settings.get("kappa", 0)), int(settings.get("beta", 0)))]
    if kind != "first":
        models.append(("first", 0, 0))
    fold_of = {int(r): (i * folds) // len(run_ids) for i, r in enumerate(run_ids)}
    real_final = _final_rewards(inputs.trials, steps)
    per_run = int(runs or params.get("runs") or 100)
    results = []
    for name, kappa, beta in models:
        if name not in CONTEXTS:
            continue
        real_all: list[float] = []
        sim_all: list[float] = []
        by_fold = []
        for f in range(folds):
            held = [r for r, k in fold_of.items() if k == f]
            train = inputs.trials[~inputs.trials["run"].isin(held)]
            chains = exploration.then(chains_from_trials(train))
            fitted = fit(chains, name, table.n_states, table.n_actions, kappa=kappa, beta=beta)
            folded = TransitionTable(fitted.n1, table.reset_rows)
            latent = None
            if name != "first":
                counts, observe, context = latent_counts(fitted)
                latent = LatentModel(
                    name, TransitionTable(counts), observe, context, table.n_states, kappa, beta
                )
            sim = [
                float(
                    run_agent(
                        folded, task, inputs.agent, preset=params["preset"],
                        cost=str(params.get("cost", "ops")),
                        seed=np.random.SeedSequence(seed, spawn_key=(1 + f, i)), steps=steps,
                        model=latent,
                    )["reward"].sum()
                )
                for i in range(per_run)
            ]  # fmt: skip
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
        results.append(
            {
                "model": name,
                "kappa": kappa,
                "beta": beta,
                "real_mean": float(np.mean(real_all)),
                "sim_mean": float(np.mean(sim_all)),
                "ratio": reward_ratio(np.asarray(real_all), np.asarray(sim_all), seed=seed),
                "folds": by_fold,
            }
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
        "held out once (95 % BCa bootstrap).",
        "",
        "| model | real mean | simulated mean | ratio [95 % CI] | per fold |",
        "|---|---|---|---|---|",
    ]
    for m in metrics["models"]:
        r = m["ratio"]
        folds = "; ".join(
            f"{f['ratio']['estimate']:.2f}" if f["ratio"]["estimate"] is not None else "—"
            for f in m["folds"]
        )
        interval = (
            "—"
            if r["estimate"] is None
            else f"{r['estimate']:.3f} [{_num(r['low'])}, {_num(r['high'])}]"
        )
        lines.append(
            f"| {m['model']} | {m['real_mean']:.2f} | {m['sim_mean']:.2f} | {interval} | {folds} |"
        )
    return [*lines, ""]


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"
