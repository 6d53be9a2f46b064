"""The criteria from the literature (metanav.agents.arbiters): their values on small cases, by
hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metanav.agents.arbiters import (
    EntropyGate,
    Reliability,
    ValueOfInformation,
    Watched,
    information_value,
)
from metanav.agents.base import Criterion, Transition, softmax
from metanav.agents.mb import ModelBased
from metanav.agents.metacontroller import MetaController
from metanav.agents.mf import ModelFree
from metanav.agents.params import PRESETS, GateParams, ReliabilityParams, VOIParams, preset
from metanav.agents.registry import AGENTS, build_agent


class _Errors:
    """An observer that keeps what it is given."""

    def __init__(self) -> None:
        self.seen: list[tuple[float | None, float | None]] = []

    def observe(self, transition: Transition, rpe: float | None, spe: float | None) -> None:
        self.seen.append((rpe, spe))


def test_watched_mf_reports_mf_rpe_and_mb_spe_before_they_learn() -> None:
    mf, mb = ModelFree(2, 2), ModelBased(2, 2)
    errors = _Errors()
    watched = Watched(mf, mb, errors)
    step = Transition(0, 1, 1, 0.0)
    watched.learn(step)  # RPE 0 + 0.9 * 1 - 1 = -0.1; MB had never seen (0, 1): SPE 1
    mb.learn(step)
    watched.learn(step)  # Q(0, 1) = 0.94: RPE 0.9 - 0.94 = -0.04; T(0, 1, 1) = 1: SPE 0
    mb.learn(step)
    assert errors.seen[0] == pytest.approx((-0.1, 1.0))
    assert errors.seen[1] == pytest.approx((-0.04, 0.0))
    assert mf.q[0, 1] == pytest.approx(0.94 + 0.6 * -0.04)  # MF itself learned as usual
    # a paid arrival makes 1 rewarded; acting from it is the reset, learned by neither
    paid = Transition(0, 0, 1, 1.0)
    watched.learn(paid)
    mb.learn(paid)
    watched.learn(Transition(1, 0, 0, 0.0))
    assert errors.seen[-1] == (None, None)


def test_reliability_moves_p_mb_by_the_transition_rates() -> None:
    criterion = Reliability(ReliabilityParams(), tau=0.02)
    assert isinstance(criterion, Criterion)
    assert criterion.p_mb == 0.5
    step = Transition(0, 1, 1, 0.0)
    criterion.observe(step, -0.1, 1.0)
    # |RPE| filter 0.2 * 0.1 = 0.02, SPE filter 0.2: chi_MF 0.98, chi_MB 0.8
    assert (criterion.chi_mf, criterion.chi_mb) == pytest.approx((0.98, 0.8))
    alpha, beta = 1 / (1 + math.exp(4.9)), 1 / (1 + math.exp(4.0))
    assert (alpha, beta) == pytest.approx((0.0073915, 0.0179862), abs=1e-7)
    assert criterion.p_mb == pytest.approx(0.5 + 0.5 * alpha - 0.5 * beta)
    assert criterion.p_mb == pytest.approx(0.4947027, abs=1e-7)
    criterion.observe(step, -0.04, 0.0)
    # filters 0.02 + 0.2 * 0.02 = 0.024 and 0.2 - 0.2 * 0.2 = 0.16
    assert (criterion.chi_mf, criterion.chi_mb) == pytest.approx((0.976, 0.84))
    assert criterion.p_mb == pytest.approx(0.4912037, abs=1e-7)
    # no RPE (the reset): the MF filter stands still
    criterion.observe(step, None, 0.0)
    assert criterion.chi_mf == pytest.approx(0.976)
    # the MC's softmax at its own tau draws MB with probability P exactly
    values = criterion.values(np.zeros(2), np.zeros(2))
    assert softmax(values, 0.02).tolist() == pytest.approx([1 - criterion.p_mb, criterion.p_mb])


def test_reliability_saturates_at_certainty() -> None:
    params = ReliabilityParams(mf_to_mb_a=2.0, mf_to_mb_b=0.0, mb_to_mf_a=0.0, p_mb_start=0.0)
    criterion = Reliability(params, tau=0.02)
    criterion.observe(Transition(0, 0, 0, 0.0), 0.0, 0.0)  # alpha = 2 / 2 = 1: P(MB) = 1
    assert criterion.p_mb == 1.0
    assert criterion.values(np.zeros(2), np.zeros(2)).tolist() == [-math.inf, 0.0]


def test_value_of_perfect_information_of_gaussian_estimates() -> None:
    # best 1, second 0.5, all sd 0.5: gaps 0.5, 0.5, 1 -> z = 1, 1, 2;
    # VPI = sd (phi(z) - z (1 - Phi(z))): 0.5 (0.2419707 - 0.1586553), 0.5 (0.0539910 - 0.0455003)
    vpi = information_value(np.array([1.0, 0.5, 0.0]), np.full(3, 0.5))
    assert vpi.tolist() == pytest.approx([0.0416577, 0.0416577, 0.0042454], abs=1e-7)
    # a certain estimate is worth nothing; equal means: sd phi(0) = 0.5 / sqrt(2 pi)
    assert information_value(np.array([1.0, 0.0]), np.zeros(2)).tolist() == [0.0, 0.0]
    tie = information_value(np.array([1.0, 1.0]), np.full(2, 0.5))
    assert tie.tolist() == pytest.approx([0.5 / math.sqrt(2 * math.pi)] * 2)


def test_value_of_information_against_the_cost_of_deliberation() -> None:
    mf = ModelFree(2, 3)
    mf.q[0] = [1.0, 0.5, 0.0]
    criterion = ValueOfInformation(mf, 2, VOIParams(prior_sd=0.5, price=2.0))
    criterion.locate(0)
    assert criterion.gain() == pytest.approx(0.0416577, abs=1e-7)
    # no reward yet: deliberation costs nothing, MB's value is the gain
    assert criterion.values(np.zeros(2), np.array([1.0, 40.0])).tolist() == pytest.approx(
        [0.0, 0.0416577], abs=1e-7
    )
    criterion.observe(Transition(0, 1, 1, 1.0), -0.1, 0.5)
    # variance 0.25 + 0.2 (0.01 - 0.25) = 0.202; R-bar 0.05 * 1
    assert criterion.variance[0, 1] == pytest.approx(0.202)
    assert criterion.reward_rate == pytest.approx(0.05)
    # cost = 2 * 0.05 * (40 / 40): MB's filtered time is the larger, scaled to 1
    assert criterion.cost(np.array([1.0, 40.0])) == pytest.approx(0.1)
    assert criterion.cost(np.array([0.0, 0.0])) == 0.0
    sd = np.sqrt([0.25, 0.202, 0.25])
    z = 0.5 / sd[1]
    vpi_1 = sd[1] * (math.exp(-z * z / 2) / math.sqrt(2 * math.pi) - z * math.erfc(z / 2**0.5) / 2)
    assert criterion.gain() == pytest.approx(max(0.0416577, vpi_1), abs=1e-7)
    values = criterion.values(np.zeros(2), np.array([1.0, 40.0]))
    assert values[1] == pytest.approx(criterion.gain() - 0.1)
    assert int(values.argmax()) == 0  # here planning is not worth its cost


def test_entropy_gate_with_hysteresis() -> None:
    mf = ModelFree(1, 8)
    gate = EntropyGate(mf, 1, GateParams(on_bits=1.2, off_bits=0.5))
    mc = MetaController(2, 1, 8, gate)
    rng = np.random.default_rng(0)

    def winner(q: list[float]) -> int:
        mf.q[0] = q
        return mc.arbitrate(0, rng).winner

    uniform, two_way, one_way = [1.0] * 8, [1.0, 1.0] + [0.0] * 6, [1.0] + [0.0] * 7
    # H = 3 bits > 1.2: MB; 1 bit, not under 0.5: still MB; ~0 bits: MF; 1 bit, not above 1.2: MF
    assert [winner(q) for q in (uniform, two_way, one_way, two_way, uniform)] == [1, 1, 0, 0, 1]
    assert gate.values(np.zeros(2), np.zeros(2)).tolist() == [-math.inf, 0.0]


def test_gate_thresholds_are_checked() -> None:
    with pytest.raises(ValueError, match=r"off_bits=2\.0 must lie between 0 and on_bits=1\.0"):
        GateParams(on_bits=1.0, off_bits=2.0)


def test_new_agents_are_registered_after_the_old_and_read_their_preset_records() -> None:
    assert AGENTS[-3:] == ("MC-Rel", "MC-VOI", "MC-Gate")
    assert AGENTS.index("MC-Rel") == 7  # seeds use the index: the old agents keep theirs
    for name in PRESETS:
        setup = build_agent("MC-Gate", 4, 8, preset(name))
        assert [e.name for e in setup.experts] == ["MF", "MB"]
    rules = preset("paper", gate=GateParams(on_bits=2.0, off_bits=1.5))
    gate = build_agent("MC-Gate", 4, 8, rules).criterion
    assert isinstance(gate, EntropyGate) and gate.params.on_bits == 2.0
    rel = build_agent(
        "MC-Rel", 4, 8, preset("paper", reliability=ReliabilityParams(p_mb_start=0.9))
    )
    assert isinstance(rel, type(rel)) and rel.criterion.p_mb == 0.9  # type: ignore[attr-defined]
    voi = build_agent("MC-VOI", 4, 8, preset("paper", voi=VOIParams(prior_sd=0.1)))
    assert voi.criterion.variance[0, 0] == pytest.approx(0.01)  # type: ignore[attr-defined]
