"""The world: a transition table and a task, sampled with the run's own generator.

Dromnelle et al. (2020), "The experimental task": the simulation draws the next state from the
transition probabilities of a 13-hour exploration of the real arena; reaching the rewarded state
pays a unitary reward and the robot is returned at random to one of the initial states.

Semantics (SPEC, "World and task" and "Details that pin the semantics"):

- Steps count from 0; a change ``at = k`` applies from step k on (the (k+1)-th action).
- ``paper`` rules: after an arrival that paid, the next action, whatever it is, takes the agent
  to an initial state drawn uniformly; that reset pays nothing and is flagged (``Step.reset``) so
  that the run loop does not teach it to the experts.
- ``public-code`` rules (:class:`metanav.agents.params.RunRules`): the reset is triggered by acting
  from the world's current rewarded state (an agent standing on the old goal when the reward moves
  is not reset), and the reward of the first action after the reward moves is discarded.
- A pair (s, a) the table never tried leaves the agent where it is: the table invents no
  destination, and a bump that does not change state is the robot's own "no move" outcome.
- With a :class:`metanav.core.model.LatentModel` the world steps on the model's hidden states
  and shows the agent each one's map state (``state``); a run starts, and a reset puts the
  robot, in the hidden state of that map state with no context. A block removes every hidden
  transition between the two map states; a task that swaps in a whole table cannot run on a
  model (the table has no hidden states) and is refused.

Sampling is a binary search of one uniform draw in the pair's cumulative counts
(:func:`bisect.bisect_right` on precomputed lists): no loop over successors, no numpy call per
step (on 8-element rows numpy's per-call overhead dominates).
"""

from __future__ import annotations

from bisect import bisect_right
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.agents.params import RunRules
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimError
from metanav.sim.task import Task, block_counts, read_any_table

if TYPE_CHECKING:
    from metanav.core.model import LatentModel

__all__ = ["Step", "World", "block_hidden", "check_model"]

Transitions = list[list[list[tuple[float, int, float, bool]]]]


class Step(NamedTuple):
    """What one action did: the state reached, the reward paid, whether it was the reset."""

    next_state: int
    reward: float
    reset: bool


