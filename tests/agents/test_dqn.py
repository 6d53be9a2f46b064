"""The DQN baseline (agents/dqn.py): network, training step, learning on a chain, seeding, and
the one-line error without torch. Tests that need torch skip when it is absent."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from metanav.agents.base import Transition
from metanav.agents.dqn import INSTALL_HINT, DQNExpert, DQNParams, TorchMissingError, import_torch

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def torch() -> Any:
    return pytest.importorskip("torch", reason="the DQN needs torch: pip install torch==2.13.0")


def run_chain(
    expert: DQNExpert, steps: int, seed: int, n: int = 5
) -> tuple[list[int], list[float]]:
    """A deterministic chain 0 .. n-1: action 0 moves right, action 1 left (0 is a wall).

    Arriving in n-1 pays 1; the next action, whatever it is, resets to 0 and is not learned
    (the run loop's paper rules)."""
    rng = np.random.default_rng(seed)
    state, paid = 0, False
    actions: list[int] = []
    rewards: list[float] = []
    for _ in range(steps):
        expert.infer(state)
        action = expert.decide(state, rng).action
        actions.append(action)
        if paid:
            state, paid = 0, False
            rewards.append(0.0)
            continue
        arrival = min(state + 1, n - 1) if action == 0 else max(state - 1, 0)
        reward = 1.0 if arrival == n - 1 else 0.0
        expert.learn(Transition(state, action, arrival, reward))
        rewards.append(reward)
        state, paid = arrival, reward > 0
    return actions, rewards


# -- the network -----------------------------------------------------------------------------


def test_network_shapes_and_one_hot_equivalence(torch: Any) -> None:
    expert = DQNExpert(38, 8, seed=3)
    net = expert.online
    assert [tuple(p.shape) for p in net.parameters] == [
        (76, 38), (76,), (76, 76), (76,), (8, 76), (8,),
    ]  # fmt: skip
    states = torch.tensor([0, 5, 37, 5])
    q = net.forward(states)
    assert q.shape == (4, 8)
    # Reading column s of the first layer is the product with the one-hot vector of s.
    dense = net.forward_dense(torch.nn.functional.one_hot(states, 38).float())
    torch.testing.assert_close(q, dense)
    with torch.inference_mode():
        one = net.values(5)
    assert one.shape == (8,)
    torch.testing.assert_close(one, q[1].detach())
    inference = expert.infer(5)
    assert inference.values.shape == (8,)
    assert inference.values.dtype == np.float64
    assert inference.ops == 76 * 76 + 76 * 8
    # nn.Linear's default initialisation bound, 1/sqrt(fan_in)
    assert float(net.w1.detach().abs().max()) <= 38**-0.5
    assert float(net.w2.detach().abs().max()) <= 76**-0.5


def test_one_training_step_lowers_the_loss_on_a_fixed_batch(torch: Any) -> None:
    expert = DQNExpert(6, 3, seed=0)
    batch = (
        torch.tensor([0, 1, 2, 3, 4, 4, 2, 0]),  # states
        torch.tensor([0, 1, 2, 0, 1, 2, 1, 0]),  # actions
        torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]),  # rewards
        torch.tensor([1, 2, 3, 4, 5, 5, 1, 1]),  # next states
        torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0]),  # 1 - done
    )
    before = expert.td_loss(batch)
    expert.optimizer.zero_grad()
    before.backward()
    expert.optimizer.step()
    after = float(expert.td_loss(batch).detach())
    assert after < float(before.detach())
    # The loss is the Huber loss of Q(s, a) against r + gamma (1 - done) max Q_target(s', .):
    # recompute it by hand from the networks.
    with torch.no_grad():
        q = expert.online.forward(batch[0]).numpy()[np.arange(8), batch[1].numpy()]
        best = expert.target.forward(batch[3]).numpy().max(axis=1)
    target = batch[2].numpy() + 0.95 * batch[4].numpy() * best
    err = np.abs(q - target)
    huber = np.where(err < 1, 0.5 * err**2, err - 0.5).mean()
    assert after == pytest.approx(huber, rel=1e-5)


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_a_training_step_is_the_optimisers_update_by_hand(torch: Any, optimizer: str) -> None:
    # SGD: w - lr g. Adam's first step (Kingma & Ba 2015, bias-corrected moments m = g,
    # v = g^2): w - lr g / (|g| + eps), with eps 1e-8 (torch's default)
    lr = 0.1 if optimizer == "sgd" else 1e-3
    expert = DQNExpert(4, 2, DQNParams(optimizer=optimizer, learning_rate=lr), seed=3)  # type: ignore[arg-type]
    batch = (
        torch.tensor([0, 1, 2, 3]),
        torch.tensor([0, 1, 0, 1]),
        torch.tensor([0.0, 1.0, 0.0, 0.0]),
        torch.tensor([1, 2, 3, 0]),
        torch.tensor([1.0, 0.0, 1.0, 1.0]),
    )
    before = [w.detach().clone().double() for w in expert.online.parameters]
    expert.optimizer.zero_grad()
    expert.td_loss(batch).backward()
    grads = [w.grad.detach().clone().double() for w in expert.online.parameters]
    expert.optimizer.step()
    for w, w0, g in zip(expert.online.parameters, before, grads, strict=True):
        step = g if optimizer == "sgd" else g / (g.abs() + 1e-8)
        assert np.allclose(w.detach().double().numpy(), (w0 - lr * step).numpy(), atol=1e-6)
    assert any(float(g.abs().max()) > 0 for g in grads)


