"""The compiled run: a whole run of MF, MB and the meta-controller in one numba kernel.

This is the reference loop of :mod:`metanav.sim.loop` with the experts of :mod:`metanav.agents.mf`
and :mod:`metanav.agents.mb`, the meta-controller of :mod:`metanav.agents.metacontroller` and the
criteria of :mod:`metanav.agents.criteria` and :mod:`metanav.agents.arbiters`, written once more
over flat arrays so that a run never leaves native code. The Python modules stay the documentation
of the algorithm; this one follows them operation for operation, in the same floating-point order,
so that a run gives the same trace bit for bit (tests/sim/test_engine.py runs both on the same
seeds):

- random draws are the run's own generators' doubles, drawn beforehand in Python
  (``Generator.random(n)`` gives the same doubles as n calls of ``random()``, and each stream is
  used by one consumer: the world, the decisions, the MC);
- sums follow the reference: Python's left-to-right ``sum`` and ``accumulate`` over floats,
  numpy's pairwise sum in the entropy, numpy's own ``log`` (:mod:`metanav.sim.native`);
- ``math.exp``, ``math.log`` and ``math.erfc`` are the C library's, as in CPython (3.11 on
  Linux; tests/sim/test_engine_criteria.py checks it);
- MC-Rel's and MC-VOI's prediction errors are taken where :class:`metanav.agents.arbiters.Watched`
  takes them: MB's SPE before the experts learn, MF's RPE right after MF learns.

The ``wall`` cost model reads the monotonic clock (:func:`metanav.sim.native.monotonic_ns`, that of
``time.perf_counter_ns``) where the Python loop reads it; a fake clock replaces it in tests, so
that decisions under ``wall`` can be compared with the reference's under the same readings.
What it does not do: experts other than MF and MB, criteria other than the shipped ones.
:mod:`metanav.sim.engine` decides which runs come here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from metanav.agents.arbiters import _INV_SQRT_2PI, _SQRT2
from metanav.agents.mb import compiled_sweeps
from metanav.sim.engine_cache import restore_cache, use_keyed_cache
from metanav.sim.native import monotonic_ns, ufunc_log

__all__ = ["run_kernel"]

# Every function below is cached in a folder keyed on all the sources compiled into the kernel
# (metanav.sim.engine_cache), not on this file alone; the setting is restored at the end of the
# module.
_numba_cache = use_keyed_cache()

_sweeps = compiled_sweeps()  # MB's value iteration, called from the kernel

# Criterion codes (metanav.sim.engine maps the criteria objects to these).
EC, ENTROPY, RANDOM, SINGLE = 0, 1, 2, 3
# ... and those of metanav.agents.arbiters: MC-Rel, MC-VOI, MC-Gate.
RELIABILITY, VOI, GATE = 4, 5, 6
# Clocks: none (cost "ops"), the monotonic clock (cost "wall"), a fake one (tests).
NO_CLOCK, MONOTONIC, FAKE = 0, 1, 2

# Indices of the float and int parameter vectors (metanav.sim.engine fills them).
(F_MF_ALPHA, F_MF_GAMMA, F_MF_TAU, F_MF_RSCALE, F_MB_GAMMA, F_MB_TAU, F_MB_THRESHOLD,
 F_MB_RSCALE, F_MC_ALPHA, F_MC_ETA, F_MC_TAU, F_MC_FLOOR, F_H_SCALE, F_REWARD_VALUE,
 F_MF_QINIT, F_MB_QINIT, N_FLOAT) = range(17)  # fmt: skip
(I_MF_SINGLE, I_MB_SINGLE, I_MB_WINDOW, I_MB_BINARY, I_MB_MAX_SWEEPS, I_MB_IN_PLACE,
 I_MB_PAID_PAIRS, I_MC_ARGMAX, I_MC_SCALED, I_MC_REFRESH_ALL, I_MC_FIRST_BOTH, I_CRITERION,
 I_CRIT_INDEX, I_START_STATE, I_START_VISITED, I_PHANTOM, I_RESET_PAID, I_DISCARD,
 I_REWARD_STATE, I_NEUMAIER, I_N_ACTIONS, I_CLOCK, I_FAKE_TICK, I_TICK,
 N_INT) = range(25)  # fmt: skip
# The map's states the agents see (the world may step on more: a model's hidden states).
I_N_STATES, N_INT = N_INT, N_INT + 1
# The criteria of metanav.agents.arbiters, appended (the indices above keep their values): their
# parameter records (ReliabilityParams, VOIParams, GateParams) and the criteria's own tau, floor.
(F_REL_RPE_RATE, F_REL_SPE_RATE, F_REL_RPE_MAX, F_REL_TO_MB_A, F_REL_TO_MB_B, F_REL_TO_MF_A,
 F_REL_TO_MF_B, F_REL_P_START, F_REL_TAU, F_VOI_PRIOR_VAR, F_VOI_VARIANCE_RATE,
 F_VOI_REWARD_RATE, F_VOI_PRICE, F_GATE_ON, F_GATE_OFF, F_GATE_FLOOR,
 N_FLOAT) = range(N_FLOAT, N_FLOAT + 17)  # fmt: skip


# ------------------------------------------------------------------------------ arithmetic


@njit(cache=True)
def _py_sum(w: NDArray[np.float64], n: int, neumaier: bool) -> float:  # pragma: no cover
    """CPython's ``sum`` of a list of floats (3.12+: Neumaier-compensated)."""
    total = w[0]
    if not neumaier:
        for i in range(1, n):
            total += w[i]
        return float(total)
    c = 0.0
    for i in range(1, n):
        x = w[i]
        t = total + x
        if abs(total) >= abs(x):
            c += (total - t) + x
        else:
            c += (x - t) + total
        total = t
    if c != 0.0 and math.isfinite(c):
        total += c
    return float(total)


