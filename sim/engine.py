"""The compiled run engine: which runs take :mod:`metanav.sim.kernel`, and the arrays it is given.

:func:`metanav.sim.loop.run_agent` asks :func:`compiled_run` first; it returns None for a run the
kernel does not do, and the Python loop runs it. The kernel does the paper's agents — MF only, MB
only, MC-EC, MC-E and MC-Rnd — and MC-Rel, MC-VOI and MC-Gate (:mod:`metanav.agents.arbiters`), that
is the experts :class:`metanav.agents.mf.ModelFree` (for MC-Rel and MC-VOI seen through
:class:`metanav.agents.arbiters.Watched`) and :class:`metanav.agents.mb.ModelBased` under any of the
shipped criteria, with either preset (or any :class:`metanav.agents.params.Preset` built from their
fields, the criteria's records included), under both cost models. Which agent
is which is read from what :func:`metanav.sim.loop.build_agent` builds (the experts' and the
criterion's classes and parameters), not from its name, so a re-registered name cannot be run as
something else.

Both cost models: ``ops`` gives the reference's trace bit for bit; ``wall`` times each inference
alone with the monotonic clock at the preset's resolution, as the Python loop does, but what it
times is the compiled inference (docs/engine.md: what that means against the paper's figures).

Not compiled (the Python loop runs them, with the same results as before):

- the DQN and any expert or criterion other than the shipped ones, and a Watched MF that wraps
  another MB or reports to another criterion (or MC-Rel / MC-VOI without it);
- :func:`metanav.sim.loop.run_agent_in` (a caller's own world: the stand-in's trials).

``METANAV_ENGINE=python`` in the environment turns the engine off (the reference loop for every
run), e.g. to compare the two.
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING

import numpy as np

from metanav.agents.arbiters import EntropyGate, Reliability, ValueOfInformation, Watched
from metanav.agents.criteria import EntropyAndCost, EntropyOnly, Random, SingleExpert
from metanav.agents.mb import ModelBased
from metanav.agents.mf import ModelFree
from metanav.sim import kernel as k
from metanav.sim.native import log_loop
from metanav.sim.task import read_any_table

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from metanav.agents.base import AgentSetup
    from metanav.agents.params import Preset
    from metanav.core.model import LatentModel
    from metanav.core.table import TransitionTable
    from metanav.sim.task import Task

__all__ = ["ENGINE_ENV", "compiled_run", "enabled", "parameters"]

#: The environment variable that turns the engine off (``python``) or on (anything else).
ENGINE_ENV = "METANAV_ENGINE"


def enabled() -> bool:
    """Whether runs may take the compiled engine (``METANAV_ENGINE`` is not ``python``)."""
    return os.environ.get(ENGINE_ENV, "compiled").strip().lower() != "python"


def parameters(
    setup: AgentSetup,
    rules: Preset,
    task: Task,
    n_actions: int,
    *,
    cost: str = "ops",
    fake_clock_ns: int | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """The kernel's parameter vectors for this agent, or None if the kernel cannot run it."""
    experts, criterion = setup.experts, setup.criterion
    if len(experts) != 2 or type(experts[1]) is not ModelBased:
        return None
    mf_expert = _model_free(experts[0], experts[1], criterion)
    if mf_expert is None:
        return None
    mf, mb = mf_expert.params, experts[1].params
    mc, run = rules.mc, rules.run
    h_scale = 1.0
    if type(criterion) is EntropyAndCost:
        if criterion.mf_index != 0 or criterion.scaled != mc.scaled:
            return None
        code, index, h_scale, eta = k.EC, 0, criterion._h_scale, criterion.eta
    elif type(criterion) is EntropyOnly:
        code, index, h_scale, eta = k.ENTROPY, 0, criterion._h_scale, mc.eta
    elif type(criterion) is Random:
        code, index, eta = k.RANDOM, 0, mc.eta
    elif type(criterion) is SingleExpert and criterion.index in (0, 1):
        code, index, eta = k.SINGLE, criterion.index, mc.eta
    elif type(criterion) in (Reliability, ValueOfInformation, EntropyGate):
        code, index, eta = _ARBITERS[type(criterion)], 0, mc.eta
    else:
        return None
    fp = np.zeros(k.N_FLOAT)
    fp[k.F_MF_ALPHA], fp[k.F_MF_GAMMA], fp[k.F_MF_TAU] = mf.alpha, mf.gamma, mf.tau
    fp[k.F_MF_RSCALE], fp[k.F_MF_QINIT] = mf.reward_scale, mf.q_init
    fp[k.F_MB_GAMMA], fp[k.F_MB_TAU], fp[k.F_MB_THRESHOLD] = mb.gamma, mb.tau, mb.threshold
    fp[k.F_MB_RSCALE], fp[k.F_MB_QINIT] = mb.reward_scale, mb.q_init
    fp[k.F_MC_ALPHA], fp[k.F_MC_ETA], fp[k.F_MC_TAU] = mc.alpha, eta, mc.tau
    fp[k.F_MC_FLOOR], fp[k.F_H_SCALE] = mc.entropy_floor, h_scale
    fp[k.F_REWARD_VALUE] = task.reward_value
    _arbiter_parameters(criterion, fp)
    ip = np.zeros(k.N_INT, dtype=np.int64)
    ip[k.I_MF_SINGLE] = mf.goal_memory == "single"
    ip[k.I_MB_SINGLE] = mb.goal_memory == "single"
    ip[k.I_MB_WINDOW] = mb.window
    ip[k.I_MB_BINARY] = mb.window_kind == "binary-history"
    ip[k.I_MB_MAX_SWEEPS] = 0 if mb.max_sweeps is None else mb.max_sweeps
    ip[k.I_MB_IN_PLACE] = mb.sweep == "in-place"
    ip[k.I_MB_PAID_PAIRS] = mb.reward_model == "paid-pairs"
    ip[k.I_MC_ARGMAX] = mc.selection == "argmax"
    ip[k.I_MC_SCALED] = mc.scaled
    ip[k.I_MC_REFRESH_ALL] = mc.refresh == "every-step"
    ip[k.I_MC_FIRST_BOTH] = mc.first_visit_both
    ip[k.I_CRITERION], ip[k.I_CRIT_INDEX] = code, index
    ip[k.I_START_STATE] = -1 if run.start_state is None else run.start_state
    ip[k.I_START_VISITED] = run.start_visited
    ip[k.I_PHANTOM] = run.phantom_transition
    ip[k.I_RESET_PAID] = run.reset_on == "paid"
    ip[k.I_DISCARD] = run.discard_reward_at_move
    ip[k.I_REWARD_STATE] = task.reward_state
    ip[k.I_NEUMAIER] = sys.version_info >= (3, 12)  # CPython's float sum() became compensated
    ip[k.I_N_ACTIONS] = n_actions
    if cost == "wall":
        ip[k.I_CLOCK] = k.MONOTONIC if fake_clock_ns is None else k.FAKE
        ip[k.I_FAKE_TICK] = fake_clock_ns or 0
    ip[k.I_TICK] = mc.clock_ns
    return fp, ip