def test_replay_buffer_overwrites_the_oldest(torch: Any) -> None:
    expert = DQNExpert(4, 2, DQNParams(replay_capacity=3, learning_starts=3, batch_size=2))
    for k in range(4):
        expert.learn(Transition(k % 3, k % 2, (k + 1) % 3, 0.0))
    assert expert.replay.size == 3
    states = expert.replay.tensors[0].tolist()
    assert states == [0, 1, 2]  # slot 0 now holds the 4th transition, from state 3 % 3 = 0
    assert expert.replay.tensors[1].tolist() == [1, 1, 0]
    assert expert.train_steps == 2  # from the 3rd stored transition on, one step each


def test_arrival_that_pays_is_terminal_and_the_reset_is_not_learned(torch: Any) -> None:
    expert = DQNExpert(4, 2, DQNParams(learning_starts=1, batch_size=1))
    expert.learn(Transition(2, 0, 3, 1.0))
    expert.learn(Transition(3, 1, 0, 0.0))  # the reset out of the rewarded state
    assert expert.replay.size == 1
    assert expert.replay.tensors[4].tolist()[0] == 0.0  # done
    expert.learn(Transition(0, 1, 3, 0.0))  # the reward moved: 3 pays 0, ordinary again
    expert.learn(Transition(3, 0, 1, 0.0))
    assert expert.replay.size == 3


# -- learning ----------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reaches_the_goal_of_a_chain_reliably(torch: Any, seed: int) -> None:
    # Optimal: 4 moves and a reset, 1 reward per 5 actions (80 in 400); a uniform random walk
    # takes 16 moves on average (about 24 in 400).
    expert = DQNExpert(5, 2, seed=seed)
    _, rewards = run_chain(expert, 800, seed)
    first = rewards.index(1.0)
    assert first < 200
    assert sum(rewards[400:]) >= 50


def test_same_seed_same_trace_other_seed_other_trace(torch: Any) -> None:
    runs = []
    for seed in (7, 7, 8):
        expert = DQNExpert(5, 2, seed=np.random.SeedSequence(seed))
        actions, rewards = run_chain(expert, 300, seed=1)
        weights = np.concatenate([p.detach().numpy().ravel() for p in expert.online.parameters])
        runs.append((actions, rewards, weights, expert.last_loss))
    assert runs[0][:2] == runs[1][:2]
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    assert runs[0][3] == runs[1][3]
    assert not np.array_equal(runs[0][2], runs[2][2])


def test_seed_starts_afresh(torch: Any) -> None:
    expert = DQNExpert(5, 2, seed=4)
    initial = expert.online.w3.detach().clone()
    run_chain(expert, 100, seed=0)
    assert expert.train_steps > 0
    expert.seed(4)
    torch.testing.assert_close(expert.online.w3.detach(), initial)
    assert expert.replay.size == 0
    assert expert.train_steps == 0


