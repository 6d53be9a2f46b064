"""The one run loop: any agent (experts + a criterion) against the world, a row per step.

Each step follows the paper's fig. 1: the MC reads its monitoring data for the current state
and designates the winner; the winner's inference runs (timed alone) and its decision draws the
action; the world executes it; every expert learns from the executed transition, whoever chose
it. The MC's own work (arbitration and filtering) is timed apart (``mc_ns``), as is the experts'
learning (``learn_ns``).

Agents are built by name from the registry (:mod:`metanav.agents.registry`, through
:func:`metanav.sim.resolve.agent_setup`). A run's randomness comes from its own
``numpy.random.SeedSequence`` alone: three child streams (world, decisions, MC) are derived from
it statelessly, so calling :func:`run_agent` twice with one seed gives one run twice. An expert
with randomness of its own (the DQN's weights and minibatches) defines ``seed(SeedSequence)``
and is given a stream of its own (4th, 5th, ... in expert order).

Cost models: ``wall`` (default, as in the paper) measures ``time.perf_counter_ns`` around each
inference and feeds the MC seconds; ``ops`` feeds it counted backups (MF's read = 1), which makes
a run bit-for-bit repeatable from its seed — the measured columns (``cost_ns``, ``mc_ns``,
``learn_ns``) then hold :data:`NOT_MEASURED`. Under ``wall`` the MC reads the clock at the
preset's resolution (``MCParams.clock_ns``: 1 us in the public code); the columns keep ns.
"""

from __future__ import annotations

from collections.abc import Sequence
from time import perf_counter_ns
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from metanav.agents.base import AgentSetup, Expert, Transition
from metanav.agents.mb import ModelBased, Planner
from metanav.agents.metacontroller import MetaController
from metanav.agents.params import Preset
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimError, SimOptionError
from metanav.sim.resolve import agent_setup, resolve_preset
from metanav.sim.task import Task, validate
from metanav.sim.world import Step, World, check_model

if TYPE_CHECKING:
    from metanav.core.model import LatentModel

__all__ = [
    "COLUMNS",
    "NOT_MEASURED",
    "Environment",
    "run_agent",
    "run_agent_in",
    "seed_experts",
]

#: The per-step columns :func:`run_agent` returns (TRACES without run, agent, seed).
COLUMNS: tuple[str, ...] = (
    "step",
    "state",
    "action",
    "next_state",
    "reward",
    "winner",
    "p_mb",
    "h_mf",
    "h_mb",
    "cost_ns",
    "cost_ops",
    "mc_ns",
    "learn_ns",
)

#: What a measured-time column holds under ``cost="ops"`` (write it as null).
NOT_MEASURED = -1

Cost = Literal["wall", "ops"]


class Environment(Protocol):
    """What the loop needs of a world: the table's (:class:`metanav.sim.world.World`) or another."""

    @property
    def state(self) -> int: ...
    @property
    def n_states(self) -> int: ...
    @property
    def n_actions(self) -> int: ...
    def step(self, action: int) -> Step: ...


def seed_experts(experts: Sequence[Expert], seed: np.random.SeedSequence, *, first: int) -> None:
    """Seed each expert ``i`` that has randomness of its own (the DQN): stream ``first + i``."""
    for expert, own in zip(experts, _streams(seed, first + len(experts))[first:], strict=True):
        reseed = getattr(expert, "seed", None)
        if callable(reseed):
            reseed(own)


def _streams(seed: np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """The run's child streams 0..n-1: world, decisions, MC, then one per expert.

    Not ``seed.spawn()``: that advances the SeedSequence, so a second run with it would differ.
    """
    return [np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, i)) for i in range(n)]


def _check_start(rules: Preset, n_states: int) -> None:
    """Refuse a preset whose fixed start state is not a state of the table (the compiled engine
    would index out of its arrays)."""
    start = rules.run.start_state
    if start is not None and not 0 <= start < n_states:
        msg = f"run.start_state={start!r} is not a state of the table (states 0..{n_states - 1})"
        raise SimOptionError("run.start_state", msg)


