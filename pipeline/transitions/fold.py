"""Trials folded into the transition table: the loop exploration -> trials -> better table.

``metanav transitions BAG... --map STATES --fold-trials TRIALS.parquet -o OUT`` (issue 15): the
trials' transitions (``metanav trials``' traces, mapped on the same ``states.parquet``) are
added to the exploration's counts as further experience. What is added is what the reality-gap
report compares (:func:`metanav.pipeline.gap.compare.dynamics_steps`): not the reset after a paid
step (the experimenter's hand is not dynamics), not a step without an action, not a state whose
table row encodes a reset. The table's provenance lists each trials file among its inputs (with
its sha256) and the count added from it (``parameters["folded_trials"]``).

Deviation: the trials are a policy's experience, not random exploration: the counts of the pairs
the policy prefers grow faster, and a pair whose outcome depends on how the state was entered
(docs/reality-gap) takes the policy's side of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from metanav.core.provenance import InputFile, Provenance, read_provenance
from metanav.core.schemas import TRANSITIONS
from metanav.core.states import STATES_FILE, read_states
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.core.traces import read_traces_provenance, traces_dataset, traces_files
from metanav.pipeline.errors import TrialsError

__all__ = ["fold_trials", "read_trials_of", "same_centres", "trial_counts"]


def trial_counts(frame: pd.DataFrame, table: TransitionTable) -> tuple[np.ndarray, int]:
    """n(s, a, s') of the trial steps that are dynamics, and the number of steps left out."""
    frame = frame.sort_values(["run", "step"], kind="stable")
    paid_before = frame.groupby("run")["reward"].shift(1).fillna(0.0) > 0
    keep = ~paid_before & frame["action"].notna() & ~frame["state"].isin(list(table.reset_rows))
    kept = frame[keep]
    counts = np.zeros_like(table.counts)
    np.add.at(
        counts,
        (
            kept["state"].to_numpy(np.int64),
            kept["action"].to_numpy(np.int64),
            kept["next_state"].to_numpy(np.int64),
        ),
        1,
    )
    return counts, int((~keep).sum())


def same_centres(trial_map: str | None, states: Path) -> bool:
    """Whether the trials' map file, where it still exists, has the table's centres: a map
    reused with ``--map`` is rewritten (a new provenance, a new sha256) but the same states."""
    if not trial_map or not Path(trial_map).exists():
        return False
    mine, theirs = read_states(states).centres, read_states(Path(trial_map)).centres
    return mine.shape == theirs.shape and bool(np.allclose(mine, theirs))


def _check_map(path: Path, parameters: dict[str, Any], table_dir: Path, n_states: int) -> None:
    trial_map = parameters.get("map") or {}
    states = table_dir / STATES_FILE
    sha = trial_map.get("sha256")
    if (
        sha
        and states.exists()
        and InputFile.of(states).sha256 != sha
        and not same_centres(trial_map.get("path"), states)
    ):
        msg = (
            f"the trials {str(path)!r} were mapped on {trial_map.get('path')!r}, not on "
            f"{str(states)!r}: their states are another map's; map them with this one"
        )
        raise TrialsError(msg)
    if trial_map.get("n_states") not in (None, n_states):
        msg = (
            f"the trials {str(path)!r} were mapped on {trial_map['n_states']!r} states, the "
            f"table has {n_states}; map them with {str(states)!r}"
        )
        raise TrialsError(msg)


def read_trials_of(path: Path, table_dir: Path, n_states: int) -> pd.DataFrame:
    """The trial traces ``path`` (``metanav trials``), checked to be of the map of
    ``table_dir`` and to record their actions."""
    path = Path(path) / "trials.parquet" if Path(path).is_dir() else Path(path)
    if not (path.exists() and traces_files(path)):
        msg = f"no trial traces at {str(path)!r}; make them with `metanav trials`"
        raise TrialsError(msg)
    _check_map(path, read_traces_provenance(path).parameters, table_dir, n_states)
    frame: pd.DataFrame = traces_dataset(path).to_table().to_pandas()
    if frame["action"].isna().all():
        msg = (
            f"the trials {str(path)!r} record no action (the public implementation's logs "
            "do not): they hold no (state, action) transition to add or to score"
        )
        raise TrialsError(msg)
    highest = int(max(frame["state"].max(), frame["next_state"].max()))
    if highest >= n_states or int(frame["state"].min()) < 0:
        msg = (
            f"the trials {str(path)!r} visit state {highest!r}, the table has states "
            f"0..{n_states - 1}: map them with {str(Path(table_dir) / STATES_FILE)!r}"
        )
        raise TrialsError(msg)
    return frame


def fold_trials(table_dir: Path, trials: list[Path]) -> dict[str, int]:
    """Add the trials' transitions to ``table_dir/transitions.parquet``, rewritten atomically
    with the trials among its inputs; returns the count added per trials file (none given: the
    table is left as it is)."""
    if not trials:
        return {}
    table_dir = Path(table_dir)
    table_path = table_dir / TABLE_FILE
    table = TransitionTable.read(table_path)
    provenance = read_provenance(table_path, TRANSITIONS.name, TRANSITIONS.version)
    counts = table.counts.copy()
    added: dict[str, int] = {}
    inputs = list(provenance.inputs)
    for given in trials:
        path = Path(given) / "trials.parquet" if Path(given).is_dir() else Path(given)
        frame = read_trials_of(path, table_dir, table.n_states)
        more, _ = trial_counts(frame, table)
        counts += more
        added[str(path)] = int(more.sum())
        inputs.append(InputFile.of(path))
    folded = Provenance(
        TRANSITIONS.name,
        TRANSITIONS.version,
        inputs=inputs,
        parameters={**provenance.parameters, "folded_trials": added},
        summary=dict(provenance.summary),
    )
    TransitionTable(counts, table.reset_rows, table.extra).write(table_dir, folded)
    return added
