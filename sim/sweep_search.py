"""The multi-objective search of a sweep: Optuna's NSGA-II over the axes' values, resumable.

Optuna (the optional extra ``metanav[search]``) is imported when a search runs. The study is
kept in a SQLite file; asked again with the same name, it loads the finished trials and runs
only the rest. Objectives: maximise the reward ratio, minimise the cost ratio (to MB only).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sim.errors import SimError

__all__ = ["nsga2"]

Evaluate = Callable[[dict[str, Any]], tuple[float, float]]


def nsga2(
    axes: Sequence[tuple[str, Sequence[Any]]],
    evaluate: Evaluate,
    *,
    trials: int,
    seed: int,
    storage: Path,
    study_name: str,
    population: int = 10,
) -> list[dict[str, Any]]:
    """Run the study ``study_name`` in ``storage`` up to ``trials`` finished trials, each
    ``evaluate(point)`` of a point drawn from ``axes`` (``(record.field, values)`` pairs);
    returns the points of all its finished trials (earlier runs' too)."""
    try:
        import optuna
    except ImportError as err:
        msg = "search='nsga2' needs Optuna, which is not installed; pip install 'metanav[search]'"
        raise SimError(msg) from err
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=study_name,
        storage=f"sqlite:///{storage}",
        directions=["maximize", "minimize"],
        sampler=optuna.samplers.NSGAIISampler(population_size=population, seed=seed),
        load_if_exists=True,
    )
    finished = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    remaining = max(trials - finished, 0)

    def objective(trial: optuna.Trial) -> tuple[float, float]:
        point = {path: trial.suggest_categorical(path, list(values)) for path, values in axes}
        return evaluate(point)

    if remaining:
        study.optimize(objective, n_trials=remaining)
    complete = optuna.trial.TrialState.COMPLETE
    return [dict(t.params) for t in study.trials if t.state == complete]
