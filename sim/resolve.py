"""Presets and agents by name, resolved once where they enter the simulator.

A user names a preset (``paper``, ``public-code``: :data:`metanav.agents.params.PRESETS`) and agents
(:data:`metanav.agents.registry.AGENTS`, and any registered later) as strings. The entry points — a
replication (:func:`metanav.sim.replicate.replicate`), one run (:func:`metanav.sim.loop.run_agent`),
the Gymnasium environment (:class:`metanav.sim.env.TableEnv`) and the stand-in's trials
(:func:`metanav.standin.trials.synth_trials`) — resolve them here before any work and hand the
:class:`~metanav.agents.params.Preset` and the checked names inward, so that an unknown name is
refused at once, with one message that names the argument, as a
:class:`~metanav.sim.errors.SimOptionError` (the agents' own errors are plain :class:`ValueError`:
agents import nothing of metanav).
"""

from __future__ import annotations

from collections.abc import Sequence

from metanav.agents.base import AgentSetup
from metanav.agents.params import Preset, preset
from metanav.agents.registry import agent_names, build_agent, check_agents
from metanav.sim.errors import SimError, SimOptionError

__all__ = ["agent_setup", "resolve_agent", "resolve_agents", "resolve_preset"]


def resolve_preset(named: str | Preset) -> Preset:
    """The preset called ``named``, or ``named`` itself when it already is a preset."""
    if isinstance(named, Preset):
        return named
    try:
        return preset(named)
    except ValueError as err:
        raise SimOptionError("preset", str(err)) from err


def resolve_agents(agents: str | Sequence[str]) -> tuple[str, ...]:
    """Agent names from a comma list (or a sequence): each known, each named once."""
    try:
        return check_agents(agents)
    except ValueError as err:
        raise SimOptionError("agents", str(err)) from err


def resolve_agent(agent: str) -> str:
    """One known agent's name."""
    try:
        (name,) = check_agents([agent])
    except ValueError:
        msg = f"agent={agent!r} is not an agent; choose from {', '.join(agent_names())}"
        raise SimOptionError("agent", msg) from None
    return name


def agent_setup(agent: str, n_states: int, n_actions: int, rules: Preset) -> AgentSetup:
    """The experts and criterion of ``agent`` (:func:`metanav.agents.registry.build_agent`); a
    missing optional dependency (torch, for the DQN) is a :class:`SimError` that says how to install
    it."""
    name = resolve_agent(agent)
    try:
        return build_agent(name, n_states, n_actions, rules)
    except ImportError as err:
        raise SimError(str(err)) from err
