"""Every input the simulator used to accept as nonsense, refused in one line by `metanav replicate`
before any work: tables, world files, tasks and options (issue 12); and the reachability warning.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.core.errors import TableError
from metanav.core.provenance import Provenance
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.sim.reach import reach_warnings
from metanav.sim.task import Change, Task

TASK = "steps = 100\ninitial_states = [0, 1]\n[reward]\nstate = 3\nvalue = 1.0\n"


def _counts() -> np.ndarray:
    """Four states on a ring: action 0 forward (3 of 4) or stay, the others stay."""
    counts = np.zeros((4, 8, 4), dtype=np.int64)
    for s in range(4):
        counts[s, 0, (s + 1) % 4] = 3
        counts[s, 0, s] = 1
        counts[s, 1:, s] = 2
    return counts


@pytest.fixture
def good(tmp_path: Path) -> Path:
    TransitionTable(_counts()).write(tmp_path / "good", Provenance("transitions", 1))
    return tmp_path / "good"


def _rewrite(good: Path, where: Path, edit: Callable[[pd.DataFrame], pd.DataFrame]) -> Path:
    """``good``'s table with its rows edited, its metadata (provenance) kept."""
    original = pq.read_table(good / TABLE_FILE)
    frame = edit(original.to_pandas())
    table = pa.Table.from_pandas(frame, preserve_index=False)
    where.mkdir()
    pq.write_table(table.replace_schema_metadata(original.schema.metadata), where / TABLE_FILE)
    return where


def _replicate(
    capsys: pytest.CaptureFixture[str], table: Path, task: Path, out: Path, *extra: str
) -> tuple[int, str]:
    argv = ["replicate", str(table), "--task", str(task), "-o", str(out), "--agents", "MF"]
    code = main([*argv, "--runs", "1", "--workers", "1", "--cost", "ops", *extra])
    return code, capsys.readouterr().err


def _refused(code: int, err: str, pattern: str, out: Path) -> None:
    assert code == 1, err
    assert err.count("\n") == 1, err
    assert err.startswith("error: ") and "internal error" not in err
    assert re.search(pattern, err), err
    assert not out.exists()  # nothing was written