@njit(cache=True)
def _pairwise(a: NDArray[np.float64], lo: int, n: int) -> float:  # pragma: no cover
    """numpy's pairwise summation of a[lo:lo+n] (what ``ndarray.sum`` does on a row)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return float(res)
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[lo + i]
            r1 += a[lo + i + 1]
            r2 += a[lo + i + 2]
            r3 += a[lo + i + 3]
            r4 += a[lo + i + 4]
            r5 += a[lo + i + 5]
            r6 += a[lo + i + 6]
            r7 += a[lo + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return float(res)
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@njit(cache=True)
def _entropies(  # noqa: PLR0917 - a compiled kernel takes positional arguments
    loop: NDArray[np.int64],
    probs: NDArray[np.float64],
    floor: float,
    scratch: NDArray[np.float64],
    logs: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:  # pragma: no cover
    """``entropy_bits(probs, floor)`` of an (E, A) block, into ``out`` (E,)."""
    n_experts, n_actions = probs.shape
    n = n_experts * n_actions
    smallest = np.inf
    for e in range(n_experts):
        for a in range(n_actions):
            p = probs[e, a]
            if floor > 0.0:
                p = max(p, floor)
            scratch[e * n_actions + a] = p
            smallest = min(smallest, p)
    positive = smallest > 0.0
    if not positive:
        for i in range(n):
            logs[i] = scratch[i]
            if scratch[i] <= 0.0:
                logs[i] = 1.0
        ufunc_log(loop, logs, logs)
    else:
        ufunc_log(loop, scratch, logs)
    for i in range(n):
        logs[i] = scratch[i] * logs[i] if scratch[i] > 0.0 else 0.0
    for e in range(n_experts):
        out[e] = -_pairwise(logs, e * n_actions, n_actions) / math.log(2.0)


@njit(cache=True)
def _softmax(
    row: NDArray[np.float64],
    tau: float,
    weights: NDArray[np.float64],
    out: NDArray[np.float64],
    neumaier: bool,
) -> None:  # pragma: no cover
    """:func:`metanav.agents.base.softmax` into ``out``."""
    n = row.shape[0]
    top = row[0]
    for i in range(1, n):
        top = max(top, row[i])
    for i in range(n):
        weights[i] = math.exp((row[i] - top) / tau)
    total = _py_sum(weights, n, neumaier)
    for i in range(n):
        out[i] = weights[i] / total


@njit(cache=True)
def _bisect_right(cum: NDArray[np.float64], n: int, x: float) -> int:  # pragma: no cover
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if x < cum[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _softmax_decision(
    row: NDArray[np.float64], tau: float, u: float, cum: NDArray[np.float64],
    out: NDArray[np.float64],
) -> int:  # pragma: no cover  # fmt: skip
    """:func:`metanav.agents.base.softmax_decision`: the action, its distribution into ``out``."""
    n = row.shape[0]
    top = row[0]
    for i in range(1, n):
        top = max(top, row[i])
    acc = 0.0
    for i in range(n):
        out[i] = math.exp((row[i] - top) / tau)
        acc = out[i] if i == 0 else acc + out[i]
        cum[i] = acc
    total = cum[n - 1]
    k: int = min(_bisect_right(cum, n, u * total), n - 1)
    for i in range(n):
        out[i] = out[i] / total
    return k


@njit(cache=True)
def _clock(kind: int, fake: NDArray[np.int64], tick: int) -> int:  # pragma: no cover
    """A clock reading (ns). The fake clock's i-th reading advances by tick * (1 + i % 7)."""
    if kind == MONOTONIC:
        return int(monotonic_ns())
    if kind == FAKE:
        fake[1] += tick * (1 + fake[0] % 7)
        fake[0] += 1
        return int(fake[1])
    return 0


