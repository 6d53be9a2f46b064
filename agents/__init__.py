"""The experts (model-free, model-based, DQN), the arbitration criteria, the meta-controller, and
the agents they make by name (:mod:`metanav.agents.registry`: the canonical list and the paper's
four).

This package depends on nothing else in metanav: it sees integer states, actions and rewards.
Only the parameters and the registry are imported with the package; the rest on first use (numpy
for every expert, numba for the model-based one's value iteration), so that reading the agents'
names costs the command line nothing. The DQN imports torch (an optional extra) only when one is
built.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from metanav.agents.params import PRESETS, MBParams, MCParams, MFParams, Preset, RunRules, preset
from metanav.agents.registry import (
    AGENTS,
    PAPER_AGENTS,
    AgentFactory,
    agent_names,
    build_agent,
    register_agent,
)

if TYPE_CHECKING:
    from metanav.agents.base import (
        AgentSetup,
        Criterion,
        Decision,
        Expert,
        Inference,
        RewardedStates,
        Transition,
    )
    from metanav.agents.criteria import (
        EntropyAndCost,
        EntropyOnly,
        Random,
        SingleExpert,
        entropy_bits,
        kappa,
    )
    from metanav.agents.dqn import DQNExpert, DQNParams
    from metanav.agents.mb import ModelBased, value_iteration
    from metanav.agents.metacontroller import Arbitration, MetaController
    from metanav.agents.mf import ModelFree

# Imported on first use (numpy, and numba for MB): the command line reads the registry's names to
# build its help, and importing this package must stay cheap for it.
_LAZY = {
    "AgentSetup": "base",
    "Criterion": "base",
    "Decision": "base",
    "Expert": "base",
    "Inference": "base",
    "RewardedStates": "base",
    "Transition": "base",
    "EntropyAndCost": "criteria",
    "EntropyOnly": "criteria",
    "Random": "criteria",
    "SingleExpert": "criteria",
    "entropy_bits": "criteria",
    "kappa": "criteria",
    "DQNExpert": "dqn",
    "DQNParams": "dqn",
    "ModelBased": "mb",
    "value_iteration": "mb",
    "Arbitration": "metacontroller",
    "MetaController": "metacontroller",
    "ModelFree": "mf",
}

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
    module = _LAZY.get(name)
    if module is None:
        msg = f"module {__name__!r} has no attribute {name!r}"
        raise AttributeError(msg)
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
