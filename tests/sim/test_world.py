"""The world: sampling against the table, resets, and the timing of scheduled changes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chisquare

from metanav.agents.params import PRESETS
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.sim.task import Change, Task
from metanav.sim.world import World

PAPER, PUBLIC = PRESETS["paper"].run, PRESETS["public-code"].run


def _line(n: int = 6) -> TransitionTable:
    """Action 0 moves right surely, action 1 moves left surely; state n-1 loops."""
    counts = np.zeros((n, 2, n), dtype=np.int64)
    for s in range(n):
        counts[s, 0, min(s + 1, n - 1)] = 1
        counts[s, 1, max(s - 1, 0)] = 1
    return TransitionTable(counts=counts)


def _task(
    reward: int = 3, changes: tuple[Change, ...] = (), initial: tuple[int, ...] = (0,)
) -> Task:
    return Task(steps=100, initial_states=initial, reward_state=reward, changes=changes)


def test_sampling_frequencies_match_the_table() -> None:
    counts = np.zeros((5, 1, 5), dtype=np.int64)
    counts[0, 0] = [0, 3, 5, 2, 0]
    counts[1:, 0, 0] = 1
    world = World(TransitionTable(counts=counts), _task(reward=4), np.random.default_rng(2024))
    draws = []
    for _ in range(6000):
        world.state = 0
        draws.append(world.step(0).next_state)
    observed = np.bincount(draws, minlength=5)[1:4]
    result = chisquare(observed, 6000 * np.array([0.3, 0.5, 0.2]))
    assert observed.sum() == 6000
    assert result.pvalue > 0.01  # fixed seed: this number is deterministic
    assert np.allclose(world.probabilities()[0, 0], [0, 0.3, 0.5, 0.2, 0])


def test_real_arena_row_frequencies(shared_data: Path) -> None:
    from metanav.sim.task import read_any_table

    table = read_any_table(shared_data / "realisticNavWorld.json")
    world = World(table, _task(reward=18, initial=(0, 32)), np.random.default_rng(5))
    draws = []
    for _ in range(4000):
        world.state = 25
        draws.append(world.step(3).next_state)
    expected = table.probabilities()[25, 3]
    observed = np.bincount(draws, minlength=table.n_states)
    tried = expected > 0
    assert observed[~tried].sum() == 0
    assert chisquare(observed[tried], 4000 * expected[tried]).pvalue > 0.01


def test_paper_reset_after_a_paid_arrival_whatever_the_action() -> None:
    world = World(_line(), _task(reward=2, initial=(0, 4)), np.random.default_rng(0), PAPER)
    world.state = 1
    assert world.step(0) == (2, 1.0, False)  # paid
    after = [world.step(0)]
    assert after[0].reset and after[0].reward == 0.0 and after[0].next_state in (0, 4)
    draws = []
    for _ in range(400):
        world.state = 1
        world.step(0)
        draws.append(world.step(1).next_state)
    assert set(draws) == {0, 4}
    assert np.mean(np.asarray(draws) == 0) == pytest.approx(0.5, abs=0.08)


def test_change_at_k_applies_from_step_k() -> None:
    world = World(
        _line(), _task(reward=5, changes=(Change(2, move_reward=1),)), np.random.default_rng(0)
    )
    assert world.state == 0
    assert world.step(0) == (1, 0.0, False)  # step 0: the reward is at 5
    assert world.step(1) == (0, 0.0, False)  # step 1
    assert world.step(0) == (1, 1.0, False)  # step 2: moved to 1
    assert world.reward_state == 1 and world.t == 3


def test_paper_paid_just_before_the_move_still_resets() -> None:
    task = _task(reward=2, changes=(Change(3, move_reward=4),), initial=(0,))
    world = World(_line(), task, np.random.default_rng(0), PAPER)
    world.step(0)
    world.step(0)  # step 1: arrives in 2, paid
    world.step(1)  # step 2: reset to 0
    world.step(0)
    world.step(0)  # step 4: arrives in 2 (the reward is at 4 now): nothing paid
    assert world.step(0) == (3, 0.0, False)  # no reset out of the old goal


def test_public_code_old_goal_not_reset_and_reward_discarded_at_the_move() -> None:
    task = _task(reward=2, changes=(Change(3, move_reward=3),), initial=(0,))
    world = World(_line(), task, np.random.default_rng(0), PUBLIC)
    assert world.state == 0  # public code: always 0
    assert [world.step(a) for a in (1, 0, 0)][-1] == (2, 1.0, False)  # step 2: paid in 2
    # step 3: the reward moves to 3; standing on the old goal does not reset, and the reward
    # of this first action after the move is discarded
    assert world.step(0) == (3, 0.0, False)
    assert world.step(1) == (0, 0.0, True)  # acting from the new goal resets, though unpaid
    assert world.step(0) == (1, 0.0, False)


def test_public_code_reset_from_the_goal_itself() -> None:
    world = World(_line(), _task(reward=1, initial=(4,)), np.random.default_rng(0), PUBLIC)
    assert world.step(0) == (1, 1.0, False)
    assert world.step(0) == (4, 0.0, True)


def test_block_renormalises_both_directions_and_swap(tmp_path: Path) -> None:
    counts = np.zeros((3, 1, 3), dtype=np.int64)
    counts[0, 0] = [0, 1, 3]
    counts[1, 0] = [1, 0, 1]
    counts[2, 0] = [2, 2, 0]
    other = np.zeros((3, 1, 3), dtype=np.int64)
    other[:, 0, 1] = 1
    TransitionTable(counts=other).write(tmp_path, Provenance("x", 1))
    changes = (Change(1, block=(0, 2)), Change(2, table=tmp_path))
    world = World(
        TransitionTable(counts=counts), _task(reward=1, changes=changes), np.random.default_rng(0)
    )
    assert np.allclose(
        world.probabilities()[:, 0], counts[:, 0] / counts[:, 0].sum(1, keepdims=True)
    )
    world.step(0)
    assert np.allclose(world.probabilities()[:, 0], [[0, 1, 0], [1 / 2, 0, 1 / 2], [0, 1, 0]])
    world.state = 0
    world.step(0)
    assert np.allclose(world.probabilities()[:, 0], [[0, 1, 0]] * 3)
    assert world.reset() == 0 and np.allclose(world.probabilities()[0, 0], [0, 1 / 4, 3 / 4])


def test_untried_pair_stays_and_gymnasium_p() -> None:
    counts = np.zeros((3, 2, 3), dtype=np.int64)
    counts[0, 0, 1] = 1
    counts[1, 0, 2] = 1
    world = World(
        TransitionTable(counts=counts), _task(reward=2, initial=(0,)), np.random.default_rng(0)
    )
    assert world.step(1) == (0, 0.0, False)  # (0, 1) never tried: no move
    p = world.P
    assert p[0][0] == [(1.0, 1, 0.0, False)]
    assert p[1][0] == [(1.0, 2, 1.0, True)]
    assert p[2][1] == [(1.0, 0, 0.0, False)]  # the rewarded state's row is the reset
    assert (world.n_states, world.n_actions) == (3, 2)


def test_first_state_drawn_uniformly_paper_fixed_public() -> None:
    task = _task(reward=2, initial=(0, 4))
    starts = [World(_line(), task, np.random.default_rng(seed)).state for seed in range(400)]
    assert set(starts) == {0, 4}
    assert np.mean(np.asarray(starts) == 4) == pytest.approx(0.5, abs=0.08)
    assert World(_line(), task, np.random.default_rng(1), PUBLIC).state == 0