def run_agent(
    table: TransitionTable,
    task: Task,
    agent: str,
    *,
    preset: str | Preset = "paper",
    cost: str = "wall",
    seed: np.random.SeedSequence,
    steps: int | None = None,
    planner: Planner = "compiled",
    model: LatentModel | None = None,
) -> dict[str, NDArray[np.generic]]:
    """Run ``agent`` on ``table`` with ``task`` for ``steps`` actions (default: the task's).

    ``model`` (a :class:`metanav.core.model.LatentModel` of the table's map): the world steps
    on its hidden states instead of the table's, and the agent still sees the table's states.

    ``preset`` names a preset (``paper``, ``public-code``) or is a
    :class:`metanav.agents.params.Preset` (e.g. ``metanav.agents.params.preset("paper",
    mc=MCParams(eta=3.0))`` for a sweep, or ``MCParams(scaled=False)`` for eq. 7 unscaled). The task
    is validated against the table (:func:`metanav.sim.task.validate`) first.

    Returns the columns of :data:`COLUMNS`, one entry per step. ``winner`` holds the expert
    names; ``p_mb`` the probability that MB was selected (0 for an agent without MB); ``h_mf``
    and ``h_mb`` the MC's filtered entropies in bits at the decision (NaN for an absent expert);
    ``cost_ns`` / ``cost_ops`` the inference cost of the step (both experts' on a public-code
    first visit, when both run).

    ``planner="interpreted"`` runs the Python loop with MB's sweeps as plain Python: no numba
    is imported or loaded (~1.4 s), which a run of a few hundred actions never repays. Under
    ``cost="ops"`` the trace is the compiled engine's, bit for bit; under ``"wall"`` the costs
    measured are the interpreter's (milliseconds per inference, not microseconds).
    """
    rules = resolve_preset(preset)
    if cost not in ("wall", "ops"):
        msg = f"unknown cost model {cost!r}; choose 'wall' or 'ops'"
        raise SimError(msg)
    validate(task, table)
    _check_start(rules, table.n_states)
    if model is not None:
        check_model(model, table, task)
    n_steps = task.steps if steps is None else int(steps)
    world_rng, decide_rng, mc_rng = (np.random.default_rng(s) for s in _streams(seed, 3))
    setup = agent_setup(agent, table.n_states, table.n_actions, rules)
    # The paper's agents (two experts, MF and MB) run in the compiled engine (under "ops", the
    # same trace bit for bit). Imported here, not at the top: a one-expert run (the DQN) never
    # takes it, and then does not pay numba's import (~0.4 s of its start-up).
    if planner == "interpreted":
        for expert in setup.experts:
            if isinstance(expert, ModelBased):
                expert.planner = "interpreted"
    elif len(setup.experts) == 2:
        from metanav.sim.engine import compiled_run

        compiled = compiled_run(
            table,
            task,
            setup,
            rules,
            cost=cost,
            n_steps=n_steps,
            world_rng=world_rng,
            decide_rng=decide_rng,
            mc_rng=mc_rng,
            model=model,
        )
        if compiled is not None:
            return compiled
    world = World(table, task, world_rng, rules.run, model=model)
    seed_experts(setup.experts, seed, first=3)
    return run_agent_in(
        world,
        setup,
        rules,
        wall=cost == "wall",
        n_steps=n_steps,
        decide_rng=decide_rng,
        mc_rng=mc_rng,
    )


def run_agent_in(
    world: Environment,
    setup: AgentSetup,
    rules: Preset,
    *,
    wall: bool,
    n_steps: int,
    decide_rng: np.random.Generator,
    mc_rng: np.random.Generator,
) -> dict[str, NDArray[np.generic]]:
    """Run the built agent ``setup`` in a world of the caller's (the stand-in robot's trials,
    :mod:`metanav.standin.trials`) for ``n_steps`` actions; the loop and the columns of
    :func:`run_agent`.

    Nothing is validated or reseeded: the caller gives the decision and MC streams, and seeds
    experts with randomness of their own. ``wall``: measured inference time, else counted ops.
    """
    names = [e.name for e in setup.experts]
    mc = MetaController(
        len(setup.experts), world.n_states, world.n_actions, setup.criterion, rules.mc
    )
    return _loop(
        world,
        experts=setup.experts,
        names=names,
        mc=mc,
        rules=rules,
        wall=wall,
        n_steps=n_steps,
        decide_rng=decide_rng,
        mc_rng=mc_rng,
    )