@njit(cache=True, inline="always")
def _apply_due_changes(  # noqa: PLR0917 - a compiled helper takes positional arguments
    change_at: NDArray[np.int64],
    change_move: NDArray[np.int64],
    change_table: NDArray[np.int64],
    t: int,
    next_change: int,
    reward_state: int,
    moved_now: bool,
    table: int,
) -> tuple[int, int, bool, int]:  # pragma: no cover
    """:meth:`metanav.sim.world.World._apply_due_changes`: the changes due by step ``t``, applied in
    order; returns (next change, rewarded state, whether the reward moved at ``t``, table)."""
    while next_change < change_at.shape[0] and change_at[next_change] <= t:
        c = next_change
        next_change += 1
        if change_move[c] >= 0:
            reward_state = change_move[c]
            moved_now = change_at[c] == t
        else:
            table = change_table[c]
    return next_change, reward_state, moved_now, table


# ------------------------------------------------------------------------------ rewarded states


@njit(cache=True)
def _observe(goals: NDArray[np.bool_], single: bool, s2: int, r: float) -> tuple[bool, bool]:
    """:meth:`metanav.agents.base.RewardedStates.observe`: (became rewarded, some state dropped)."""
    was = goals[s2]
    if r > 0.0:
        if was:
            return False, False
        dropped = False
        if single:
            for s in range(goals.shape[0]):
                if goals[s]:
                    dropped = True
                    goals[s] = False
        goals[s2] = True
        return True, dropped
    if was and not single:
        goals[s2] = False
        return False, True
    return False, False


# ------------------------------------------------------------------------------ the criteria of
# metanav.agents.arbiters (MC-Rel, MC-VOI, MC-Gate): their per-run data and what they read of
# the experts


@njit(cache=True)
def _modelled(  # noqa: PLR0917 - a compiled helper takes positional arguments
    binary: bool,
    succ: NDArray[np.int64],
    visits: NDArray[np.int64],
    window: int,
    hist_n: NDArray[np.int64],
    prob: NDArray[np.float64],
    pair: int,
    s2: int,
) -> float:  # pragma: no cover
    """T(s, a, s') of MB's model (``metanav.agents.mb.ModelBased.t``), before it learns the
    transition.

    Outcomes: the row's first n = min(visits, window) slots are the window's next states, so
    the reference's count of s' is how many of them are s' (t = count / n, 0 before the first
    visit). Binary history: the row's first ``hist_n`` slots are the next states seen."""
    if not binary:
        n = min(visits[pair], window)
        if n == 0:
            return 0.0
        count = 0
        for i in range(n):
            if succ[pair, i] == s2:
                count += 1
        return float(count / n)
    for h in range(hist_n[pair]):
        if succ[pair, h] == s2:
            return float(prob[pair, h])  # k / total, as the reference's probs
    return 0.0


@njit(cache=True)
def _reliability_observe(  # noqa: PLR0917 - a compiled helper takes positional arguments
    rel: NDArray[np.float64],
    fp: NDArray[np.float64],
    rpe: float,
    has_rpe: bool,
    spe: float,
    has_spe: bool,
) -> None:  # pragma: no cover
    """:meth:`metanav.agents.arbiters.Reliability.observe` on rel = [filtered |RPE|, filtered SPE,
    P(MB)].

    Python's ``min(x, 1.0)`` and ``max(x, 0.0)`` spelled out (the first argument on a tie)."""
    if has_rpe:
        rel[0] += fp[F_REL_RPE_RATE] * (abs(rpe) - rel[0])
    if has_spe:
        rel[1] += fp[F_REL_SPE_RATE] * (spe - rel[1])
    ratio = rel[0] / fp[F_REL_RPE_MAX]
    chi_mf = 1.0 - (1.0 if ratio > 1.0 else ratio)
    chi_mb = 1.0 - rel[1]
    to_mb = fp[F_REL_TO_MB_A] / (1.0 + math.exp(fp[F_REL_TO_MB_B] * chi_mf))
    to_mf = fp[F_REL_TO_MF_A] / (1.0 + math.exp(fp[F_REL_TO_MF_B] * chi_mb))
    p = rel[2]
    moved = p + to_mb * (1.0 - p) - to_mf * p
    moved = 0.0 if moved < 0.0 else moved
    rel[2] = 1.0 if moved > 1.0 else moved


@njit(cache=True)
def _log_weight(p: float, tau: float) -> float:  # pragma: no cover
    """``metanav.agents.arbiters._log_weight``: tau log p, -inf for p = 0."""
    return tau * math.log(p) if p > 0.0 else -np.inf


