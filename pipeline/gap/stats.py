"""The statistics of the reality-gap report: distances, small-count tests, FDR, bootstrap.

The report (:mod:`metanav.pipeline.gap.compare`) sets real trials against the exploration table and
the simulated replications (SPEC, "Replications, figures, reality gap"; the paper's figure 4
compares 10 real runs with 100 simulated ones). Everything here is a pure function of arrays and a
seed:

- :func:`total_variation` and :func:`jensen_shannon` (the JS *distance*, base 2, in [0, 1]);
- :func:`mc_homogeneity` — is a pair's next-state histogram in the trials drawn from the same
  P(.|s, a) as in the exploration? A Monte Carlo version of the exact conditional test of the
  2 x K table (fixed margins: the trial row is a multivariate hypergeometric draw from the pooled
  counts), with the likelihood-ratio G or Pearson's chi-square as statistic. It accounts for the
  exploration's own sampling noise and needs no rule for next states the exploration never saw.
- :func:`mc_goodness_of_fit` — the one-sample alternative: the trials against the exploration's
  P(.|s, a) taken as exact, with a pseudo-count on next states the exploration never saw;
- :func:`compare_dynamics` runs one of them on every (s, a) seen in the trials, with
  Benjamini–Hochberg control of the false discovery rate over the pairs tested;
- :func:`compare_visitation` — state occupancy, real against simulated runs, with a run-level
  permutation test (steps within a run are not independent, runs are);
- :func:`bootstrap_difference` (studentized) and :func:`mean_band` for the curves (the phases of
  expert selection are the simulator's rule, :func:`metanav.sim.phases.phase_timing`).

Monte Carlo p-values are ``(1 + #{T_b >= T_obs}) / (B + 1)``, valid at any count; a pair's draws
come from ``SeedSequence(seed, spawn_key=(s, a))`` so that its p-value does not depend on which
other pairs were tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, get_args

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.spatial.distance import jensenshannon

from metanav.pipeline.errors import GapError, GapOptionError

__all__ = [
    "DynamicsComparison",
    "DynamicsOptions",
    "Interval",
    "VisitationComparison",
    "benjamini_hochberg",
    "bootstrap_difference",
    "compare_dynamics",
    "compare_visitation",
    "jensen_shannon",
    "mc_goodness_of_fit",
    "mc_homogeneity",
    "mean_band",
    "resamples_needed",
    "samples_to_resolve",
    "total_variation",
]

Statistic = Literal["g", "chi2"]
Method = Literal["homogeneity", "goodness-of-fit"]
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Ties between a resampled and the observed statistic must count as "at least as extreme" even
# after floating-point noise, or a discrete test turns anticonservative.
_TIE = 1e-9


# ----------------------------------------------------------------------------------- distances


def _normalise(counts: ArrayLike) -> FloatArray:
    values = np.asarray(counts, dtype=np.float64)
    totals = values.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(totals > 0, values / np.maximum(totals, 1e-300), 0.0))


def total_variation(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """0.5 * sum |p - q| along the last axis (inputs are normalised first); in [0, 1]."""
    return np.asarray(0.5 * np.abs(_normalise(p) - _normalise(q)).sum(axis=-1))


def jensen_shannon(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """The Jensen–Shannon distance (square root of the divergence), base 2: in [0, 1]."""
    return np.asarray(jensenshannon(_normalise(p), _normalise(q), base=2, axis=-1))


# ------------------------------------------------------------------------------------- tests


def _g(observed: FloatArray, expected: FloatArray) -> FloatArray:
    """2 sum O ln(O / E) along the last axis, with 0 ln 0 = 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.where(observed > 0, observed * np.log(observed / expected), 0.0)
    return np.asarray(2.0 * terms.sum(axis=-1))


