"""Entropy, kappa, the criteria's expert values and the meta-controller's choice, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metanav.agents.base import Criterion
from metanav.agents.criteria import (
    EntropyAndCost,
    EntropyOnly,
    Random,
    SingleExpert,
    entropy_bits,
    kappa,
)
from metanav.agents.metacontroller import MetaController
from metanav.agents.params import PRESETS, MCParams


def test_entropy_in_bits_of_known_distributions() -> None:
    assert entropy_bits(np.full(8, 1 / 8)) == pytest.approx(3.0)
    assert entropy_bits(np.array([0.5, 0.5, 0, 0])) == pytest.approx(1.0)
    assert entropy_bits(np.array([1.0, 0, 0, 0])) == 0.0
    assert entropy_bits(np.array([0.25, 0.25, 0.5])) == pytest.approx(1.5)
    # the public code's floor: seven zeros raised to 1e-7
    floored = entropy_bits(np.eye(8)[0], floor=1e-7)
    assert floored == pytest.approx(-7 * 1e-7 * math.log2(1e-7))
    rows = entropy_bits(np.array([[0.5, 0.5], [1.0, 0.0]]))
    assert rows.tolist() == [1.0, 0.0]


def test_kappa() -> None:
    assert kappa(0.0) == 1.0
    assert kappa(1.0) == pytest.approx(9.118819655545162e-4)
    assert kappa(0.5, eta=2.0) == pytest.approx(math.exp(-1.0))


def test_expert_values_mf_uncertain_mb_chosen() -> None:
    criterion = EntropyAndCost(0, 8)
    assert isinstance(criterion, Criterion)
    entropy, time = np.array([1.5, 0.3]), np.array([1e-5, 1e-2])
    values = criterion.values(entropy, time)
    k = math.exp(-7 * 1.5)
    assert values.tolist() == pytest.approx([-(0.5 + k * 1e-3), -(0.1 + k * 1.0)])
    mc = MetaController(2, 1, 8, criterion)
    mc.probs[0] = np.array([[1, 1, 1, 1, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0, 0, 0]]) / [[4], [1]]
    mc.time[0] = time
    choice = mc.arbitrate(0, np.random.default_rng(0))
    assert choice.entropy.tolist() == [2.0, 0.0]
    assert choice.winner == 1
    kk = math.exp(-14.0)
    q_mf, q_mb = -(2 / 3 + kk * 1e-3), -(0.0 + kk)
    assert choice.probabilities[1] == pytest.approx(1 / (1 + math.exp((q_mf - q_mb) / 0.02)))


def test_expert_values_mf_learned_mf_chosen_and_why_scaling_matters() -> None:
    entropy, time = np.array([0.1, 0.05]), np.array([1e-5, 1e-2])
    k = math.exp(-0.7)
    scaled = EntropyAndCost(0, 8).values(entropy, time)
    assert scaled.tolist() == pytest.approx([-(0.1 / 3 + k * 1e-3), -(0.05 / 3 + k)])
    assert int(scaled.argmax()) == 0  # the time term makes the cheap MF win
    raw = EntropyAndCost(0, 8, scaled=False).values(entropy, time)
    assert raw.tolist() == pytest.approx([-(0.1 + k * 1e-5), -(0.05 + k * 1e-2)])
    assert int(raw.argmax()) == 1  # seconds against bits: time hardly counts


def test_other_criteria() -> None:
    entropy, time = np.array([2.0, 1.0]), np.array([1.0, 5.0])
    assert EntropyOnly(8).values(entropy, time).tolist() == pytest.approx([-2 / 3, -1 / 3])
    assert Random().values(entropy, time).tolist() == [0.0, 0.0]
    assert SingleExpert(1, "MB").values(entropy, time).tolist() == [-math.inf, 0.0]


def test_filters_and_single_expert_choice() -> None:
    mc = MetaController(2, 3, 8, SingleExpert(0, "MF"))
    mc.filter_probabilities(2, 0, np.eye(8)[0])
    assert mc.probs[2, 0].tolist() == pytest.approx([0.65] + [0.05] * 7)
    assert mc.probs[2, 1].tolist() == [1 / 8] * 8  # only the given expert's copy moves
    mc.filter_time(2, 1, 10.0)
    mc.filter_time(2, 1, 10.0)
    assert mc.time[2].tolist() == pytest.approx([0.0, 6.0 + 0.4 * 6.0])
    choice = mc.arbitrate(2, np.random.default_rng(0))
    assert (choice.winner, choice.run, choice.probabilities.tolist()) == (0, (0,), [1.0, 0.0])


def test_argmax_ties_at_random_and_first_visit_runs_both() -> None:
    mc = MetaController(2, 2, 8, EntropyAndCost(0, 8), PRESETS["public-code"].mc)
    rng = np.random.default_rng(7)
    first = mc.arbitrate(0, rng)
    assert first.probabilities.tolist() == [0.5, 0.5]  # uniform copies, zero times: a tie
    assert sorted(first.run) == [0, 1] and first.run[0] == first.winner
    again = mc.arbitrate(0, rng)
    assert again.run == (again.winner,)
    winners = [mc.arbitrate(0, rng).winner for _ in range(2000)]
    assert np.mean(winners) == pytest.approx(0.5, abs=0.04)


def test_softmax_selection_tau() -> None:
    mc = MetaController(2, 1, 8, EntropyOnly(8, scaled=False), MCParams(tau=0.5))
    mc.probs[0, 1] = np.eye(8)[3]
    choice = mc.arbitrate(0, np.random.default_rng(1))
    # values -3 and 0 bits, tau 0.5
    assert choice.probabilities[1] == pytest.approx(1 / (1 + math.exp(-6.0)))
