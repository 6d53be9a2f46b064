"""The agents by name: the one canonical list, the paper's default set, and how each is built.

An agent is its experts and a criterion (:class:`metanav.agents.base.AgentSetup`), built for a table
of (n_states, n_actions) under a preset (:class:`metanav.agents.params.Preset`). :data:`AGENTS` is
the canonical list and order of the built-in agents: reports list agents in it, and a run's seed
uses an agent's index in :func:`agent_names` (the built-ins, then any registered later), so an agent
keeps its index for good — a new one goes at the end, none is ever reordered. :data:`PAPER_AGENTS`
are the four of the paper's figure 3, the default of a replication.

Every built-in is named ``"module:function"`` and imported on its first build, so that reading
the names (the command line does, to build its help and defaults) imports neither numba (MB's
compiled value iteration) nor torch (the DQN's, an optional extra).

Errors are :class:`~metanav.agents.errors.AgentOptionError`, which is also a :class:`ValueError`;
the simulator resolves names through :mod:`metanav.sim.resolve`, which gives them as its own errors.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from metanav.agents.errors import AgentOptionError
from metanav.agents.params import Preset

if TYPE_CHECKING:  # metanav.agents.base imports numpy, which reading the names need not
    from metanav.agents.base import AgentSetup

__all__ = [
    "AGENTS",
    "PAPER_AGENTS",
    "AgentFactory",
    "agent_names",
    "build_agent",
    "canonical_order",
    "check_agents",
    "register_agent",
]

#: Builds an agent for a table of (n_states, n_actions) under a preset.
AgentFactory = Callable[[int, int, Preset], "AgentSetup"]

# In the canonical order: a run's seed is its agent's index here (append, never reorder).
_REGISTRY: dict[str, AgentFactory | str] = {
    "MF": "metanav.agents.setups:mf_only",
    "MB": "metanav.agents.setups:mb_only",
    "MC-EC": "metanav.agents.setups:mc_ec",
    "MC-E": "metanav.agents.setups:mc_e",
    "MC-Rnd": "metanav.agents.setups:mc_rnd",
    "DQN": "metanav.agents.dqn:dqn_agent",
    "DQN-Adam": "metanav.agents.dqn:dqn_adam_agent",
    "MC-Rel": "metanav.agents.setups:mc_rel",
    "MC-VOI": "metanav.agents.setups:mc_voi",
    "MC-Gate": "metanav.agents.setups:mc_gate",
}

#: Every built-in agent, in the canonical order.
AGENTS: tuple[str, ...] = tuple(_REGISTRY)

#: The four agents of the paper's figure 3: the default of a replication.
PAPER_AGENTS: tuple[str, ...] = ("MF", "MB", "MC-EC", "MC-Rnd")


def register_agent(name: str, factory: AgentFactory | str) -> None:
    """Add an agent (after the built-ins); ``factory`` may be ``"module:function"``, imported on
    first use (so that an optional dependency is imported only by runs that need it)."""
    _REGISTRY[name] = factory


def agent_names() -> tuple[str, ...]:
    """Every agent that can be built: :data:`AGENTS` first, then those registered later."""
    return tuple(_REGISTRY)


def _unknown(name: str) -> str:
    return f"unknown agent {name!r}; choose from {', '.join(agent_names())}"


def check_agents(agents: str | Sequence[str]) -> tuple[str, ...]:
    """Agent names from a comma list (or a sequence), each known and named once."""
    names = [a.strip() for a in agents.split(",")] if isinstance(agents, str) else list(agents)
    names = [a for a in names if a]
    if not names:
        msg = f"agents={agents!r} names no agent; choose from {', '.join(agent_names())}"
        raise AgentOptionError("agents", msg)
    for name in names:
        if name not in _REGISTRY:
            raise AgentOptionError("agents", f"agents={agents!r}: {_unknown(name)}")
    if len(set(names)) != len(names):
        msg = f"agents={agents!r} lists an agent twice; name each agent once"
        raise AgentOptionError("agents", msg)
    return tuple(names)


def canonical_order(names: Sequence[str]) -> list[str]:
    """``names`` in the order of :func:`agent_names`; names it does not know last, by name."""
    order = agent_names()
    return sorted(names, key=lambda n: (order.index(n) if n in order else len(order), n))


def build_agent(name: str, n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """The experts and criterion of agent ``name``.

    An optional dependency missing (torch, for the DQN) raises its :class:`ImportError`.
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise AgentOptionError("name", _unknown(name)) from None
    if isinstance(factory, str):
        module, _, function = factory.partition(":")
        factory = getattr(importlib.import_module(module), function)
        _REGISTRY[name] = factory
    return factory(n_states, n_actions, preset)