def _chi2(observed: FloatArray, expected: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.where(expected > 0, (observed - expected) ** 2 / expected, 0.0)
    return np.asarray(terms.sum(axis=-1))


def _statistic(observed: FloatArray, expected: FloatArray, statistic: Statistic) -> FloatArray:
    return _g(observed, expected) if statistic == "g" else _chi2(observed, expected)


def _mc_pvalue(observed: float, resampled: FloatArray) -> float:
    extreme = int(np.count_nonzero(resampled >= observed - _TIE * max(1.0, abs(observed))))
    return (1 + extreme) / (resampled.size + 1)


def mc_goodness_of_fit(
    counts: IntArray,
    probabilities: FloatArray,
    resamples: int,
    rng: np.random.Generator,
    statistic: Statistic = "g",
) -> tuple[float, float]:
    """(statistic, Monte Carlo p-value) of ``counts`` as a multinomial draw from ``probabilities``.

    Valid for any count: the null distribution is sampled, not approximated by chi-square.
    """
    counts = np.asarray(counts, dtype=np.int64)
    probs = _normalise(probabilities)
    if counts.shape != probs.shape or counts.ndim != 1:
        msg = f"counts and probabilities must be 1-D of one length, not {counts.shape!r}"
        raise GapError(msg)
    if np.any((probs == 0) & (counts > 0)):
        msg = "an observed next state has probability 0 under the null; add a pseudo-count"
        raise GapError(msg)
    n = int(counts.sum())
    expected = n * probs
    observed_stat = float(_statistic(counts.astype(np.float64), expected, statistic))
    draws = rng.multinomial(n, probs, size=resamples).astype(np.float64)
    return observed_stat, _mc_pvalue(observed_stat, _statistic(draws, expected, statistic))


def mc_homogeneity(
    trial: IntArray,
    explored: IntArray,
    resamples: int,
    rng: np.random.Generator,
    statistic: Statistic = "g",
) -> tuple[float, float]:
    """(statistic, Monte Carlo p-value) that two next-state histograms share one distribution.

    The conditional test of the 2 x K table given both margins (the exact test of Freeman and
    Halton, sampled): under the null the trial row is a multivariate hypergeometric draw of its
    size from the pooled counts.
    """
    trial = np.asarray(trial, dtype=np.int64)
    explored = np.asarray(explored, dtype=np.int64)
    pooled = trial + explored
    keep = pooled > 0
    trial, explored, pooled = trial[keep], explored[keep], pooled[keep]
    n_trial, n_total = int(trial.sum()), int(pooled.sum())
    if n_trial in (0, n_total) or keep.sum() < 2:
        return 0.0, 1.0  # one empty row, or one next state: the table cannot disagree
    share = n_trial / n_total
    expected = np.stack([share * pooled, (1 - share) * pooled])

    def stat(rows: FloatArray) -> FloatArray:  # rows: (..., K), the trial row
        both = np.stack([rows, pooled - rows], axis=-2)
        return np.asarray(_statistic(both, expected, statistic).sum(axis=-1))

    observed_stat = float(stat(trial.astype(np.float64)))
    draws = rng.multivariate_hypergeometric(pooled, n_trial, size=resamples, method="marginals")
    return observed_stat, _mc_pvalue(observed_stat, stat(draws.astype(np.float64)))


def benjamini_hochberg(pvalues: FloatArray) -> FloatArray:
    """Benjamini–Hochberg adjusted p-values (q-values); reject where q <= the FDR level."""
    pvalues = np.asarray(pvalues, dtype=np.float64)
    if pvalues.size == 0:
        return pvalues
    return np.asarray(stats.false_discovery_control(pvalues, method="bh"))


# ------------------------------------------------------------------------- dynamics per (s, a)


@dataclass(frozen=True)
class DynamicsOptions:
    """How the trials' transitions are tested against the exploration table."""

    #: "homogeneity": two-sample conditional test (default; the exploration is a sample too);
    #: "goodness-of-fit": against the exploration's P(.|s, a) taken as exact.
    method: Method = "homogeneity"
    #: "g" (likelihood ratio) or "chi2" (Pearson).
    statistic: Statistic = "g"
    #: goodness-of-fit only: count added to each next state seen in the trials but never in the
    #: exploration, so that the null gives it a small probability instead of zero.
    pseudo_count: float = 0.5
    #: a pair tried fewer times in the trials is reported but not tested (it could not reach
    #: significance, and would only dilute the FDR control).
    min_count: int = 5
    resamples: int = 9999
    fdr: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        for name, kind in (("method", Method), ("statistic", Statistic)):
            value, allowed = getattr(self, name), get_args(kind)
            if value not in allowed:
                msg = f"{name}={value!r} must be one of {', '.join(allowed)}"
                raise GapOptionError(name, msg)
        if self.min_count < 1:
            msg = f"min_count={self.min_count!r} must be at least 1"
            raise GapOptionError("min_count", msg)
        if not 0 < self.fdr < 1:
            msg = f"fdr={self.fdr!r} must lie strictly between 0 and 1"
            raise GapOptionError("fdr", msg)
        if self.resamples < 99:
            msg = (
                f"resamples={self.resamples!r} must be at least 99 (a Monte Carlo p-value is a "
                "multiple of 1/(resamples + 1))"
            )
            raise GapOptionError("resamples", msg)


@dataclass(frozen=True)
class DynamicsComparison:
    """Per-pair results, ranked by divergence, and the pairs that could not be compared."""

    #: one row per (s, a) seen in the trials and tried in exploration: state, action, n_trial,
    #: n_explored, tv, js, statistic, p, q, flagged, tested, novel (next states never explored).
    pairs: pd.DataFrame
    #: (state, action, next_state, count) reached in the trials, never in the exploration.
    novel: pd.DataFrame
    #: (state, action, n_trial) tried in the trials, never in the exploration.
    unexplored: pd.DataFrame
    options: DynamicsOptions = field(default_factory=DynamicsOptions)
    #: the resamples per pair actually drawn (see :func:`resamples_needed`)
    resamples: int = 0

    @property
    def tested(self) -> int:
        return int(self.pairs["tested"].sum())

    @property
    def flagged(self) -> int:
        return int(self.pairs["flagged"].sum())


def compare_dynamics(
    trial_counts: IntArray, explored_counts: IntArray, options: DynamicsOptions | None = None
) -> DynamicsComparison:
    """Test every (s, a) seen in the trials against the exploration's counts, both (S, A, S)."""
    options = options or DynamicsOptions()
    trial_counts = np.asarray(trial_counts, dtype=np.int64)
    explored_counts = np.asarray(explored_counts, dtype=np.int64)
    if trial_counts.shape != explored_counts.shape:
        msg = (
            f"trial counts of shape {trial_counts.shape!r} do not match the exploration table's "
            f"{explored_counts.shape!r}: the trials were mapped onto another map; map them with "
            "the exploration's states.parquet"
        )
        raise GapError(msg)
    n_trial = trial_counts.sum(axis=2)
    n_explored = explored_counts.sum(axis=2)
    seen = n_trial > 0
    compared = seen & (n_explored > 0)
    if not compared.any():
        raise GapError(_nothing_in_common(n_trial, n_explored))
    un_s, un_a = np.nonzero(seen & (n_explored == 0))
    unexplored = pd.DataFrame(
        {"state": un_s, "action": un_a, "n_trial": n_trial[un_s, un_a]}
    ).sort_values("n_trial", ascending=False, ignore_index=True)
    novel_mask = (trial_counts > 0) & (explored_counts == 0) & compared[:, :, None]
    nv_s, nv_a, nv_s2 = np.nonzero(novel_mask)
    novel = pd.DataFrame(
        {
            "state": nv_s,
            "action": nv_a,
            "next_state": nv_s2,
            "count": trial_counts[nv_s, nv_a, nv_s2],
        }
    )

    s_idx, a_idx = np.nonzero(compared)
    trial_rows = trial_counts[s_idx, a_idx]
    explored_rows = explored_counts[s_idx, a_idx]
    tv = total_variation(trial_rows, explored_rows)
    js = jensen_shannon(trial_rows, explored_rows)
    tested = n_trial[s_idx, a_idx] >= options.min_count
    statistic = np.full(len(s_idx), np.nan)
    pvalue = np.full(len(s_idx), np.nan)
    resamples = resamples_needed(int(tested.sum()), options)
    for i in np.flatnonzero(tested):
        s, a = int(s_idx[i]), int(a_idx[i])
        rng = np.random.default_rng(np.random.SeedSequence(options.seed, spawn_key=(s, a)))
        if options.method == "homogeneity":
            statistic[i], pvalue[i] = mc_homogeneity(
                trial_rows[i], explored_rows[i], resamples, rng, options.statistic
            )
        else:
            null = explored_rows[i] + options.pseudo_count * (
                (trial_rows[i] > 0) & (explored_rows[i] == 0)
            )
            statistic[i], pvalue[i] = mc_goodness_of_fit(
                trial_rows[i], null, resamples, rng, options.statistic
            )
    qvalue = np.full(len(s_idx), np.nan)
    qvalue[tested] = benjamini_hochberg(pvalue[tested])
    novel_per_pair = (novel_mask[s_idx, a_idx]).sum(axis=1)
    resolve = np.array(
        [
            samples_to_resolve(trial_rows[i], explored_rows[i], float(tv[i]))
            for i in range(len(s_idx))
        ],
        dtype=np.int64,
    )
    pairs = pd.DataFrame(
        {
            "state": s_idx.astype(np.int64),
            "action": a_idx.astype(np.int64),
            "n_trial": n_trial[s_idx, a_idx],
            "n_explored": n_explored[s_idx, a_idx],
            "tv": tv,
            "js": js,
            "statistic": statistic,
            "p": pvalue,
            "q": qvalue,
            "flagged": tested & (np.nan_to_num(qvalue, nan=1.0) <= options.fdr),
            "tested": tested,
            "novel": novel_per_pair,
            #: exploration tries still needed for the row to be known to within tv / 2
            "explore_more": np.maximum(resolve - n_explored[s_idx, a_idx], 0),
        }
    )
    pairs = pairs.sort_values(["js", "n_trial"], ascending=[False, False], ignore_index=True)
    return DynamicsComparison(
        pairs=pairs, novel=novel, unexplored=unexplored, options=options, resamples=resamples
    )


def _nothing_in_common(n_trial: IntArray, n_explored: IntArray) -> str:
    """Why no pair of the trials can be compared: no state in common, or no action."""
    if not n_trial.any():
        return (
            "the trials hold no step with a recorded action: the dynamics need (state, action) "
            "pairs; leave them out (compute_gap does when the action column is null)"
        )
    trial_states = np.flatnonzero(n_trial.sum(axis=1) > 0)
    explored_states = np.flatnonzero(n_explored.sum(axis=1) > 0)
    shared = np.intersect1d(trial_states, explored_states)
    if shared.size == 0:
        return (
            f"no (state, action) pair of the trials was tried in the exploration: the trials "
            f"visit states {_listed(trial_states)}, the exploration tried actions only in "
            f"{_listed(explored_states)}, so they share no states; check that both come from "
            "the same arena and map"
        )
    return (
        f"no (state, action) pair of the trials was tried in the exploration, though both visit "
        f"the states {_listed(shared)}: the actions differ; check that both number the actions "
        "alike"
    )


def _listed(states: IntArray, most: int = 10) -> str:
    shown = ", ".join(str(int(s)) for s in states[:most])
    return f"[{shown}{', ...' if states.size > most else ''}]"


def samples_to_resolve(trial: IntArray, explored: IntArray, tv: float) -> int:
    """Exploration tries of a pair, in all, for its table row to be known to within half the
    divergence ``tv`` seen in the trials: the n at which the row's expected sampling error,
    E[TV(p_n, p)] ~ sum_i sqrt(p_i (1 - p_i) / (2 pi n)) (each |p_n,i - p_i| is about half-normal),
    is ``tv / 2``, with p the pooled outcomes of both. Beyond it a divergence that stays is the
    robot's, not the exploration's noise; the report gives it minus the tries already made."""
    pooled = _normalise(np.asarray(trial, np.float64) + np.asarray(explored, np.float64))
    spread = float(np.sqrt(pooled * (1 - pooled)).sum())
    if tv <= 0 or spread == 0:
        return 0
    return math.ceil(spread**2 / (2 * math.pi * (tv / 2) ** 2))


def resamples_needed(tests: int, options: DynamicsOptions) -> int:
    """Monte Carlo resamples per pair: at least ``options.resamples``, and enough that the
    smallest attainable p-value, 1 / (B + 1), is half Benjamini–Hochberg's first threshold
    (fdr / m): with fewer, no pair could ever be flagged however different it is."""
    floor = math.ceil(2 * max(tests, 1) / options.fdr)
    return max(options.resamples, floor)


# ------------------------------------------------------------------------------- occupancy


class VisitationComparison(NamedTuple):
    """State occupancy of the real runs against the simulated ones, pooled over steps."""

    real: FloatArray  # (S,) occupancy distribution of the real runs
    sim: FloatArray  # (S,) of the simulated runs
    tv: float
    js: float
    p: float  # run-level permutation test of the JS distance
    resamples: int


def compare_visitation(
    real_runs: IntArray, sim_runs: IntArray, resamples: int = 9999, seed: int = 0
) -> VisitationComparison:
    """Compare visit counts per run, (R_real, S) against (R_sim, S).

    The test permutes which runs are labelled real (all of them exchangeable under the null);
    the statistic is the JS distance between the pooled occupancies.
    """
    real_runs = np.asarray(real_runs, dtype=np.float64)
    sim_runs = np.asarray(sim_runs, dtype=np.float64)
    if real_runs.ndim != 2 or sim_runs.ndim != 2 or real_runs.shape[1] != sim_runs.shape[1]:
        msg = f"visit counts of shapes {real_runs.shape!r}, {sim_runs.shape!r} do not match"
        raise GapError(msg)
    real, sim = _normalise(real_runs.sum(axis=0)), _normalise(sim_runs.sum(axis=0))
    observed = float(jensen_shannon(real, sim))
    runs = np.concatenate([real_runs, sim_runs])
    n_real, n_all = len(real_runs), len(runs)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    # Each permutation picks n_real runs as "real": a 0/1 mask per resample, then two sums.
    keys = rng.random((resamples, n_all))
    chosen = np.argsort(keys, axis=1)[:, :n_real]
    mask = np.zeros((resamples, n_all))
    np.put_along_axis(mask, chosen, 1.0, axis=1)
    first = mask @ runs
    second = runs.sum(axis=0) - first
    permuted = jensen_shannon(first, second)
    return VisitationComparison(
        real=real,
        sim=sim,
        tv=float(total_variation(real, sim)),
        js=observed,
        p=_mc_pvalue(observed, np.asarray(permuted)),
        resamples=resamples,
    )


# ---------------------------------------------------------------------------------- curves


class Interval(NamedTuple):
    """A difference (real minus simulated) with its bootstrap confidence interval."""

    estimate: float
    low: float
    high: float
    level: float
    resamples: int


def bootstrap_difference(
    real: FloatArray, sim: FloatArray, resamples: int = 10000, level: float = 0.95, seed: int = 0
) -> Interval:
    """mean(real) - mean(sim) with a studentized (bootstrap-t) CI, the groups resampled apart.

    Studentized, not percentile: with the paper's 10 real runs the percentile interval is too
    narrow (its spread is the plug-in one, sqrt((n-1)/n) of the sample's, and it ignores the
    t quantiles); on two samples of one process it covered the true difference of 0 at 91 % for
    a nominal 95 %, the bootstrap-t at 95 % (:mod:`metanav.pipeline.gap.calibrate`). Each resample's
    difference is scaled by its own Welch standard error; resamples whose error is 0 (a group
    drawn as one repeated value) carry no scale and are left out. A group of one run, or no
    usable resample, falls back to the percentile interval.

    Written here because :func:`scipy.stats.bootstrap` has no studentized method (percentile,
    basic and BCa only), and its BCa is no better than the percentile here: on 400 pairs of
    gamma(2, 50) samples of 10 and 100 runs (the same process, so the true difference is 0;
    2000 resamples each), BCa covered 0 at 90.3 %, the percentile at 90.8 % and this
    bootstrap-t at 94.3 % (issue 22, 2026-12-22).
    """
    real = np.asarray(real, dtype=np.float64)
    sim = np.asarray(sim, dtype=np.float64)
    if real.size == 0 or sim.size == 0:
        msg = "a bootstrap difference needs at least one real and one simulated run"
        raise GapError(msg)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    real_draws = real[rng.integers(0, real.size, (resamples, real.size))]
    sim_draws = sim[rng.integers(0, sim.size, (resamples, sim.size))]
    diffs = real_draws.mean(axis=1) - sim_draws.mean(axis=1)
    estimate = float(real.mean() - sim.mean())
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(diffs, [tail, 100 - tail])
    if real.size > 1 and sim.size > 1:
        error = math.sqrt(real.var(ddof=1) / real.size + sim.var(ddof=1) / sim.size)
        errors = np.sqrt(
            real_draws.var(axis=1, ddof=1) / real.size + sim_draws.var(axis=1, ddof=1) / sim.size
        )
        usable = errors > 0
        if error == 0.0:
            low = high = estimate
        elif usable.any():
            t = (diffs[usable] - estimate) / errors[usable]
            t_low, t_high = np.percentile(t, [tail, 100 - tail])
            low, high = estimate - t_high * error, estimate - t_low * error
    return Interval(estimate, float(low), float(high), level, resamples)


def mean_band(
    sim_curves: FloatArray,
    n_real: int,
    resamples: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[FloatArray, FloatArray]:
    """Where the mean of ``n_real`` simulated runs lies with probability ``level``, per column.

    The reference for a real mean curve of ``n_real`` runs: if the robot behaved like the
    simulator, its mean curve would lie in this band at a fraction ``level`` of the steps.
    """
    sim_curves = np.asarray(sim_curves, dtype=np.float64)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))
    tail = (1 - level) / 2 * 100
    # Chunks of resamples keep memory at (chunk, n_real, columns).
    chunk = max(1, 4_000_000 // max(1, n_real * sim_curves.shape[1]))
    means = []
    for start in range(0, resamples, chunk):
        size = min(chunk, resamples - start)
        picks = rng.integers(0, len(sim_curves), (size, n_real))
        means.append(sim_curves[picks].mean(axis=1))
    stacked = np.concatenate(means)
    lows, highs = np.percentile(stacked, [tail, 100 - tail], axis=0)
    return np.asarray(lows), np.asarray(highs)
