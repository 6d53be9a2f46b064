"""The model-based expert: value iteration against closed forms, the window, the reward model."""

from __future__ import annotations

import numpy as np
import pytest

from metanav.agents.base import Transition
from metanav.agents.mb import ModelBased, value_iteration
from metanav.agents.params import PRESETS, MBParams

GAMMA = 0.95


def _chain(p_advance: float) -> tuple[np.ndarray, np.ndarray]:
    """0 -> 1 with p (else stay), 1 -> 2 surely; 2 pays 1 on arrival. One action."""
    t = np.zeros((3, 3))
    t[0, 1], t[0, 0] = p_advance, 1.0 - p_advance
    t[1, 2] = 1.0
    return t, np.array([0.0, 0.0, 1.0])


def test_value_iteration_three_state_chain_closed_form() -> None:
    t, r = _chain(0.5)
    q = np.zeros((3, 1))
    value_iteration(q, t, np.array([0, 1]), gamma=GAMMA, state_reward=r, threshold=1e-13)
    # Q(1) = r(2) + gamma * 0 = 1; Q(0) = 0.5 gamma Q(1) + 0.5 gamma Q(0)
    assert q[1, 0] == pytest.approx(1.0)
    assert q[0, 0] == pytest.approx(0.5 * GAMMA / (1.0 - 0.5 * GAMMA), rel=1e-10)
    assert q[2, 0] == 0.0  # the rewarded state is not backed up


def test_sweep_counts_synchronous_and_in_place_order() -> None:
    t, r = _chain(1.0)
    kwargs = {"gamma": GAMMA, "state_reward": r}
    # synchronous: Q(1) = 1 (sweep 1), Q(0) = 0.95 (sweep 2), no change (sweep 3): 3 x 2 pairs
    q = np.zeros((3, 1))
    assert value_iteration(q, t, np.array([0, 1]), **kwargs) == 6  # type: ignore[arg-type]
    assert q[:, 0].tolist() == pytest.approx([GAMMA, 1.0, 0.0])
    # in place, 1 before 0: sweep 1 already sees Q(1) = 1; sweep 2 changes nothing
    q = np.zeros((3, 1))
    ops = value_iteration(q, t, np.array([1, 0]), in_place=True, **kwargs)  # type: ignore[arg-type]
    assert ops == 4
    assert q[:, 0].tolist() == pytest.approx([GAMMA, 1.0, 0.0])
    # a cap of one sweep stops there
    q = np.zeros((3, 1))
    assert value_iteration(q, t, np.array([0, 1]), max_sweeps=1, **kwargs) == 2  # type: ignore[arg-type]
    assert q[:, 0].tolist() == [0.0, 1.0, 0.0]


def test_untried_actions_keep_their_optimistic_value_in_the_max() -> None:
    mb = ModelBased(3, 2)
    mb.learn(Transition(0, 0, 1, 0.0))
    mb.learn(Transition(1, 0, 1, 0.0))
    mb.infer(0)
    # (1, 1) is untried and still 1: Q(0,0) = gamma * max(Q(1,0), 1) = 0.95
    assert mb.q[1, 1] == 1.0
    assert mb.q[0, 0] == pytest.approx(GAMMA)


def test_window_forgets_an_old_outcome_after_n_new_ones() -> None:
    mb = ModelBased(3, 1, MBParams(window=6))
    mb.learn(Transition(0, 0, 1, 0.0))
    mb.learn(Transition(0, 0, 2, 0.0))
    assert mb.t[0].tolist() == [0.0, 0.5, 0.5]  # not full: counts over min(visits, N)
    for _ in range(4):
        mb.learn(Transition(0, 0, 2, 0.0))
    assert mb.t[0, 1] == pytest.approx(1 / 6)
    mb.learn(Transition(0, 0, 2, 0.0))  # the 6th outcome after the 1 pushes it out
    assert mb.t[0].tolist() == [0.0, 0.0, 1.0]


def test_binary_history_window_of_the_public_code() -> None:
    mb = ModelBased(3, 1, PRESETS["public-code"].mb)
    mb.learn(Transition(0, 0, 1, 0.0))
    mb.learn(Transition(0, 0, 2, 0.0))  # first sight of 2: a single one, 1 not shifted
    assert mb.t[0].tolist() == [0.0, 0.5, 0.5]
    mb.learn(Transition(0, 0, 2, 0.0))  # histories 1: 0b10, 2: 0b11
    assert mb.t[0].tolist() == pytest.approx([0.0, 1 / 3, 2 / 3])
    for _ in range(8):
        mb.learn(Transition(0, 0, 2, 0.0))
    assert mb.t[0, 1] == pytest.approx(1 / 11)  # 1's one is 9 executions old: still in
    mb.learn(Transition(0, 0, 2, 0.0))
    assert mb.t[0].tolist() == [0.0, 0.0, 1.0]