_ARBITERS: dict[type, int] = {
    Reliability: k.RELIABILITY,
    ValueOfInformation: k.VOI,
    EntropyGate: k.GATE,
}


def _model_free(first: object, mb: ModelBased, criterion: object) -> ModelFree | None:
    """The MF expert the kernel models (expert 0), or None if the pair is not one it knows.

    MC-Rel and MC-VOI see MF through :class:`metanav.agents.arbiters.Watched`, which must wrap this
    run's MB and report to this criterion; a criterion that reads MF's table (MC-VOI, MC-Gate)
    must read this MF's. Any other wrapping or pairing is left to the Python loop."""
    if type(first) is Watched:
        watched = type(criterion) in (Reliability, ValueOfInformation)
        if not watched or first.mb is not mb or first.observer is not criterion:
            return None
        first = first.mf
    elif type(criterion) in (Reliability, ValueOfInformation):
        return None  # not watched: the criterion would observe nothing
    if type(first) is not ModelFree:
        return None
    if isinstance(criterion, (ValueOfInformation, EntropyGate)) and criterion.mf is not first:
        return None
    return first


def _arbiter_parameters(criterion: object, fp: NDArray[np.float64]) -> None:
    """The parameters of MC-Rel, MC-VOI or MC-Gate into the float vector (its own records:
    the criterion's ``params``, and the tau or entropy floor it was built with)."""
    if type(criterion) is Reliability:
        rel = criterion.params
        fp[k.F_REL_RPE_RATE], fp[k.F_REL_SPE_RATE] = rel.rpe_rate, rel.spe_rate
        fp[k.F_REL_RPE_MAX], fp[k.F_REL_P_START] = rel.rpe_max, rel.p_mb_start
        fp[k.F_REL_TO_MB_A], fp[k.F_REL_TO_MB_B] = rel.mf_to_mb_a, rel.mf_to_mb_b
        fp[k.F_REL_TO_MF_A], fp[k.F_REL_TO_MF_B] = rel.mb_to_mf_a, rel.mb_to_mf_b
        fp[k.F_REL_TAU] = criterion.tau
    elif type(criterion) is ValueOfInformation:
        voi = criterion.params
        fp[k.F_VOI_PRIOR_VAR] = voi.prior_sd**2  # Python's power, as the reference's
        fp[k.F_VOI_VARIANCE_RATE], fp[k.F_VOI_REWARD_RATE] = voi.variance_rate, voi.reward_rate
        fp[k.F_VOI_PRICE] = voi.price
    elif type(criterion) is EntropyGate:
        gate = criterion.params
        fp[k.F_GATE_ON], fp[k.F_GATE_OFF] = gate.on_bits, gate.off_bits
        fp[k.F_GATE_FLOOR] = criterion.floor


