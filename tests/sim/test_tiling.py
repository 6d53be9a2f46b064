"""The tiled worlds of metanav.sim.tiling and `metanav world tile`: a hand-checked tiling of a
4-state table (counts, indices, corridors, reset rows, the task), the one-copy identity on the real
arena, and the command's one-line errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from metanav.cli import main
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimOptionError
from metanav.sim.task import load_task, validate
from metanav.sim.tiling import TASK_FILE, Corridor, tile_world, write_tiled

ROOT = Path(__file__).resolve().parents[2]

# A 4-state arena: 0 is the start, 1 the first goal, 3 the goal after the change; 2 bumps on
# its east wall (+x, action 0, 6 times) and 0 on its west wall (-x, action 4, 5 times).
# In the first table 1's row encodes the reset (to 0); in the swapped one 3's does.
_FIRST = [
    *[(0, a, 1, 2) for a in range(4)],
    (0, 4, 0, 5),
    *[(0, a, 0, 1) for a in range(5, 8)],
    *[(1, a, 0, 1) for a in range(8)],
    (2, 0, 2, 6),
    *[(2, a, 3, 1) for a in range(1, 8)],
    *[(3, a, 2, 3) for a in range(8)],
]
_REAL_1 = [(1, a, 2, 2) for a in range(8)]  # state 1's real dynamics
_RESET_3 = [(3, a, 0, 1) for a in range(8)]


def _table(triples: list[tuple[int, int, int, int]], resets: tuple[int, ...]) -> TransitionTable:
    counts = np.zeros((4, 8, 4), dtype=np.int64)
    for s, a, s2, n in triples:
        counts[s, a, s2] += n
    return TransitionTable(counts=counts, reset_rows=resets)


@pytest.fixture
def tiny(tmp_path: Path) -> tuple[Path, Path]:
    first = _table(_FIRST, (1,))
    swapped = [t for t in _FIRST if t[0] not in (1, 3)] + _REAL_1 + _RESET_3
    first.write(tmp_path / "first", Provenance("transitions", 1))
    _table(swapped, (3,)).write(tmp_path / "second", Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text(
        "steps = 20\ninitial_states = [0]\n[reward]\nstate = 1\n"
        '[[change]]\nat = 10\nmove_reward = 3\n[[change]]\nat = 10\ntable = "second"\n'
    )
    return tmp_path / "first", task


def test_three_copies_of_a_tiny_table_by_hand(tiny: tuple[Path, Path], tmp_path: Path) -> None:
    table_dir, task_file = tiny
    first, task = TransitionTable.read(table_dir), load_task(task_file)
    world = tile_world(first, task, 3, corridor_count=2)
    assert world.corridor == Corridor(east=2, west=0, moved=2)  # the walls that bump most
    assert (world.goal_copy, world.states_per_copy) == (1, 4)
    c = world.table.counts
    assert c.shape == (12, 8, 12)
    # copy 2 (states 8..11) away from the corridors' rows is the table itself
    assert np.array_equal(c[10:12, :, 8:12], first.counts[2:4])
    # the corridors: 2 of the 6 east bumps of 2 (copy 0) go to 4 (copy 1's 0), 2 of its 5 west
    # bumps come back; the same between copy 1 (6) and copy 2 (8); the copy 2 east wall stays
    assert (c[2, 0, 2], c[2, 0, 4], c[4, 4, 4], c[4, 4, 2]) == (4, 2, 3, 2)
    assert (c[6, 0, 6], c[6, 0, 8], c[8, 4, 8], c[8, 4, 6]) == (4, 2, 3, 2)
    assert (c[10, 0, 10], c[0, 4, 0]) == (6, 5)
    # every pair keeps its number of executions
    assert np.array_equal(c.sum(axis=2)[[2, 4, 6, 8]], first.counts.sum(axis=2)[[2, 0, 2, 0]])
    # state 1's reset stays in the home copy only; copies 1 and 2 get its real dynamics
    assert world.table.reset_rows == (1,)
    assert c[1, :, 0].tolist() == [1] * 8 and c[1].sum() == 8
    assert c[5, :, 6].tolist() == [2] * 8 and c[5].sum() == 16
    assert c[9, :, 10].tolist() == [2] * 8 and c[9].sum() == 16
    assert int(c.sum()) == 3 * int(first.counts.sum()) + 2 * 8
    # the task: start and first goal at home, the change in copy 1, the swap tiled likewise
    assert (world.task.initial_states, world.task.reward_state) == ((0,), 1)
    assert [ch.move_reward for ch in world.task.changes] == [7, None]
    (swap,) = world.swaps
    s = swap.counts
    assert swap.reset_rows == (7,)
    assert s[7, :, 0].tolist() == [1] * 8 and s[7].sum() == 8  # to the home copy's start
    assert s[3, :, 2].tolist() == [3] * 8 and s[11, :, 10].tolist() == [3] * 8
    assert (s[2, 0, 4], s[6, 0, 8]) == (2, 2)
    # 0 -> 1 for the first goal; 0 1 2 | 4 5 6 7 for the moved one
    assert world.distances == {1: 1, 7: 6}

    out = tmp_path / "tiled"
    task_path = write_tiled(world, out, inputs=[table_dir, task_file])
    again, again_task = TransitionTable.read(out), load_task(task_path)
    validate(again_task, again)  # the written task runs on the written tables
    assert np.array_equal(again.counts, c) and again.reset_rows == (1,)
    assert np.array_equal(TransitionTable.read(out / "swap1").counts, s)
    assert again_task.changes[1].table == (out / "swap1").resolve()
    provenance = read_provenance(out / "transitions.parquet", "transitions", 1)
    assert provenance.parameters["copies"] == 3
    assert provenance.parameters["corridor"] == {"east": 2, "west": 0, "moved": 2}
    assert len(provenance.inputs) == 2


def test_the_goal_copy_and_given_borders(tiny: tuple[Path, Path]) -> None:
    first, task = TransitionTable.read(tiny[0]), load_task(tiny[1])
    world = tile_world(first, task, 3, goal_copy=2, corridor_count=1)
    assert [ch.move_reward for ch in world.task.changes] == [11, None]
    assert world.swaps[0].reset_rows == (11,)
    assert world.distances[11] == 9  # two corridors: 0 1 2 | 4 5 6 | 8 9 10 11
    with pytest.raises(SimOptionError, match=r"east=1 is a reset-encoding row"):
        tile_world(first, task, 2, east=1)
    with pytest.raises(SimOptionError, match=r"east=0 bumps 0 times moving action 0"):
        tile_world(first, task, 2, east=0)
    with pytest.raises(SimOptionError, match=r"goal_copy=3 must be a copy, 0\.\.2"):
        tile_world(first, task, 3, goal_copy=3)
    with pytest.raises(SimOptionError, match=r"copies=0 must be an integer >= 1"):
        tile_world(first, task, 0)
    # 4 states x 8 actions: (4c)^2 x 8 x 8 bytes <= 4 GiB for c <= 2048 copies
    with pytest.raises(
        SimOptionError, match=r"copies=2049 makes a table of 4 GiB .* at most 2048 copies"
    ):
        tile_world(first, task, 2049)


def test_one_copy_of_the_real_arena_is_the_real_arena() -> None:
    table = TransitionTable.read(ROOT / "data" / "real-arena" / "realistic")
    task = load_task(ROOT / "data" / "tasks" / "paper_real_arena.toml")
    world = tile_world(table, task, 1)
    newgoal = TransitionTable.read(ROOT / "data" / "real-arena" / "newgoal")
    assert np.array_equal(world.table.counts, table.counts)
    assert np.array_equal(world.swaps[0].counts, newgoal.counts)
    assert (world.table.reset_rows, world.swaps[0].reset_rows) == ((18,), (34,))
    assert [ch.move_reward for ch in world.task.changes] == [34, None]
    # on the real arena the corridor goes through 31's east wall and 0's west wall
    assert world.corridor == Corridor(east=31, west=0, moved=4)


def test_the_command_writes_the_world_and_its_errors_are_one_line(
    tiny: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table_dir, task_file = tiny
    out = tmp_path / "cli"
    base = ["world", "tile", str(table_dir), "--task", str(task_file)]
    assert main([*base, "--copies", "2", "--corridor-count", "2", "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["swap1", TASK_FILE, "transitions.parquet"]
    assert TransitionTable.read(out).n_states == 8
    assert "2 copies x 4 states = 8 states" in capsys.readouterr().err
    cases = [
        (["--copies", "0"], r"^error: --copies 0 must be an integer >= 1"),
        (["--copies", "2", "--goal-copy", "2"], r"^error: --goal-copy 2 must be a copy, 0\.\.1"),
        (["--copies", "2", "--west", "3"], r"^error: --west 3 is a reset-encoding row"),
        (["--copies", "2", "--corridor-count", "9"], r"^error: --east 2 bumps 6 times"),
    ]
    for extra, pattern in cases:
        assert main([*base, *extra, "-o", str(tmp_path / "bad")]) == 1
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, err
        assert re.search(pattern, err), err
        assert not (tmp_path / "bad").exists()
    missing = ["world", "tile", str(tmp_path / "nope"), "--task", str(task_file)]
    assert main([*missing, "--copies", "2", "-o", str(tmp_path / "bad")]) == 1
    assert capsys.readouterr().err.startswith("error: no table at ")