def test_reward_model_after_the_goal_moves_paper() -> None:
    mb = ModelBased(5, 1)
    mb.learn(Transition(0, 0, 2, 0.0))
    mb.learn(Transition(0, 0, 3, 0.0))  # T(0,0) = 1/2 to 2, 1/2 to 3
    mb.learn(Transition(1, 0, 2, 1.0))  # 2 pays: it is the rewarded state
    assert mb.expected_reward()[[0, 1]].tolist() == [0.5, 1.0]
    mb.learn(Transition(1, 0, 2, 0.0))  # the reward moved away: 2 pays 0 now
    mb.learn(Transition(4, 0, 3, 1.0))  # ... and 3 pays
    reward = mb.expected_reward()
    assert reward[0] == pytest.approx(0.5)  # half to 3, which pays 1
    assert reward[1] == 0.0
    assert reward[4] == 1.0
    assert 2 not in mb.goals and 3 in mb.goals


def test_reward_model_after_the_goal_moves_public_code() -> None:
    mb = ModelBased(6, 1, PRESETS["public-code"].mb)
    mb.learn(Transition(1, 0, 3, 0.0))  # led into 3 before 3 paid: no credit
    mb.learn(Transition(0, 0, 2, 1.0))
    mb.learn(Transition(0, 0, 4, 0.0))  # T(0,0): 1/2 to the goal 2
    assert mb.expected_reward()[0] == pytest.approx(0.5 * 1.9)
    mb.learn(Transition(5, 0, 3, 1.0))  # 3 pays: the one rewarded state is now 3
    mb.learn(Transition(0, 0, 3, 1.0))  # (0,0) now paid into 3 too: the later goal's value
    reward = mb.expected_reward()
    assert reward[1] == 0.0
    assert reward[5] == pytest.approx(1.9)
    assert reward[0] == pytest.approx(1.9 * mb.t[0, 3])
    assert mb.goals.rewarded.tolist() == [False, False, False, True, False, False]


def test_rewarded_state_outgoing_model_erased_and_not_backed_up() -> None:
    mb = ModelBased(3, 2)
    mb.learn(Transition(2, 0, 0, 0.0))  # 2 is ordinary: its transition is modelled
    assert 2 * 2 in mb.sweep_pairs().tolist()
    mb.learn(Transition(0, 1, 2, 1.0))  # 2 pays: erased, Q(2,.) = 0
    assert mb.t[4].sum() == 0.0
    assert mb.sweep_pairs().tolist() == [1]  # only (0, 1)
    mb.learn(Transition(2, 1, 0, 0.0))  # the reset: not modelled
    mb.infer(0)
    assert mb.q[2].tolist() == [0.0, 0.0]
    assert mb.q[0, 1] == pytest.approx(1.0)  # r(2) + gamma * 0
    assert mb.infer(0).ops == 1  # warm start: one pair, one sweep that changes nothing


def test_sweep_order_states_first_left_actions_first_tried() -> None:
    mb = ModelBased(4, 3)
    for s, a in [(2, 1), (0, 2), (2, 0), (0, 0), (1, 1)]:
        mb.learn(Transition(s, a, 3, 0.0))
    assert mb.sweep_pairs().tolist() == [2 * 3 + 1, 2 * 3 + 0, 0 * 3 + 2, 0 * 3 + 0, 1 * 3 + 1]


@pytest.mark.parametrize("n_states", [3, 400])  # the dense start and the lazy one (few pairs)
def test_one_sweep_is_the_bellman_backup_computed_apart(n_states: int) -> None:
    # one synchronous sweep over 3 pairs, against numpy's Q'(p) = R(p) + sum T(p, s') w(s'),
    # w = r + gamma max_a Q: the same doubles whichever way the sweeps computed w
    from metanav.agents.mb import _sweeps

    rng = np.random.default_rng(4)
    n_actions, gamma = 2, 0.9
    q = rng.random((n_states, n_actions))
    succ = rng.integers(0, n_states, (n_states * n_actions, 2)).astype(np.int64)
    prob = np.tile([0.25, 0.75], (n_states * n_actions, 1))
    used = np.full(n_states * n_actions, 2, dtype=np.int64)
    state_reward, pair_reward = rng.random(n_states), np.zeros(n_states * n_actions)
    pairs = np.array([1, 2, 5], dtype=np.int64)
    w = state_reward + gamma * q.max(axis=1)
    expected = q.copy()
    for p in pairs:
        expected[p // n_actions, p % n_actions] = 0.0 + 0.25 * w[succ[p, 0]] + 0.75 * w[succ[p, 1]]
    scratch = np.empty(n_states), np.zeros(n_states + 1, np.int64)
    ops = _sweeps(q, succ, prob, used, state_reward, pair_reward, pairs, pairs // n_actions,
                  gamma, 0.0, 1, False, *scratch)  # fmt: skip
    assert ops == 3
    assert np.array_equal(q, expected)
