"""The one run loop: columns, determinism, the reset/learning semantics, the agent registry."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from metanav.agents.base import AgentSetup, Decision, Inference, Transition
from metanav.agents.criteria import SingleExpert
from metanav.agents.mf import ModelFree
from metanav.agents.params import MCParams, Preset, RunRules, preset
from metanav.agents.registry import AGENTS, agent_names, register_agent
from metanav.core.schemas import TRACES
from metanav.core.table import TransitionTable
from metanav.sim.engine import ENGINE_ENV
from metanav.sim.errors import SimError, SimOptionError
from metanav.sim.loop import COLUMNS, NOT_MEASURED, run_agent
from metanav.sim.task import Change, Task


def _corridor(n: int = 8) -> TransitionTable:
    """Action 0 right (or stay, 1 in 4), action 1 left, the others stay."""
    counts = np.zeros((n, 4, n), dtype=np.int64)
    for s in range(n):
        counts[s, 0, min(s + 1, n - 1)] = 3
        counts[s, 0, s] += 1
        counts[s, 1, max(s - 1, 0)] = 1
        counts[s, 2:, s] = 1
    return TransitionTable(counts=counts)


TASK = Task(steps=600, initial_states=(0, 1), reward_state=5, changes=(Change(300, move_reward=3),))


def test_columns_follow_the_traces_schema() -> None:
    out = run_agent(_corridor(), TASK, "MC-EC", seed=np.random.SeedSequence(1))
    schema = set(TRACES.arrow.names) - {"run", "agent", "seed"}
    assert set(out) == schema == set(COLUMNS)
    assert all(len(column) == 600 for column in out.values())
    assert out["step"].tolist() == list(range(600))
    assert set(np.unique(out["winner"])) <= {"MF", "MB"}
    assert (out["cost_ns"] > 0).all() and (out["mc_ns"] > 0).all()
    assert np.all((out["h_mf"] >= 0) & (out["h_mf"] <= 2.0 + 1e-12))  # log2(4 actions)
    assert out["reward"].sum() > 0


@pytest.mark.parametrize("preset", ["paper", "public-code"])
def test_ops_cost_is_repeatable_from_the_seed(preset: str) -> None:
    for agent in ("MC-EC", "MC-Rnd"):
        runs = [
            run_agent(
                _corridor(), TASK, agent, preset=preset, cost="ops", seed=np.random.SeedSequence(9)
            )
            for _ in range(2)
        ]
        for name in COLUMNS:
            nan_ok = runs[0][name].dtype.kind == "f"
            assert np.array_equal(runs[0][name], runs[1][name], equal_nan=nan_ok), name
        assert (runs[0]["cost_ns"] == NOT_MEASURED).all()
    other = run_agent(
        _corridor(), TASK, "MC-EC", preset=preset, cost="ops", seed=np.random.SeedSequence(10)
    )
    assert not np.array_equal(other["action"], runs[0]["action"])


def test_per_run_seed_from_spawn_key_is_stateless() -> None:
    seed = np.random.SeedSequence(5, spawn_key=(3, 2))
    first = run_agent(_corridor(), TASK, "MB", cost="ops", seed=seed, steps=200)
    second = run_agent(_corridor(), TASK, "MB", cost="ops", seed=seed, steps=200)
    assert first["state"].tolist() == second["state"].tolist()
    assert len(first["state"]) == 200


def test_reset_semantics_in_the_traces() -> None:
    out = run_agent(_corridor(), TASK, "MB", cost="ops", seed=np.random.SeedSequence(2))
    paid = np.flatnonzero(out["reward"] > 0)
    assert len(paid) > 3
    for i in paid[paid < 599]:
        assert out["next_state"][i] == (5 if i < 300 else 3)
        assert out["state"][i + 1] == out["next_state"][i]
        assert out["next_state"][i + 1] in (0, 1)  # the next action resets, whatever it is
        assert out["reward"][i + 1] == 0.0
    assert out["state"][0] in (0, 1)
    assert (out["winner"] == "MB").all() and (out["p_mb"] == 1.0).all()


def test_single_experts_and_ops_of_mf() -> None:
    out = run_agent(_corridor(), TASK, "MF", cost="ops", seed=np.random.SeedSequence(3))
    assert (out["winner"] == "MF").all() and (out["p_mb"] == 0.0).all()
    assert (out["cost_ops"] == 1).all()
    assert (out["h_mb"] == 2.0).all()  # MB never selected: its filtered copy stays uniform


def test_public_code_run_starts_in_zero_first_visits_run_both() -> None:
    seed = np.random.SeedSequence(4)
    out = run_agent(_corridor(), TASK, "MC-E", preset="public-code", cost="ops", seed=seed)
    assert out["state"][0] == 0
    # state 0 counts as visited: only the winner runs (MF's read is 1; MB backs up the phantom)
    assert (out["winner"][0] == "MF") == (out["cost_ops"][0] == 1)
    first_visits = np.unique(out["state"], return_index=True)[1]
    later = [i for i in first_visits if out["state"][i] != 0]
    assert len(later) > 3
    # both ran: MF's read (1) plus MB's backups, whoever won
    assert all(out["cost_ops"][i] > 1 for i in later)
    assert any(out["winner"][i] == "MF" for i in later)
    mf_only = run_agent(_corridor(), TASK, "MF", preset="public-code", cost="ops", seed=seed)
    assert (mf_only["cost_ops"] == 1).all()  # a single-expert agent runs its expert alone


def test_preset_object_unscaled_criterion() -> None:
    unscaled = preset("paper", mc=MCParams(scaled=False))
    seed = np.random.SeedSequence(8)
    out = run_agent(_corridor(), TASK, "MC-EC", preset=unscaled, cost="ops", seed=seed)
    scaled = run_agent(_corridor(), TASK, "MC-EC", cost="ops", seed=seed)
    assert not np.array_equal(out["p_mb"], scaled["p_mb"])


def test_wall_cost_is_measured() -> None:
    out = run_agent(_corridor(), TASK, "MC-Rnd", cost="wall", seed=np.random.SeedSequence(6))
    mb = out["winner"] == "MB"
    assert 0.3 < mb.mean() < 0.7 and (out["p_mb"] == 0.5).all()
    assert (out["cost_ns"] > 0).all() and (out["learn_ns"] > 0).all()


def test_registry() -> None:
    # The canonical order, which the seeds rest on: an agent's index never changes.
    assert AGENTS == ("MF", "MB", "MC-EC", "MC-E", "MC-Rnd", "DQN", "DQN-Adam", "MC-Rel", "MC-VOI",
                      "MC-Gate")  # fmt: skip
    assert agent_names()[: len(AGENTS)] == AGENTS
    with pytest.raises(SimError, match=r"^agent='XX' is not an agent; choose from MF, MB, MC-EC,"):
        run_agent(_corridor(), TASK, "XX", seed=np.random.SeedSequence(0))
    with pytest.raises(SimError, match=r"^preset='nope' must be one of paper, public-code$"):
        run_agent(_corridor(), TASK, "MF", preset="nope", seed=np.random.SeedSequence(0))
    with pytest.raises(SimError, match=r"unknown cost model 'cpu'"):
        run_agent(_corridor(), TASK, "MF", cost="cpu", seed=np.random.SeedSequence(0))
    with pytest.raises(SimError, match=r"initial state 9 is not a state of the table"):
        bad = Task(steps=10, initial_states=(9,), reward_state=5)
        run_agent(_corridor(), bad, "MF", seed=np.random.SeedSequence(0))

    def lone_mf(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
        return AgentSetup((ModelFree(n_states, n_actions, preset.mf),), SingleExpert(0, "MF"))

    register_agent("lone-MF", lone_mf)
    assert agent_names()[-1] == "lone-MF"
    out = run_agent(_corridor(), TASK, "lone-MF", cost="ops", seed=np.random.SeedSequence(0))
    assert np.isnan(out["h_mb"]).all() and (out["p_mb"] == 0.0).all()
    register_agent("lazy-MF", f"{__name__}:_lazy_factory")
    assert (
        run_agent(_corridor(), TASK, "lazy-MF", seed=np.random.SeedSequence(0), steps=5)[
            "step"
        ].size
        == 5
    )


def _lazy_factory(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    return AgentSetup((ModelFree(n_states, n_actions, preset.mf),), SingleExpert(0, "MF"))


class _SeededMF(ModelFree):
    seen: ClassVar[list[tuple[int, ...]]] = []

    def seed(self, seed: np.random.SeedSequence) -> None:
        _SeededMF.seen.append(tuple(seed.spawn_key))


def test_experts_with_randomness_get_a_stream_of_the_run() -> None:
    def seeded(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
        return AgentSetup((_SeededMF(n_states, n_actions),), SingleExpert(0, "MF"))

    register_agent("seeded-MF", seeded)
    run_agent(_corridor(), TASK, "seeded-MF", seed=np.random.SeedSequence(1, spawn_key=(7, 5)))
    assert _SeededMF.seen == [(7, 5, 3)]


class _Scripted:
    """An expert that plays a fixed list of actions and records what it is taught."""

    name = "MF"

    def __init__(self, actions: list[int], n_actions: int) -> None:
        self.actions, self.n_actions = list(actions), n_actions
        self.taught: list[tuple[int, int, int, float]] = []

    def learn(self, transition: Transition) -> None:
        self.taught.append(tuple(transition))  # type: ignore[arg-type]

    def infer(self, state: int) -> Inference:
        return Inference(np.zeros(self.n_actions), 1)

    def policy(self, state: int) -> np.ndarray:
        return np.full(self.n_actions, 1.0 / self.n_actions)

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        return Decision(self.actions.pop(0), self.policy(state))


def _line(n: int = 6) -> TransitionTable:
    counts = np.zeros((n, 2, n), dtype=np.int64)
    for s in range(n):
        counts[s, 0, min(s + 1, n - 1)] = 1
        counts[s, 1, max(s - 1, 0)] = 1
    return TransitionTable(counts=counts)


@pytest.mark.parametrize("name", ["paper", "public-code"])
def test_what_the_experts_are_taught_around_the_move(name: str) -> None:
    scripted = _Scripted([1, 0, 0, 0, 1], 2)
    register_agent(
        "scripted", lambda n_states, n_actions, p: AgentSetup((scripted,), SingleExpert(0, "MF"))
    )
    task = Task(steps=5, initial_states=(0,), reward_state=2, changes=(Change(3, move_reward=3),))
    out = run_agent(
        _line(), task, "scripted", preset=name, cost="ops", seed=np.random.SeedSequence(0)
    )
    assert out["reward"].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]
    if name == "paper":
        # step 3 is the reset after the paid arrival (not taught); step 4 acts from 0
        assert out["next_state"].tolist() == [0, 1, 2, 0, 0]
        assert scripted.taught == [(0, 1, 0, 0.0), (0, 0, 1, 0.0), (1, 0, 2, 1.0), (0, 1, 0, 0.0)]
    else:
        # the phantom first; standing on the old goal at the move: no reset, the reward of the
        # 1st action after the move discarded; the reset out of the new goal taught as ordinary
        assert out["next_state"].tolist() == [0, 1, 2, 3, 0]
        assert scripted.taught == [
            (0, 0, 0, 0.0),
            (0, 1, 0, 0.0),
            (0, 0, 1, 0.0),
            (1, 0, 2, 1.0),
            (2, 0, 3, 0.0),
            (3, 1, 0, 0.0),
        ]


def test_seed_experts_gives_each_seeded_expert_its_own_stream() -> None:
    from metanav.sim.loop import seed_experts

    class Seeded:
        def __init__(self) -> None:
            self.got: np.random.SeedSequence | None = None

        def seed(self, seed: np.random.SeedSequence) -> None:
            self.got = seed

    class Plain:  # no randomness of its own: left alone
        pass

    experts = [Seeded(), Plain(), Seeded()]
    seed_experts(experts, np.random.SeedSequence(11, spawn_key=(4, 2)), first=2)  # type: ignore[arg-type]
    first, _, third = experts
    assert isinstance(first, Seeded) and isinstance(third, Seeded)
    assert first.got is not None and third.got is not None
    assert (first.got.entropy, first.got.spawn_key) == (11, (4, 2, 2))
    assert third.got.spawn_key == (4, 2, 4)


@pytest.mark.parametrize("start", [8, 999, -5])
@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_a_fixed_start_state_outside_the_table_is_refused(
    start: int, engine: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A preset's run.start_state (a sweep can set it) must be a state of the table: the compiled
    engine would index out of its arrays (a segfault), the Python loop raise an IndexError."""
    monkeypatch.setenv(ENGINE_ENV, engine)
    table = _corridor()  # 8 states
    task = Task(steps=20, initial_states=(0,), reward_state=7)
    rules = preset("paper", run=RunRules(start_state=start))
    with pytest.raises(SimOptionError, match=r"run\.start_state=.* is not a state .*0\.\.7"):
        run_agent(table, task, "MC-EC", preset=rules, cost="ops", seed=np.random.SeedSequence(0))
    ok = preset("paper", run=RunRules(start_state=7))
    out = run_agent(table, task, "MC-EC", preset=ok, cost="ops", seed=np.random.SeedSequence(0))
    assert out["state"][0] == 7
