"""The model-free expert: hand-computed Q-learning updates (paper, eq. 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metanav.agents.base import Expert, Transition
from metanav.agents.mf import ModelFree
from metanav.agents.params import PRESETS, MFParams


def test_q_learning_update_by_hand() -> None:
    mf = ModelFree(4, 3)
    mf.learn(Transition(0, 2, 1, 0.0))
    # Q(0,2) = 1 + 0.6 (0 + 0.9 * max Q(1,.) - 1) = 1 + 0.6 (0.9 - 1)
    assert mf.q[0, 2] == pytest.approx(0.94)
    mf.learn(Transition(1, 1, 1, 0.0))
    assert mf.q[1, 1] == pytest.approx(0.94)
    mf.learn(Transition(0, 2, 1, 0.0))
    # max Q(1,.) is still 1 (untried actions stay at 1): 0.94 + 0.6 (0.9 - 0.94)
    assert mf.q[0, 2] == pytest.approx(0.94 + 0.6 * (0.9 - 0.94))
    assert mf.q[0, 0] == 1.0
    assert isinstance(mf, Expert)


def test_rewarded_state_zeroed_before_learning_and_reset_not_learned() -> None:
    mf = ModelFree(4, 3)
    mf.learn(Transition(1, 0, 1, 0.0))  # Q(1,0) = 0.94
    mf.learn(Transition(1, 0, 2, 1.0))  # 2 pays: Q(2,.) = 0 first, then the update
    assert mf.q[2].tolist() == [0.0, 0.0, 0.0]
    assert mf.q[1, 0] == pytest.approx(0.94 + 0.6 * (1.0 + 0.9 * 0.0 - 0.94))
    mf.learn(Transition(2, 1, 0, 0.0))  # the reset out of the rewarded state
    assert mf.q[2].tolist() == [0.0, 0.0, 0.0]


def test_paper_memory_old_goal_learned_afresh_after_paying_zero() -> None:
    mf = ModelFree(4, 2)
    mf.learn(Transition(1, 0, 2, 1.0))
    mf.learn(Transition(1, 0, 2, 0.0))  # the reward has moved away: 2 is ordinary again
    mf.learn(Transition(2, 1, 3, 0.0))
    assert mf.q[2, 1] == pytest.approx(0.0 + 0.6 * (0.0 + 0.9 * 1.0 - 0.0))
    assert mf.q[2, 0] == 0.0  # stays as it was until learned


def test_public_code_memory_and_reward_scale() -> None:
    mf = ModelFree(6, 2, PRESETS["public-code"].mf)
    mf.learn(Transition(1, 0, 2, 1.0))
    assert mf.q[1, 0] == pytest.approx(1.0 + 0.6 * (1.9 * 1.0 - 1.0))
    mf.learn(Transition(1, 1, 2, 0.0))  # paid 0: still the rewarded state for the experts
    mf.learn(Transition(2, 1, 3, 0.0))
    assert mf.q[2, 1] == 0.0  # not learned: 2 stays "the rewarded state"
    mf.learn(Transition(4, 0, 5, 1.0))  # a reward paid elsewhere replaces it
    mf.learn(Transition(2, 1, 3, 0.0))
    assert mf.q[2, 1] == pytest.approx(0.6 * 0.9)
    assert mf.q[5].tolist() == [0.0, 0.0]


def test_softmax_decision_and_inference_read() -> None:
    mf = ModelFree(1, 2, MFParams(q_init=1.0))
    mf.q[0] = [1.0, 0.98]
    probs = mf.policy(0)
    assert probs[0] == pytest.approx(1.0 / (1.0 + math.exp(-0.02 / 0.02)))
    inference = mf.infer(0)
    assert inference.ops == 1
    assert inference.values.tolist() == [1.0, 0.98]
    rng = np.random.default_rng(3)
    draws = [mf.decide(0, rng).action for _ in range(4000)]
    assert np.mean(np.asarray(draws) == 0) == pytest.approx(probs[0], abs=0.03)
