"""The experts (model-free, model-based, DQN), the arbitration criteria, the meta-controller, and
the agents they make by name (:mod:`agents.registry`: the canonical list and the paper's four).

This package depends on nothing else in metanav: it sees integer states, actions and rewards.
The model-based expert (and numba, which compiles its value iteration) is imported on first use;
the DQN imports torch (an optional extra) only when one is built.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.base import (
    AgentSetup,
    Criterion,
    Decision,
    Expert,
    Inference,
    RewardedStates,
    Transition,
)
from agents.criteria import EntropyAndCost, EntropyOnly, Random, SingleExpert, entropy_bits, kappa
from agents.dqn import DQNExpert, DQNParams
from agents.metacontroller import Arbitration, MetaController
from agents.mf import ModelFree
from agents.params import PRESETS, MBParams, MCParams, MFParams, Preset, RunRules, preset
from agents.registry import (
    AGENTS,
    PAPER_AGENTS,
    AgentFactory,
    agent_names,
    build_agent,
    register_agent,
)

if TYPE_CHECKING:
    from agents.mb import ModelBased, value_iteration

__all__ = [
    "AGENTS",
    "PAPER_AGENTS",
    "PRESETS",
    "AgentFactory",
    "AgentSetup",
    "Arbitration",
    "Criterion",
    "DQNExpert",
    "DQNParams",
    "Decision",
    "EntropyAndCost",
    "EntropyOnly",
    "Expert",
    "Inference",
    "MBParams",
    "MCParams",
    "MFParams",
    "MetaController",
    "ModelBased",
    "ModelFree",
    "Preset",
    "Random",
    "RewardedStates",
    "RunRules",
    "SingleExpert",
    "Transition",
    "agent_names",
    "build_agent",
    "entropy_bits",
    "kappa",
    "preset",
    "register_agent",
    "value_iteration",
]


def __getattr__(name: str) -> Any:
    if name in ("ModelBased", "value_iteration"):
        from agents import mb

        return getattr(mb, name)
    msg = f"module 'agents' has no attribute {name!r}"
    raise AttributeError(msg)
