"""Fixtures of the simulator's tests."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from metanav.agents.params import PRESETS
from metanav.agents.registry import build_agent
from metanav.core.table import TransitionTable
from metanav.sim import loop
from metanav.sim.engine import ENGINE_ENV, compiled_run
from metanav.sim.loop import run_agent
from metanav.sim.task import Task


def random_table(seed: int, n_states: int = 12, n_actions: int = 4) -> TransitionTable:
    """Each pair leads to 1-3 states, with counts 1-5; some pairs untried (the world leaves the
    agent in place)."""
    rng = np.random.default_rng(seed)
    counts = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            if rng.random() < 0.1:
                continue
            succ = rng.choice(n_states, size=int(rng.integers(1, 4)), replace=False)
            counts[s, a, succ] = rng.integers(1, 6, size=len(succ))
    return TransitionTable(counts=counts)


@pytest.fixture(scope="session")
def random_tables() -> Callable[..., TransitionTable]:
    """:func:`random_table`: ``random_tables(seed)``, the engine tests' small random worlds."""
    return random_table


class FakeClock:
    """The kernel's fake clock (``metanav.sim.kernel``, ``FAKE``) for the Python loop: the i-th
    reading advances by tick * (1 + i % 7) ns, so that both engines see the same readings."""

    def __init__(self, tick: int) -> None:
        self.tick, self.calls, self.now = tick, 0, 0

    def __call__(self) -> int:
        self.now += self.tick * (1 + self.calls % 7)
        self.calls += 1
        return self.now


@pytest.fixture
def wall_runs(monkeypatch: pytest.MonkeyPatch) -> Callable[..., tuple[Any, Any]]:
    """``wall_runs(table, task, agent, preset_name, seed=, tick=)``: one run of ``agent`` under
    cost "wall" in the Python loop with a fake clock over ``perf_counter_ns``, and the same run
    in the compiled engine with the kernel's fake clock of the same tick: (reference, compiled)."""

    def run(
        table: TransitionTable, task: Task, agent: str, preset_name: str, *, seed: int, tick: int
    ) -> tuple[Any, Any]:
        rules = PRESETS[preset_name]
        monkeypatch.setenv(ENGINE_ENV, "python")
        monkeypatch.setattr(loop, "perf_counter_ns", FakeClock(tick))
        sequence = np.random.SeedSequence(seed)
        reference = run_agent(table, task, agent, preset=preset_name, cost="wall", seed=sequence)
        monkeypatch.setenv(ENGINE_ENV, "compiled")
        streams = loop._streams(np.random.SeedSequence(seed), 3)
        world_rng, decide_rng, mc_rng = (np.random.default_rng(s) for s in streams)
        compiled = compiled_run(
            table,
            task,
            build_agent(agent, table.n_states, table.n_actions, rules),
            rules,
            cost="wall",
            n_steps=task.steps,
            world_rng=world_rng,
            decide_rng=decide_rng,
            mc_rng=mc_rng,
            fake_clock_ns=tick,
        )
        assert compiled is not None
        return reference, compiled

    return run