def test_training_time_is_recorded_apart(torch: Any) -> None:
    expert = DQNExpert(5, 2, DQNParams(learning_starts=10))
    run_chain(expert, 60, seed=0)
    assert expert.train_steps > 0
    assert expert.train_ns_total > 0


# -- without torch ----------------------------------------------------------------------------


def test_without_torch_a_one_line_error_says_how_to_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "torch", None)  # what an absent package looks like
    with pytest.raises(TorchMissingError, match=r"pip install 'metanav\[dqn\]'") as info:
        import_torch()
    assert "\n" not in str(info.value)
    assert INSTALL_HINT in str(info.value)
    assert "torch==2.13.0" in str(info.value)
    with pytest.raises(TorchMissingError, match="needs PyTorch"):
        DQNExpert(5, 2)


def test_the_agents_package_imports_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import metanav.agents, metanav.agents.dqn\n"
        "print(metanav.agents.dqn.DQNParams().hidden)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "76"


def test_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="batch_size must be >= 1, got 0"):
        DQNParams(batch_size=0)
    with pytest.raises(ValueError, match="learning_starts 2000 exceeds replay_capacity 1000"):
        DQNParams(learning_starts=2000)


# -- through the run loop ------------------------------------------------------------------------


def _chain_table(n: int = 6) -> Any:
    from metanav.core.table import TransitionTable

    counts = np.zeros((n, 2, n), dtype=np.int64)
    for s in range(n):
        counts[s, 0, min(s + 1, n - 1)] = 1
        counts[s, 1, max(s - 1, 0)] = 1
    return TransitionTable(counts=counts)


def test_run_loop_same_seed_same_trace(torch: Any) -> None:
    from metanav.sim.loop import COLUMNS, NOT_MEASURED, run_agent
    from metanav.sim.task import Change, Task

    task = Task(
        steps=300, initial_states=(0,), reward_state=5, changes=(Change(150, move_reward=3),)
    )
    runs = [
        run_agent(_chain_table(), task, "DQN", cost="ops", seed=np.random.SeedSequence(seed))
        for seed in (5, 5, 6)
    ]
    for name in COLUMNS:
        nan_ok = runs[0][name].dtype.kind == "f"
        assert np.array_equal(runs[0][name], runs[1][name], equal_nan=nan_ok), name
    assert not np.array_equal(runs[0]["action"], runs[2]["action"])
    assert set(runs[0]["winner"]) == {"DQN"}
    assert (runs[0]["cost_ops"] == 76 * 76 + 76 * 2).all()
    assert (runs[0]["cost_ns"] == NOT_MEASURED).all()
    assert runs[0]["reward"].sum() > 0
    wall = run_agent(_chain_table(), task, "DQN", seed=np.random.SeedSequence(5), steps=100)
    assert (wall["cost_ns"] > 0).all()
    assert wall["learn_ns"].sum() > wall["cost_ns"].sum()  # training dominates the DQN's compute


def test_registered_agents(torch: Any) -> None:
    from metanav.agents.params import PRESETS
    from metanav.agents.registry import agent_names, build_agent

    assert {"DQN", "DQN-Adam"} <= set(agent_names())
    for name, optimizer, rate in (("DQN", "sgd", 0.1), ("DQN-Adam", "adam", 1e-3)):
        setup = build_agent(name, 6, 2, PRESETS["paper"])
        (expert,) = setup.experts
        assert isinstance(expert, DQNExpert)
        assert (expert.params.optimizer, expert.params.learning_rate) == (optimizer, rate)
        assert type(expert.optimizer).__name__.lower() == optimizer
        assert setup.criterion.values(np.zeros(1), np.zeros(1)).tolist() == [0.0]


def test_run_loop_without_torch_is_a_one_line_sim_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from metanav.sim.errors import SimError
    from metanav.sim.loop import run_agent
    from metanav.sim.task import Task

    monkeypatch.setitem(sys.modules, "torch", None)
    task = Task(steps=10, initial_states=(0,), reward_state=5)
    with pytest.raises(SimError, match=r"needs PyTorch.*pip install 'metanav\[dqn\]'"):
        run_agent(_chain_table(), task, "DQN", seed=np.random.SeedSequence(0))