@njit(cache=True)
def _information_gain(
    mu: NDArray[np.float64], var: NDArray[np.float64]
) -> float:  # pragma: no cover
    """``information_value(mu, sqrt(var)).max()`` (:mod:`metanav.agents.arbiters`), in its order.

    The best action is the first maximum (a stable argsort of -mu), the second best the first
    maximum of the others; a NaN gain makes the maximum NaN, as numpy's ``max``."""
    n = mu.shape[0]
    first = 0
    for i in range(1, n):
        if mu[i] > mu[first]:
            first = i
    best = mu[first]
    second = best
    if n > 1:
        runner = 1 if first == 0 else 0
        for i in range(n):
            if i != first and mu[i] > mu[runner]:
                runner = i
        second = mu[runner]
    top = -np.inf
    for a in range(n):
        gap = best - second if a == first else best - mu[a]
        sd = np.sqrt(var[a])
        gain = 0.0
        if not sd <= 0.0:
            z = gap / sd
            tail = 0.5 * math.erfc(z / _SQRT2)  # 1 - Phi(z)
            gain = sd * (_INV_SQRT_2PI * math.exp(-0.5 * z * z) - z * tail)
        if math.isnan(gain):
            return gain
        if a == 0 or gain > top:
            top = gain
    return float(top)


# ------------------------------------------------------------------------------ the run


