"""The held-out score of the transition models, and the choice among them.

The candidates are those of :mod:`metanav.pipeline.transitions.models`.

Score (:func:`score_models`): the mean log-probability, in nats per step, that a model fitted on
other data gives the next state actually reached. Folds are whole stretches (k contiguous time
blocks of the exploration, or whole held-out recordings), never random steps: neighbouring steps
are correlated. An outcome a model never saw from (s, a) gets the floor ``FLOOR / n_states``
instead of probability zero (the model is mixed with ``FLOOR`` of the uniform distribution), the
same for every candidate; how many held-out steps needed it is reported. The 95 % interval
resamples the held-out blocks (:func:`scipy.stats.bootstrap`, percentile, paired across models).

Selection (:func:`select_model`): each family's ``kappa`` is the best on the same folds; then the
simplest family (fewest hidden states) whose score lies inside the best family's interval wins:
parsimony, so that on a world that is first order by construction first order is chosen.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from metanav.pipeline.errors import ModelOptionError, ModelsError
from metanav.pipeline.transitions.models import (
    BETAS,
    CELLS,
    CONTEXTS,
    FLOOR,
    HISTORY,
    KAPPAS,
    Chains,
    Context,
    Fit,
    fit,
    latent_counts,
    log_likelihood,
)

__all__ = ["ModelScore", "Scores", "hidden_states", "score_models", "select_model"]


@dataclass(frozen=True)
class ModelScore:
    """One candidate's held-out score: nats per step with its 95 % interval."""

    kind: Context
    kappa: int
    beta: int
    nats_per_step: float
    ci: tuple[float, float]
    steps: int
    unseen: int  #: held-out steps whose outcome the model never saw (scored by the floor)
    hidden_states: int  #: the simulator's hidden states for this model (its size)
    by_setting: Mapping[str, float] = field(default_factory=dict)  #: every (kappa, beta) tried

    def as_dict(self) -> dict[str, Any]:
        return {
            "model": self.kind,
            "kappa": self.kappa,
            "beta": self.beta,
            "nats_per_step": self.nats_per_step,
            "ci95": list(self.ci),
            "steps": self.steps,
            "unseen_outcomes": self.unseen,
            "hidden_states": self.hidden_states,
            "by_setting": dict(self.by_setting),
        }


@dataclass(frozen=True)
class Scores:
    """Every candidate's score on one evaluation, the choice and how it was made."""

    evaluation: str  #: "k-fold over N time blocks" or "held-out recordings (N trials)"
    candidates: tuple[ModelScore, ...]
    best: Context
    chosen: Context
    gains: Mapping[str, tuple[float, float, float]]  #: kind -> (gain over first, CI low, high)

    def by_kind(self, kind: str) -> ModelScore:
        for c in self.candidates:
            if c.kind == kind:
                return c
        raise KeyError(kind)

    def as_dict(self) -> dict[str, Any]:
        return {
            "evaluation": self.evaluation,
            "candidates": [c.as_dict() for c in self.candidates],
            "best": self.best,
            "chosen": self.chosen,
            "rule": "the simplest model (fewest hidden states) whose score lies inside the 95 % "
            "interval of the best's, among the models of the state history (fine, which needs "
            "the poses, is scored but kept only by name); kappa and beta per model: the best on "
            "the same folds",
            "gain_over_first": {
                k: {"nats_per_step": g[0], "ci95": [g[1], g[2]]} for k, g in self.gains.items()
            },
            "floor": FLOOR,
        }


