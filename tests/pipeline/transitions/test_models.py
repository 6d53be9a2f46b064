"""Transition models beyond first order: contexts, hand-computed probabilities, the simulator's
hidden table, and model selection on worlds of known order."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from metanav.pipeline.errors import ModelOptionError
from metanav.pipeline.transitions.models import (
    FLOOR,
    NONE,
    Chains,
    chains_from_steps,
    chains_from_trials,
    contexts,
    fit,
    latent_counts,
    log_likelihood,
)
from metanav.pipeline.transitions.scoring import score_models


def _chain(states: list[int], actions: list[int], fresh: list[int] | None = None) -> Chains:
    """A chain whose step i goes from states[i] to states[i + 1] with actions[i]."""
    s = np.asarray(states[:-1], dtype=np.int64)
    n = len(s)
    flags = np.zeros(n, dtype=np.bool_)
    flags[0] = True
    for i in fresh or []:
        flags[i] = True
    return Chains(s, np.asarray(actions, dtype=np.int64), np.asarray(states[1:], dtype=np.int64),
                  flags, np.zeros(n, dtype=np.int64))  # fmt: skip


def test_contexts_read_the_history() -> None:
    # 0 -> 1 -> 1 (a bump) -> 2 -> 1, then a fresh start at step 4
    chain = _chain([0, 1, 1, 2, 1, 0], [3, 5, 5, 6, 7], fresh=[4])
    assert contexts(chain, "first").tolist() == [NONE] * 5
    assert contexts(chain, "prev-state").tolist() == [NONE, 0, 1, 1, NONE]
    assert contexts(chain, "prev-action").tolist() == [NONE, 3, 5, 5, NONE]
    # entered 1 from 0; the bump keeps it; entered 2 from 1
    assert contexts(chain, "entry").tolist() == [NONE, 0, 0, 1, NONE]


def test_trials_leave_out_the_reset_and_start_afresh_after_it() -> None:
    trials = pd.DataFrame(
        {
            "run": [0, 0, 0, 0, 1, 1],
            "step": [0, 1, 2, 3, 0, 1],
            "state": [0, 1, 2, 0, 0, 1],
            "action": [1, 1, 4, 1, 1, 1],
            "next_state": [1, 2, 0, 1, 1, 2],
            "reward": [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        }
    )
    chains = chains_from_trials(trials)
    assert chains.state.tolist() == [0, 1, 0, 0, 1]  # the reset 2 -> 0 is gone
    assert chains.fresh.tolist() == [True, False, True, True, False]
    assert chains.block.tolist() == [0, 0, 0, 1, 1]


def test_exploration_blocks_are_contiguous_stretches() -> None:
    steps = pd.DataFrame(
        {
            "t_start": np.arange(10)[::-1],  # given out of order: sorted by time
            "state": [0] * 10,
            "action": [0] * 10,
            "next_state": [0] * 10,
            "bag": ["a"] * 10,
        }
    )
    assert chains_from_steps(steps, 5).block.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    with pytest.raises(ModelOptionError, match=r"blocks=1 cannot cut 10 steps"):
        chains_from_steps(steps, 1)


def _two_way_chain() -> Chains:
    # from state 1 under action 0: to 2 when it came from 0 (3 times), to 0 when from 2 (once)
    return _chain([0, 1, 2, 1, 2, 1, 0, 1, 2], [0, 0, 0, 0, 0, 0, 0, 0])


def test_back_off_probability_computed_by_hand() -> None:
    chain = _two_way_chain()
    model = fit(chain, "prev-state", 3, 1, kappa=2)
    # n(1, 0, .) = [1, 0, 3]: P1(2|1,0) = 3/4, P1(0|1,0) = 1/4
    # context 0 at state 1: n(0,1,0,.) = [0, 0, 2] -> P(2) = (2 + 2 * 3/4) / (2 + 2) = 7/8
    # context 2 at state 1: n(2,1,0,.) = [1, 0, 1] -> P(0) = (1 + 2 * 1/4) / (2 + 2) = 3/8
    probe = _chain([0, 1, 2], [0, 0])
    ll, unseen = log_likelihood(model, probe)
    p_first = 2 / 2  # n(0, 0, .) = [0, 2, 0]: from 0 always to 1, no context at a fresh start
    assert ll[0] == pytest.approx(math.log((1 - FLOOR) * p_first + FLOOR / 3))
    assert ll[1] == pytest.approx(math.log((1 - FLOOR) * 7 / 8 + FLOOR / 3))
    probe = _chain([2, 1, 0], [0, 0])
    ll, _ = log_likelihood(model, probe)
    assert ll[1] == pytest.approx(math.log((1 - FLOOR) * 3 / 8 + FLOOR / 3))
    assert not unseen.any()


def test_smoothing_towards_the_state_row_computed_by_hand() -> None:
    chain = _two_way_chain()
    model = fit(chain, "smoothed", 3, 1, beta=2)
    # one action: m(1, .) = n(1, 0, .) = [1, 0, 3]; (1 + 2 * 1/4) / (4 + 2) = 1/4
    ll, _ = log_likelihood(model, _chain([2, 1, 0], [0, 0]))
    assert ll[1] == pytest.approx(math.log((1 - FLOOR) * 0.25 + FLOOR / 3))


def test_an_unseen_outcome_costs_the_floor() -> None:
    model = fit(_two_way_chain(), "first", 3, 1)
    ll, unseen = log_likelihood(model, _chain([0, 2], [0]))  # 0 -> 2 never seen
    assert unseen.tolist() == [True]
    assert ll[0] == pytest.approx(math.log(FLOOR / 3))


def test_the_hidden_table_of_first_order_is_the_table() -> None:
    chain = _two_way_chain()
    model = fit(chain, "first", 3, 1)
    counts, observe, context = latent_counts(model)
    np.testing.assert_array_equal(counts, model.n1)
    assert observe.tolist() == [0, 1, 2] and context.tolist() == [NONE] * 3


def test_the_hidden_table_gives_the_model_probabilities() -> None:
    chain = _two_way_chain()
    model = fit(chain, "prev-state", 3, 1, kappa=2, beta=1)
    counts, observe, context = latent_counts(model)
    assert observe[:3].tolist() == [0, 1, 2] and (context[:3] == NONE).all()
    for h in range(len(observe)):
        c, s = int(context[h]), int(observe[h])
        row = counts[h, 0]
        if row.sum() == 0:
            continue
        for s2 in range(3):
            p_hidden = row[observe == s2].sum() / row.sum()
            if c == NONE:
                probe = _chain([s, s2], [0])
            else:  # a chain whose second step has context c at state s
                probe = Chains(np.array([c, s]), np.array([0, 0]), np.array([s, s2]),
                               np.array([True, False]), np.zeros(2, dtype=np.int64))  # fmt: skip
            ll, _ = log_likelihood(model, probe)
            p_model = (math.exp(ll[-1]) - FLOOR / 3) / (1 - FLOOR)
            assert p_hidden == pytest.approx(p_model, abs=1e-12), (h, s2)


def _markov_chain(order: int, n: int, seed: int) -> Chains:
    """A chain of 6 states and 2 actions whose next state depends on the state (order 1) or
    also on the previous state (order 2), with random actions."""
    rng = np.random.default_rng(seed)
    n_states, n_actions = 6, 2
    first = rng.dirichlet(np.full(n_states, 0.5), size=(n_states, n_actions))
    second = rng.dirichlet(np.full(n_states, 0.3), size=(n_states, n_states, n_actions))
    states = [0, 1]
    actions = []
    for _ in range(n):
        a = int(rng.integers(n_actions))
        p = first[states[-1], a] if order == 1 else second[states[-2], states[-1], a]
        states.append(int(rng.choice(n_states, p=p)))
        actions.append(a)
    s = np.asarray(states[1:-1], dtype=np.int64)
    fresh = np.zeros(n, dtype=np.bool_)
    fresh[0] = True
    block = (np.arange(n) * 20) // n
    return Chains(s, np.asarray(actions, dtype=np.int64), np.asarray(states[2:], dtype=np.int64),
                  fresh, block.astype(np.int64))  # fmt: skip


def test_selection_keeps_first_order_on_a_first_order_world() -> None:
    scores = score_models(None, _markov_chain(1, 6000, seed=1), 6, 2, folds=5)
    assert scores.by_kind(scores.chosen).hidden_states == 6  # a first-order model
    for kind in ("prev-state", "entry"):
        _gain, low, _high = scores.gains[kind]
        assert low <= 0.01  # no richer model is clearly better


def test_selection_finds_the_second_order_world() -> None:
    scores = score_models(None, _markov_chain(2, 6000, seed=2), 6, 2, folds=5)
    assert scores.chosen == "prev-state"
    _gain, low, _ = scores.gains["prev-state"]
    assert low > 0.1


def test_held_out_scoring_fits_on_the_training_chain() -> None:
    chain = _markov_chain(2, 6000, seed=3)
    later = np.arange(len(chain)) >= 4000
    train, test = chain.take(~later), chain.take(later)
    test = Chains(test.state, test.action, test.next_state, test.fresh, test.block - 13)
    scores = score_models(train, test, 6, 2)
    assert "held-out recordings" in scores.evaluation
    assert scores.by_kind("prev-state").nats_per_step > scores.by_kind("first").nats_per_step


def test_too_many_folds_are_refused() -> None:
    with pytest.raises(ModelOptionError, match=r"folds=30 must lie in 2\.\.20"):
        score_models(None, _markov_chain(1, 400, seed=4), 6, 2, folds=30)


def _fine_chain() -> Chains:
    """A corridor 0 - 1 - 2 walked back and forth under one action; each step's cell says where
    in its state it started: entering 1 from 0 the robot stands in cell 0, from 2 in cell 2."""
    states = [0, 1, 2, 1, 0, 1, 2, 1, 0, 1, 2]
    s = np.asarray(states[:-1])
    cell = np.asarray([1, 0, 1, 2, 1, 0, 1, 2, 1, 0])
    fresh = np.zeros(len(s), dtype=np.bool_)
    fresh[0] = True
    return Chains(s, np.zeros(len(s), dtype=np.int64), np.asarray(states[1:]), fresh,
                  np.zeros(len(s), dtype=np.int64), cell)  # fmt: skip


def test_the_fine_model_conditions_on_the_cell_and_its_table_agrees() -> None:
    from dataclasses import replace

    from metanav.pipeline.transitions.models import CELLS, LANDING_SCALE

    chain = _fine_chain()
    model = replace(fit(chain, "fine", 3, 1, kappa=1), centre_cell=np.array([1, 1, 1]))
    # from 1: n(1, 0, .) = [2, 0, 3]; from its cell 0 (came from 0): to 2 three times, never
    # to 0: (3 + 1 * 3/5) / (3 + 1) = 9/10
    probe = Chains(np.array([1]), np.array([0]), np.array([2]), np.array([True]),
                   np.zeros(1, dtype=np.int64), np.array([0]))  # fmt: skip
    ll, _ = log_likelihood(model, probe)
    assert ll[0] == pytest.approx(math.log((1 - FLOOR) * 9 / 10 + FLOOR / 3))
    counts, observe, _ = latent_counts(model)
    assert len(observe) == 3 * (CELLS + 1) and observe[:3].tolist() == [0, 1, 2]
    hidden = 3 + 1 * CELLS + 0  # state 1, cell 0
    row = counts[hidden, 0]
    assert row[observe == 2].sum() / row.sum() == pytest.approx(9 / 10, abs=1e-12)
    # it lands in 2's cell 1 (every landing seen there), with all of the share
    to_two = row[3 + 2 * CELLS : 3 + 3 * CELLS]
    assert to_two.tolist() == [0, to_two.sum(), 0] and to_two.sum() % LANDING_SCALE == 0
    # a reset's hidden state 1 has the row of 1's centre cell (1): never entered, first order
    np.testing.assert_array_equal(counts[1, 0], counts[3 + 1 * CELLS + 1, 0])


def test_fine_is_scored_only_where_the_cells_are_known() -> None:
    chain = _markov_chain(1, 2000, seed=5)
    scores = score_models(None, chain, 6, 2, folds=4)
    assert "fine" not in [c.kind for c in scores.candidates]
    cells = np.random.default_rng(0).integers(0, 3, len(chain))
    with_cells = Chains(
        chain.state, chain.action, chain.next_state, chain.fresh, chain.block, cells
    )
    scores = score_models(None, with_cells, 6, 2, folds=4)
    assert "fine" in [c.kind for c in scores.candidates]
    assert scores.chosen != "fine"  # kept only by name


def test_a_fold_with_too_few_steps_is_refused() -> None:
    with pytest.raises(ModelOptionError, match=r"fold 0 holds 12 steps, fewer than 20"):
        score_models(None, _markov_chain(1, 60, seed=6), 6, 2, folds=5)
