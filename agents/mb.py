"""The model-based (MB) expert: sliding-window transition model, reward model, value iteration.

Dromnelle et al. (2020), "Model-based expert": the transition model counts the outcomes of each
(s, a) over its last N = 6 executions, T(s,a,s') = V_N(s,a,s') / V_N(s,a) (eq. 1), so estimates
are multiples of 1/N and follow a changing world; the reward model keeps the most recent reward
received on arriving in each state; inference is value iteration (eq. 2),
``Q(s,a) <- sum_s' T(s,a,s') [r(s') + gamma max_a' Q(s',a')]``, gamma = 0.95; decision a softmax
(eq. 3, tau = 0.02). Q starts at 1 ("General information").

Where the paper's text is silent, SPEC pins it (paper preset):

- Value iteration backs up the tried pairs of the states not known to be rewarded, in sweeps,
  until the summed |dQ| of a sweep is under 0.01, at most 1000 sweeps; the max over next actions
  includes untried pairs, still at their initial 1 (optimism spreads). Paper: synchronous sweeps.
- Warm start: each inference starts from the Q left by the previous one (the paper keeps one Q
  table, "updated according to the previous ones"). The ``ops`` cost, pairs backed up summed over
  the sweeps (the last one included), therefore counts the sweeps needed to re-converge after
  what was learned since, not from scratch; this is what the public code's timings measure too.
- The rewarded state becomes known on the first arrival that pays r > 0: its Q values are 0 from
  then on, MB erases what it had learned of its outgoing transitions, and does not model the
  reset out of it. When the reward has moved away it is an ordinary state again, learned afresh
  (its Q values stay as they were until it is backed up again).

``public-code`` preset (SPEC, "Two presets"): gamma = 0.9; a window of 10 kept as one 10-bit
history per observed next state (a next state seen for the first time starts with a single one
and the other histories are not shifted on that execution; T = that state's ones over all ones);
the reward times 1.9; only pairs that produced a paid arrival in a rewarded state are credited,
with their current probability of reaching it times its latest reward (the later goal's value,
not a sum); in-place (Gauss-Seidel) sweeps with no cap, visiting states in the order they were
first left and actions in the order first tried.

Speed: the sweeps run in one compiled kernel (numba) over a compressed copy of the tried rows
(at most N successors each), so an inference costs microseconds, not the public code's ~13 ms.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from agents.base import Decision, Inference, RewardedStates, Transition, draw
from agents.params import MBParams

__all__ = ["ModelBased", "value_iteration"]

#: Number of ones in each 10-bit history (the public code's binary window).
_POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 16)], dtype=np.int64)


@njit(cache=True)
def _sweeps(  # noqa: PLR0917 - a compiled kernel takes positional arguments
    q: NDArray[np.float64],
    t: NDArray[np.float64],
    reward: NDArray[np.float64],
    pairs: NDArray[np.int64],
    gamma: float,
    threshold: float,
    max_sweeps: int,
    in_place: bool,
) -> int:
    n_states, n_actions = q.shape
    n = pairs.shape[0]
    # Compress the tried rows once: a row has at most a handful of successors.
    width = 0
    for i in range(n):
        k = 0
        for j in range(n_states):
            if t[pairs[i], j] != 0.0:
                k += 1
        width = max(width, k)
    succ = np.zeros((n, max(width, 1)), dtype=np.int64)
    prob = np.zeros((n, max(width, 1)), dtype=np.float64)
    for i in range(n):
        k = 0
        for j in range(n_states):
            if t[pairs[i], j] != 0.0:
                succ[i, k] = j
                prob[i, k] = t[pairs[i], j]
                k += 1
    v = np.empty(n_states)
    for s in range(n_states):
        v[s] = q[s].max()
    new = np.empty(n)
    ops = 0
    sweeps = 0
    while True:
        sweeps += 1
        delta = 0.0
        for i in range(n):
            acc = 0.0
            for k in range(width):
                acc += prob[i, k] * v[succ[i, k]]
            value = reward[pairs[i]] + gamma * acc
            if in_place:
                s = pairs[i] // n_actions
                a = pairs[i] % n_actions
                delta += abs(value - q[s, a])
                q[s, a] = value
                v[s] = q[s].max()
            else:
                new[i] = value
        if not in_place:
            for i in range(n):
                s = pairs[i] // n_actions
                a = pairs[i] % n_actions
                delta += abs(new[i] - q[s, a])
                q[s, a] = new[i]
            for i in range(n):
                s = pairs[i] // n_actions
                v[s] = q[s].max()
        ops += n
        if delta < threshold or (max_sweeps > 0 and sweeps >= max_sweeps):
            return int(ops)


def value_iteration(
    q: NDArray[np.float64],
    t: NDArray[np.float64],
    reward: NDArray[np.float64],
    pairs: NDArray[np.int64],
    *,
    gamma: float,
    threshold: float = 0.01,
    max_sweeps: int | None = 1000,
    in_place: bool = False,
) -> int:
    """Sweep ``Q(p) <- reward(p) + gamma sum_s' T(p, s') max_a' Q(s', a')`` over ``pairs``.

    ``q`` (S, A) is updated in place (warm start); ``t`` is (S*A, S), ``reward`` (S*A,), ``pairs``
    the flat indices s*A + a to back up, in sweep order. Stops after the sweep whose summed |dQ| is
    under ``threshold``, or after ``max_sweeps`` (None: no cap). Returns the backups done (ops).
    """
    cap = 0 if max_sweeps is None else int(max_sweeps)
    return int(
        _sweeps(
            q,
            np.ascontiguousarray(t, dtype=np.float64),
            np.ascontiguousarray(reward, dtype=np.float64),
            np.ascontiguousarray(pairs, dtype=np.int64),
            float(gamma),
            float(threshold),
            cap,
            bool(in_place),
        )
    )


class ModelBased:
    """Sliding-window model and value iteration (paper, eqs. 1-3)."""

    name = "MB"

    def __init__(self, n_states: int, n_actions: int, params: MBParams | None = None) -> None:
        self.params = params or MBParams()
        p = self.params
        if p.window_kind == "binary-history" and p.window > 16:
            msg = f"a binary-history window holds at most 16 executions, not {p.window!r}"
            raise ValueError(msg)
        self.n_states, self.n_actions = n_states, n_actions
        pairs = n_states * n_actions
        self.q = np.full((n_states, n_actions), p.q_init, dtype=np.float64)
        self.t = np.zeros((pairs, n_states), dtype=np.float64)  # T(s,a,s'), row s*A + a
        self.arrival_reward = np.zeros(n_states, dtype=np.float64)  # latest r(s'), scaled
        self.paid_goal = np.full(pairs, -1, dtype=np.int64)  # public: the goal a pair paid into
        self.goals = RewardedStates(n_states, p.goal_memory)
        # Window of outcomes (paper): the last N next states of each pair, and their counts.
        self._outcomes = np.zeros((pairs, p.window), dtype=np.int64)
        self._counts = np.zeros((pairs, n_states), dtype=np.int64)
        self.visits = np.zeros(pairs, dtype=np.int64)
        # Binary histories (public code): one bit per execution, per observed next state.
        self._bits = np.zeros((pairs, n_states), dtype=np.int64)
        self._seen = np.zeros((pairs, n_states), dtype=bool)
        # Sweep order: states in the order first left, actions in the order first tried.
        self._state_order: list[int] = []
        self._action_order: list[list[int]] = [[] for _ in range(n_states)]
        self._pairs: NDArray[np.int64] | None = None

    # ---------------------------------------------------------------- learning

    def learn(self, transition: Transition) -> None:
        s, a, s2, r = transition
        if s in self.goals:
            return  # neither models nor backs up the reset out of the rewarded state
        became, dropped = self.goals.observe(s2, r)
        if became:
            self.q[s2] = 0.0
            self._erase(s2)
        if became or dropped:
            self._pairs = None
        p = self.params
        pair = s * self.n_actions + a
        self.arrival_reward[s2] = p.reward_scale * r
        if r > 0.0:
            self.paid_goal[pair] = s2
        if self.visits[pair] == 0 and not self._seen[pair].any():
            if not self._action_order[s]:
                self._state_order.append(s)
            self._action_order[s].append(a)
            self._pairs = None
        if p.window_kind == "outcomes":
            self._observe_outcome(pair, s2)
        else:
            self._observe_bits(pair, s2)

    def _observe_outcome(self, pair: int, s2: int) -> None:
        n = self.params.window
        slot = int(self.visits[pair] % n)
        if self.visits[pair] >= n:
            self._counts[pair, self._outcomes[pair, slot]] -= 1
        self._outcomes[pair, slot] = s2
        self._counts[pair, s2] += 1
        self.visits[pair] += 1
        self.t[pair] = self._counts[pair] / min(int(self.visits[pair]), n)

    def _observe_bits(self, pair: int, s2: int) -> None:
        bits, seen = self._bits[pair], self._seen[pair]
        if not seen[s2]:
            seen[s2] = True
            bits[s2] = 1  # the other histories are not shifted on this execution
        else:
            mask = (1 << self.params.window) - 1
            bits[seen] = (bits[seen] << 1) & mask
            bits[s2] |= 1
        self.visits[pair] += 1
        ones = _POPCOUNT[bits]
        self.t[pair] = ones / ones.sum()

    def _erase(self, state: int) -> None:
        rows = slice(state * self.n_actions, (state + 1) * self.n_actions)
        for array in (self.t, self._counts, self._outcomes, self._bits, self._seen):
            array[rows] = 0
        self.visits[rows] = 0
        self.paid_goal[rows] = -1
        if self._action_order[state]:
            self._state_order.remove(state)
            self._action_order[state] = []

    # ---------------------------------------------------------------- inference: value iteration

    def sweep_pairs(self) -> NDArray[np.int64]:
        """The pairs value iteration backs up, in sweep order."""
        if self._pairs is None:
            a_count = self.n_actions
            self._pairs = np.array(
                [
                    s * a_count + a
                    for s in self._state_order
                    if s not in self.goals
                    for a in self._action_order[s]
                ],
                dtype=np.int64,
            )
        return self._pairs

    def expected_reward(self) -> NDArray[np.float64]:
        """R(s, a) of every pair, (S*A,), from the current models."""
        if self.params.reward_model == "arrival":
            return np.asarray(self.t @ self.arrival_reward)
        credited = np.flatnonzero(self.paid_goal >= 0)
        reward = np.zeros(len(self.paid_goal))
        goal = self.paid_goal[credited]
        reward[credited] = self.t[credited, goal] * self.arrival_reward[goal]
        return reward

    def infer(self, state: int) -> Inference:
        p = self.params
        ops = value_iteration(
            self.q,
            self.t,
            self.expected_reward(),
            self.sweep_pairs(),
            gamma=p.gamma,
            threshold=p.threshold,
            max_sweeps=p.max_sweeps,
            in_place=p.sweep == "in-place",
        )
        return Inference(self.q[state].copy(), ops)

    # ---------------------------------------------------------------- decision (eq. 3)

    def policy(self, state: int) -> NDArray[np.float64]:
        row = self.q[state]
        weights = np.exp((row - row.max()) / self.params.tau)
        return np.asarray(weights / weights.sum())

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        probs = self.policy(state)
        return Decision(draw(probs, rng), probs)
