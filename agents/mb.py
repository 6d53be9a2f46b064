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
  what was learned since, not from scratch (a cold start from Q = 1 at every inference would
  cost several times more sweeps; SPEC's ops definition counts whatever sweeps are run).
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

Speed: the sweeps run in one compiled kernel (numba, ``cache=True``) over compact rows — the
paper's window itself (N slots weighing 1/n each), or the public code's observed next states —
so an inference costs microseconds, not the public code's ~13 ms. Measured against synchronous
sweeps as dense numpy products in bench/bench_agents.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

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
from metanav.agents.errors import AgentOptionError
from metanav.agents.params import MBParams

__all__ = ["ModelBased", "Planner", "compiled_sweeps", "value_iteration"]

#: How MB's sweeps run: ``compiled`` (numba, the default) or ``interpreted`` (the same function
#: as plain Python: the same doubles, ~1000 times slower, and no numba to import).
Planner = Literal["compiled", "interpreted"]

_SweepsFn = Callable[..., int]


def _sweeps(  # noqa: PLR0917 - a compiled kernel takes positional arguments
    q: NDArray[np.float64],
    succ: NDArray[np.int64],
    prob: NDArray[np.float64],
    used: NDArray[np.int64],
    state_reward: NDArray[np.float64],
    pair_reward: NDArray[np.float64],
    pairs: NDArray[np.int64],
    pair_state: NDArray[np.int64],
    gamma: float,
    threshold: float,
    max_sweeps: int,
    in_place: bool,
    w: NDArray[np.float64],
    seen: NDArray[np.int64],
) -> int:
    """The sweeps of :func:`value_iteration`; returns the backups done.

    Pair ``pairs[i]`` is the flat index s*A + a of state ``pair_state[i]``; its row holds
    ``used[p]`` successors ``succ[p, :used]`` with probabilities ``prob[p, :used]``. What is
    computed, and in which order, is the plain backup ``acc += prob * (r(s') + gamma * v(s'))``
    over every slot of the row, with v = max_a Q recomputed for every state after a sweep (or
    after each backup, in place); three shortcuts give the same doubles:

    - the slots past ``used[p]`` have probability 0 and add ``0.0 * x``, which is +-0.0 as every
      value is finite (Q starts finite, rewards are finite, gamma < 1), and ``acc + 0.0 == acc``
      (acc is never -0.0: it starts from a reward >= +0.0 and -0.0 is only the sum of two -0.0);
      so they are skipped;
    - ``r(s') + gamma * v(s')`` is the same double for every pair that reaches s', so it is
      computed once per state (``w``) when v(s') changes, not once per slot;
    - v only changes for the states whose pairs were backed up, so only those are recomputed;
    - ``w`` is computed when a sweep first reads it, not for every state of the world up
      front (except where the world has at most 4 (state, action) per pair swept, for which
      the dense loop is cheaper): the work of an inference follows the pairs the model has
      tried, whatever the world's size (at 3990 states it was ~0.4 ns per (state, action) of the
      world, 14 us of an inference's 17). ``w`` (S,) and ``seen`` (S + 1,) are the caller's scratch,
      kept between calls: ``seen[s]`` equals the call's number (counted in ``seen[S]``) once
      ``w[s]`` is this call's. A state whose Q the sweep changes has its ``w`` recomputed and
      marked, as before.

    Plain Python, compiled on demand (:func:`compiled_sweeps`): the row maxima are written out,
    not a helper, so that the interpreted function needs nothing of numba.
    """
    n_states, n_actions = q.shape
    n = pairs.shape[0]
    call = seen[n_states] + 1  # this call's number: w[s] is this call's where seen[s] == call
    seen[n_states] = call
    # a small world: w of every state up front (a dense loop, cheaper than a check per read)
    lazy = n_states * n_actions > 4 * n
    if not lazy:
        for s in range(n_states):
            best = q[s, 0]
            for a in range(1, n_actions):
                best = max(best, q[s, a])
            w[s] = state_reward[s] + gamma * best
    new = np.empty(n)
    ops = 0
    sweeps = 0
    while True:
        sweeps += 1
        # the later sweeps read the same successors: all computed by then
        check = lazy and sweeps == 1
        delta = 0.0
        for i in range(n):
            p = pairs[i]
            acc = pair_reward[p]
            for k in range(used[p]):
                t = succ[p, k]
                if check and seen[t] != call:  # w = r(s') + gamma * max_a Q(s', a), on first read
                    seen[t] = call
                    best = q[t, 0]
                    for b in range(1, n_actions):
                        best = max(best, q[t, b])
                    w[t] = state_reward[t] + gamma * best
                acc += prob[p, k] * w[t]
            if in_place:
                s = pair_state[i]
                a = p - s * n_actions
                delta += abs(acc - q[s, a])
                q[s, a] = acc
                best = q[s, 0]
                for b in range(1, n_actions):
                    best = max(best, q[s, b])
                w[s] = state_reward[s] + gamma * best
                seen[s] = call
            else:
                new[i] = acc
        if not in_place:
            for i in range(n):
                s = pair_state[i]
                a = pairs[i] - s * n_actions
                delta += abs(new[i] - q[s, a])
                q[s, a] = new[i]
            for i in range(n):
                s = pair_state[i]
                if i == 0 or s != pair_state[i - 1]:  # a state's pairs are adjacent (or redone)
                    best = q[s, 0]
                    for a in range(1, n_actions):
                        best = max(best, q[s, a])
                    w[s] = state_reward[s] + gamma * best
                    seen[s] = call
        ops += n
        if delta < threshold or (max_sweeps > 0 and sweeps >= max_sweeps):
            return int(ops)


_compiled: _SweepsFn | None = None


def compiled_sweeps() -> _SweepsFn:
    """:func:`_sweeps` compiled by numba (``cache=True``), imported and loaded on first use."""
    global _compiled  # noqa: PLW0603 - one dispatcher per process, made when first asked for
    if _compiled is None:
        from numba import njit  # ~0.4 s to import, ~1 s more to load the cached code

        _compiled = njit(cache=True)(_sweeps)
    return _compiled


def compress(t: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Rows of T (S*A, S) as (successors, probabilities), padded with probability 0."""
    width = max(int((t != 0.0).sum(axis=1).max(initial=0)), 1)
    order = np.argsort(t == 0.0, axis=1, kind="stable")[:, :width]
    return order.astype(np.int64), np.take_along_axis(t, order, axis=1)


def value_iteration(
    q: NDArray[np.float64],
    t: NDArray[np.float64],
    pairs: NDArray[np.int64],
    *,
    gamma: float,
    state_reward: NDArray[np.float64] | None = None,
    pair_reward: NDArray[np.float64] | None = None,
    threshold: float = 0.01,
    max_sweeps: int | None = 1000,
    in_place: bool = False,
) -> int:
    """Sweep ``Q(p) <- R(p) + sum_s' T(p, s') [r(s') + gamma max_a' Q(s', a')]`` over ``pairs``.

    ``q`` (S, A) is updated in place (warm start); ``t`` is (S*A, S), rows s*A + a; ``pairs``
    the flat indices to back up, in sweep order; ``state_reward`` r(s') (S,) and ``pair_reward``
    R(p) (S*A,) default to 0. Stops after the sweep whose summed |dQ| is under ``threshold``, or
    after ``max_sweeps`` (None: no cap). Returns the backups done (the ``ops`` cost).
    """
    succ, prob = compress(t)
    n_states, n_actions = q.shape
    pairs = np.ascontiguousarray(pairs, dtype=np.int64)
    return int(
        compiled_sweeps()(
            q,
            succ,
            prob,
            (t != 0.0).sum(axis=1).astype(np.int64),
            np.zeros(n_states) if state_reward is None else np.asarray(state_reward, np.float64),
            np.zeros(n_states * n_actions)
            if pair_reward is None
            else np.asarray(pair_reward, np.float64),
            pairs,
            pairs // n_actions,
            float(gamma),
            float(threshold),
            0 if max_sweeps is None else int(max_sweeps),
            bool(in_place),
            np.empty(n_states),
            np.zeros(n_states + 1, dtype=np.int64),
        )
    )


class ModelBased:
    """Sliding-window model and value iteration (paper, eqs. 1-3).

    ``planner`` says how the sweeps run (:data:`Planner`); either gives the same Q and ops. The
    run loop sets ``interpreted`` for a run too short to repay loading numba
    (:mod:`metanav.sim.loop`).
    """

    name = "MB"

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        params: MBParams | None = None,
        *,
        planner: Planner = "compiled",
    ) -> None:
        self.params = params or MBParams()
        self.planner: Planner = planner
        p = self.params
        if p.window_kind == "binary-history" and p.window > 16:
            msg = f"a binary-history window holds at most 16 executions, not {p.window!r}"
            raise AgentOptionError("window", msg)
        self.n_states, self.n_actions = n_states, n_actions
        pairs = n_states * n_actions
        self.q = np.full((n_states, n_actions), p.q_init, dtype=np.float64)
        # the sweeps' scratch (:func:`_sweeps`): r(s) + gamma max Q, and which call computed it
        self._w = np.empty(n_states)
        self._seen = np.zeros(n_states + 1, dtype=np.int64)
        self.t = np.zeros((pairs, n_states), dtype=np.float64)  # T(s,a,s'), row s*A + a
        self.arrival_reward = np.zeros(n_states, dtype=np.float64)  # latest r(s'), scaled
        self.paid_goal = np.full(pairs, -1, dtype=np.int64)  # public: the goal a pair paid into
        self.goals = RewardedStates(n_states, p.goal_memory)
        # Window of outcomes (paper): the last N next states of each pair, and their counts.
        self._outcomes = np.zeros((pairs, p.window), dtype=np.int64)
        self._counts = np.zeros((pairs, n_states), dtype=np.int64)
        self.visits = np.zeros(pairs, dtype=np.int64)
        self._used = np.zeros(pairs, dtype=np.int64)  # slots of each row in use (the rest are 0)
        # Binary histories (public code): one bit per execution, per observed next state.
        self._histories: list[dict[int, int]] = [{} for _ in range(pairs)]
        # Sweep order: states in the order first left, actions in the order first tried.
        self._state_order: list[int] = []
        self._action_order: list[list[int]] = [[] for _ in range(n_states)]
        self._pairs: NDArray[np.int64] | None = None
        self._pair_states: NDArray[np.int64] = np.zeros(0, dtype=np.int64)  # of _pairs
        # T's rows compressed for the kernel: successors and probabilities, padded with p = 0.
        # (the window of outcomes is already such a row: T(s,a,.) puts 1/n on each slot)
        self._succ = (
            self._outcomes if p.window_kind == "outcomes" else np.zeros_like(self._outcomes)
        )
        self._prob = np.zeros((pairs, p.window), dtype=np.float64)
        self._no_state_reward = np.zeros(n_states)
        self._no_pair_reward = np.zeros(pairs)
        self._pair_reward = np.zeros(pairs)
        self._credited: NDArray[np.int64] | None = None  # pairs with a paid goal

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
            self._credited = None
        if self.visits[pair] == 0:
            if not self._action_order[s]:
                self._state_order.append(s)
            self._action_order[s].append(a)
            self._pairs = None
        if p.window_kind == "outcomes":
            self._observe_outcome(pair, s2)
        else:
            self._observe_bits(pair, s2)

    def _observe_outcome(self, pair: int, s2: int) -> None:
        window = self.params.window
        visits = int(self.visits[pair])
        slot = visits % window
        counts = self._counts[pair]
        if visits >= window:
            counts[self._outcomes[pair, slot]] -= 1
        self._outcomes[pair, slot] = s2
        counts[s2] += 1
        visits += 1
        self.visits[pair] = visits
        n = min(visits, window)
        self._used[pair] = n
        self.t[pair] = counts / n
        # The kernel reads the window itself: each outcome slot weighs 1/n (repeats add up).
        self._prob[pair, :n] = 1.0 / n

    def _observe_bits(self, pair: int, s2: int) -> None:
        # A few observed next states per pair: Python ints beat numpy rows of S entries here.
        histories = self._histories[pair]
        if s2 not in histories:
            histories[s2] = 1  # the other histories are not shifted on this execution
        else:
            mask = (1 << self.params.window) - 1
            for state, bits in histories.items():
                histories[state] = ((bits << 1) | (state == s2)) & mask
        self.visits[pair] += 1
        states = list(histories)
        ones = [bits.bit_count() for bits in histories.values()]
        total = sum(ones)
        probs = [k / total for k in ones]
        k = len(states)
        if k > self._succ.shape[1]:  # more next states seen than the arrays' width
            grow = ((0, 0), (0, k - self._succ.shape[1]))
            self._succ, self._prob = np.pad(self._succ, grow), np.pad(self._prob, grow)
        self.t[pair] = 0.0
        self.t[pair, states] = probs
        self._succ[pair, :k] = states
        self._prob[pair, :k] = probs
        self._used[pair] = k

    def _erase(self, state: int) -> None:
        rows = slice(state * self.n_actions, (state + 1) * self.n_actions)
        for array in (self.t, self._counts, self._outcomes, self._prob):
            array[rows] = 0
        for pair in range(rows.start, rows.stop):
            self._histories[pair] = {}
        self.visits[rows] = 0
        self._used[rows] = 0
        self.paid_goal[rows] = -1
        self._credited = None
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
            self._pair_states = self._pairs // a_count
        return self._pairs

    def expected_reward(self) -> NDArray[np.float64]:
        """R(s, a) of every pair, (S*A,): sum_s' T(s, a, s') r(s') (paper), or for a pair that
        paid into a goal g, T(s, a, g) r(g) (public code)."""
        if self.params.reward_model == "arrival":
            return np.asarray(self.t @ self.arrival_reward)
        return self._paid_pair_reward()

    def _paid_pair_reward(self) -> NDArray[np.float64]:
        if self._credited is None:
            self._credited = np.flatnonzero(self.paid_goal >= 0)
        credited = self._credited
        reward = self._pair_reward
        reward[:] = 0.0
        goal = self.paid_goal[credited]
        reward[credited] = self.t[credited, goal] * self.arrival_reward[goal]
        return reward

    def infer(self, state: int) -> Inference:
        p = self.params
        if p.reward_model == "arrival":
            state_reward, pair_reward = self.arrival_reward, self._no_pair_reward
        else:
            state_reward, pair_reward = self._no_state_reward, self._paid_pair_reward()
        pairs = self.sweep_pairs()
        sweeps = _sweeps if self.planner == "interpreted" else compiled_sweeps()
        ops = sweeps(  # the arrays are already contiguous float64 / int64
            self.q,
            self._succ,
            self._prob,
            self._used,
            state_reward,
            pair_reward,
            pairs,
            self._pair_states,
            p.gamma,
            p.threshold,
            0 if p.max_sweeps is None else p.max_sweeps,
            p.sweep == "in-place",
            self._w,
            self._seen,
        )
        return Inference(self.q[state].copy(), ops)

    # ---------------------------------------------------------------- decision (eq. 3)

    def policy(self, state: int) -> NDArray[np.float64]:
        return softmax(self.q[state], self.params.tau)

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        return softmax_decision(self.q[state], self.params.tau, rng)
