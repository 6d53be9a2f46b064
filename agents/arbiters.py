"""Arbitration criteria from the literature, beside the paper's MC-EC / MC-E / MC-Rnd.

Each is a :class:`metanav.agents.base.Criterion` over the same two experts (MF expert 0, MB expert
1) and the same meta-controller; the MC's selection rule (softmax or argmax, ``MCParams``) turns
their expert values into the winner. Their parameters live in the preset records
(:class:`metanav.agents.params.ReliabilityParams`, :class:`~metanav.agents.params.VOIParams`,
:class:`~metanav.agents.params.GateParams`). Two hooks, both outside the paper's interface:

- ``locate(state)``: the MC tells a criterion the current state before asking for its values
  (:meth:`metanav.agents.metacontroller.MetaController.arbitrate`), for per-state data of its own;
- :class:`Watched`: MF wrapped so that every executed transition also gives the criterion MF's
  reward prediction error and MB's state prediction error, computed from the experts' own tables
  just before they learn it. The run loop is unchanged: it sees an expert called "MF".

**MC-Rel** (:class:`Reliability`): Lee, Shimojo & O'Doherty (2014), "Neural computations
underlying arbitration between model-based and model-free learning", Neuron 81:687. MF's
reliability from its reward prediction errors (RPE), MB's from its state prediction errors
(SPE = 1 - T(s, a, s') before the update), and P(MB) following a two-state transition-rate
model, ``P <- P + alpha(chi_MF) (1 - P) - beta(chi_MB) P`` with
``alpha = A_a / (1 + exp(B_a chi_MF))`` and ``beta = A_b / (1 + exp(B_b chi_MB))``. Deviations:
both reliabilities are exponential filters (MF: Pearce-Hall-like ``1 - |RPE|`` filtered, over
``rpe_max``; MB: ``1 - SPE`` filtered) rather than Lee et al.'s Dirichlet-Bayes estimate of
MB's reliability; P(MB) selects an expert (as the MC does: the loser's inference is not run)
rather than weighting the two experts' values; one P(MB) for the whole run (as in Lee et al.),
not one per state; defaults are not their fitted values (see the record). The expert values
are ``tau log(1 - P), tau log P``, so that the MC's softmax (temperature tau) draws MB with
probability exactly P; under argmax MB wins when P > 1/2.

**MC-VOI** (:class:`ValueOfInformation`): Keramati, Dezfouli & Piray (2011), "Speed/accuracy
trade-off between the habitual and the goal-directed processes", PLoS Comput Biol 7:e1002055.
Deliberate (run MB) in a state where the value of perfect information about MF's action values
exceeds the cost of deliberation, the average reward rate R-bar times the deliberation time.
With MF's estimates Q(s, a) ~ N(mu, sd^2) and the best action a1 (mu1; second best mu2), the
gain of knowing Q(s, a) exactly is ``E[(mu2 - Q)^+]`` for a1 and ``E[(Q - mu1)^+]`` for the
others, i.e. ``sd (phi(z) - z (1 - Phi(z)))`` with ``z = gap / sd``. Deviations: MF's
uncertainty is a per-pair filter of squared RPEs (from ``prior_sd``) instead of Keramati et
al.'s Kalman TD; the state's gain is the largest action's VPI, and the choice is all-or-nothing
per state (the MC runs one expert) rather than per action; the deliberation time is the MC's
filtered MB time scaled by the larger expert time in the state (MC-EC's scaling), times a
``price``; R-bar is a filter of the rewards of the learned transitions. Expert values:
``0`` for MF, ``VPI - cost`` for MB.

**MC-Gate** (:class:`EntropyGate`): the cheap gate a researcher tries first (SPEC, "What the
replication found"): MB in a state while the entropy of MF's *current* policy there is high,
with hysteresis — MB takes the state over above ``on_bits`` and hands it back under
``off_bits``. The current policy, not the MC's filtered copy: under the paper preset the filter
of an expert is refreshed only when it is selected, so a gate on it would never hand a state
back. Expert values: 0 for the gated expert, -inf for the other (so on a public-code first
visit only the gated expert runs).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from metanav.agents.criteria import entropy_bits

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from metanav.agents.base import Decision, Inference, Transition
    from metanav.agents.mb import ModelBased
    from metanav.agents.mf import ModelFree
    from metanav.agents.params import GateParams, ReliabilityParams, VOIParams

__all__ = ["EntropyGate", "Reliability", "ValueOfInformation", "Watched", "information_value"]

_SQRT2 = math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


class Watched:
    """MF, passing each transition's prediction errors to an ``observer`` as it learns it.

    ``observer.observe(transition, rpe, spe)``: ``rpe`` MF's reward prediction error of the
    update (None when MF does not learn the transition: the reset out of its rewarded state),
    ``spe = 1 - T(s, a, s')`` of MB's model before it learns it (None when MB does not model
    it). MF must be expert 0 so that MB (expert 1) has not yet learned the transition.
    """

    name = "MF"

    def __init__(self, mf: ModelFree, mb: ModelBased, observer: _Observer) -> None:
        self.mf, self.mb, self.observer = mf, mb, observer

    def learn(self, transition: Transition) -> None:
        s, a, s2, _ = transition
        mf, mb = self.mf, self.mb
        spe = None if s in mb.goals else 1.0 - float(mb.t[s * mb.n_actions + a, s2])
        learns = s not in mf.goals
        before = float(mf.q[s, a])
        mf.learn(transition)
        # Q += alpha * RPE, so the RPE is the change over alpha (MF's own goal handling included)
        rpe = (float(mf.q[s, a]) - before) / mf.params.alpha if learns else None
        self.observer.observe(transition, rpe, spe)

    def infer(self, state: int) -> Inference:
        return self.mf.infer(state)

    def policy(self, state: int) -> NDArray[np.float64]:
        return self.mf.policy(state)

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        return self.mf.decide(state, rng)


class _Observer:
    def observe(self, transition: Transition, rpe: float | None, spe: float | None) -> None:
        """Take one executed transition's prediction errors."""


class Reliability(_Observer):
    """MC-Rel: P(MB) from MF's and MB's reliabilities (Lee et al. 2014)."""

    name = "reliability"

    def __init__(self, params: ReliabilityParams, *, tau: float) -> None:
        self.params, self.tau = params, tau
        self.rpe = 0.0  # filtered |RPE| of MF
        self.spe = 0.0  # filtered SPE of MB
        self.p_mb = params.p_mb_start

    @property
    def chi_mf(self) -> float:
        """MF's reliability in [0, 1]."""
        return 1.0 - min(self.rpe / self.params.rpe_max, 1.0)

    @property
    def chi_mb(self) -> float:
        """MB's reliability in [0, 1]."""
        return 1.0 - self.spe

    def observe(self, transition: Transition, rpe: float | None, spe: float | None) -> None:
        p = self.params
        if rpe is not None:
            self.rpe += p.rpe_rate * (abs(rpe) - self.rpe)
        if spe is not None:
            self.spe += p.spe_rate * (spe - self.spe)
        to_mb = p.mf_to_mb_a / (1.0 + math.exp(p.mf_to_mb_b * self.chi_mf))
        to_mf = p.mb_to_mf_a / (1.0 + math.exp(p.mb_to_mf_b * self.chi_mb))
        moved = self.p_mb + to_mb * (1.0 - self.p_mb) - to_mf * self.p_mb
        self.p_mb = min(max(moved, 0.0), 1.0)

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        p = self.p_mb
        return np.array([_log_weight(1.0 - p, self.tau), _log_weight(p, self.tau)])


def _log_weight(p: float, tau: float) -> float:
    return tau * math.log(p) if p > 0.0 else -math.inf


def information_value(mu: NDArray[np.float64], sd: NDArray[np.float64]) -> NDArray[np.float64]:
    """VPI(s, a) of each action from Gaussian estimates N(mu, sd^2) (Keramati et al. 2011).

    The gap of the best action is to the second best; of any other, to the best. A pair with
    sd = 0 is worth nothing.
    """
    order = np.argsort(-mu, kind="stable")
    best, second = float(mu[order[0]]), float(mu[order[1]]) if len(mu) > 1 else float(mu[0])
    gains = []
    for a, (m, s) in enumerate(zip(mu.tolist(), sd.tolist(), strict=True)):
        gap = best - second if a == order[0] else best - m
        if s <= 0.0:
            gains.append(0.0)
            continue
        z = gap / s
        tail = 0.5 * math.erfc(z / _SQRT2)  # 1 - Phi(z)
        gains.append(s * (_INV_SQRT_2PI * math.exp(-0.5 * z * z) - z * tail))
    return np.array(gains)


class ValueOfInformation(_Observer):
    """MC-VOI: MB where MF's value of perfect information exceeds the deliberation cost."""

    name = "voi"

    def __init__(self, mf: ModelFree, n_states: int, params: VOIParams) -> None:
        self.mf, self.params = mf, params
        self.variance = np.full((n_states, mf.n_actions), params.prior_sd**2)
        self.reward_rate = 0.0
        self.state = 0

    def observe(self, transition: Transition, rpe: float | None, spe: float | None) -> None:
        p = self.params
        if rpe is not None:
            s, a = transition.state, transition.action
            self.variance[s, a] += p.variance_rate * (rpe * rpe - self.variance[s, a])
            self.reward_rate += p.reward_rate * (transition.reward - self.reward_rate)

    def locate(self, state: int) -> None:
        self.state = state

    def gain(self) -> float:
        """The largest VPI of an action in the current state."""
        s = self.state
        return float(information_value(self.mf.q[s], np.sqrt(self.variance[s])).max())

    def cost(self, time: NDArray[np.float64]) -> float:
        """price * R-bar * MB's filtered time scaled by the larger expert time in the state."""
        t_mf, t_mb = time.tolist()
        longest = max(t_mf, t_mb)
        scaled = t_mb / longest if longest > 0.0 else 0.0
        return self.params.price * self.reward_rate * scaled

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return np.array([0.0, self.gain() - self.cost(time)])


class EntropyGate:
    """MC-Gate: MB while the entropy of MF's current policy is high, with hysteresis."""

    name = "gate"

    def __init__(
        self, mf: ModelFree, n_states: int, params: GateParams, *, floor: float = 0.0
    ) -> None:
        self.mf, self.params, self.floor = mf, params, floor
        self.mb_on = np.zeros(n_states, dtype=bool)
        self.state = 0

    def locate(self, state: int) -> None:
        s, p = state, self.params
        self.state = s
        h = float(entropy_bits(self.mf.policy(s), self.floor))
        if self.mb_on[s]:
            self.mb_on[s] = h >= p.off_bits
        else:
            self.mb_on[s] = h > p.on_bits

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        if self.mb_on[self.state]:
            return np.array([-math.inf, 0.0])
        return np.array([0.0, -math.inf])