def _ratio_ci(
    sums: Sequence[NDArray[np.float64]], counts: NDArray[np.float64], seed: int
) -> tuple[float, float]:
    """95 % percentile interval of sum(x - y ...)/sum(n) over resampled blocks."""
    if len(counts) < 2:
        return (float("nan"), float("nan"))

    def statistic(*columns: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
        *values, n = columns
        total = values[0].sum(axis=axis)
        for v in values[1:]:
            total = total - v.sum(axis=axis)
        return np.asarray(total / n.sum(axis=axis))

    result = stats.bootstrap(
        (*sums, counts),
        statistic,
        paired=True,
        vectorized=True,
        n_resamples=2000,
        method="percentile",
        confidence_level=0.95,
        random_state=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def _block_sums(
    ll: NDArray[np.float64], block: NDArray[np.int64], n_blocks: int
) -> NDArray[np.float64]:
    return np.asarray(np.bincount(block, weights=ll, minlength=n_blocks), dtype=np.float64)


def hidden_states(model: Fit) -> int:
    """How many hidden states the simulator of ``model`` has (see :func:`latent_counts`)."""
    if model.kind == "fine":  # each state itself (a reset's) and its cells
        return int(model.n1.shape[0] * (CELLS + 1))
    return int(latent_counts(model)[0].shape[0])


def score_models(
    train: Chains | None,
    held_out: Chains,
    n_states: int,
    n_actions: int,
    *,
    folds: int = 5,
    kinds: Sequence[Context] = CONTEXTS,
    kappas: Sequence[int] = KAPPAS,
    betas: Sequence[int] = BETAS,
    seed: int = 0,
    extra: Chains | None = None,
    settings: Mapping[str, tuple[int, int]] | None = None,
) -> Scores:
    """Score every candidate, choose one (:func:`select_model`).

    ``train`` None: k-fold over ``held_out``'s blocks (``folds`` contiguous groups of blocks,
    each scored by a model fitted on the others). Otherwise: fitted on ``train``, scored on
    ``held_out`` (every block a held-out recording). ``extra``: more training steps (trials
    folded into the table), added to every fold's training and never scored. ``settings``:
    each model's (kappa, beta) fixed beforehand (chosen on other data), instead of the best of
    the grids on ``held_out`` itself.
    """
    if len(held_out) == 0:
        msg = "no held-out step to score: the recordings hold no completed action"
        raise ModelsError(msg)
    for chains in (held_out, train, extra):
        highest = (
            -1
            if chains is None or not len(chains)
            else int(max(chains.state.max(), chains.next_state.max()))
        )
        if highest >= n_states or (chains is not None and len(chains) and (
            int(chains.action.max()) >= n_actions or int(chains.state.min()) < 0
        )):  # fmt: skip
            msg = (
                f"the steps reach state {highest} or an action outside the model's "
                f"{n_states} states and {n_actions} actions: give the table's sizes"
            )
            raise ModelOptionError("n_states", msg)
    if held_out.cell is None or (train is not None and train.cell is None):
        kinds = [k for k in kinds if k != "fine"]  # no poses: no cell to condition on
    n_blocks = int(held_out.block.max()) + 1
    if train is None:
        if not 2 <= folds <= n_blocks:
            msg = (
                f"folds={folds!r} must lie in 2..{n_blocks} (the stretches the steps are cut into)"
            )
            raise ModelOptionError("folds", msg)
        fold_of_block = (np.arange(n_blocks) * folds) // n_blocks
        step_fold = fold_of_block[held_out.block]
        small = [f for f in range(folds) if (step_fold == f).sum() < 20]
        if small:
            msg = (
                f"fold {small[0]} holds {(step_fold == small[0]).sum()} steps, fewer than 20: "
                "give fewer folds or a longer recording"
            )
            raise ModelOptionError("folds", msg)
        splits = [(held_out.take(step_fold != f), step_fold == f) for f in range(folds)]
        if extra is not None:
            splits = [(on.then(extra), scored) for on, scored in splits]
        evaluation = f"k-fold over time: {folds} folds of contiguous stretches, {n_blocks} blocks"
    else:
        on = train if extra is None else train.then(extra)
        splits = [(on, np.ones(len(held_out), dtype=np.bool_))]
        evaluation = f"held-out recordings: {n_blocks} of them, each one block"
    counts = np.bincount(held_out.block, minlength=n_blocks).astype(np.float64)

    def grid(kind: Context) -> list[tuple[int, int]]:
        if settings is not None and kind in settings:
            return [settings[kind]]
        if kind == "first":
            return [(0, 0)]
        if kind == "smoothed":
            return [(0, b) for b in betas if b > 0]
        return [(k, b) for k in kappas for b in betas]

    results: dict[str, tuple[int, int, NDArray[np.float64], int, dict[str, float]]] = {}
    for kind in kinds:
        fitted = [(fit(on, kind, n_states, n_actions), scored) for on, scored in splits]
        best: tuple[float, int, int, NDArray[np.float64], int] | None = None
        by_setting: dict[str, float] = {}
        for kappa, beta in grid(kind):
            ll = np.empty(len(held_out))
            unseen = 0
            for model, scored in fitted:
                # contexts come from the whole chain: a fold's first step keeps its history
                values, floor_only = log_likelihood(
                    replace(model, kappa=kappa, beta=beta), held_out
                )
                ll[scored] = values[scored]
                unseen += int(floor_only[scored].sum())
            mean = float(ll.mean())
            by_setting[f"kappa={kappa},beta={beta}"] = mean
            if best is None or mean > best[0]:
                best = (mean, kappa, beta, ll, unseen)
        assert best is not None
        results[kind] = (best[1], best[2], best[3], best[4], by_setting)

    sums = {k: _block_sums(r[2], held_out.block, n_blocks) for k, r in results.items()}
    full = train if train is not None else held_out
    if extra is not None:
        full = full.then(extra)
    candidates = []
    for name, (kappa, beta, ll, unseen, by_setting) in results.items():
        kind = _as_context(name)
        size = hidden_states(fit(full, kind, n_states, n_actions, kappa=kappa, beta=beta))
        candidates.append(
            ModelScore(
                kind,
                kappa,
                beta,
                float(ll.mean()),
                _ratio_ci([sums[kind]], counts, seed),
                len(ll),
                unseen,
                size,
                by_setting,
            )
        )
    gains: dict[str, tuple[float, float, float]] = {}
    if "first" in results:
        for name in results:
            if name != "first":
                low, high = _ratio_ci([sums[name], sums["first"]], counts, seed)
                gain = float(results[name][2].mean() - results["first"][2].mean())
                gains[name] = (gain, low, high)
    # fine is scored beside the others, but kept only when asked for by name: the trials carry
    # no poses, so it can be neither scored on held-out trials nor folded with them
    best_kind, chosen = select_model([c for c in candidates if c.kind in HISTORY])
    return Scores(evaluation, tuple(candidates), best_kind, chosen, gains)


def _as_context(name: str) -> Context:
    for kind in CONTEXTS:
        if kind == name:
            return kind
    raise ModelsError(f"unknown model {name!r}; the candidates are {', '.join(CONTEXTS)}")


def select_model(candidates: Sequence[ModelScore]) -> tuple[Context, Context]:
    """(best, chosen): the best score, and the simplest candidate (fewest hidden states, then
    the order of :data:`CONTEXTS`) whose score lies inside the best's 95 % interval."""
    best = max(candidates, key=lambda c: c.nats_per_step)
    low = best.ci[0] if np.isfinite(best.ci[0]) else best.nats_per_step
    within = [c for c in candidates if c.nats_per_step >= low]
    chosen = min(within, key=lambda c: (c.hidden_states, CONTEXTS.index(c.kind)))
    return best.kind, chosen.kind
