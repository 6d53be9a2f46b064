"""The Gymnasium environment: API conformance, seeding, episodes, the task's clock."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from metanav.agents.params import preset
from metanav.core.table import TransitionTable
from metanav.sim.env import ENV_ID, MAX_EPISODE_STEPS, TableEnv
from metanav.sim.errors import SimError
from metanav.sim.task import Change, Task


def _chain() -> TransitionTable:
    """Four states in a row, two actions: 0 moves right (or stays, 1 in 4), 1 moves left."""
    counts = np.zeros((4, 2, 4), dtype=np.int64)
    for s in range(4):
        counts[s, 0, min(s + 1, 3)] += 3
        counts[s, 0, s] += 1
        counts[s, 1, max(s - 1, 0)] += 4
    return TransitionTable(counts)


def _task(move_at: int | None = None, move_to: int = 0) -> Task:
    moves = () if move_at is None else (Change(at=move_at, move_reward=move_to),)
    return Task(steps=100, initial_states=(0, 1), reward_state=3, changes=moves)


def test_passes_gymnasium_env_checker() -> None:
    env = TableEnv(_chain(), _task())
    check_env(env, skip_render_check=True)


def test_registered_with_a_time_limit() -> None:
    env = gym.make(ENV_ID, table=_chain(), task=_task())
    assert env.spec is not None
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS
    assert env.observation_space == gym.spaces.Discrete(4)
    assert env.action_space == gym.spaces.Discrete(2)
    env.close()


def _rollout(seed: int, n: int = 200) -> list[tuple[int, float, bool, int]]:
    env = TableEnv(_chain(), _task())
    state, _ = env.reset(seed=seed)
    actions = np.random.default_rng(99).integers(0, 2, size=n)
    out = []
    for action in actions:
        state, reward, terminated, _, info = env.step(int(action))
        out.append((state, float(reward), terminated, info["t"]))
        if terminated:
            state, _ = env.reset()
    return out


def test_same_seed_same_rollout() -> None:
    assert _rollout(3) == _rollout(3)
    assert _rollout(3) != _rollout(4)


def test_episode_ends_on_the_paid_arrival_and_the_reset_is_an_action() -> None:
    env = TableEnv(_chain(), _task())
    state, info = env.reset(seed=0)
    assert state in (0, 1) and info["t"] == 0
    steps = 0
    terminated = False
    while not terminated:
        state, reward, terminated, truncated, info = env.step(0)
        steps += 1
        assert not truncated
    assert state == 3 and reward == 1.0 and info["t"] == steps
    state, info = env.reset()
    # The paper's reset action was executed: one more action on the clock, back at a start.
    assert state in (0, 1) and info["reset"] and info["t"] == steps + 1


def test_the_task_clock_runs_across_episodes() -> None:
    env = TableEnv(_chain(), _task(move_at=5, move_to=0))
    env.reset(seed=1)
    for _ in range(4):
        _, _, terminated, _, info = env.step(1)  # walking left never pays
        assert not terminated
    assert info["reward_state"] == 3
    env.reset()  # a new episode after a truncation does not restart the experiment
    _, _, _, _, info = env.step(1)
    _, reward, terminated, _, info = env.step(1)
    assert info["t"] == 6 and info["reward_state"] == 0
    assert reward == 1.0 and terminated  # state 0 now pays
    _, info = env.reset(options={"restart": True})
    assert info["t"] == 0 and info["reward_state"] == 3


def test_p_has_the_table_probabilities() -> None:
    env = TableEnv(_chain(), _task())
    env.reset(seed=0)
    assert sorted(env.P[1][0]) == [(0.25, 1, 0.0, False), (0.75, 2, 0.0, False)]
    assert env.P[2][0] == [(0.25, 2, 0.0, False), (0.75, 3, 1.0, True)]


def test_step_before_reset_and_bad_action_are_one_line_errors() -> None:
    env = TableEnv(_chain(), _task())
    with pytest.raises(SimError, match=r"call reset\(\) before step\(\)"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(SimError, match=r"action 5 is not in 0\.\.1"):
        env.step(5)


def test_the_preset_is_resolved_on_construction() -> None:
    with pytest.raises(SimError, match=r"^preset='papr' must be one of paper, public-code$"):
        TableEnv(_chain(), _task(), preset="papr")
    public = TableEnv(_chain(), _task(), preset=preset("public-code"))
    assert public.reset(seed=0)[0] == 0  # the public code always starts in state 0
