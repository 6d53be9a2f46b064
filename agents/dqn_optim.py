"""The DQN's two optimisers, plain SGD and Adam, written out: the very arithmetic of torch.optim's.

Why not ``torch.optim``: building any of its optimisers imports ``torch._dynamo`` (the compiler,
through the ``torch._disable_dynamo`` wrappers of ``Optimizer``), which costs as much as
importing torch itself — 1.5-2.5 s of every DQN run's start-up, for a compiler the DQN never
uses. These classes do what :func:`torch.optim.sgd` and :func:`torch.optim.adam` do for the
DQN's case (CPU tensors, no momentum, no weight decay, no amsgrad, not maximising, not
capturable): their single-tensor loops, the same in-place operations in the same order, so the
weights are bit-for-bit those of ``torch.optim`` (``tests/agents/test_dqn_optim.py`` checks it
step by step against torch's own, for both).

Kingma & Ba (2015) for Adam; its defaults here are torch's (betas 0.9, 0.999; eps 1e-8).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

__all__ = ["SGD", "Adam"]


def _zero_grad(parameters: Sequence[torch.Tensor]) -> None:
    """``Optimizer.zero_grad()`` (``set_to_none=True``, its default): the gradients dropped."""
    for p in parameters:
        if p.grad is not None:
            p.grad = None


class SGD:
    """Plain stochastic gradient descent: ``w -= lr * grad``."""

    def __init__(self, parameters: Sequence[torch.Tensor], lr: float) -> None:
        self.parameters = list(parameters)
        self.lr = lr

    def zero_grad(self) -> None:
        _zero_grad(self.parameters)

    def step(self) -> None:
        th = importlib.import_module("torch")
        with th.no_grad():
            for p in self.parameters:
                if p.grad is not None:
                    p.add_(p.grad, alpha=-self.lr)


class Adam:
    """Adam (Kingma & Ba 2015) as torch computes it, one moment pair per parameter."""

    def __init__(
        self,
        parameters: Sequence[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.parameters = list(parameters)
        self.lr, self.betas, self.eps = lr, betas, eps
        self.steps = [0] * len(self.parameters)
        self.exp_avgs: list[torch.Tensor | None] = [None] * len(self.parameters)
        self.exp_avg_sqs: list[torch.Tensor | None] = [None] * len(self.parameters)

    def zero_grad(self) -> None:
        _zero_grad(self.parameters)

    def step(self) -> None:
        th = importlib.import_module("torch")
        beta1, beta2 = self.betas
        with th.no_grad():
            for i, p in enumerate(self.parameters):
                grad = p.grad
                if grad is None:
                    continue
                exp_avg, exp_avg_sq = self.exp_avgs[i], self.exp_avg_sqs[i]
                if exp_avg is None or exp_avg_sq is None:
                    exp_avg = th.zeros_like(p, memory_format=th.preserve_format)
                    exp_avg_sq = th.zeros_like(p, memory_format=th.preserve_format)
                    self.exp_avgs[i], self.exp_avg_sqs[i] = exp_avg, exp_avg_sq
                self.steps[i] += 1
                # torch counts in a float tensor and reads it back as a Python float
                step = float(self.steps[i])
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                bias_correction1 = 1 - beta1**step
                bias_correction2 = 1 - beta2**step
                step_size = self.lr / bias_correction1
                bias_correction2_sqrt = bias_correction2**0.5
                denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(self.eps)
                p.addcdiv_(exp_avg, denom, value=-step_size)
