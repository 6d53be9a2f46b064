"""How well the simulator's transition models predict the trials, and the reward ratio.

Two figures of the reality-gap report (issue 20) that say whether the learned simulator predicts
the robot:

- the held-out log-likelihood of the trials' next states under each candidate model
  (:mod:`metanav.pipeline.transitions.models`), fitted on the whole exploration beside the table:
  the trials are recordings no model saw, each one a resampling block of the 95 % interval;
- the robot/simulation ratio of the mean cumulative reward, with a 95 % BCa bootstrap interval
  (:func:`scipy.stats.bootstrap`, the real and simulated runs resampled apart; the percentile
  interval where BCa's jackknife has no spread): a ratio whose
  interval holds 1 is a simulator the robot does not contradict.

The replication's own world model (``metanav replicate --model``, in its provenance) is named
beside them, so a reader sees which model the simulated curves come from.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.pipeline.errors import ModelsError
from metanav.pipeline.gap.entry import STEPS_FILE
from metanav.pipeline.gap.inputs import GapInputs
from metanav.pipeline.transitions.choose import exploration_chains
from metanav.pipeline.transitions.models import chains_from_trials
from metanav.pipeline.transitions.scoring import score_models
from metanav.sim.intervals import ratio_interval

__all__ = [
    "BLOCKS",
    "model_headline",
    "prediction_metrics",
    "reward_ratio",
    "warning_lines",
]

#: Stretches of the exploration (its blocks when it is the held-out data; unused as training).
BLOCKS = 50


def reward_ratio(
    real: NDArray[np.float64], sim: NDArray[np.float64], level: float = 0.95, seed: int = 0
) -> dict[str, float | None]:
    """mean(real) / mean(sim) with a BCa bootstrap interval (groups resampled apart,
    :func:`metanav.sim.intervals.ratio_interval`); None where the simulated mean is 0 or a group
    has fewer than 2 runs."""
    if len(real) < 2 or len(sim) < 2:
        return {"estimate": None, "low": None, "high": None}
    got = ratio_interval(real, sim, level=level, seed=seed)
    estimate, low, high = (None if not np.isfinite(v) else v for v in got)
    return {"estimate": estimate, "low": low, "high": high}


def prediction_metrics(inputs: GapInputs, seed: int = 0) -> dict[str, Any]:
    """Every candidate model scored on the held-out trials, fitted on the exploration."""
    import pandas as pd  # the exploration's steps

    sim_model = inputs.sim_parameters.get("model", "first")
    table_dir = inputs.paths[2] if inputs.paths[2].is_dir() else inputs.paths[2].parent
    steps_path = table_dir / STEPS_FILE
    base: dict[str, Any] = {"sim_model": sim_model}
    if not steps_path.exists():
        note = f"no exploration {STEPS_FILE} beside the table: no model can be fitted"
        return {**base, "recorded": False, "note": note}
    if inputs.trials["action"].isna().all():
        return {**base, "recorded": False, "note": "the trials record no action"}
    steps = pd.read_parquet(steps_path, columns=["state"])
    table = inputs.table
    if len(steps) < 2 * BLOCKS or int(steps["state"].max()) >= table.n_states:
        note = f"the exploration's {STEPS_FILE} is too short or not of the table's map"
        return {**base, "recorded": False, "note": note}
    held_out = chains_from_trials(inputs.trials)
    try:
        exploration, _ = exploration_chains(table_dir, BLOCKS)
        # each model's smoothing chosen on the exploration (5-fold), not on the trials it scores
        tuned = score_models(None, exploration, table.n_states, table.n_actions, seed=seed)
        settings: dict[str, tuple[int, int]] = {c.kind: (c.kappa, c.beta) for c in tuned.candidates}
        scores = score_models(
            exploration, held_out, table.n_states, table.n_actions, seed=seed, settings=settings
        )
    except ModelsError as err:
        return {**base, "recorded": False, "note": str(err)}
    return {**base, "recorded": True, **scores.as_dict()}


def prediction_lines(metrics: dict[str, Any]) -> list[str]:
    """The report's section on the models' held-out score."""
    lines = ["## How well the simulator predicts the trials", ""]
    model = metrics["sim_model"]
    lines.append(
        f"The simulated runs stepped on the **{model}** model"
        + (" (the paper's table)." if model == "first" else " (`metanav transitions --model`).")
    )
    lines.append("")
    if not metrics.get("recorded"):
        return [*lines, f"Models not scored: {metrics['note']}.", ""]
    lines += [
        "![models](models.png)",
        "",
        f"Held-out log-likelihood of the trials' next states ({metrics['evaluation']}; every "
        "model fitted on the whole exploration, its kappa and beta chosen by 5-fold over the "
        "exploration, never on the trials; a 95 % interval from resampling the trials). "
        f"Best: {metrics['best']}; the rule ({metrics['rule']}) keeps **{metrics['chosen']}**.",
        "",
        "| model | nats/step [95 % CI] | gain over first [95 % CI] | kappa | beta | hidden states "
        "| unseen outcomes |",
        "|---|---|---|---|---|---|---|",
    ]
    gains = metrics["gain_over_first"]
    for c in metrics["candidates"]:
        g = gains.get(c["model"])
        gain = (
            "—"
            if g is None
            else f"{g['nats_per_step']:+.3f} [{g['ci95'][0]:+.3f}, {g['ci95'][1]:+.3f}]"
        )
        lo, hi = c["ci95"]
        lines.append(
            f"| {c['model']} | {c['nats_per_step']:.3f} [{lo:.3f}, {hi:.3f}] | {gain} | "
            f"{c['kappa']} | {c['beta']} | {c['hidden_states']} | {c['unseen_outcomes']} |"
        )
    lines += [
        "",
        f"An outcome a model never saw is scored at the floor ({metrics['floor']} of the uniform "
        "distribution), the same for every model; 'unseen outcomes' counts the steps that "
        "needed it. '—': first order is the reference."
        + (
            ""
            if any(c["model"] == "fine" for c in metrics["candidates"])
            else " `fine` is not scored here: the trials carry no poses, so no cell."
        ),
        "",
    ]
    return lines


def models_figure(metrics: dict[str, Any], path: Any) -> None:
    """Held-out nats per step of each model, with its 95 % interval (the report's models.png)."""
    # the report's backend (Agg) is set by metanav.pipeline.gap.report
    import matplotlib.pyplot as plt

    candidates = metrics["candidates"]
    names = [c["model"] for c in candidates]
    means = np.asarray([c["nats_per_step"] for c in candidates])
    lows = means - np.asarray([c["ci95"][0] for c in candidates])
    highs = np.asarray([c["ci95"][1] for c in candidates]) - means
    fig, ax = plt.subplots(figsize=(7, 3.8))
    colors = ["tab:red" if n == metrics["chosen"] else "tab:blue" for n in names]
    ax.bar(names, means, color=colors, alpha=0.7)
    ax.errorbar(names, means, yerr=[lows, highs], fmt="none", ecolor="black", capsize=4)
    for i, c in enumerate(candidates):
        ax.annotate(f"{c['nats_per_step']:.3f}", (i, c["ci95"][0]), ha="center", va="top",
                    xytext=(0, -4), textcoords="offset points", fontsize=8)  # fmt: skip
    ax.set_ylabel("held-out log-likelihood (nats / step)")
    ax.set_ylim(min(c["ci95"][0] for c in candidates) * 1.15, 0.0)  # room for the labels
    ax.set_title(
        f"Next-state prediction of the trials, by model ({metrics['evaluation']})\n"
        f"red: kept by the rule ({metrics['chosen']}); bars: 95 % interval over the trials",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.3g}"


def warning_lines(m: dict[str, Any]) -> list[str]:
    """The headline's warnings: trials the table has seen, and two sides on two cost models."""
    lines = []
    if m.get("trials_folded_into_table"):
        lines.append(
            "- **these trials are folded into the table** (`--fold-trials`): the simulation has "
            "seen them, so the comparisons below are not held out; the folded section judges "
            "folding on trials a simulator never saw;"
        )
    modes = m.get("cost_modes") or {}
    if modes.get("sim") and modes["trials"] != modes["sim"]:
        lines.append(
            f"- **the two sides ran different cost models**: the trials {modes['trials']}, the "
            f"simulation {modes['sim']}; a criterion that reads the cost (MC-EC's) chose under "
            "different costs: run both with `--cost ops`;"
        )
    return lines


def model_headline(m: dict[str, Any]) -> list[str]:
    """The headline's lines on the simulator's model: the reward ratio, the models' scores on
    the trials, and the trials folded in, judged held out."""
    lines = []
    ratio = m["performance"]["reward"]["points"]["end"].get("ratio") or {}
    if ratio.get("estimate") is not None:
        lines.append(
            f"- reward ratio real / simulated at the end: {_fmt(ratio['estimate'])} "
            f"[{_fmt(ratio['low'])}, {_fmt(ratio['high'])}] (95 % BCa bootstrap; the simulator "
            f"stepped on the {m['prediction']['sim_model']} model);"
        )
    pred = m["prediction"]
    if pred.get("recorded"):
        chosen = next(c for c in pred["candidates"] if c["model"] == pred["chosen"])
        first = next(c for c in pred["candidates"] if c["model"] == "first")
        lines.append(
            f"- next-state prediction of the trials, held out: first order "
            f"{first['nats_per_step']:.3f} nats/step, {pred['chosen']} (kept by the rule) "
            f"{chosen['nats_per_step']:.3f}, best {pred['best']};"
        )
    for model in m["heldout"].get("models", []):
        r = model["ratio"]
        if r["estimate"] is not None:
            lines.append(
                f"- trials folded in, judged on held-out trials ({m['heldout']['folds']}-fold): "
                f"{model['model']} model, reward ratio {_fmt(r['estimate'])} "
                f"[{_fmt(r['low'])}, {_fmt(r['high'])}];"
            )
    return lines
