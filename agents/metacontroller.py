"""The meta-controller (MC): which expert's inference and decision run in the current state.

Dromnelle et al. (2020), "Meta-controller and arbitration method": for each state s and expert E
the MC keeps a low-pass-filtered copy of E's action probabilities,
``f <- (1 - alpha) f + alpha P`` (eq. 5, alpha = 0.6, uniform at start), and of E's measured
inference time (0 at start), both updated only when E was selected. A criterion
(:mod:`metanav.agents.criteria`) turns the entropies (eq. 6) and times into expert values (eq. 7);
the MC draws the winner by a softmax over them (tau = 0.02). The loser's inference is not run: that
is the saving.

Deviations:

- ``public-code`` preset (SPEC, "Two presets"): every expert's filtered probabilities are
  refreshed at every step from its current Q, before the selection, whether it is selected or
  not; the filtered time only for an expert that ran its inference (read before this step's
  inference); the winner is the argmax of the expert values, exact ties at random; on a state's
  first visit every expert the criterion can choose runs its inference (the winner's action is
  executed; MF-only and MB-only run theirs alone); entropies floor probabilities at 1e-7.
- Under argmax the reported probability of selecting an expert is 1 for a sole maximum and 1/k
  among k tied experts.
"""

from __future__ import annotations

from math import inf
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.agents.base import Criterion, draw, softmax
from metanav.agents.criteria import entropy_bits
from metanav.agents.params import MCParams

__all__ = ["Arbitration", "MetaController"]


class Arbitration(NamedTuple):
    """The MC's choice in a state: the winner, the selection probabilities and what it saw."""

    winner: int
    probabilities: NDArray[np.float64]
    entropy: NDArray[np.float64]
    run: tuple[int, ...]
    """The experts whose inference runs this step (the winner first)."""


class MetaController:
    """Filtered monitoring data per state and expert, and the selection among experts."""

    def __init__(
        self,
        n_experts: int,
        n_states: int,
        n_actions: int,
        criterion: Criterion,
        params: MCParams | None = None,
    ) -> None:
        self.params = params or MCParams()
        self.criterion = criterion
        self.n_experts = n_experts
        self.probs = np.full((n_states, n_experts, n_actions), 1.0 / n_actions)
        self.time = np.zeros((n_states, n_experts))
        self.visited = np.zeros(n_states, dtype=bool)
        # A criterion that keeps per-state data of its own (metanav.agents.arbiters) is told the
        # state.
        self._locate = getattr(criterion, "locate", None)

    def arbitrate(self, state: int, rng: np.random.Generator) -> Arbitration:
        """Compute the expert values in ``state`` and draw the winner (eqs. 6-7)."""
        p = self.params
        entropy = entropy_bits(self.probs[state], p.entropy_floor)
        if self._locate is not None:
            self._locate(state)
        values = self.criterion.values(entropy, self.time[state])
        if p.selection == "softmax":
            chances = softmax(values, p.tau)
        else:
            best = values == values.max()
            chances = best / best.sum()
        listed = chances.tolist()
        top = max(listed)
        winner = draw(chances, rng) if top < 1.0 else listed.index(top)
        if p.first_visit_both and not self.visited[state]:
            # every expert the criterion could choose (a single-expert criterion runs one)
            run = (winner, *(k for k in range(self.n_experts) if k != winner and values[k] > -inf))
        else:
            run = (winner,)
        self.visited[state] = True
        return Arbitration(winner, chances, entropy, run)

    def filter_probabilities(
        self, state: int, expert: int, probabilities: NDArray[np.float64]
    ) -> None:
        """``f <- (1 - alpha) f + alpha P`` for ``expert`` in ``state`` (eq. 5)."""
        alpha = self.params.alpha
        row = self.probs[state, expert]
        row *= 1.0 - alpha
        row += alpha * probabilities

    def filter_time(self, state: int, expert: int, cost: float) -> None:
        """The same low-pass filter on the inference cost of ``expert`` in ``state``."""
        alpha = self.params.alpha
        self.time[state, expert] = (1.0 - alpha) * self.time[state, expert] + alpha * cost
