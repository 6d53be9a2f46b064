"""The multi-objective search of a sweep: Optuna's NSGA-II over the axes' values, resumable.

Optuna (the optional extra ``metanav[search]``) is imported when a search runs. The study is
kept in a SQLite file; asked again with the same name, it loads the finished trials and runs
only the rest. Objectives: maximise the reward ratio, minimise the cost ratio (to MB only).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from metanav.sim.errors import SimError

__all__ = ["nsga2", "storage_url", "trials_to_run"]

Evaluate = Callable[[dict[str, Any]], tuple[float, float]]


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as err:
        msg = "search='nsga2' needs Optuna, which is not installed; pip install 'metanav[search]'"
        raise SimError(msg) from err
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def storage_url(storage: Path) -> str:
    """The SQLite URL of ``storage``, escaped (issue 26, item 4): a ``?``, ``%`` or ``#`` in
    the output path is the path's, not the URL's query or an escape, so the study stays in the
    output folder whatever its name."""
    from sqlalchemy.engine import URL  # Optuna's own dependency: there wherever Optuna is

    return URL.create("sqlite", database=str(Path(storage).resolve())).render_as_string(
        hide_password=False
    )


def trials_to_run(storage: Path, study_name: str, trials: int) -> int:
    """How many trials :func:`nsga2` will run now to reach ``trials`` finished ones; first marks
    FAIL the trials an earlier, killed session left RUNNING.

    The caller must hold the sweep folder's lock: no other session can be running this study,
    so a RUNNING trial is one whose process died (Optuna would keep it RUNNING for good).
    """
    optuna = _optuna()
    if not storage.is_file():
        return trials
    try:
        study = optuna.load_study(study_name=study_name, storage=storage_url(storage))
    except KeyError:  # no such study yet in the file
        return trials
    _fail_abandoned(optuna, study)
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    return max(trials - len(complete), 0)


def _fail_abandoned(optuna: Any, study: Any) -> None:
    """Mark FAIL the trials left RUNNING (see :func:`trials_to_run`)."""
    running = optuna.trial.TrialState.RUNNING
    for trial in study.get_trials(deepcopy=False, states=(running,)):
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)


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
    returns the points of all its finished trials (earlier runs' too). Trials an earlier,
    killed session left RUNNING are marked FAIL first (the caller holds the folder's lock)."""
    optuna = _optuna()
    study = optuna.create_study(
        study_name=study_name,
        storage=storage_url(storage),
        directions=["maximize", "minimize"],
        sampler=optuna.samplers.NSGAIISampler(population_size=population, seed=seed),
        load_if_exists=True,
    )
    _fail_abandoned(optuna, study)
    finished = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    remaining = max(trials - finished, 0)
    if finished:
        # resumed: the sampler seeded again from the same seed would draw the kept trials' points
        # once more; seeded past them, its draws are new (not those an uninterrupted search
        # would have made, as the sweep says)
        study.sampler = optuna.samplers.NSGAIISampler(
            population_size=population, seed=seed + finished
        )

    def objective(trial: Any) -> tuple[float, float]:
        point = {path: trial.suggest_categorical(path, list(values)) for path, values in axes}
        return evaluate(point)

    if remaining:
        study.optimize(objective, n_trials=remaining)
    complete = optuna.trial.TrialState.COMPLETE
    return [dict(t.params) for t in study.trials if t.state == complete]
