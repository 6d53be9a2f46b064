"""The two interfaces of the decision layer, and the records that flow through them.

Dromnelle et al. (2020), "Materials and Methods", fig. 1: each expert runs three processes in a
row — *learning* (from the executed transition, whoever chose it), *inference* (planning, or a read
of its table) and *decision* (a softmax over its action values) — and a meta-controller (MC)
arbitrates, with a criterion, which expert's inference and decision run in the current state.

- :class:`Expert` is what the run loop and the MC see of an expert (MF, MB, DQN, ...).
- :class:`Criterion` turns the MC's monitoring data (filtered entropies and inference times of
  each expert in the current state) into expert values; the MC's selection rule (softmax or
  argmax) turns those into a choice.

A new expert or arbitration criterion implements one of these and plugs into the one run loop
(``sim/loop.py``) without touching it. Everything here is plain integers and numpy arrays.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from itertools import accumulate
from typing import TYPE_CHECKING, NamedTuple, Protocol, runtime_checkable

import numpy as np

from metanav.agents.errors import AgentOptionError

if TYPE_CHECKING:
    from numpy.typing import NDArray

__all__ = [
    "AgentSetup",
    "Criterion",
    "Decision",
    "Expert",
    "Inference",
    "RewardedStates",
    "Transition",
    "draw",
    "softmax",
    "softmax_decision",
]


class Transition(NamedTuple):
    """One executed action: from ``state``, ``action`` led to ``next_state`` and paid ``reward``."""

    state: int
    action: int
    next_state: int
    reward: float


class Inference(NamedTuple):
    """What an expert's inference hands the MC: its action values in the state, and its cost.

    ``ops`` counts the elementary operations of the inference: Bellman backups of (s, a) pairs
    summed over the sweeps of value iteration (the last sweep included), 1 for a read of a
    Q table. It is the deterministic cost model (``cost = "ops"``).
    """

    values: NDArray[np.float64]
    ops: int


class Decision(NamedTuple):
    """An expert's decision: the action drawn and the distribution it was drawn from."""

    action: int
    probabilities: NDArray[np.float64]


@runtime_checkable
class Expert(Protocol):
    """An expert of the decision layer (paper, fig. 1: learning, inference, decision).

    An expert with randomness of its own (a network's initial weights, minibatches) also defines
    ``seed(seed: numpy.random.SeedSequence) -> None``: the run loop calls it with a stream of the
    run's own seed before the first step.
    """

    #: The expert's name as it appears in traces ("MF", "MB", "DQN").
    name: str

    def learn(self, transition: Transition) -> None:
        """Learn from an executed transition, whoever chose the action."""
        ...

    def infer(self, state: int) -> Inference:
        """Run the inference alone (planning or a read) and return the values in ``state``.

        This is what the inference cost measures: the softmax decision is not inside it.
        """
        ...

    def policy(self, state: int) -> NDArray[np.float64]:
        """P(a | state) from the current values (no inference): eq. (3) of the paper."""
        ...

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        """Draw an action from :meth:`policy` with the run's generator."""
        ...


@runtime_checkable
class Criterion(Protocol):
    """An arbitration criterion: the MC's expert values from its monitoring data in a state.

    ``entropy`` (bits) and ``time`` (the filtered inference cost, in the run's cost unit) have one
    entry per expert, in the MC's expert order. The MC draws from its selection rule over the
    returned values; ``-inf`` excludes an expert (the single-expert criteria), equal values tie.

    A criterion with per-state data of its own also defines ``locate(state: int) -> None``: the
    MC calls it with the current state just before :meth:`values` (:mod:`metanav.agents.arbiters`).
    """

    #: A short name ("entropy-cost", "entropy", "random", "only-MF", ...).
    name: str

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The expert values Q(s, E), one per expert (higher is preferred)."""
        ...


def softmax(values: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """exp(v / tau) / sum exp(v / tau), computed stably; ``-inf`` entries get probability 0.

    In Python floats: on the few entries of an action or expert row this is about twice as fast
    as the numpy expression, and it runs several times per step.
    """
    row = values.tolist()
    top = max(row)
    weights = [math.exp((v - top) / tau) for v in row]
    total = sum(weights)
    return np.array([w / total for w in weights])


class RewardedStates:
    """Which states an expert takes to be rewarded, learned from the rewards it is paid.

    A state becomes rewarded on the first arrival that pays r > 0 (SPEC, "Details that pin the
    semantics"). ``memory = "latest"`` (paper): a state stays rewarded while its latest arrival
    paid r > 0, so an arrival paying 0 after the reward moved makes it ordinary again.
    ``memory = "single"`` (public code): one rewarded state at a time, which stays the rewarded
    state until a reward is paid elsewhere.
    """

    def __init__(self, n_states: int, memory: str = "latest") -> None:
        if memory not in ("latest", "single"):
            msg = f"unknown goal memory {memory!r}; choose 'latest' or 'single'"
            raise AgentOptionError("memory", msg)
        self.memory = memory
        self.rewarded = np.zeros(n_states, dtype=bool)

    def __contains__(self, state: int) -> bool:
        return bool(self.rewarded[state])

    def observe(self, next_state: int, reward: float) -> tuple[bool, tuple[int, ...]]:
        """Record an arrival; returns (whether ``next_state`` just became rewarded, the states
        that just stopped being rewarded)."""
        was = bool(self.rewarded[next_state])
        if reward > 0.0:
            if was:
                return False, ()
            dropped: tuple[int, ...] = ()
            if self.memory == "single":
                dropped = tuple(int(s) for s in np.flatnonzero(self.rewarded))
                self.rewarded[:] = False
            self.rewarded[next_state] = True
            return True, dropped
        if was and self.memory == "latest":
            self.rewarded[next_state] = False
            return False, (next_state,)
        return False, ()


class AgentSetup(NamedTuple):
    """What the run loop needs to run an agent: its experts (in the MC's order) and criterion."""

    experts: tuple[Expert, ...]
    criterion: Criterion


def draw(probs: NDArray[np.float64], rng: np.random.Generator) -> int:
    """An index drawn from ``probs`` with one uniform draw (inverse of the cumulative sum)."""
    cumulative = list(accumulate(probs.tolist()))  # a list: numpy's per-call cost dominates here
    k = bisect_right(cumulative, rng.random() * cumulative[-1])
    return min(k, len(cumulative) - 1)


def softmax_decision(values: NDArray[np.float64], tau: float, rng: np.random.Generator) -> Decision:
    """Draw an action by softmax over ``values`` (eq. 3): what MF's and MB's ``decide`` do.

    The same as ``draw(softmax(values, tau), rng)``, in one pass over Python floats.
    """
    row = values.tolist()
    top = max(row)
    weights = [math.exp((v - top) / tau) for v in row]
    cumulative = list(accumulate(weights))
    total = cumulative[-1]
    k = min(bisect_right(cumulative, rng.random() * total), len(row) - 1)
    return Decision(k, np.array([w / total for w in weights]))
