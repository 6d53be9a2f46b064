"""Task files: loading, the --steps override, and every refusal (one-line TaskError)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.sim.errors import TaskError
from metanav.sim.task import Change, load_task, read_any_table, validate
from metanav.sim.worldfile import export_world

REPO = Path(__file__).resolve().parents[2]
BASE = """steps = 100
initial_states = [0, 3]
[reward]
state = 2
value = 1.0
"""


def _table(n: int = 5, resets: tuple[int, ...] = ()) -> TransitionTable:
    counts = np.zeros((n, 8, n), dtype=np.int64)
    for s in range(n):
        counts[s, 0, (s + 1) % n] = 2  # action 0: the next state
        counts[s, 0, s] = 1  # ... or stay
        counts[s, 1:, s] = 1  # the others: stay
        counts[s, 1, (s - 1) % n] = 1  # ... or go back
    return TransitionTable(counts=counts, reset_rows=resets)


def _write(tmp_path: Path, text: str, name: str = "task.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_paper_tasks_load() -> None:
    task = load_task(REPO / "data" / "tasks" / "paper_goal_change.toml")
    assert (task.steps, task.initial_states, task.reward_state, task.reward_value) == (
        6400,
        (0, 32),
        18,
        1.0,
    )
    assert task.changes == (Change(1600, move_reward=34),)
    arena = load_task(REPO / "data" / "tasks" / "paper_real_arena.toml", steps=3200)
    assert arena.steps == 3200
    assert [c.kind for c in arena.changes] == ["move_reward", "table"]
    assert arena.changes[1].table == (REPO / "data" / "real-arena" / "newgoal").resolve()


def test_paper_arena_task_validates_on_the_real_arena(shared_data: Path) -> None:
    table = read_any_table(shared_data / "realisticNavWorld.json")
    validate(load_task(REPO / "data" / "tasks" / "paper_real_arena.toml"), table)
    with pytest.raises(TaskError, match=r"from step 1600 state 18 is not rewarded .* swap in"):
        validate(load_task(REPO / "data" / "tasks" / "paper_goal_change.toml"), table)


def test_changes_in_order_and_relative_table_path(tmp_path: Path) -> None:
    sub = tmp_path / "tables" / "other"
    sub.mkdir(parents=True)
    _table().write(sub, Provenance("x", 1))
    text = (
        BASE + '[[change]]\nat = 10\nblock = [0, 4]\n[[change]]\nat = 50\ntable = "tables/other"\n'
    )
    task = load_task(_write(tmp_path, text))
    assert [(c.at, c.kind) for c in task.changes] == [(10, "block"), (50, "table")]
    assert task.changes[1].table == sub.resolve()
    validate(task, _table())


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("steps = 10\n", r"missing 'initial_states'"),
        ("speed = 3\n" + BASE, r"unknown keys \['speed'\]"),
        (BASE + "colour = 3\n", r"unknown \[reward\] keys \['colour'\]"),
        (BASE.replace("[0, 3]", "[]"), r"initial_states must be a non-empty list"),
        (BASE.replace("steps = 100", "steps = -4"), r"steps must be an integer >= 1, not -4"),
        (BASE + "[[change]]\nat = 100\nmove_reward = 3\n", r"change at step 100 is past the end"),
        (BASE + "[[change]]\nat = 5\n", r"needs exactly one of"),
        (BASE + "[[change]]\nat = 5\nmove_reward = 3\nblock = [1, 2]\n", r"exactly one of"),
        (BASE + "[[change]]\nat = 5\nblock = [1, 1]\n", r"two different states"),
        (BASE + "[[change]]\nat = 5\nwhat = 1\n", r"unknown \[\[change\]\] keys \['what'\]"),
        ("steps = [1\n", r"is not valid TOML"),
        (
            BASE + "[[change]]\nat = 50\nmove_reward = 3\n[[change]]\nat = 10\nmove_reward = 1\n",
            r"the change at step 10 is listed after the one at step 50; list the \[\[change\]\] "
            r"tables in the order of their steps$",
        ),
        (BASE.replace("value = 1.0", "value = nan"), r"reward value must be a finite number"),
        (BASE.replace("value = 1.0", "value = -inf"), r"reward value must be a finite number"),
    ],
)
def test_load_refusals(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(TaskError, match=match):
        load_task(_write(tmp_path, text))


def test_missing_file_and_steps_override(tmp_path: Path) -> None:
    with pytest.raises(TaskError, match=r"no task file at .*nope.toml"):
        load_task(tmp_path / "nope.toml")
    path = _write(tmp_path, BASE + "[[change]]\nat = 60\nmove_reward = 3\n")
    assert load_task(path, steps=500).steps == 500
    # a shorter --steps cuts the task, and says so (test_a_shorter_steps_cuts_the_task_...)
    with pytest.warns(UserWarning, match=r"its change move_reward at step 60 is left out"):
        assert load_task(path, steps=40).changes == ()


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("", r"initial state 7 is not a state of the table \(states 0\.\.4\)"),
        ("[[change]]\nat = 5\nmove_reward = 9\n", r"the reward moved at step 5 9 is not a state"),
        ("[[change]]\nat = 5\nblock = [1, 8]\n", r"blocked state at step 5 8 is not a state"),
    ],
)
def test_states_the_table_lacks(tmp_path: Path, extra: str, match: str) -> None:
    text = (BASE.replace("[0, 3]", "[0, 7]") if not extra else BASE) + extra
    with pytest.raises(TaskError, match=match):
        validate(load_task(_write(tmp_path, text)), _table())


def test_block_that_empties_a_row_is_named(tmp_path: Path) -> None:
    counts = _table().counts.copy()
    counts[1, 0] = 0
    counts[1, 0, 2] = 3  # (1, 0) only leads to 2
    task = load_task(_write(tmp_path, BASE + "[[change]]\nat = 5\nblock = [2, 1]\n"))
    with pytest.raises(TaskError, match=r"blocking 2<->1 at step 5 leaves \(state 1, action 0\)"):
        validate(task, TransitionTable(counts=counts))


def test_reset_rows_refused_unless_rewarded(tmp_path: Path) -> None:
    validate(load_task(_write(tmp_path, BASE)), _table(resets=(2,)))  # 2 is rewarded: fine
    with pytest.raises(TaskError, match=r"from step 0 state 4 is not rewarded .* state 4's real"):
        validate(load_task(_write(tmp_path, BASE)), _table(resets=(4,)))
    moved = load_task(_write(tmp_path, BASE + "[[change]]\nat = 30\nmove_reward = 4\n"))
    with pytest.raises(TaskError, match=r"from step 30 state 2 is not rewarded"):
        validate(moved, _table(resets=(2,)))


def test_swapped_world_file_and_shape_check(tmp_path: Path) -> None:
    export_world(_table(resets=(4,)), tmp_path / "world.json")
    text = (
        BASE + '[[change]]\nat = 30\nmove_reward = 4\n[[change]]\nat = 30\ntable = "world.json"\n'
    )
    task = load_task(_write(tmp_path, text))
    validate(task, _table(resets=(2,)))
    export_world(_table(n=6), tmp_path / "world.json")
    with pytest.raises(TaskError, match=r"has shape \(6, 8, 6\), the task's table \(5, 8, 5\)"):
        validate(task, _table(resets=(2,)))
    with pytest.raises(TaskError, match=r"no table at"):
        read_any_table(tmp_path / "absent")


def test_a_shorter_steps_cuts_the_task_and_says_which_changes_it_leaves_out(
    tmp_path: Path,
) -> None:
    from metanav.core.errors import MetanavWarning

    path = tmp_path / "task.toml"
    path.write_text(
        "steps = 6400\ninitial_states = [0]\n\n[reward]\nstate = 2\n\n"
        "[[change]]\nat = 500\nmove_reward = 1\n\n[[change]]\nat = 1600\nblock = [0, 1]\n"
    )
    with pytest.warns(MetanavWarning, match=r"^steps=1000 cuts the task .* short: its change "
                      r"block at step 1600 is left out$"):  # fmt: skip
        task = load_task(path, steps=1000)
    assert (task.steps, [c.at for c in task.changes]) == (1000, [500])
    # the file's own steps: a change past them is still an error, not a cut
    path.write_text(path.read_text().replace("steps = 6400", "steps = 1000"))
    with pytest.raises(TaskError, match=r"a change at step 1600 is past the end of a 1000-step"):
        load_task(path)
