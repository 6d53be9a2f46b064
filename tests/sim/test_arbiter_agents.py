"""The criteria from the literature as agents: in ``replicate``, in ``synth trials`` and against
the Gymnasium environment, each repeatable from its seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metanav.agents.params import preset
from metanav.cli import main
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.core.traces import read_traces
from metanav.sim.env import TableEnv
from metanav.sim.loop import run_agent_in
from metanav.sim.replicate import replicate
from metanav.sim.resolve import agent_setup
from metanav.sim.task import Task
from metanav.sim.world import Step
from metanav.standin.arena import default_arena, even_centres
from metanav.standin.robot import RobotParams
from metanav.standin.trials import TrialsConfig, default_task, run_trial

NEW = ("MC-Rel", "MC-VOI", "MC-Gate")


def _counts() -> np.ndarray:
    rng = np.random.default_rng(11)
    counts = rng.integers(0, 4, size=(6, 8, 6))
    counts[np.arange(6), :, np.arange(6)] += 1
    return counts


@pytest.fixture(scope="module")
def arena(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("arena")
    TransitionTable(_counts()).write(root / "table", Provenance("transitions", 1))
    task = root / "task.toml"
    task.write_text(
        "steps = 200\ninitial_states = [0, 1]\n[reward]\nstate = 5\nvalue = 1.0\n"
        "[[change]]\nat = 80\nmove_reward = 3\n"
    )
    return root / "table", task


def test_new_criteria_replicate_repeatably_and_choose_both_experts(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    table, task = arena
    options = {"runs": 2, "seed": 4, "cost": "ops", "progress": False}
    replicate(table, task, tmp_path / "a", agents=",".join(NEW), workers=1, **options)  # type: ignore[arg-type]
    replicate(table, task, tmp_path / "b", agents=",".join(NEW), workers=2, **options)  # type: ignore[arg-type]
    first = read_traces(tmp_path / "a" / "traces.parquet")
    again = read_traces(tmp_path / "b" / "traces.parquet")
    assert len(first) == 3 * 2 * 200
    assert first.equals(again)  # across workers, bit for bit under ops
    for agent in NEW:
        winners = set(first.loc[first["agent"] == agent, "winner"])
        assert winners == {"MF", "MB"}, agent
        paid = first.loc[first["agent"] == agent, "reward"].sum()
        assert paid > 0, agent


def test_new_criteria_run_from_the_cli(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = arena
    out = tmp_path / "cli"
    args = ["replicate", str(table), "--task", str(task), "-o", str(out), "--agents", "MB,MC-Gate",
            "--runs", "2", "--cost", "ops", "--workers", "1", "--steps", "120"]  # fmt: skip
    assert main(args) == 0
    traces = read_traces(out / "traces.parquet")
    assert sorted(set(traces["agent"])) == ["MB", "MC-Gate"]


class _EnvWorld:
    """The Gymnasium environment as the run loop's world: the action after a terminated
    episode is the paper's reset, which ``reset()`` executes."""

    def __init__(self, env: TableEnv, seed: int) -> None:
        self.env = env
        obs, _ = env.reset(seed=seed)
        self._state, self._terminated = int(obs), False

    @property
    def state(self) -> int:
        return self._state

    @property
    def n_states(self) -> int:
        return int(self.env.observation_space.n)

    @property
    def n_actions(self) -> int:
        return int(self.env.action_space.n)

    def step(self, action: int) -> Step:
        if self._terminated:
            obs, _ = self.env.reset()
            self._state, self._terminated = int(obs), False
            return Step(self._state, 0.0, True)
        obs, reward, terminated, _, _ = self.env.step(np.int64(action))
        self._state, self._terminated = int(obs), terminated
        return Step(self._state, float(reward), False)


@pytest.mark.parametrize("agent", NEW)
def test_new_criteria_drive_the_gymnasium_env(agent: str) -> None:
    table = TransitionTable(_counts())
    task = Task(steps=150, initial_states=(0, 1), reward_state=5)
    rules = preset("paper")

    def run() -> dict[str, np.ndarray]:
        world = _EnvWorld(TableEnv(table, task), seed=3)
        setup = agent_setup(agent, world.n_states, world.n_actions, rules)
        return run_agent_in(
            world,
            setup,
            rules,
            wall=False,
            n_steps=150,
            decide_rng=np.random.default_rng(1),
            mc_rng=np.random.default_rng(2),
        )

    first, second = run(), run()
    assert first["reward"].sum() >= 1
    for column in ("state", "action", "winner", "cost_ops"):
        assert (first[column] == second[column]).all()


@pytest.mark.parametrize("agent", NEW)
def test_new_criteria_run_stand_in_trials(agent: str) -> None:
    arena = default_arena()
    centres = even_centres(arena, 0.75, RobotParams().radius)
    task = default_task(arena, centres, 60)
    config = TrialsConfig(agent=agent, steps=60, seed=2, cost="ops")
    first = run_trial(config, task, arena, centres, 0).columns
    again = run_trial(config, task, arena, centres, 0).columns
    assert len(first["action"]) == 60
    assert set(first["winner"]) <= {"MF", "MB"}
    assert (first["action"] == again["action"]).all()