class _World:
    """The world's dynamics for the kernel: one compact table per phase, and the changes.

    Built from the tables' nonzero counts, never from a dense (S, A, S) copy: at 4000 states x
    8 actions a dense int64 copy is 1 GB, and the kernel's world is O(pairs x successors).
    """

    def __init__(
        self, table: TransitionTable, task: Task, model: LatentModel | None = None
    ) -> None:
        # With a model the world's states are its hidden states (metanav.sim.world.World)
        dynamics = table if model is None else model.hidden
        n_states, n_actions = dynamics.n_states, dynamics.n_actions
        observe = np.arange(n_states, dtype=np.int64) if model is None else model.observe
        phases = [_prepared(_entries(dynamics.counts), n_states, n_actions)]
        at, move, which = [], [], []
        for change in task.changes:
            at.append(int(change.at))
            if change.move_reward is not None:
                move.append(int(change.move_reward))
                which.append(-1)
                continue
            if change.block is not None:
                blocked = _blocked(phases[-1], n_actions, change.block, observe)
                phases.append(_prepared(blocked, n_states, n_actions))
            else:
                counts = read_any_table(change.table).counts  # type: ignore[arg-type]
                phases.append(_prepared(_entries(counts), n_states, n_actions))
            move.append(-1)
            which.append(len(phases) - 1)
        pairs = n_states * n_actions
        n_succ = [np.bincount(pair, minlength=pairs) for pair, _, _ in phases]
        width = max(int(n.max()) for n in n_succ)
        self.succ = np.zeros((len(phases), pairs, width), dtype=np.int64)
        self.cum = np.zeros((len(phases), pairs, width))
        self.n_succ = np.zeros((len(phases), pairs), dtype=np.int64)
        self.total = np.zeros((len(phases), pairs))
        for i, (pair, nxt, count) in enumerate(phases):
            # entries come sorted by (pair, next state): a row's slots are its nonzero counts in
            # order, and its running sum is the dense row's cumsum read at those next states
            first = np.concatenate(([0], np.cumsum(n_succ[i])[:-1]))
            slot = np.arange(len(pair)) - first[pair]
            running = np.cumsum(count)
            before = np.concatenate(([0], running))[first]  # the sum of the earlier rows
            self.succ[i, pair, slot] = nxt
            self.cum[i, pair, slot] = running - before[pair]
            self.n_succ[i] = n_succ[i]
            self.total[i] = np.bincount(pair, weights=count, minlength=pairs)
        self.at = np.asarray(at, dtype=np.int64)
        self.move = np.asarray(move, dtype=np.int64)
        self.which = np.asarray(which, dtype=np.int64)
        # a map state's hidden state with no context has the same index
        self.initial = np.asarray(task.initial_states, dtype=np.int64)
        self.observe = np.asarray(observe, dtype=np.int64)


Entries = tuple["NDArray[np.int64]", "NDArray[np.int64]", "NDArray[np.int64]"]


def _entries(counts: NDArray[np.int64]) -> Entries:
    """A table's nonzero counts as (pair s*A + a, next state, count), sorted by pair then s'."""
    s, a, nxt = np.nonzero(counts)
    return s * counts.shape[1] + a, nxt, np.asarray(counts[s, a, nxt], dtype=np.int64)


