"""The compiled engine's compact world and MB's compact rows: wide rows, blocks, untried pairs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metanav.agents.params import PRESETS
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.sim.engine import ENGINE_ENV, _World
from metanav.sim.loop import COLUMNS, run_agent
from metanav.sim.task import Change, Task, block_counts


def _dense_world(table: TransitionTable, task: Task) -> dict[str, np.ndarray]:
    """The kernel's world arrays computed the plain way, from dense (S, A, S) counts."""

    def prepared(counts: np.ndarray) -> np.ndarray:
        counts = counts.copy()
        s_idx, a_idx = np.nonzero(counts.sum(axis=2) == 0)
        counts[s_idx, a_idx, s_idx] = 1
        return counts

    phases = [prepared(table.counts)]
    for change in task.changes:
        if change.block is not None:
            phases.append(prepared(block_counts(phases[-1], *change.block)))
        elif change.table is not None:
            phases.append(prepared(TransitionTable.read(change.table).counts))
    pairs = table.n_states * table.n_actions
    width = max(int((c > 0).sum(axis=2).max()) for c in phases)
    out = {
        "succ": np.zeros((len(phases), pairs, width), dtype=np.int64),
        "cum": np.zeros((len(phases), pairs, width)),
        "n_succ": np.zeros((len(phases), pairs), dtype=np.int64),
        "total": np.zeros((len(phases), pairs)),
    }
    for i, counts in enumerate(phases):
        flat = counts.reshape(pairs, table.n_states)
        for p in range(pairs):
            succ = np.nonzero(flat[p])[0]
            out["succ"][i, p, : len(succ)] = succ
            out["cum"][i, p, : len(succ)] = np.cumsum(flat[p])[succ]
            out["n_succ"][i, p] = len(succ)
            out["total"][i, p] = flat[p].sum()
    return out


def _wide_table(seed: int, n_states: int = 20, n_actions: int = 3) -> TransitionTable:
    """Pairs with up to 16 next states (wider than the public code's 10-bit window)."""
    rng = np.random.default_rng(seed)
    counts = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            if rng.random() < 0.1:
                continue  # untried
            succ = rng.choice(n_states, size=int(rng.integers(1, 17)), replace=False)
            counts[s, a, succ] = rng.integers(1, 4, size=len(succ))
    return TransitionTable(counts=counts)


def test_the_compact_world_equals_the_dense_one(tmp_path: Path) -> None:
    table = _wide_table(1)
    counts = table.counts.copy()
    counts[4, :, :] = 0
    counts[4, 0, 7] = 5  # state 4's only tried move goes to 7: blocking 4 <-> 7 leaves it untried
    table = TransitionTable(counts=counts)
    _wide_table(2).write(tmp_path, Provenance("transitions", 1))
    task = Task(
        steps=100,
        initial_states=(0,),
        reward_state=3,
        changes=(
            Change(10, block=(4, 7)),
            Change(20, move_reward=9),
            Change(30, block=(2, 2)),  # a self-loop removed
            Change(40, table=tmp_path),
            Change(50, block=(0, 1)),
        ),
    )
    world, dense = _World(table, task), _dense_world(table, task)
    for name, expected in dense.items():
        got = getattr(world, name)
        assert got.dtype == expected.dtype and got.shape == expected.shape, name
        assert np.array_equal(got, expected), name
    # the block left (4, a) untried for every a: the world keeps the agent in place
    assert world.n_succ[1, 4 * 3 : 5 * 3].tolist() == [1, 1, 1]
    assert world.succ[1, 4 * 3 : 5 * 3, 0].tolist() == [4, 4, 4]


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
def test_rows_wider_than_the_window_give_the_reference_traces(
    preset_name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Pairs that lead to more next states than the binary window's 10 bits: the kernel's rows
    grow past their first width, and the traces stay the reference's."""
    table = _wide_table(3)
    task = Task(
        steps=600, initial_states=(0, 1), reward_state=5, changes=(Change(300, move_reward=11),)
    )
    widest = 0
    for seed in range(4):
        runs = []
        for engine in ("python", "compiled"):
            monkeypatch.setenv(ENGINE_ENV, engine)
            runs.append(
                run_agent(
                    table,
                    task,
                    "MB",
                    preset=preset_name,
                    cost="ops",
                    seed=np.random.SeedSequence(seed),
                )
            )
        reference, compiled = runs
        for name in COLUMNS:
            nan_ok = reference[name].dtype.kind == "f"
            same = np.array_equal(reference[name], compiled[name], equal_nan=nan_ok)
            assert same and reference[name].dtype == compiled[name].dtype, (seed, name)
        pairs = compiled["state"].astype(np.int64) * 3 + compiled["action"]
        for p in np.unique(pairs):
            widest = max(widest, len(np.unique(compiled["next_state"][pairs == p])))
    assert widest > PRESETS["public-code"].mb.window  # the growing path was taken
