"""Trials folded into the transition table as more experience, resets left out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet
import pytest

from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import InputFile, Provenance, read_provenance
from metanav.core.schemas import STATES, TRACES, TRANSITIONS
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.pipeline.errors import TrialsError
from metanav.pipeline.transitions.fold import fold_trials


def _trials(path: Path, rows: list[tuple[int, int, int, float | None, int]], n_states: int) -> Path:
    """rows: (state, action or None, next_state, reward, run)."""
    frame = pd.DataFrame(rows, columns=["state", "action", "next_state", "reward", "run"])
    frame["step"] = frame.groupby("run").cumcount()
    frame["agent"], frame["seed"] = "MC-EC", 0
    for name in TRACES.arrow.names:
        if name not in frame:
            frame[name] = None
    table = pa.Table.from_pandas(frame[TRACES.arrow.names], schema=TRACES.arrow,
                                 preserve_index=False)  # fmt: skip
    parameters = {"map": {"n_states": n_states}}
    write_parquet_atomic(
        table, path, Provenance(TRACES.name, TRACES.version, parameters=parameters)
    )
    return path


@pytest.fixture
def table_dir(tmp_path: Path) -> Path:
    counts = np.zeros((3, 2, 3), dtype=np.int64)
    counts[0, 0, 1] = counts[1, 0, 2] = counts[2, 1, 0] = 4
    TransitionTable(counts=counts).write(tmp_path / "explore", Provenance("transitions", 1))
    return tmp_path / "explore"


def test_trials_add_their_transitions_but_not_the_resets(table_dir: Path, tmp_path: Path) -> None:
    rows = [
        (0, 0, 1, 0.0, 0),
        (1, 0, 2, 1.0, 0),  # paid
        (2, 1, 0, 0.0, 0),  # the reset: the hand, not dynamics
        (0, 0, 0, 0.0, 0),  # a bump
        (0, 1, 2, 0.0, 1),  # a new run: a transition the exploration never saw
    ]
    trials = _trials(tmp_path / "trials.parquet", rows, n_states=3)
    assert fold_trials(table_dir, [trials]) == {str(trials): 4}
    table = TransitionTable.read(table_dir)
    assert table.counts[0, 0].tolist() == [1, 5, 0]
    assert table.counts[1, 0, 2] == 5
    assert table.counts[2, 1, 0] == 4  # the reset was not added
    assert table.counts[0, 1].tolist() == [0, 0, 1]
    assert int(table.counts.sum()) == 12 + 4
    provenance = read_provenance(table_dir / TABLE_FILE, TRANSITIONS.name, TRANSITIONS.version)
    assert provenance.inputs[-1].path.endswith("trials.parquet")
    assert provenance.parameters["folded_trials"] == {str(trials): 4}


def test_fold_refuses_trials_without_actions_or_of_another_map(
    table_dir: Path, tmp_path: Path
) -> None:
    logs = _trials(tmp_path / "logs.parquet", [(0, None, 1, 0.0, 0)], n_states=3)  # type: ignore[list-item]
    with pytest.raises(TrialsError, match=r"record no action .* no \(state, action\) transition"):
        fold_trials(table_dir, [logs])
    other = _trials(tmp_path / "other.parquet", [(0, 0, 1, 0.0, 0)], n_states=38)
    with pytest.raises(TrialsError, match=r"mapped on 38 states, the table has 3"):
        fold_trials(table_dir, [other])
    before = TransitionTable.read(table_dir).counts
    assert int(before.sum()) == 12  # nothing written after a refusal


def _states(path: Path, xs: list[float], made_by: str = "transitions") -> Path:
    table = pa.table(
        {"state": np.arange(len(xs), dtype=np.int32), "x": xs, "y": [0.5] * len(xs),
         "samples": np.ones(len(xs), dtype=np.int64)},
        schema=STATES.arrow,
    )  # fmt: skip
    summary = {"frame": "map", "made_by": made_by}
    write_parquet_atomic(table, path, Provenance("states", 1, summary=summary))
    return path


def test_fold_takes_a_reused_map_and_refuses_another(table_dir: Path, tmp_path: Path) -> None:
    # the table's own map, rewritten by `--map` reuse (a new file, the same centres), is the
    # trials' map; another map of as many states is not
    mine = _states(table_dir / "states.parquet", [0.5, 1.5, 2.5])
    reused = _states(tmp_path / "first" / "states.parquet", [0.5, 1.5, 2.5], "the first run")
    other = _states(tmp_path / "other" / "states.parquet", [0.5, 1.0, 2.5])
    assert InputFile.of(mine).sha256 != InputFile.of(reused).sha256
    rows = [(0, 0, 1, 0.0, 0)]

    def mapped_on(states: Path, name: str) -> Path:
        path = _trials(tmp_path / name, rows, n_states=3)
        frame = pa.parquet.read_table(path)
        parameters = {"map": {"n_states": 3, **vars(InputFile.of(states))}}
        write_parquet_atomic(frame, path, Provenance(TRACES.name, TRACES.version,
                                                     parameters=parameters))  # fmt: skip
        return path

    assert fold_trials(table_dir, [mapped_on(reused, "a.parquet")]) == {
        str(tmp_path / "a.parquet"): 1
    }
    with pytest.raises(TrialsError, match=r"were mapped on .*other/states.parquet.*another map"):
        fold_trials(table_dir, [mapped_on(other, "b.parquet")])


def test_trials_of_another_map_are_refused_for_scoring_too(table_dir: Path, tmp_path: Path) -> None:
    """Issue 20's bad input: `metanav score --trials` (and the model's fit) read trials with
    the folding's checks: trials mapped on another map are one-line refusals."""
    from metanav.pipeline.transitions.choose import read_trial_steps

    other = _trials(tmp_path / "other.parquet", [(0, 0, 1, 0.0, 0)], n_states=5)
    with pytest.raises(TrialsError, match=r"were mapped on 5 states, the table has 3"):
        read_trial_steps(other, table_dir, TransitionTable.read(table_dir))
    mine = _trials(tmp_path / "mine.parquet", [(0, 0, 1, 0.0, 0), (1, 0, 2, 0.0, 0)], n_states=3)
    assert len(read_trial_steps(mine, table_dir, TransitionTable.read(table_dir))) == 2
