"""The model stage: score the candidate transition models and write the chosen one.

``metanav transitions ... --model auto`` (after the table) and ``metanav score`` come here.
The candidates and their score are :mod:`metanav.pipeline.transitions.models`; this module reads the
recordings (the exploration's ``steps.parquet``, trial traces), checks they are of the table's
map, and writes ``model.parquet`` (:mod:`metanav.core.model`) beside the table, with every
candidate's score in its provenance and in ``scores.json``.

Every run writes both ``model.parquet`` (for first order, the table itself) and ``scores.json``
into the stage's staging folder, so the folder's table, model and scores are always one run's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from metanav.core.atomic import write_json_atomic
from metanav.core.model import LatentModel
from metanav.core.poses import POSES_FILE, read_poses
from metanav.core.provenance import InputFile, Provenance, json_safe, read_provenance, sibling
from metanav.core.schemas import TRANSITIONS
from metanav.core.states import STATES_FILE, read_states
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.pipeline.errors import ModelOptionError, ModelsError
from metanav.pipeline.transitions.finer import Partition, partition_steps
from metanav.pipeline.transitions.fold import read_trials_of
from metanav.pipeline.transitions.models import (
    CONTEXTS,
    Chains,
    Context,
    chains_from_steps,
    chains_from_trials,
    fit,
    latent_counts,
)
from metanav.pipeline.transitions.scoring import ModelScore, Scores, score_models
from metanav.pipeline.transitions.steps import STEPS_FILE

__all__ = [
    "MODELS",
    "SCORES_FILE",
    "ModelOptions",
    "ModelResult",
    "build_model",
    "exploration_chains",
    "folded_into",
    "read_trial_steps",
    "score_folder",
]

#: What ``--model`` takes: a candidate's name, or ``auto`` (the selection rule chooses).
MODELS: tuple[str, ...] = ("auto", *CONTEXTS)
SCORES_FILE = "scores.json"


@dataclass(frozen=True)
class ModelOptions:
    """Which transition model to build and how to score the candidates.

    ``model``: ``first`` (the paper's table: nothing is scored or written), ``auto`` (every
    candidate scored, the simplest within the best's interval kept) or a candidate's name
    (scored beside the others, kept whatever its score). ``folds``: the k of the k-fold over
    the exploration, in contiguous stretches; ``blocks``: how many stretches the exploration is
    cut into for the interval (each fold is ``blocks / folds`` of them). ``seed``: the
    bootstrap's.
    """

    model: str = "first"
    folds: int = 5
    blocks: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            msg = f"model={self.model!r} must be one of {', '.join(MODELS)}"
            raise ModelOptionError("model", msg)
        if isinstance(self.folds, bool) or not isinstance(self.folds, int) or self.folds < 2:
            msg = f"folds={self.folds!r} must be an integer >= 2 (5 is the default)"
            raise ModelOptionError("folds", msg)
        if not isinstance(self.blocks, int) or self.blocks < self.folds:
            msg = (
                f"folds={self.folds!r} needs at least as many blocks (blocks={self.blocks!r}): "
                "give fewer folds or more blocks"
            )
            raise ModelOptionError("folds", msg)


@dataclass(frozen=True)
class ModelResult:
    """What the stage scored and kept."""

    scores: Scores | None
    kind: str
    path: Path | None  #: the model written, None for first order

    def summary_lines(self) -> list[str]:
        lines = []
        if self.scores is not None:
            lines += score_lines(self.scores)
        where = f": {self.path}" if self.path is not None else " (the table itself)"
        lines.append(f"model: {self.kind}{where}")
        return lines


def score_lines(scores: Scores) -> list[str]:
    """The scores as the console shows them: one line per candidate."""
    lines = [f"held-out log-likelihood of the next state ({scores.evaluation}):"]
    for c in scores.candidates:
        gain = scores.gains.get(c.kind)
        extra = f", gain over first {gain[0]:+.3f} [{gain[1]:+.3f}, {gain[2]:+.3f}]" if gain else ""
        mark = " <- chosen" if c.kind == scores.chosen else ""
        lines.append(
            f"  {c.kind:<11} {c.nats_per_step:7.3f} nats/step [{c.ci[0]:.3f}, {c.ci[1]:.3f}] "
            f"(kappa {c.kappa}, beta {c.beta}, {c.hidden_states} hidden states, "
            f"{c.unseen} unseen outcomes){extra}{mark}"
        )
    return lines


def _partition(table_dir: Path, steps: pd.DataFrame) -> Partition | None:
    """The cells of the exploration's steps (the ``fine`` model), where its poses are beside
    the table; None without them (``fine`` is then not a candidate)."""
    poses, states = table_dir / POSES_FILE, table_dir / STATES_FILE
    if not (poses.exists() and states.exists()):
        return None
    return partition_steps(steps, read_poses(poses), read_states(states).centres)


def exploration_chains(table_dir: Path, blocks: int) -> tuple[Chains, Partition | None]:
    """The exploration's steps beside a table as chains in ``blocks`` stretches, with their
    cells where the poses are there too."""
    frame = _exploration(Path(table_dir))
    partition = _partition(Path(table_dir), frame)
    cells = None if partition is None else partition.cell
    return chains_from_steps(frame, blocks, cells), partition


def _exploration(table_dir: Path) -> pd.DataFrame:
    path = table_dir / STEPS_FILE
    if not path.exists():
        msg = (
            f"no {STEPS_FILE} in {str(table_dir)!r}: a model is fitted on the exploration's "
            "steps; give a folder of `metanav transitions`"
        )
        raise ModelsError(msg)
    return pd.read_parquet(path, columns=["t_start", "state", "action", "next_state", "bag"])


def read_trial_steps(path: Path, table_dir: Path, table: TransitionTable) -> pd.DataFrame:
    """A trials file of ``metanav trials`` on the table's map, checked
    (:func:`metanav.pipeline.transitions.fold.read_trials_of`)."""
    return read_trials_of(path, table_dir, table.n_states)


def _folded(table_dir: Path, table: TransitionTable, folded: Sequence[Path]) -> Chains | None:
    """The steps of the trials folded into the table, one chain after the other."""
    chains = None
    for path in folded:
        more = chains_from_trials(read_trial_steps(path, table_dir, table))
        chains = more if chains is None else chains.then(more)
    return chains


def score_folder(
    table_dir: Path,
    options: ModelOptions,
    trials: Path | None = None,
    folded: Sequence[Path] | None = None,
) -> tuple[TransitionTable, Scores]:
    """Every candidate's score: k-fold over the exploration of ``table_dir``, or fitted on the
    whole exploration and scored on the held-out ``trials``; ``folded`` trials are more
    training data in either case (the table's ``--fold-trials``; None: those the table's
    provenance lists)."""
    table_dir = Path(table_dir)
    table = TransitionTable.read(table_dir / TABLE_FILE)
    if folded is None:
        folded = folded_into(table_dir)
    steps = _exploration(table_dir)
    if len(steps) < 2 * options.blocks:
        msg = (
            f"the exploration holds {len(steps)} steps, too few for {options.blocks} blocks of "
            "at least 2: give fewer blocks (--blocks) or a longer exploration"
        )
        raise ModelOptionError("blocks", msg)
    if int(steps["state"].max()) >= table.n_states:
        msg = f"{str(table_dir / STEPS_FILE)!r} is not of the table's map ({table.n_states} states)"
        raise ModelsError(msg)
    partition = _partition(table_dir, steps)
    exploration = chains_from_steps(
        steps, options.blocks, None if partition is None else partition.cell
    )
    extra = _folded(table_dir, table, folded)
    if trials is None:
        scores = score_models(
            None, exploration, table.n_states, table.n_actions, folds=options.folds,
            seed=options.seed, extra=extra,
        )  # fmt: skip
    else:
        held_out = chains_from_trials(read_trial_steps(trials, table_dir, table))
        scores = score_models(
            exploration, held_out, table.n_states, table.n_actions, seed=options.seed,
            extra=extra,
        )  # fmt: skip
    return table, scores


def folded_into(table_dir: Path) -> list[Path]:
    """The trials files folded into the table of ``table_dir`` (its provenance), checked to
    be there still."""
    provenance = read_provenance(
        Path(table_dir) / TABLE_FILE, TRANSITIONS.name, TRANSITIONS.version
    )
    paths = [Path(p) for p in provenance.parameters.get("folded_trials") or {}]
    gone = [p for p in paths if not p.exists()]
    if gone:
        msg = (
            f"the table in {str(table_dir)!r} has the trials {str(gone[0])!r} folded in, and they "
            "are gone: its model cannot be fitted or scored without them"
        )
        raise ModelsError(msg)
    return paths


def build_model(table_dir: Path, options: ModelOptions, folded: Sequence[Path] = ()) -> ModelResult:
    """Score and write the model ``options`` asks for beside ``table_dir``'s table; ``folded``:
    the trials folded into the table (:func:`metanav.pipeline.transitions.fold.fold_trials`), which
    the model is fitted on too.

    Both files are always written, so that a folder made in one staging swap never keeps an
    earlier run's model beside a new table: ``model.parquet`` (for first order the table itself,
    with no hidden context) and ``scores.json`` (for ``first``: that nothing was scored)."""
    table_dir = Path(table_dir)
    parameters: dict[str, Any] = {"model": json_safe(asdict(options))}
    table = TransitionTable.read(table_dir / TABLE_FILE)
    scores: Scores | None = None
    if options.model == "first":
        kind: Context = "first"
        payload: dict[str, Any] = {"parameters": parameters, "kept": "first", "scored": False}
    else:
        table, scores = score_folder(table_dir, options, folded=folded)
        kind = scores.chosen if options.model == "auto" else options.model  # type: ignore[assignment]
        payload = {"parameters": parameters, **scores.as_dict(), "kept": kind, "scored": True}
    write_json_atomic(payload, table_dir / SCORES_FILE)
    summary: dict[str, Any] = {"chosen_by": options.model}
    if scores is not None:
        summary["scores"] = scores.as_dict()
    if kind == "first":
        n = table.n_states
        model = LatentModel("first", table, np.arange(n), np.full(n, -1), n)
    else:
        assert scores is not None
        model = _fitted_model(
            table_dir, table, scores.by_kind(kind), options, folded=folded, summary=summary
        )
    provenance = Provenance(
        "model",
        1,
        inputs=[
            sibling(table_dir / TABLE_FILE),
            sibling(table_dir / STEPS_FILE),
            *(InputFile.of(Path(p)) for p in folded),
        ],
        parameters=parameters,
        summary=summary,
    )
    path = model.write(table_dir, provenance)
    return ModelResult(scores, kind, None if kind == "first" else path)


def _fitted_model(
    table_dir: Path,
    table: TransitionTable,
    chosen: ModelScore,
    options: ModelOptions,
    *,
    folded: Sequence[Path],
    summary: dict[str, Any],
) -> LatentModel:
    """The chosen candidate fitted on the whole exploration (and the folded trials)."""
    kind = chosen.kind
    steps, partition = exploration_chains(table_dir, options.blocks)
    extra = _folded(table_dir, table, folded)
    if extra is not None:
        steps = steps.then(extra)
    fitted = fit(steps, kind, table.n_states, table.n_actions, kappa=chosen.kappa, beta=chosen.beta)
    if kind == "fine":
        assert partition is not None  # scored, so the poses were there
        fitted = replace(fitted, centre_cell=partition.centre_cell)
        summary["cell_centres"] = np.round(partition.centres, 4).tolist()
    if not np.array_equal(fitted.n1, table.counts):
        msg = (
            f"the table in {str(table_dir)!r} is not the count of its steps and folded trials "
            "(another run's table, or trials folded in by hand): make it again with "
            "`metanav transitions`"
        )
        raise ModelsError(msg)
    counts, observe, context = latent_counts(fitted)
    return LatentModel(
        kind, TransitionTable(counts), observe, context, table.n_states, chosen.kappa, chosen.beta
    )