@njit(cache=True)
def run_kernel(  # noqa: PLR0917 - one run, in the reference's order
    fp: NDArray[np.float64],
    ip: NDArray[np.int64],
    succ_w: NDArray[np.int64],
    cum_w: NDArray[np.float64],
    n_succ_w: NDArray[np.int64],
    total_w: NDArray[np.float64],
    change_at: NDArray[np.int64],
    change_move: NDArray[np.int64],
    change_table: NDArray[np.int64],
    initial: NDArray[np.int64],
    observe: NDArray[np.int64],
    u_world: NDArray[np.float64],
    u_decide: NDArray[np.float64],
    u_mc: NDArray[np.float64],
    loop: NDArray[np.int64],
    n_steps: int,
) -> tuple[
    NDArray[np.int32], NDArray[np.int8], NDArray[np.int32], NDArray[np.float64],
    NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
    NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
]:  # pragma: no cover  # fmt: skip
    """One run; returns (state, action, next_state, reward, winner, p_mb, h_mf, h_mb,
    cost_ops, cost_ns, mc_ns, learn_ns), one entry per step. Experts: 0 = MF, 1 = MB.

    The world steps on its own states (``succ_w``'s rows are hidden state x action) and the
    agents see ``observe[hidden]``: the identity for the paper's table, a model's map states
    otherwise (:class:`metanav.core.model.LatentModel`); ``initial`` and the start are hidden.

    The clock is read where the Python loop reads it, as often: around the MC's work, around
    each inference alone, around the learning."""
    n_actions = ip[I_N_ACTIONS]
    n_states = ip[I_N_STATES]
    n_pairs = n_states * n_actions
    neumaier = ip[I_NEUMAIER] != 0

    # ---- the world (metanav.sim.world.World)
    w_table = 0
    w_reward_state = ip[I_REWARD_STATE]
    w_next_change = 0
    w_paid = False
    w_moved_now = False
    w_t = 0
    iw = 0
    n_initial = initial.shape[0]
    start = ip[I_START_STATE]
    if start < 0:
        hidden = initial[int(u_world[iw] * n_initial)]
        iw += 1
    else:
        hidden = start
    state = observe[hidden]
    next_hidden = hidden
    # World._apply_due_changes at t = 0
    w_next_change, w_reward_state, w_moved_now, w_table = _apply_due_changes(
        change_at, change_move, change_table, w_t,
        w_next_change, w_reward_state, w_moved_now, w_table,
    )  # fmt: skip

    # ---- MF (metanav.agents.mf.ModelFree)
    mf_alpha, mf_gamma, mf_tau = fp[F_MF_ALPHA], fp[F_MF_GAMMA], fp[F_MF_TAU]
    mf_rscale = fp[F_MF_RSCALE]
    mf_single = ip[I_MF_SINGLE] != 0
    mf_q = np.full((n_states, n_actions), fp[F_MF_QINIT])
    mf_goals = np.zeros(n_states, dtype=np.bool_)

    # ---- MB (metanav.agents.mb.ModelBased)
    mb_gamma, mb_tau, mb_threshold = fp[F_MB_GAMMA], fp[F_MB_TAU], fp[F_MB_THRESHOLD]
    mb_rscale = fp[F_MB_RSCALE]
    mb_single = ip[I_MB_SINGLE] != 0
    window = ip[I_MB_WINDOW]
    binary = ip[I_MB_BINARY] != 0
    max_sweeps = ip[I_MB_MAX_SWEEPS]
    in_place = ip[I_MB_IN_PLACE] != 0
    paid_pairs = ip[I_MB_PAID_PAIRS] != 0
    mb_q = np.full((n_states, n_actions), fp[F_MB_QINIT])
    mb_w = np.empty(n_states)  # the sweeps' scratch (metanav.agents.mb._sweeps)
    mb_seen = np.zeros(n_states + 1, dtype=np.int64)
    mb_goals = np.zeros(n_states, dtype=np.bool_)
    arrival_reward = np.zeros(n_states)
    paid_goal = np.full(n_pairs, -1, dtype=np.int64)
    # Per-run memory is O(pairs x window): no (pairs, states) array. The window of outcomes is
    # T's row itself (each slot weighs 1/n), so the reference's counts are not kept; a binary
    # history lives in the slot of its next state in succ (hist_bits), as wide as succ.
    outcomes = np.zeros((n_pairs, window), dtype=np.int64)
    visits = np.zeros(n_pairs, dtype=np.int64)
    used = np.zeros(n_pairs, dtype=np.int64)  # the slots of each pair's row in use
    hist_bits = np.zeros((n_pairs, window if binary else 0), dtype=np.int64)
    hist_n = np.zeros(n_pairs, dtype=np.int64)
    state_order = np.zeros(n_states, dtype=np.int64)
    n_order = 0
    action_order = np.zeros((n_states, n_actions), dtype=np.int64)
    n_action_order = np.zeros(n_states, dtype=np.int64)
    pairs = np.zeros(n_pairs, dtype=np.int64)
    pair_state = np.zeros(n_pairs, dtype=np.int64)  # the state of pairs[i]
    n_sweep_pairs = 0
    pairs_dirty = True
    succ = outcomes if not binary else np.zeros((n_pairs, window), dtype=np.int64)
    prob = np.zeros((n_pairs, window))
    no_state_reward = np.zeros(n_states)
    no_pair_reward = np.zeros(n_pairs)
    pair_reward = np.zeros(n_pairs)  # 0 but for the credited pairs
    credited = np.zeros(n_pairs, dtype=np.int64)  # the pairs with a paid goal, in any order
    n_credited = 0
    mask = (1 << window) - 1

    # ---- the MC (metanav.agents.metacontroller.MetaController)
    mc_alpha, mc_eta, mc_tau, floor = fp[F_MC_ALPHA], fp[F_MC_ETA], fp[F_MC_TAU], fp[F_MC_FLOOR]
    h_scale = fp[F_H_SCALE]
    argmax = ip[I_MC_ARGMAX] != 0
    scaled = ip[I_MC_SCALED] != 0
    refresh_all = ip[I_MC_REFRESH_ALL] != 0
    first_both = ip[I_MC_FIRST_BOTH] != 0
    criterion = ip[I_CRITERION]
    crit_index = ip[I_CRIT_INDEX]
    mc_probs = np.full((n_states, 2, n_actions), 1.0 / n_actions)
    mc_time = np.zeros((n_states, 2))
    visited = np.zeros(n_states, dtype=np.bool_)
    reward_value = fp[F_REWARD_VALUE]
    reset_paid = ip[I_RESET_PAID] != 0
    discard = ip[I_DISCARD] != 0
    learn_resets = not reset_paid

    # ---- the criteria of metanav.agents.arbiters: MC-Rel's [filtered |RPE|, filtered SPE, P(MB)],
    # MC-VOI's per-pair variance of MF's Q and R-bar, MC-Gate's per-state hand-over
    observes = criterion in (RELIABILITY, VOI)  # metanav.agents.arbiters.Watched
    rel = np.array([0.0, 0.0, fp[F_REL_P_START]])
    rel_tau = fp[F_REL_TAU]
    voi_var = np.full((n_states, n_actions), fp[F_VOI_PRIOR_VAR])
    voi_rbar = 0.0
    voi_variance_rate, voi_reward_rate = fp[F_VOI_VARIANCE_RATE], fp[F_VOI_REWARD_RATE]
    voi_price = fp[F_VOI_PRICE]
    gate_mb_on = np.zeros(n_states, dtype=np.bool_)
    gate_on, gate_off, gate_floor = fp[F_GATE_ON], fp[F_GATE_OFF], fp[F_GATE_FLOOR]
    gate_policy = np.empty((1, n_actions))
    gate_scratch = np.empty(n_actions)
    gate_logs = np.empty(n_actions)
    gate_h = np.empty(1)
    rpe = spe = before = 0.0
    has_rpe = has_spe = False

    # scratch
    scratch = np.empty(2 * n_actions)
    logs = np.empty(2 * n_actions)
    entropy = np.empty(2)
    values = np.empty(2)
    chances = np.empty(2)
    weights = np.empty(max(n_actions, 2))
    policy = np.empty(n_actions)
    decision = np.empty(n_actions)
    cum = np.empty(n_actions)
    cum2 = np.empty(2)
    costs = np.zeros(2)
    run = np.empty(2, dtype=np.int64)

    out_state = np.empty(n_steps, dtype=np.int32)
    out_action = np.empty(n_steps, dtype=np.int8)
    out_next = np.empty(n_steps, dtype=np.int32)
    out_reward = np.empty(n_steps)
    out_winner = np.empty(n_steps, dtype=np.int64)
    out_p_mb = np.empty(n_steps)
    out_h_mf = np.empty(n_steps)
    out_h_mb = np.empty(n_steps)
    out_ops = np.empty(n_steps, dtype=np.int64)
    out_cost_ns = np.empty(n_steps, dtype=np.int64)
    out_mc_ns = np.empty(n_steps, dtype=np.int64)
    out_learn_ns = np.empty(n_steps, dtype=np.int64)
    imc = 0
    clock = ip[I_CLOCK]
    wall = clock != NO_CLOCK
    fake = np.zeros(2, dtype=np.int64)
    fake_tick = ip[I_FAKE_TICK]
    tick = max(ip[I_TICK], 1)  # the resolution of the clock the MC reads
    mc_ns = cost_ns = 0

    phantom = ip[I_PHANTOM] != 0
    if ip[I_START_VISITED] != 0:
        visited[state] = True

    for step in range(-1 if phantom else 0, n_steps):
        if step >= 0:
            # -------- arbitration (MetaController.arbitrate)
            began = _clock(clock, fake, fake_tick)
            if refresh_all:
                _softmax(mf_q[state], mf_tau, weights, policy, neumaier)
                for i in range(n_actions):
                    mc_probs[state, 0, i] = mc_probs[state, 0, i] * (1.0 - mc_alpha)
                    mc_probs[state, 0, i] = mc_probs[state, 0, i] + mc_alpha * policy[i]
                _softmax(mb_q[state], mb_tau, weights, policy, neumaier)
                for i in range(n_actions):
                    mc_probs[state, 1, i] = mc_probs[state, 1, i] * (1.0 - mc_alpha)
                    mc_probs[state, 1, i] = mc_probs[state, 1, i] + mc_alpha * policy[i]
            _entropies(loop, mc_probs[state], floor, scratch, logs, entropy)
            if criterion == EC:
                weight = math.exp(-mc_eta * entropy[0])
                t0, t1 = mc_time[state, 0], mc_time[state, 1]
                if scaled:
                    longest = max(t0, t1)
                    if longest > 0.0:
                        t0, t1 = t0 / longest, t1 / longest
                    else:
                        t0, t1 = 0.0, 0.0
                values[0] = -(entropy[0] * h_scale + weight * t0)
                values[1] = -(entropy[1] * h_scale + weight * t1)
            elif criterion == ENTROPY:
                values[0] = -entropy[0] * h_scale
                values[1] = -entropy[1] * h_scale
            elif criterion == RANDOM:
                values[0] = 0.0
                values[1] = 0.0
            elif criterion == RELIABILITY:  # arbiters.Reliability.values
                values[0] = _log_weight(1.0 - rel[2], rel_tau)
                values[1] = _log_weight(rel[2], rel_tau)
            elif criterion == VOI:  # arbiters.ValueOfInformation.values
                gain = _information_gain(mf_q[state], voi_var[state])
                t0, t1 = mc_time[state, 0], mc_time[state, 1]
                longest = t1 if t1 > t0 else t0
                share = t1 / longest if longest > 0.0 else 0.0
                values[0] = 0.0
                values[1] = gain - voi_price * voi_rbar * share
            elif criterion == GATE:  # arbiters.EntropyGate.locate, then its values
                _softmax(mf_q[state], mf_tau, weights, gate_policy[0], neumaier)
                _entropies(loop, gate_policy, gate_floor, gate_scratch, gate_logs, gate_h)
                if gate_mb_on[state]:
                    gate_mb_on[state] = gate_h[0] >= gate_off
                else:
                    gate_mb_on[state] = gate_h[0] > gate_on
                values[0] = -np.inf if gate_mb_on[state] else 0.0
                values[1] = 0.0 if gate_mb_on[state] else -np.inf
            else:
                values[0] = -np.inf
                values[1] = -np.inf
                values[crit_index] = 0.0
            if not argmax:
                _softmax(values, mc_tau, weights, chances, neumaier)
            else:
                best = max(values[0], values[1])
                ties = (values[0] == best) + (values[1] == best)
                chances[0] = (values[0] == best) / ties
                chances[1] = (values[1] == best) / ties
            top = max(chances[0], chances[1])
            if top < 1.0:
                cum2[0] = chances[0]
                cum2[1] = chances[0] + chances[1]
                winner = min(_bisect_right(cum2, 2, u_mc[imc] * cum2[1]), 1)
                imc += 1
            else:
                winner = 0 if chances[0] == top else 1
            n_run = 1
            run[0] = winner
            if first_both and not visited[state]:
                other = 1 - winner
                if values[other] > -np.inf:
                    run[1] = other
                    n_run = 2
            visited[state] = True
            mc_ns = _clock(clock, fake, fake_tick) - began

            # -------- inference (the winner's, and on a public first visit the other's)
            cost_ops = cost_ns = 0
            for j in range(n_run):
                k = run[j]
                started = _clock(clock, fake, fake_tick)
                if k == 0:
                    ops = 1
                else:
                    if pairs_dirty:
                        n_sweep_pairs = 0
                        for oi in range(n_order):
                            s = state_order[oi]
                            if mb_goals[s]:
                                continue
                            for ai in range(n_action_order[s]):
                                pairs[n_sweep_pairs] = s * n_actions + action_order[s, ai]
                                pair_state[n_sweep_pairs] = s
                                n_sweep_pairs += 1
                        pairs_dirty = False
                    if not paid_pairs:
                        ops = _sweeps(mb_q, succ, prob, used, arrival_reward, no_pair_reward,
                                      pairs[:n_sweep_pairs], pair_state[:n_sweep_pairs],
                                      mb_gamma, mb_threshold,
                                      max_sweeps, in_place, mb_w, mb_seen)  # fmt: skip
                    else:
                        for ci in range(n_credited):
                            p = credited[ci]
                            g = paid_goal[p]
                            tp = 0.0
                            for h in range(hist_n[p]):
                                if succ[p, h] == g:
                                    tp = prob[p, h]
                            pair_reward[p] = tp * arrival_reward[g]
                        ops = _sweeps(mb_q, succ, prob, used, no_state_reward, pair_reward,
                                      pairs[:n_sweep_pairs], pair_state[:n_sweep_pairs],
                                      mb_gamma, mb_threshold,
                                      max_sweeps, in_place, mb_w, mb_seen)  # fmt: skip
                elapsed = _clock(clock, fake, fake_tick) - started
                cost_ns += elapsed
                cost_ops += ops
                costs[k] = (elapsed - elapsed % tick) * 1e-9 if wall else float(ops)

            # -------- decision (the winner's softmax)
            if winner == 0:
                action = _softmax_decision(mf_q[state], mf_tau, u_decide[step], cum, decision)
            else:
                action = _softmax_decision(mb_q[state], mb_tau, u_decide[step], cum, decision)
            began = _clock(clock, fake, fake_tick)
            for j in range(n_run):
                k = run[j]
                mc_time[state, k] = (1.0 - mc_alpha) * mc_time[state, k] + mc_alpha * costs[k]
            if not refresh_all:
                for i in range(n_actions):
                    mc_probs[state, winner, i] = mc_probs[state, winner, i] * (1.0 - mc_alpha)
                    mc_probs[state, winner, i] = mc_probs[state, winner, i] + mc_alpha * decision[i]
            mc_ns += _clock(clock, fake, fake_tick) - began

            # -------- the world's step (World.step)
            resets = w_paid if reset_paid else state == w_reward_state
            if resets:
                next_hidden = initial[int(u_world[iw] * n_initial)]
                iw += 1
                reward = 0.0
            else:
                pair = hidden * n_actions + action
                ns = n_succ_w[w_table, pair]
                kk = _bisect_right(cum_w[w_table, pair], ns, u_world[iw] * total_w[w_table, pair])
                iw += 1
                next_hidden = succ_w[w_table, pair, min(kk, ns - 1)]
            next_state = observe[next_hidden]
            if not resets:
                reward = reward_value if next_state == w_reward_state else 0.0
                if w_moved_now and discard:
                    reward = 0.0
            w_paid = reward > 0.0
            w_t += 1
            w_moved_now = False
            w_next_change, w_reward_state, w_moved_now, w_table = _apply_due_changes(
                change_at, change_move, change_table, w_t,
                w_next_change, w_reward_state, w_moved_now, w_table,
            )  # fmt: skip
            learn = learn_resets or not resets
            s, a, s2, r = state, action, next_state, reward
        else:  # the public code's phantom transition (0, 0, 0, 0.0), learned before anything
            learn = True
            s, a, s2, r = 0, 0, 0, 0.0
            winner, cost_ops, action, next_state, reward = 0, 0, 0, 0, 0.0

        # -------- learning: every expert, from the executed transition
        began = _clock(clock, fake, fake_tick) if step >= 0 else 0
        if learn:
            if observes:  # arbiters.Watched.learn: MB's SPE before it learns, MF's Q before
                has_spe = not mb_goals[s]
                if has_spe:
                    spe = 1.0 - _modelled(binary, succ, visits, window, hist_n, prob,
                                          s * n_actions + a, s2)  # fmt: skip
                has_rpe = not mf_goals[s]
                before = mf_q[s, a]
            # MF (ModelFree.learn)
            if not mf_goals[s]:
                became, _ = _observe(mf_goals, mf_single, s2, r)
                if became:
                    for i in range(n_actions):
                        mf_q[s2, i] = 0.0
                best = mf_q[s2, 0]
                for i in range(1, n_actions):
                    best = max(best, mf_q[s2, i])
                target = mf_rscale * r + mf_gamma * best
                mf_q[s, a] += mf_alpha * (target - mf_q[s, a])
            if observes:  # ... and the criterion observes the prediction errors
                rpe = (mf_q[s, a] - before) / mf_alpha if has_rpe else 0.0
                if criterion == RELIABILITY:
                    _reliability_observe(rel, fp, rpe, has_rpe, spe, has_spe)
                elif has_rpe:  # ValueOfInformation.observe
                    voi_var[s, a] += voi_variance_rate * (rpe * rpe - voi_var[s, a])
                    voi_rbar += voi_reward_rate * (r - voi_rbar)
            # MB (ModelBased.learn)
            if not mb_goals[s]:
                became, dropped = _observe(mb_goals, mb_single, s2, r)
                if became:
                    for i in range(n_actions):
                        mb_q[s2, i] = 0.0
                    # _erase(s2)
                    for p in range(s2 * n_actions, (s2 + 1) * n_actions):
                        outcomes[p, :] = 0
                        prob[p, :] = 0.0
                        hist_n[p] = 0
                        visits[p] = 0
                        used[p] = 0
                        paid_goal[p] = -1
                        pair_reward[p] = 0.0
                    kept = 0
                    for ci in range(n_credited):
                        if paid_goal[credited[ci]] >= 0:
                            credited[kept] = credited[ci]
                            kept += 1
                    n_credited = kept
                    if n_action_order[s2] > 0:
                        for oi in range(n_order):
                            if state_order[oi] == s2:
                                for oj in range(oi, n_order - 1):
                                    state_order[oj] = state_order[oj + 1]
                                n_order -= 1
                                break
                        n_action_order[s2] = 0
                if became or dropped:
                    pairs_dirty = True
                pair = s * n_actions + a
                arrival_reward[s2] = mb_rscale * r
                if r > 0.0:
                    if paid_goal[pair] < 0:
                        credited[n_credited] = pair
                        n_credited += 1
                    paid_goal[pair] = s2
                if visits[pair] == 0:
                    if n_action_order[s] == 0:
                        state_order[n_order] = s
                        n_order += 1
                    action_order[s, n_action_order[s]] = a
                    n_action_order[s] += 1
                    pairs_dirty = True
                if not binary:
                    v = visits[pair]
                    slot = v % window
                    outcomes[pair, slot] = s2
                    v += 1
                    visits[pair] = v
                    n = min(v, window)
                    used[pair] = n
                    for i in range(n):
                        prob[pair, i] = 1.0 / n
                else:
                    # succ[pair, :hist_n] are the observed next states, in first-seen order
                    found = -1
                    for h in range(hist_n[pair]):
                        if succ[pair, h] == s2:
                            found = h
                    if found < 0:
                        k = hist_n[pair]
                        if k == succ.shape[1]:  # more next states seen than the arrays' width
                            grown_succ = np.zeros((n_pairs, k + 1), dtype=np.int64)
                            grown_prob = np.zeros((n_pairs, k + 1))
                            grown_bits = np.zeros((n_pairs, k + 1), dtype=np.int64)
                            grown_succ[:, :k] = succ
                            grown_prob[:, :k] = prob
                            grown_bits[:, :k] = hist_bits
                            succ, prob, hist_bits = grown_succ, grown_prob, grown_bits
                        succ[pair, k] = s2
                        hist_bits[pair, k] = 1
                        hist_n[pair] = k + 1
                    else:
                        for h in range(hist_n[pair]):
                            hit = 1 if succ[pair, h] == s2 else 0
                            hist_bits[pair, h] = ((hist_bits[pair, h] << 1) | hit) & mask
                    visits[pair] += 1
                    k = hist_n[pair]
                    total = 0
                    for h in range(k):
                        total += _popcount(hist_bits[pair, h])
                    used[pair] = k
                    for h in range(k):
                        prob[pair, h] = _popcount(hist_bits[pair, h]) / total

        if step >= 0:
            out_state[step] = state
            out_action[step] = action
            out_next[step] = next_state
            out_reward[step] = reward
            out_winner[step] = winner
            out_p_mb[step] = chances[1]
            out_h_mf[step] = entropy[0]
            out_h_mb[step] = entropy[1]
            out_ops[step] = cost_ops
            out_learn_ns[step] = _clock(clock, fake, fake_tick) - began
            out_cost_ns[step] = cost_ns
            out_mc_ns[step] = mc_ns
            state = next_state
            hidden = next_hidden
    return (out_state, out_action, out_next, out_reward, out_winner, out_p_mb, out_h_mf,
            out_h_mb, out_ops, out_cost_ns, out_mc_ns, out_learn_ns)  # fmt: skip


@njit(cache=True)
def _popcount(x: int) -> int:  # pragma: no cover
    count = 0
    while x:
        x &= x - 1
        count += 1
    return int(count)


restore_cache(_numba_cache)  # the decorators above have chosen their cache folder