def _loop(
    world: Environment,
    *,
    experts: tuple[Expert, ...],
    names: list[str],
    mc: MetaController,
    rules: Preset,
    wall: bool,
    n_steps: int,
    decide_rng: np.random.Generator,
    mc_rng: np.random.Generator,
) -> dict[str, NDArray[np.generic]]:
    clock = perf_counter_ns if wall else _no_clock
    n_experts = len(experts)
    refresh_all = rules.mc.refresh == "every-step"
    tick = max(int(rules.mc.clock_ns), 1)  # the resolution of the clock the MC reads
    learn_resets = rules.run.reset_on != "paid"  # public code: the experts decide what to learn
    mf = names.index("MF") if "MF" in names else -1
    mb = names.index("MB") if "MB" in names else -1
    state = world.state
    if rules.run.phantom_transition:
        for expert in experts:
            expert.learn(Transition(0, 0, 0, 0.0))
    if rules.run.start_visited:
        mc.visited[state] = True

    # One list per column: appending Python scalars is cheaper than writing into numpy arrays.
    rows: tuple[list[float], ...] = tuple([] for _ in range(12))
    (states, actions, arrivals, rewards, winners, p_mbs, h_mfs, h_mbs, cost_nss, cost_opss,
     mc_nss, learn_nss) = rows  # fmt: skip
    costs = [0.0] * n_experts
    for _ in range(n_steps):
        began = clock()
        if refresh_all:
            for k, expert in enumerate(experts):
                mc.filter_probabilities(state, k, expert.policy(state))
        choice = mc.arbitrate(state, mc_rng)
        mc_ns = clock() - began
        cost_ns = cost_ops = 0
        for k in choice.run:
            started = clock()
            inference = experts[k].infer(state)
            elapsed = clock() - started
            cost_ns += elapsed
            cost_ops += inference.ops
            costs[k] = (elapsed - elapsed % tick) * 1e-9 if wall else float(inference.ops)
        decision = experts[choice.winner].decide(state, decide_rng)
        began = clock()
        for k in choice.run:
            mc.filter_time(state, k, costs[k])
        if not refresh_all:
            mc.filter_probabilities(state, choice.winner, decision.probabilities)
        mc_ns += clock() - began

        outcome = world.step(decision.action)
        began = clock()
        if learn_resets or not outcome.reset:
            transition = Transition(state, decision.action, outcome.next_state, outcome.reward)
            for expert in experts:
                expert.learn(transition)
        learn_nss.append(clock() - began)

        states.append(state)
        actions.append(decision.action)
        arrivals.append(outcome.next_state)
        rewards.append(outcome.reward)
        winners.append(choice.winner)
        p_mbs.append(choice.probabilities[mb] if mb >= 0 else 0.0)
        h_mfs.append(choice.entropy[mf] if mf >= 0 else np.nan)
        h_mbs.append(choice.entropy[mb] if mb >= 0 else np.nan)
        cost_nss.append(cost_ns)
        cost_opss.append(cost_ops)
        mc_nss.append(mc_ns)
        state = outcome.next_state

    def measured(column: list[float]) -> NDArray[np.int64]:
        if wall:
            return np.asarray(column, dtype=np.int64)
        return np.full(n_steps, NOT_MEASURED, dtype=np.int64)

    return {
        "step": np.arange(n_steps, dtype=np.int32),
        "state": np.asarray(states, dtype=np.int32),
        "action": np.asarray(actions, dtype=np.int8),
        "next_state": np.asarray(arrivals, dtype=np.int32),
        "reward": np.asarray(rewards, dtype=np.float64),
        "winner": np.asarray(names)[np.asarray(winners, dtype=np.int64)],
        "p_mb": np.asarray(p_mbs, dtype=np.float64),
        "h_mf": np.asarray(h_mfs, dtype=np.float64),
        "h_mb": np.asarray(h_mbs, dtype=np.float64),
        "cost_ns": measured(cost_nss),
        "cost_ops": np.asarray(cost_opss, dtype=np.int64),
        "mc_ns": measured(mc_nss),
        "learn_ns": measured(learn_nss),
    }


def _no_clock() -> int:
    return 0
