"""Transition models beyond first order, and their held-out predictive score.

The paper's simulator is first order: P(s'|s, a), counted over the exploration. The robot's
motion is not Markov in the map's states (SPEC, "How well a learned simulator predicts the
robot"): where it goes from s depends on where in s it stands, which depends on how it came in.
The candidates here keep the agents' observation (the map's state) and give the simulator a
richer hidden state h = (c, s), with c a *context* read off the recent history:

- ``first``: no context; the paper's table, the default and the reference;
- ``prev-action``: the previous action (the heading the robot came in with);
- ``entry``: the state the robot entered s from (kept through bumps that stay in s);
- ``prev-state``: the previous step's state, P(s'|s_prev, s, a), the issue's second order;
- ``fine``: the cell of the state the action started in, a finer partition of the poses
  (:mod:`metanav.pipeline.transitions.finer`); its next context is drawn, not read off the history.

Each context model backs off to first order with a Dirichlet prior of strength ``kappa`` centred
on the first-order row (the interpolated form of Katz back-off, MacKay & Peto 1995)::

    P(s'|c, s, a) = (n(c, s, a, s') + kappa * P1(s'|s, a)) / (n(c, s, a) + kappa)

so a context seen often speaks for itself and a rare one falls back on the pair's pooled row.
A step with no history (the start of a recording, the step after the experimenter carried the
robot back) has no context and follows P1. With ``kappa`` an integer the mixture has integer
weights (numerator and denominator times n(s, a)), so the hidden model is an ordinary count
table over the hidden states (:func:`latent_counts`) that the engine samples as it samples the
paper's.

Their held-out score and the choice among them: :mod:`metanav.pipeline.transitions.scoring`.

``fine`` needs the poses: it is a candidate only where the scored steps carry their cells
(docs/learned-simulator.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from metanav.pipeline.errors import ModelOptionError, ModelsError

__all__ = [
    "BETAS",
    "CONTEXTS",
    "FLOOR",
    "KAPPAS",
    "Chains",
    "Fit",
    "chains_from_steps",
    "chains_from_trials",
    "contexts",
    "fit",
    "latent_counts",
    "log_likelihood",
]

Context = Literal["first", "smoothed", "prev-action", "entry", "prev-state", "fine"]
#: The candidate models, simplest first (first order is the reference).
CONTEXTS: tuple[Context, ...] = (
    "first", "smoothed", "prev-action", "entry", "prev-state", "fine",
)  # fmt: skip
#: The models whose context is read off the state sequence (``fine`` needs the poses).
HISTORY: tuple[Context, ...] = CONTEXTS[:5]
#: The back-off strengths to first order tried for each context model (integers: the
#: simulator's weights stay counts).
KAPPAS: tuple[int, ...] = (0, 1, 2, 4, 8, 16, 32, 64)
#: The smoothing strengths of first order towards the state's row over any action.
BETAS: tuple[int, ...] = (0, 1, 2, 4, 8)
#: The uniform share mixed into every model's prediction so that an unseen outcome is finite.
FLOOR = 1e-4
#: "no context": a step with no history follows the first-order row.
NONE = -1
#: Cells per state of the finer partition (``fine``: 3x the map's states).
CELLS = 3


@dataclass(frozen=True)
class Chains:
    """Steps in recording order: (s, a, s') and where a history starts afresh.

    ``fresh[i]`` marks a step whose previous step is not its history (a recording's first, the
    step after a reset, a gap in the chain: the previous next state is not this state).
    ``block[i]`` is the resampling block the step belongs to (a stretch of time or a trial).
    ``cell[i]``: where in its state the step started, the cell of the finer partition
    (:mod:`metanav.pipeline.transitions.finer`), :data:`NONE` where the poses are not known.
    """

    state: NDArray[np.int64]
    action: NDArray[np.int64]
    next_state: NDArray[np.int64]
    fresh: NDArray[np.bool_]
    block: NDArray[np.int64]
    cell: NDArray[np.int64] | None = None

    @property
    def cells(self) -> NDArray[np.int64]:
        return self.cell if self.cell is not None else np.full(len(self), NONE, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.state)

    def then(self, other: Chains) -> Chains:
        """These steps, then ``other``'s (its first step starts afresh)."""
        fresh = other.fresh.copy()
        if len(fresh):
            fresh[0] = True
        return Chains(
            np.concatenate((self.state, other.state)),
            np.concatenate((self.action, other.action)),
            np.concatenate((self.next_state, other.next_state)),
            np.concatenate((self.fresh, fresh)),
            np.concatenate((self.block, other.block)),
            None
            if self.cell is None and other.cell is None
            else np.concatenate((self.cells, other.cells)),
        )

    def take(self, keep: NDArray[np.bool_]) -> Chains:
        return Chains(
            self.state[keep], self.action[keep], self.next_state[keep], self.fresh[keep],
            self.block[keep], None if self.cell is None else self.cell[keep],
        )  # fmt: skip


def _fresh_after(
    state: NDArray[np.int64], next_state: NDArray[np.int64], start: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    fresh = start.copy()
    fresh[1:] |= next_state[:-1] != state[1:]
    if len(fresh):
        fresh[0] = True
    return fresh


def chains_from_steps(
    steps: pd.DataFrame, blocks: int, cell: NDArray[np.int64] | None = None
) -> Chains:
    """The exploration's steps (``steps.parquet``) in time order, cut into ``blocks`` stretches
    of equal step counts (the resampling and fold unit). ``cell``: each step's cell of the
    finer partition, in the order of ``steps``."""
    order = np.argsort(steps["t_start"].to_numpy(), kind="stable")
    steps = steps.iloc[order]
    state = steps["state"].to_numpy(np.int64)
    action = steps["action"].to_numpy(np.int64)
    next_state = steps["next_state"].to_numpy(np.int64)
    bag = steps["bag"].to_numpy()
    start = np.zeros(len(state), dtype=np.bool_)
    start[1:] = bag[1:] != bag[:-1]
    fresh = _fresh_after(state, next_state, start)
    if blocks < 2 or len(state) < blocks:
        msg = (
            f"blocks={blocks!r} cannot cut {len(state)} steps into stretches: give at least 2 "
            "blocks and no more than there are steps"
        )
        raise ModelOptionError("blocks", msg)
    block = (np.arange(len(state)) * blocks) // len(state)
    cells = None if cell is None else np.asarray(cell, dtype=np.int64)[order]
    return Chains(state, action, next_state, fresh, block.astype(np.int64), cells)


def chains_from_trials(trials: pd.DataFrame) -> Chains:
    """Trial traces (``trials.parquet``): each trial one block; the reset after a paid arrival
    (the experimenter carries the robot) is left out, and the step after it starts afresh."""
    trials = trials.sort_values(["run", "step"], kind="stable")
    run = trials["run"].to_numpy(np.int64)
    reward = trials["reward"].fillna(0.0).to_numpy(np.float64)
    known = trials["action"].notna().to_numpy()
    state = trials["state"].to_numpy(np.int64)
    action = trials["action"].fillna(0).to_numpy(np.int64)
    next_state = trials["next_state"].to_numpy(np.int64)
    start = np.zeros(len(run), dtype=np.bool_)
    start[1:] = run[1:] != run[:-1]
    if len(run):
        start[0] = True
    reset = np.zeros(len(run), dtype=np.bool_)
    reset[1:] = (reward[:-1] > 0) & ~start[1:]
    fresh = _fresh_after(state, next_state, start)
    fresh[1:] |= reset[:-1] | ~known[:-1]
    _, block = np.unique(run, return_inverse=True)
    keep = ~reset & known
    return Chains(state, action, next_state, fresh, block.astype(np.int64)).take(keep)


def contexts(chains: Chains, kind: Context) -> NDArray[np.int64]:
    """Each step's context under ``kind`` (:data:`NONE` where the history starts afresh)."""
    n = len(chains)
    c = np.full(n, NONE, dtype=np.int64)
    if kind in ("first", "smoothed") or n == 0:
        return c
    if kind == "fine":
        return chains.cells.copy()
    prev = np.arange(n) - 1
    linked = ~chains.fresh
    if kind == "prev-state":
        c[linked] = chains.state[prev[linked]]
    elif kind == "prev-action":
        c[linked] = chains.action[prev[linked]]
    elif kind == "entry":
        # entered from the previous state where it differs; kept through a stay (a bump)
        carry = -2
        raw = np.full(n, NONE, dtype=np.int64)
        moved = linked & (chains.state[np.maximum(prev, 0)] != chains.state)
        raw[moved] = chains.state[prev[moved]]
        raw[linked & ~moved] = carry
        source = np.where(raw != carry, np.arange(n), 0)
        np.maximum.accumulate(source, out=source)
        c = raw[source]
    else:  # pragma: no cover - Literal
        raise ModelsError(f"unknown context {kind!r}")
    return c


def _alphabet(kind: Context, n_states: int, n_actions: int) -> int:
    sizes = {"prev-action": n_actions, "entry": n_states, "prev-state": n_states}
    return sizes.get(kind, CELLS if kind == "fine" else 1)


@dataclass(frozen=True)
class Fit:
    """The counts a model is made of: first order n1[s, a, s'], and by context n2[c, s, a, s']."""

    kind: Context
    kappa: int
    beta: int
    n1: NDArray[np.int64]
    n2: NDArray[np.int64] | None
    #: ``fine``: where each (s, a, s') landed, n[s, a, s', cell of the next step's start]
    landing: NDArray[np.int64] | None = None
    #: ``fine``: the cell of each state's centre (where a reset puts the robot)
    centre_cell: NDArray[np.int64] | None = None

    @property
    def n_states(self) -> int:
        return int(self.n1.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.n1.shape[1])


def fit(
    chains: Chains, kind: Context, n_states: int, n_actions: int, *, kappa: int = 0, beta: int = 0
) -> Fit:
    """Count the chains' steps for model ``kind``: back-off strength ``kappa`` (to first
    order), ``beta`` (first order to the state's row over any action)."""
    n1 = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
    np.add.at(n1, (chains.state, chains.action, chains.next_state), 1)
    if kind in ("first", "smoothed"):
        return Fit(kind, 0, int(beta), n1, None)
    c = contexts(chains, kind)
    has = c != NONE
    n2 = np.zeros((_alphabet(kind, n_states, n_actions), n_states, n_actions, n_states), np.int64)
    np.add.at(n2, (c[has], chains.state[has], chains.action[has], chains.next_state[has]), 1)
    if kind != "fine":
        return Fit(kind, int(kappa), int(beta), n1, n2)
    landing = np.zeros((n_states, n_actions, n_states, CELLS), dtype=np.int64)
    nxt = np.arange(1, len(chains))
    known = ~chains.fresh[1:] & (c[1:] != NONE)
    i = nxt[known] - 1
    np.add.at(landing, (chains.state[i], chains.action[i], chains.next_state[i], c[i + 1]), 1)
    return Fit(kind, int(kappa), int(beta), n1, n2, landing)


def _first_order(
    n1: NDArray[np.int64],
    beta: int,
    s: NDArray[np.int64],
    a: NDArray[np.int64],
    s2: NDArray[np.int64],
) -> NDArray[np.float64]:
    """P1(s'|s, a), smoothed by ``beta`` towards P(s'|s) over any action; an untried pair
    leaves the robot where it is (as the world does: nothing is invented for it)."""
    total = n1[s, a].sum(axis=1).astype(np.float64)
    seen = n1[s, a, s2].astype(np.float64)
    if beta:
        pooled = n1.sum(axis=1)
        from_s = pooled[s].sum(axis=1).astype(np.float64)
        seen = seen + beta * pooled[s, s2] / np.maximum(from_s, 1.0)
        p = seen / np.maximum(total + beta, 1.0)
    else:
        p = seen / np.maximum(total, 1.0)
    return np.asarray(np.where(total > 0, p, (s2 == s).astype(np.float64)), dtype=np.float64)


def log_likelihood(model: Fit, chains: Chains) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Per step: log of the model's probability of the next state reached (nats, floored), and
    whether the floor was all it had (an outcome the model never saw there)."""
    s, a, s2 = chains.state, chains.action, chains.next_state
    p = _first_order(model.n1, model.beta, s, a, s2)
    if model.n2 is not None:
        c = contexts(chains, model.kind)
        has = c != NONE
        if model.n2.shape[0] <= (c.max(initial=-1)):
            msg = f"a context {int(c.max())} lies outside the model's {model.n2.shape[0]}"
            raise ModelsError(msg)
        row = model.n2[c[has], s[has], a[has]]
        seen = row[np.arange(len(row)), s2[has]].astype(np.float64)
        total = row.sum(axis=1).astype(np.float64)
        denom = total + model.kappa
        mixed = np.where(denom > 0, (seen + model.kappa * p[has]) / np.maximum(denom, 1e-300),
                         p[has])  # fmt: skip
        p = p.copy()
        p[has] = mixed
    n_states = model.n_states
    floored = (1.0 - FLOOR) * p + FLOOR / n_states
    return np.log(floored), p == 0.0


def _next_context(kind: Context, c: int, s: int, a: int, s2: int) -> int:
    if kind == "prev-state":
        return s
    if kind == "prev-action":
        return a
    if kind == "entry":
        return s if s2 != s else c
    return NONE


def latent_counts(
    model: Fit,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The simulator of ``model``: integer weights over hidden states (H, A, H), each hidden
    state's observed state (H,), and its context (H,, :data:`NONE` for none).

    Hidden states 0..S-1 are (no context, s): where a run starts and where a reset puts the
    robot. The others are the (context, state) pairs reachable from them, in the order first
    reached. Each row is the model's mixture times its denominator, so its weights are integers
    and its probabilities exactly those of :func:`log_likelihood` (before the floor): with
    N = n(s, a), m(s, s') = n(s, ., s') and M = m(s, .),

    - no context: n(s,a,s') M + beta m(s,s')  (just n(s, a, s') when beta is 0);
    - context c:  n(c,s,a,s') (N + beta) M + kappa (n(s,a,s') M + beta m(s,s'))
      (n(c,s,a,s') N + kappa n(s,a,s') when beta is 0).

    An untried pair has no row: the world leaves the robot where it is. First order gives back
    the table itself (H = S).
    """
    if model.kind == "fine":
        return _fine_counts(model)
    n1 = model.n1
    n_states, n_actions = model.n_states, model.n_actions
    totals = n1.sum(axis=2)  # N(s, a)
    first_row, context_row = _rows(model)

    index: dict[tuple[int, int], int] = {(NONE, s): s for s in range(n_states)}
    keys: list[tuple[int, int]] = [(NONE, s) for s in range(n_states)]
    rows: list[tuple[int, int, int, int]] = []  # (h, a, h', weight)
    i = 0
    while i < len(keys):
        c, s = keys[i]
        for a in range(n_actions):
            pair_total = int(totals[s, a])
            if pair_total == 0:
                continue  # untried: the world leaves the robot where it is
            weights = first_row(s, a) if c == NONE else context_row(c, s, a)
            for s2 in np.flatnonzero(weights):
                nxt = _next_context(model.kind, c, s, a, int(s2))
                key = (nxt, int(s2))
                if key not in index:
                    index[key] = len(keys)
                    keys.append(key)
                rows.append((i, a, index[key], int(weights[s2])))
        i += 1
    n_hidden = len(keys)
    counts = np.zeros((n_hidden, n_actions, n_hidden), dtype=np.int64)
    if rows:
        table = np.asarray(rows, dtype=np.int64)
        np.add.at(counts, (table[:, 0], table[:, 1], table[:, 2]), table[:, 3])
    observe = np.asarray([s for _, s in keys], dtype=np.int64)
    context = np.asarray([c for c, _ in keys], dtype=np.int64)
    return counts, observe, context


RowOf = Callable[[int, int], NDArray[np.int64]]


def _rows(model: Fit) -> tuple[RowOf, Callable[[int, int, int], NDArray[np.int64]]]:
    """The integer rows of :func:`latent_counts`: first order's, and a context's."""
    n1 = model.n1
    beta, kappa = model.beta, model.kappa
    pooled = n1.sum(axis=1)  # m(s, s')
    from_s = pooled.sum(axis=1)  # M(s)
    totals = n1.sum(axis=2)  # N(s, a)

    def first_row(s: int, a: int) -> NDArray[np.int64]:
        if not beta:
            return np.asarray(n1[s, a], dtype=np.int64)
        return np.asarray(n1[s, a] * from_s[s] + beta * pooled[s], dtype=np.int64)

    def context_row(c: int, s: int, a: int) -> NDArray[np.int64]:
        base = first_row(s, a)
        if model.n2 is None:
            return base
        seen = model.n2[c, s, a]
        scale = (totals[s, a] + beta) * from_s[s] if beta else totals[s, a]
        weights = np.asarray(seen * scale + kappa * base, dtype=np.int64)
        return base if weights.sum() == 0 else weights  # kappa 0, a context never seen here

    return first_row, context_row


#: The resolution of a landing cell's share in ``fine``'s integer rows (1 / 2**16).
LANDING_SCALE = 1 << 16


def _landing_shares(counts: NDArray[np.int64], fallback: int) -> NDArray[np.int64]:
    """Shares of :data:`LANDING_SCALE` in proportion to ``counts`` (largest remainders, so they
    add up exactly); all to ``fallback`` where there is no count."""
    total = int(counts.sum())
    shares = np.zeros(len(counts), dtype=np.int64)
    if total == 0:
        shares[fallback] = LANDING_SCALE
        return shares
    exact = counts * LANDING_SCALE / total
    shares[:] = np.floor(exact)
    short = LANDING_SCALE - int(shares.sum())
    shares[np.argsort(-(exact - shares), kind="stable")[:short]] += 1
    return shares


def _fine_counts(
    model: Fit,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """:func:`latent_counts` of ``fine``: the hidden state is (cell, state), where the cell is
    where in the state the robot stands (:mod:`metanav.pipeline.transitions.finer`).

    Hidden states 0..S-1 are the states as a reset leaves the robot (at the centre: the row of
    the centre's cell); S + s * CELLS + k is cell k of state s. From (k, s) under a: the next
    state s' with the back-off mixture of ``k`` (as any context), and the cell it lands in with
    the landings seen for (s, a, s') (those of s' from anywhere where (s, a, s') has none, the
    centre's cell where s' has none), each a share of :data:`LANDING_SCALE`: so the next
    state's probability is exact and the landing's to 1 / 65 536.
    """
    n1 = model.n1
    n_states, n_actions = model.n_states, model.n_actions
    assert model.landing is not None
    landing = model.landing
    centre = (
        model.centre_cell if model.centre_cell is not None else np.zeros(n_states, dtype=np.int64)
    )
    anywhere = landing.sum(axis=(0, 1))  # (S', CELLS)
    _, context_row = _rows(model)
    totals = n1.sum(axis=2)
    n_hidden = n_states * (CELLS + 1)
    counts = np.zeros((n_hidden, n_actions, n_hidden), dtype=np.int64)
    for h in range(n_hidden):
        s, cell = (h, int(centre[h])) if h < n_states else divmod(h - n_states, CELLS)
        for a in range(n_actions):
            if totals[s, a] == 0:
                continue  # untried: the world leaves the robot where it is
            weights = context_row(cell, s, a)
            for s2 in np.flatnonzero(weights):
                seen = landing[s, a, s2]
                shares = _landing_shares(seen if seen.sum() else anywhere[s2], int(centre[s2]))
                to = n_states + s2 * CELLS + np.arange(CELLS)
                counts[h, a, to] += weights[s2] * shares
    observe = np.concatenate((np.arange(n_states), np.repeat(np.arange(n_states), CELLS)))
    context = np.concatenate((np.full(n_states, NONE), np.tile(np.arange(CELLS), n_states)))
    return counts, observe.astype(np.int64), context.astype(np.int64)