def _blocked(
    entries: Entries, n_actions: int, block: tuple[int, int], observe: NDArray[np.int64]
) -> Entries:
    """:func:`metanav.sim.task.block_counts` on entries (:func:`metanav.sim.world.block_hidden` for
    a model's hidden states): a -> b and b -> a removed (any action)."""
    pair, nxt, count = entries
    a, b = block
    state, reached = observe[pair // n_actions], observe[nxt]
    keep = ~(((state == a) & (reached == b)) | ((state == b) & (reached == a)))
    return pair[keep], nxt[keep], count[keep]


def _prepared(entries: Entries, n_states: int, n_actions: int) -> Entries:
    """:meth:`metanav.sim.world.World._set_counts`: an untried pair leaves the agent in place."""
    pair, nxt, count = entries
    tried = np.zeros(n_states * n_actions, dtype=np.bool_)
    tried[pair] = True  # the counts are validated non-negative: nonzero is positive
    untried = np.flatnonzero(~tried)
    pair = np.concatenate((pair, untried))
    nxt = np.concatenate((nxt, untried // n_actions))
    count = np.concatenate((count, np.ones(len(untried), dtype=np.int64)))
    order = np.lexsort((nxt, pair))
    return pair[order], nxt[order], count[order]


# The worlds already compiled, by (table or model object, task): a replication's runs share one.
_WORLDS: dict[tuple[int, Task], tuple[object, _World]] = {}


def _world(table: TransitionTable, task: Task, model: LatentModel | None = None) -> _World:
    dynamics: object = table if model is None else model
    key = (id(dynamics), task)
    cached = _WORLDS.get(key)
    if cached is None or cached[0] is not dynamics:
        if len(_WORLDS) >= 8:
            _WORLDS.clear()
        cached = (dynamics, _World(table, task, model))
        _WORLDS[key] = cached
    return cached[1]


def compiled_run(
    table: TransitionTable,
    task: Task,
    setup: AgentSetup,
    rules: Preset,
    *,
    cost: str,
    n_steps: int,
    world_rng: np.random.Generator,
    decide_rng: np.random.Generator,
    mc_rng: np.random.Generator,
    fake_clock_ns: int | None = None,
    model: LatentModel | None = None,
) -> dict[str, NDArray[np.generic]] | None:
    """The run in the compiled kernel, with the columns of :func:`metanav.sim.loop.run_agent`, or
    None when the kernel does not do this run (see the module docstring).

    The generators are the run's own three streams, unused so far: the kernel takes their
    doubles in the order the Python loop would. ``fake_clock_ns`` (tests, ``cost="wall"``):
    instead of the clock, the i-th reading advances by ``fake_clock_ns * (1 + i % 7)``.
    ``model``: the world steps on the model's hidden states (checked by the caller against the
    table, :func:`metanav.sim.world.check_model`); the agents see the table's states.
    """
    if cost not in ("ops", "wall") or not enabled():
        return None
    params = parameters(setup, rules, task, table.n_actions, cost=cost, fake_clock_ns=fake_clock_ns)
    if params is None:
        return None
    fp, ip = params
    ip[k.I_N_STATES] = table.n_states
    world = _world(table, task, model)
    columns = k.run_kernel(
        fp,
        ip,
        world.succ,
        world.cum,
        world.n_succ,
        world.total,
        world.at,
        world.move,
        world.which,
        world.initial,
        world.observe,
        world_rng.random(n_steps + 1),
        decide_rng.random(n_steps),
        mc_rng.random(n_steps),
        log_loop(),
        int(n_steps),
    )
    state, action, next_state, reward, winner, p_mb, h_mf, h_mb, cost_ops = columns[:9]
    cost_ns, mc_ns, learn_ns = columns[9:]
    if cost == "ops":  # metanav.sim.loop.NOT_MEASURED: the clock was not read
        cost_ns, mc_ns, learn_ns = (np.full(n_steps, -1, dtype=np.int64) for _ in range(3))
    names = np.asarray([e.name for e in setup.experts])
    return {
        "step": np.arange(n_steps, dtype=np.int32),
        "state": state,
        "action": action,
        "next_state": next_state,
        "reward": reward,
        "winner": names[winner],
        "p_mb": p_mb,
        "h_mf": h_mf,
        "h_mb": h_mb,
        "cost_ns": cost_ns,
        "cost_ops": cost_ops,
        "mc_ns": mc_ns,
        "learn_ns": learn_ns,
    }
