"""The DQN's SGD and Adam (metanav.agents.dqn_optim) against torch.optim's own: the same weights,
bit for bit, step after step (they exist only so that a DQN run does not import torch's
compiler)."""

from __future__ import annotations

from typing import Any

import pytest

from metanav.agents.dqn_optim import SGD, Adam


@pytest.fixture
def torch() -> Any:
    return pytest.importorskip("torch", reason="the DQN needs torch: pip install torch==2.13.0")


def _weights(torch: Any, seed: int) -> list[Any]:
    # the DQN's network: 38 states -> 76 hidden -> 8 actions, float32
    generator = torch.Generator().manual_seed(seed)
    shapes = [(38, 76), (76,), (76, 8), (8,)]
    return [(0.1 * torch.randn(s, generator=generator)).requires_grad_(True) for s in shapes]


def _train(torch: Any, make: Any, steps: int) -> list[list[Any]]:
    weights = _weights(torch, 0)
    optimizer = make(weights)
    generator = torch.Generator().manual_seed(1)
    inputs = torch.randn(32, 38, generator=generator)
    history = []
    for step in range(steps):
        optimizer.zero_grad()
        hidden = torch.relu(inputs @ weights[0] + weights[1])
        loss = ((hidden @ weights[2] + weights[3]) ** 2).mean() * (1 + step % 3)
        loss.backward()
        if step == 5:  # a parameter without a gradient is left alone, as torch does
            weights[3].grad = None
        optimizer.step()
        history.append([w.detach().clone() for w in weights])
    return history


@pytest.mark.parametrize(
    ("ours", "theirs"),
    [
        (lambda w: SGD(w, lr=0.1), "SGD:0.1"),
        (lambda w: Adam(w, lr=1e-3), "Adam:1e-3"),
        (lambda w: Adam(w, lr=0.1), "Adam:0.1"),
    ],
    ids=["sgd-0.1", "adam-1e-3", "adam-0.1"],
)
def test_the_same_weights_as_torch_optim_bit_for_bit(torch: Any, ours: Any, theirs: str) -> None:
    name, rate = theirs.split(":")
    reference = _train(torch, lambda w: getattr(torch.optim, name)(w, lr=float(rate)), 40)
    mine = _train(torch, ours, 40)
    for step, (a, b) in enumerate(zip(reference, mine, strict=True)):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert torch.equal(x, y), f"step {step}, weight {i}: {float((x - y).abs().max())}"
    # the weights moved, and stayed finite
    assert not torch.equal(reference[-1][0], _weights(torch, 0)[0].detach())
    assert all(bool(torch.isfinite(w).all()) for w in reference[-1])


def test_zero_grad_drops_the_gradients(torch: Any) -> None:
    weights = _weights(torch, 0)
    (weights[0].sum() * 2).backward()
    optimizer = SGD(weights, lr=0.5)
    before = weights[0].detach().clone()
    optimizer.step()
    assert torch.equal(weights[0].detach(), before - 0.5 * 2)
    optimizer.zero_grad()
    assert all(w.grad is None for w in weights)