def _halve(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(probability=f["probability"] / 2)


def _nan_probability(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(probability=f["probability"].where(f.index != 2, np.nan))


def _negative_probability(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(probability=-f["probability"])


def _duplicate(f: pd.DataFrame) -> pd.DataFrame:
    return pd.concat([f, f.iloc[[1]]], ignore_index=True)


def _count_off(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(count=f["count"].where(f.index != 0, 7))


def _empty(f: pd.DataFrame) -> pd.DataFrame:
    return f.iloc[:0]


def _string_ids(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(state=f["state"].astype(str))


def _minus_one(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(state=f["state"].where(f.index != 4, -1))


def _nan_count(f: pd.DataFrame) -> pd.DataFrame:
    return f.assign(count=f["count"].astype(float).where(f.index != 5, np.nan))


# The good table's rows, in file order: (0,0,0) 1, (0,0,1) 3, (0,1,0) 2, ..., 9 per state.
@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (_nan_probability, r"row 2 \(state 0, action 1, next_state 0\) has probability nan, but "
         r"its count 2 of 2 gives 1\.0"),
        (_halve, r"row 0 \(state 0, action 0, next_state 0\) has probability 0\.125, but its "
         r"count 1 of 4 gives 0\.25; fix the count or the probability"),
        (_negative_probability, r"row 0 .* has probability -0\.25"),
        (_duplicate, r"row 36 \(state 0, action 0, next_state 1\) repeats row 1; a triple "
         r"appears once"),
        (_count_off, r"row 0 \(state 0, action 0, next_state 0\) has probability 0\.25, but its "
         r"count 7 of 10 gives 0\.7"),
        (_empty, r"holds no transitions; a table needs at least one counted transition"),
        (_string_ids, r"state must hold integers, but row 0 \(state '0', .*\) has '0'"),
        (_minus_one, r"row 4 \(state -1, action 3, next_state 0\) has state -1, outside 0\.\.3"),
        (_nan_count, r"count must hold whole numbers, but row 5 .* has nan"),
    ],
    ids=["nan-p", "halved-p", "negative-p", "duplicate", "count-vs-p", "empty", "string-ids",
         "state-minus-1", "nan-count"],
)  # fmt: skip
def test_bad_tables_are_refused_naming_row_and_value(
    good: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    edit: Callable[[pd.DataFrame], pd.DataFrame],
    pattern: str,
) -> None:
    bad = _rewrite(good, tmp_path / "bad", edit)
    task = tmp_path / "task.toml"
    task.write_text(TASK)
    code, err = _replicate(capsys, bad, task, tmp_path / "out")
    _refused(code, err, pattern, tmp_path / "out")


def test_a_table_without_probabilities_derives_them(good: Path, tmp_path: Path) -> None:
    bare = _rewrite(good, tmp_path / "bare", lambda f: f.drop(columns="probability"))
    np.testing.assert_array_equal(TransitionTable.read(bare).counts, _counts())


def test_a_frame_with_nan_counts_is_named_not_cast() -> None:
    frame = pd.DataFrame({"state": [0], "action": [0], "next_state": [0], "count": [np.nan]})
    with pytest.raises(TableError, match=r"^a transition frame's 'count' has a missing or NaN"):
        TransitionTable.from_frame(frame)
    negative = pd.DataFrame({"state": [-1], "action": [0], "next_state": [2], "count": [1]})
    with pytest.raises(TableError, match=r"^state ids must lie in 0\.\.2, found -1$"):
        TransitionTable.from_frame(negative)


def _world(tmp_path: Path, **changes: object) -> Path:
    raw: dict[str, object] = {
        "timecount": 10,
        "actioncount": 4,
        "transitionActions": [
            {"state": s, "transitions": [{"action": 0, "state": (s + 1) % 4, "prob": 2}]}
            for s in range(4)
        ],
    }
    raw.update(changes)
    path = tmp_path / "world.json"
    path.write_text(json.dumps(raw))
    return path


def test_bad_world_files_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    task = tmp_path / "task.toml"
    task.write_text(TASK)
    out = tmp_path / "out"
    world = _world(tmp_path, timecount="abc")
    _refused(
        *_replicate(capsys, world, task, out),
        r"'timecount' is 'abc'; it counts, so it must be an integer >= 0",
        out,
    )
    entries = json.loads(_world(tmp_path).read_text())["transitionActions"]
    entries[2]["transitions"][0]["state"] = 500
    world = _world(tmp_path, transitionActions=entries)
    _refused(
        *_replicate(capsys, world, task, out),
        r"transitionActions\[2\]\.transitions\[0\]\.state is 500, a state no entry of the file "
        r"lists \(it lists 4 states, 0\.\.3\)",
        out,
    )


@pytest.mark.parametrize(
    "case",
    [
        (TASK.replace("1.0", "nan"), (), r"reward value must be a finite number, not nan"),
        # its totals would be inf, and a summary of inf and NaN
        (TASK.replace("1.0", "1e308"), (), r"reward value 1e\+308 is beyond \+-1e\+100"),
        (TASK + "[[change]]\nat = 50\nmove_reward = 2\n[[change]]\nat = 10\nmove_reward = 1\n",
         (), r"the change at step 10 is listed after the one at step 50"),
        (TASK.replace("steps = 100", "steps = 0"), ("--steps", "50"),
         r"steps must be an integer >= 1, not 0"),
        (TASK, ("--window", "0"), r"--window 0 must be a whole number of steps, at least 1"),
        (TASK, ("--window", "100000"),
         r"--window 100000 is longer than a run \(100 steps\); choose at most 100"),
        (TASK, ("--hold", "-4"), r"--hold -4 must be a whole number of steps, at least 1"),
    ],
    ids=["value-nan", "value-huge", "out-of-order", "steps-hidden", "window-0", "window-long",
         "hold-negative"],
)  # fmt: skip
def test_bad_tasks_and_options_are_refused_before_any_work(
    good: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    case: tuple[str, tuple[str, ...], str],
) -> None:
    text, extra, pattern = case
    task = tmp_path / "task.toml"
    task.write_text(text)
    code, err = _replicate(capsys, good, task, tmp_path / "out", *extra)
    _refused(code, err, pattern, tmp_path / "out")


def test_a_swapped_in_table_with_nan_probabilities_is_refused(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _rewrite(good, tmp_path / "other", _nan_probability)
    task = tmp_path / "task.toml"
    task.write_text(TASK + '[[change]]\nat = 50\ntable = "other"\n')
    code, err = _replicate(capsys, good, task, tmp_path / "out")
    _refused(
        code, err, r"other/transitions\.parquet'.*row 2 .* has probability nan", tmp_path / "out"
    )


def test_figures_refuse_a_bad_window(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["figures", str(tmp_path), "--window", "0"])
    err = capsys.readouterr().err
    assert code == 1
    assert err == "error: --window 0 must be a whole number of steps, at least 1\n"


# ------------------------------------------------------------------------------ reachability


def _task(*changes: Change, initial: tuple[int, ...] = (0, 1), reward: int = 3) -> Task:
    return Task(steps=100, initial_states=initial, reward_state=reward, changes=changes)


def test_reachable_rewards_give_no_warning() -> None:
    assert reach_warnings(_task(), TransitionTable(_counts())) == []


def test_an_unreachable_reward_is_named_with_its_stretch_of_steps() -> None:
    counts = _counts()
    counts[2, 0, 3] = 0  # 3 can no longer be entered: 0 -> 1 -> 2 and back is all
    counts[2, 0, 2] = 1
    found = reach_warnings(_task(Change(60, move_reward=2)), TransitionTable(counts))
    assert found == [  # from step 60 on the reward is at 2, which both reach
        f"the rewarded state 3 cannot be reached from initial state {s} (it reaches {seen}) in "
        "the table, steps 0..59; every run starting there earns nothing then: check the task's "
        "states against the table"
        for s, seen in ((0, "3 states: 0, 1, 2"), (1, "2 states: 1, 2"))
    ]


def test_a_start_with_no_way_out_is_named() -> None:
    counts = _counts()
    counts[1, 0, 2] = 0  # state 1 only stays
    found = reach_warnings(_task(initial=(1,)), TransitionTable(counts))
    assert len(found) == 1
    assert found[0].startswith("initial state 1 has no way out (no tried transition leaves it)")
    assert "steps 0..99" in found[0]


def test_replicate_warns_before_running(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    counts = _counts()
    counts[2, 0, 3] = 0
    counts[2, 0, 2] = 1
    TransitionTable(counts).write(tmp_path / "cut", Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text(TASK)
    code, err = _replicate(capsys, tmp_path / "cut", task, tmp_path / "out", "--steps", "60")
    assert code == 0, err
    lines = err.splitlines()
    assert lines[0] == (
        "warning: the rewarded state 3 cannot be reached from initial state 0 (it reaches 3 "
        "states: 0, 1, 2) in the table, steps 0..59; every run starting there earns nothing "
        "then: check the task's states against the table"
    )
    assert lines[1].startswith(
        "warning: the rewarded state 3 cannot be reached from initial state 1"
    )
    assert "  MF      reward 0.0" in err
