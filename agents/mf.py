"""The model-free (MF) expert: tabular Q-learning.

Dromnelle et al. (2020), "Model-free expert": learning by eq. (4),
``Q(s,a) += alpha [R(s') + gamma max_a' Q(s',a') - Q(s,a)]`` with alpha = 0.6, gamma = 0.9;
inference is a read of Q(s, .); decision a softmax (eq. 3, tau = 0.02). Q starts at 1 for every
(s, a) ("General information", as in R-max) so that untried actions attract exploration.

Deviations from the paper's text, all from SPEC (the paper does not say otherwise):

- Once the rewarded state is known (the first arrival that pays r > 0) its Q values are 0, set
  before that transition is learned, and transitions out of it (the world's reset) are not
  learned. Which state is the rewarded one is remembered as
  :class:`metanav.agents.base.RewardedStates` says (``goal_memory``).
- ``public-code`` preset: the reward is multiplied by 1.9 in the update, and one rewarded state
  is remembered at a time until a reward is paid elsewhere.
- The ops cost of the inference (the deterministic cost model) is 1: one read.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from metanav.agents.base import (
    Decision,
    Inference,
    RewardedStates,
    Transition,
    softmax,
    softmax_decision,
)
from metanav.agents.params import MFParams

__all__ = ["ModelFree"]


class ModelFree:
    """Tabular Q-learning (paper, eq. 4)."""

    name = "MF"

    def __init__(self, n_states: int, n_actions: int, params: MFParams | None = None) -> None:
        self.params = params or MFParams()
        self.n_actions = n_actions
        self.q = np.full((n_states, n_actions), self.params.q_init, dtype=np.float64)
        self.goals = RewardedStates(n_states, self.params.goal_memory)

    # ---------------------------------------------------------------- learning (eq. 4)

    def learn(self, transition: Transition) -> None:
        s, a, s2, r = transition
        if s in self.goals:
            return  # the reset out of the rewarded state is not learned
        became, _ = self.goals.observe(s2, r)
        if became:
            self.q[s2] = 0.0
        p = self.params
        row = self.q[s]
        target = p.reward_scale * r + p.gamma * float(self.q[s2].max())
        row[a] += p.alpha * (target - row[a])

    # ---------------------------------------------------------------- inference: a read

    def infer(self, state: int) -> Inference:
        return Inference(self.q[state].copy(), 1)

    # ---------------------------------------------------------------- decision (eq. 3)

    def policy(self, state: int) -> NDArray[np.float64]:
        return softmax(self.q[state], self.params.tau)

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        return softmax_decision(self.q[state], self.params.tau, rng)
