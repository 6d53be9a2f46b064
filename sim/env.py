"""The learned simulator as a Gymnasium 1.x environment, so that other agents can run in it.

``gymnasium.make("metanav/Table-v0", table=TABLE, task=TASK)`` — ``table`` a
:class:`~metanav.core.table.TransitionTable` or a table directory / ``transitions.parquet`` / world
``.json``; ``task`` a :class:`~metanav.sim.task.Task` or a task TOML file; ``preset`` (default
``paper``) a preset's name or an :class:`~metanav.agents.params.Preset`, whose run rules the world
follows. Observations are the state (``Discrete(n_states)``), actions the eight directions
(``Discrete(n_actions)``).

What an episode is: from an initial state (drawn uniformly among the task's, with
``self.np_random``) to the first arrival in the rewarded state, which pays the task's reward and
*terminates* the episode; or *truncated* after ``max_episode_steps`` actions (1600 at
registration: the length of the paper's stable phase). The paper's task is continuing — the
agent is sent back to an initial state by its next action after the reward — and the environment
keeps that task's clock across episodes:

- the world's time (``info["t"]``, actions since the experiment began) runs on across episodes,
  so the task's scheduled changes (the reward moving at action 1600, an obstacle, a table swap)
  happen at the same action count as in a replication;
- the ``reset()`` after a terminated episode *is* the paper's reset action: the world executes it
  (it counts one action on the clock, as in the paper) and the agent starts the next episode from
  the initial state it drew;
- after a truncated episode, ``reset()`` puts the agent on an initial state drawn uniformly
  without an action (the paper's task has no such case);
- ``reset(seed=...)`` (a new seed) or ``reset(options={"restart": True})`` restarts the whole
  experiment: time 0, the task's first table and rewarded state.

All randomness comes from ``self.np_random`` (seeded by ``reset(seed=...)``), so the same seed and
the same actions give the same rollout. ``P`` exposes the dynamics in force in the
``P[s][a] = [(prob, next_state, reward, terminated), ...]`` shape of Gymnasium's toy-text
environments, for planning code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from metanav.agents.params import Preset
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimError
from metanav.sim.resolve import resolve_preset
from metanav.sim.task import Task, load_task, read_any_table, validate
from metanav.sim.world import World

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "TableEnv"]

#: The registered id (versioned: a change of semantics gets a new version).
ENV_ID = "metanav/Table-v0"
MAX_EPISODE_STEPS = 1600


class TableEnv(gym.Env[np.int64, np.int64]):
    """A transition table and a task as a Gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's class attribute

    def __init__(
        self,
        table: TransitionTable | Path | str,
        task: Task | Path | str,
        preset: str | Preset = "paper",
    ) -> None:
        rules = resolve_preset(preset).run
        self.table = table if isinstance(table, TransitionTable) else read_any_table(Path(table))
        self.task = task if isinstance(task, Task) else load_task(Path(task))
        validate(self.task, self.table)
        self.observation_space = spaces.Discrete(self.table.n_states)
        self.action_space = spaces.Discrete(self.table.n_actions)
        self._world = World(self.table, self.task, np.random.default_rng(0), rules)
        self._started = False
        self._paid = False

    @property
    def P(self) -> list[list[list[tuple[float, int, float, bool]]]]:  # noqa: N802 - Gymnasium's name
        """The dynamics in force now, ``P[s][a] = [(prob, s', reward, terminated), ...]``."""
        return self._world.P

    @property
    def t(self) -> int:
        """Actions executed since the experiment began (the task's clock)."""
        return int(self._world.t)

    def _info(self, reset: bool = False) -> dict[str, Any]:
        return {"t": self.t, "reward_state": int(self._world.reward_state), "reset": reset}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        restart = bool((options or {}).get("restart", False))
        if seed is not None or restart or not self._started:
            state = self._world.reset(rng=self.np_random)
            self._started = True
            self._paid = False
            return np.int64(state), self._info()
        if self._paid:
            # The paper's reset: the action after the reward takes the agent to an initial state.
            outcome = self._world.step(0)
            self._paid = False
            return np.int64(outcome.next_state), self._info(reset=True)
        initial = self.task.initial_states
        self._world.state = int(initial[int(self.np_random.integers(len(initial)))])
        return np.int64(self._world.state), self._info()

    def step(self, action: np.int64) -> tuple[np.int64, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._started:
            msg = "call reset() before step(): the environment has no state yet"
            raise SimError(msg)
        if not self.action_space.contains(action):
            msg = f"action {action!r} is not in 0..{self.table.n_actions - 1}"
            raise SimError(msg)
        outcome = self._world.step(int(action))
        self._paid = outcome.reward > 0
        state = np.int64(outcome.next_state)
        return state, float(outcome.reward), self._paid, False, self._info()


if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID, entry_point="metanav.sim.env:TableEnv", max_episode_steps=MAX_EPISODE_STEPS
    )
