"""The paper's five tabular agents, each as its experts and a criterion.

Dromnelle et al. (2020), section 4.1: MF only, MB only, and the meta-controller over both experts
with the entropy-and-cost criterion (MC-EC), the entropy alone (MC-E) or a coin flip (MC-Rnd).
Every agent holds both experts, MF first (the MC's expert 0) and MB second, so that each learns
from every executed transition whoever chose it (SPEC, "The experts"); a single-expert agent's
criterion always picks its own. The registry (:mod:`metanav.agents.registry`) builds them by name.
"""

from __future__ import annotations

from metanav.agents.arbiters import EntropyGate, Reliability, ValueOfInformation, Watched
from metanav.agents.base import AgentSetup
from metanav.agents.criteria import EntropyAndCost, EntropyOnly, Random, SingleExpert
from metanav.agents.mb import ModelBased
from metanav.agents.mf import ModelFree
from metanav.agents.params import Preset

__all__ = ["mb_only", "mc_e", "mc_ec", "mc_gate", "mc_rel", "mc_rnd", "mc_voi", "mf_only"]


def _experts(n_states: int, n_actions: int, preset: Preset) -> tuple[ModelFree, ModelBased]:
    return ModelFree(n_states, n_actions, preset.mf), ModelBased(n_states, n_actions, preset.mb)


def mf_only(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MF only: MF decides every step (MB learns alongside, never runs its inference)."""
    return AgentSetup(_experts(n_states, n_actions, preset), SingleExpert(0, "MF"))


def mb_only(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MB only: MB decides every step (MF learns alongside)."""
    return AgentSetup(_experts(n_states, n_actions, preset), SingleExpert(1, "MB"))


def mc_ec(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-EC: the meta-controller with the entropy-and-cost criterion (eq. 7)."""
    criterion = EntropyAndCost(0, n_actions, eta=preset.mc.eta, scaled=preset.mc.scaled)
    return AgentSetup(_experts(n_states, n_actions, preset), criterion)


def mc_e(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-E: the meta-controller with the entropy alone."""
    criterion = EntropyOnly(n_actions, scaled=preset.mc.scaled)
    return AgentSetup(_experts(n_states, n_actions, preset), criterion)


def mc_rnd(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-Rnd: the meta-controller flipping a fair coin between the experts."""
    return AgentSetup(_experts(n_states, n_actions, preset), Random())


# ---------------------------------------------------------------- criteria from the literature
# (metanav.agents.arbiters): the same two experts, their parameters in the preset's records.


def mc_rel(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-Rel: reliability-based arbitration from prediction errors (Lee et al. 2014)."""
    mf, mb = _experts(n_states, n_actions, preset)
    criterion = Reliability(preset.reliability, tau=preset.mc.tau)
    return AgentSetup((Watched(mf, mb, criterion), mb), criterion)


def mc_voi(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-VOI: value of information against the cost of deliberation (Keramati et al. 2011)."""
    mf, mb = _experts(n_states, n_actions, preset)
    criterion = ValueOfInformation(mf, n_states, preset.voi)
    return AgentSetup((Watched(mf, mb, criterion), mb), criterion)


def mc_gate(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """MC-Gate: MB while MF's current policy entropy is high, with hysteresis."""
    mf, mb = _experts(n_states, n_actions, preset)
    criterion = EntropyGate(mf, n_states, preset.gate, floor=preset.mc.entropy_floor)
    return AgentSetup((mf, mb), criterion)