class World:
    """A table-driven MDP with the task's rewards, resets and scheduled changes."""

    def __init__(
        self,
        table: TransitionTable,
        task: Task,
        rng: np.random.Generator,
        rules: RunRules | None = None,
        model: LatentModel | None = None,
    ) -> None:
        self.table = table
        self.task = task
        self.rules = rules or RunRules()
        self.rng = rng
        self.n_states = table.n_states
        self.n_actions = table.n_actions
        self.model = model
        if model is not None:
            check_model(model, table, task)
        self._observe = None if model is None else model.observe.tolist()
        self._swaps = {
            c.table: read_any_table(c.table) for c in task.changes if c.table is not None
        }
        self.reset()

    @property
    def state(self) -> int:
        """The map state the agent observes (the hidden state's, with a model)."""
        return self.hidden if self._observe is None else self._observe[self.hidden]

    @state.setter
    def state(self, state: int) -> None:
        """Put the robot in map state ``state`` (with a model: its hidden state of no context)."""
        self.hidden = int(state)

    # ------------------------------------------------------------------------ episode control

    def reset(self, rng: np.random.Generator | None = None) -> int:
        """Back to step 0 with the task's first table and reward; returns the first state."""
        if rng is not None:
            self.rng = rng
        self.t = 0
        self.reward_state = self.task.reward_state
        self._next_change = 0
        self._paid = False
        self._moved_now = False
        self._set_counts(self.table.counts if self.model is None else self.model.hidden.counts)
        start = self.rules.start_state
        # a map state's hidden state with no context has the same index
        self.hidden = self._draw_initial() if start is None else int(start)
        self._apply_due_changes()
        return self.state

    def step(self, action: int) -> Step:
        """Execute ``action`` from the current state (step ``self.t``) and advance time."""
        state = self.state
        resets = self._paid if self.rules.reset_on == "paid" else state == self.reward_state
        if resets:
            next_hidden, reward = self._draw_initial(), 0.0
            next_state = next_hidden
        else:
            cum, succ, total = self._rows[self.hidden][action]
            k = bisect_right(cum, self.rng.random() * total)
            next_hidden = succ[min(k, len(succ) - 1)]
            next_state = next_hidden if self._observe is None else self._observe[next_hidden]
            reward = self.task.reward_value if next_state == self.reward_state else 0.0
            if self._moved_now and self.rules.discard_reward_at_move:
                reward = 0.0
        self._paid = reward > 0.0
        self.hidden = next_hidden
        self.t += 1
        self._apply_due_changes()  # so that the dynamics in force are those of step self.t
        return Step(next_state, reward, resets)

    # ------------------------------------------------------------------------ the dynamics

    def probabilities(self) -> NDArray[np.float64]:
        """P(s'|s, a) in force now, (S, A, S); an untried pair stays in place."""
        if self.model is not None:
            msg = (
                f"a {self.model.kind} model is not Markov in the map's states: it has no "
                "P(s'|s, a) to give (run it, or use the first-order table)"
            )
            raise SimError(msg)
        totals = self._counts.sum(axis=2, keepdims=True)
        return np.asarray(self._counts / totals, dtype=np.float64)

    @property
    def P(self) -> Transitions:  # noqa: N802 - Gymnasium's name for the tabular model
        """The dynamics in force in Gymnasium's ``P[s][a] = [(prob, s', reward, done), ...]``.

        ``done`` marks an arrival in the rewarded state; the rewarded state's own row is the
        world's reset (uniform over the initial states, reward 0).
        """
        probs = self.probabilities()
        initial = self.task.initial_states
        table: Transitions = []
        for s in range(self.n_states):
            row = []
            for a in range(self.n_actions):
                if s == self.reward_state:
                    row.append([(1.0 / len(initial), i, 0.0, False) for i in initial])
                    continue
                outcomes = np.nonzero(probs[s, a])[0]
                row.append(
                    [
                        (
                            float(probs[s, a, s2]),
                            int(s2),
                            self.task.reward_value if s2 == self.reward_state else 0.0,
                            bool(s2 == self.reward_state),
                        )
                        for s2 in outcomes
                    ]
                )
            table.append(row)
        return table

    # ------------------------------------------------------------------------ bookkeeping

    def _draw_initial(self) -> int:
        initial = self.task.initial_states
        return initial[int(self.rng.random() * len(initial))]

    def _apply_due_changes(self) -> None:
        self._moved_now = False
        changes = self.task.changes
        while self._next_change < len(changes) and changes[self._next_change].at <= self.t:
            change = changes[self._next_change]
            self._next_change += 1
            if change.move_reward is not None:
                self.reward_state = change.move_reward
                self._moved_now = change.at == self.t
            elif change.block is not None:
                if self.model is None:
                    self._set_counts(block_counts(self._counts, *change.block))
                else:
                    self._set_counts(block_hidden(self._counts, self.model.observe, *change.block))
            elif change.table is not None:
                self._set_counts(self._swaps[change.table].counts)

    def _set_counts(self, counts: NDArray[np.int64]) -> None:
        counts = np.array(counts, dtype=np.int64)
        untried = counts.sum(axis=2) == 0
        s_idx, a_idx = np.nonzero(untried)
        counts[s_idx, a_idx, s_idx] = 1  # an untried pair leaves the agent in place
        self._counts = counts
        cumulative = np.cumsum(counts, axis=2)
        rows: list[list[tuple[list[int], list[int], int]]] = []
        for s in range(counts.shape[0]):
            row = []
            for a in range(self.n_actions):
                succ = np.nonzero(counts[s, a])[0]
                row.append(
                    (cumulative[s, a, succ].tolist(), succ.tolist(), int(cumulative[s, a, -1]))
                )
            rows.append(row)
        self._rows = rows


def block_hidden(
    counts: NDArray[np.int64], observe: NDArray[np.int64], a: int, b: int
) -> NDArray[np.int64]:
    """A model's weights with every hidden transition between map states a and b removed."""
    out = counts.copy()
    from_a, from_b = observe == a, observe == b
    out[np.ix_(from_a, np.arange(counts.shape[1]), from_b)] = 0
    out[np.ix_(from_b, np.arange(counts.shape[1]), from_a)] = 0
    return out


def check_model(model: LatentModel, table: TransitionTable, task: Task) -> None:
    """Refuse a model that is not of ``table``'s map, or a task it cannot run."""
    if (model.n_states, model.n_actions) != (table.n_states, table.n_actions):
        msg = (
            f"the {model.kind} model has {model.n_states} states and {model.n_actions} actions, "
            f"the table {table.n_states} and {table.n_actions}: they are not of one map"
        )
        raise SimError(msg)
    if any(c.table is not None for c in task.changes):
        msg = (
            f"the task swaps in a whole table, which the {model.kind} model cannot run (the table "
            "has no hidden states): run it on the first-order table (--model first)"
        )
        raise SimError(msg)
