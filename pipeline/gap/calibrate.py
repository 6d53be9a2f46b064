"""The null calibration of the reality-gap report: two samples of one process show no gap.

A report that finds a gap must be shown to find none where there is none (issue 15). Here the
simulated runs of one agent are split at random, many times, into a "real" group and a
"simulated" group: both are samples of the same process, so at each repetition

- the bootstrap CI of the real-minus-simulated difference of the final cumulative reward (and
  of the cost) should cover 0 — over the repetitions, at the nominal level;
- the Mann–Whitney and the occupancy permutation tests should reject at about their level;
- the dynamics test (:func:`metanav.pipeline.gap.stats.compare_dynamics`) should flag, over all
  pairs tested, no more than the FDR: under the complete null Benjamini–Hochberg keeps the chance of
  *any* false flag at or below the FDR, and so the share of flagged pairs too.

These are the statistics the report computes (:mod:`metanav.pipeline.gap.compare`, at the end of the
runs), on the same steps (resets and resets rows left out). The dynamics of the "real" group
are set against the transitions of the "simulated" group itself, taken as the exploration:
two samples of one world (against the table that generated the runs, the test would be
conservative, the trials being drawn from the table's own frequencies).

Each repetition draws a disjoint split of the pool from ``SeedSequence(seed, spawn_key=(r,))``;
the repetitions share the pool, so their spread says how stable the rates are for *this* pool.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats

from metanav.core.table import TransitionTable
from metanav.pipeline.errors import GapOptionError
from metanav.pipeline.gap.compare import dynamics_steps, transition_counts
from metanav.pipeline.gap.stats import (
    DynamicsOptions,
    bootstrap_difference,
    compare_dynamics,
    compare_visitation,
)

__all__ = ["CalibrationOptions", "NullCalibration", "null_calibration"]


@dataclass(frozen=True)
class CalibrationOptions:
    """How the pool of simulated runs is split, and how finely each repetition is tested."""

    repetitions: int = 200
    real_runs: int = 10  #: the "real" group's size (the paper's 10 robot runs)
    sim_runs: int | None = None  #: the "simulated" group's (default: the rest of the pool)
    level: float = 0.95
    resamples: int = 2000  #: bootstrap resamples of each difference
    visitation_resamples: int = 999
    #: repetitions that also test the dynamics (the costly part: every pair of every split);
    #: default all
    dynamics_repetitions: int | None = None
    dynamics: DynamicsOptions = field(default_factory=lambda: DynamicsOptions(resamples=999))
    seed: int = 0

    def __post_init__(self) -> None:
        if self.repetitions < 1:
            msg = f"repetitions={self.repetitions!r} must be at least 1"
            raise GapOptionError("repetitions", msg)
        if self.real_runs < 2:
            msg = f"real_runs={self.real_runs!r} must be at least 2 (a bootstrap needs spread)"
            raise GapOptionError("real_runs", msg)


class NullCalibration(NamedTuple):
    """The rates over the repetitions, and one row per repetition (``trials``)."""

    #: share of repetitions whose CI of the final difference covers 0, per quantity
    coverage: dict[str, float]
    #: share of repetitions whose Mann–Whitney p < 1 - level, per quantity
    rank_test_rejections: dict[str, float]
    #: flagged pairs / tested pairs, pooled over the repetitions
    flag_rate: float
    #: share of the repetitions testing the dynamics with at least one flagged pair (under the
    #: complete null, the FDR is this chance; BH keeps it <= fdr)
    any_flag_rate: float
    #: share of repetitions whose occupancy permutation p < 1 - level
    visitation_rejections: float
    pairs_tested: int
    trials: pd.DataFrame

    def summary(self) -> dict[str, Any]:
        """The rates, for printing or metrics."""
        return {
            "coverage": self.coverage,
            "rank_test_rejections": self.rank_test_rejections,
            "flag_rate": self.flag_rate,
            "any_flag_rate": self.any_flag_rate,
            "visitation_rejections": self.visitation_rejections,
            "pairs_tested": self.pairs_tested,
            "repetitions": len(self.trials),
            "dynamics_repetitions": int(self.trials["pairs_tested"].notna().sum()),
        }


def _totals(frame: pd.DataFrame, column: str, runs: NDArray[np.int64]) -> NDArray[np.float64]:
    values = pd.to_numeric(frame[column], errors="coerce").fillna(0.0)
    per_run = values.groupby(frame["run"]).sum()
    return per_run.reindex(runs, fill_value=0.0).to_numpy(np.float64)


def _visits(frame: pd.DataFrame, runs: NDArray[np.int64], n_states: int) -> NDArray[np.int64]:
    counts = pd.crosstab(frame["run"], frame["state"]).reindex(
        index=runs, columns=range(n_states), fill_value=0
    )
    return counts.to_numpy(np.int64)


def null_calibration(
    pool: pd.DataFrame,
    table: TransitionTable,
    options: CalibrationOptions | None = None,
    *,
    costs: tuple[str, ...] = ("cost_ns",),
) -> NullCalibration:
    """Split the runs of ``pool`` (traces of one agent on ``table``, all of one length) into
    "real" and "simulated" groups ``options.repetitions`` times; the report's tests on each.

    ``costs``: the cost columns compared beside the reward (those that are not null).
    """
    options = options or CalibrationOptions()
    n_states, n_actions = table.n_states, table.n_actions
    runs = np.sort(pool["run"].unique()).astype(np.int64)
    n_sim = options.sim_runs if options.sim_runs is not None else len(runs) - options.real_runs
    if options.real_runs + n_sim > len(runs) or n_sim < 2:
        msg = (
            f"real_runs={options.real_runs!r} and sim_runs={n_sim!r} need more runs than the "
            f"pool's {len(runs)}; give a larger pool or smaller groups"
        )
        raise GapOptionError("sim_runs", msg)
    quantities = ["reward", *(c for c in costs if pool[c].notna().any())]
    totals = {q: _totals(pool, q, runs) for q in quantities}
    visits = _visits(pool, runs, n_states)
    kept, _ = dynamics_steps(pool, table)  # as the report: resets are not dynamics
    by_run = dict(list(kept.groupby("run")))
    tail = 1 - options.level
    rows = []
    for rep in range(options.repetitions):
        rng = np.random.default_rng(np.random.SeedSequence(options.seed, spawn_key=(rep,)))
        order = rng.permutation(len(runs))
        real, sim = order[: options.real_runs], order[options.real_runs : options.real_runs + n_sim]
        row: dict[str, Any] = {"repetition": rep}
        for q in quantities:
            interval = bootstrap_difference(
                totals[q][real],
                totals[q][sim],
                options.resamples,
                options.level,
                options.seed + rep,
            )
            test = stats.mannwhitneyu(totals[q][real], totals[q][sim], alternative="two-sided")
            row[f"{q}_difference"] = interval.estimate
            row[f"{q}_covered"] = interval.low <= 0.0 <= interval.high
            row[f"{q}_rank_rejected"] = float(test.pvalue) < tail
        vis = compare_visitation(
            visits[real], visits[sim], options.visitation_resamples, options.seed + rep
        )
        row["visitation_p"] = vis.p

        if options.dynamics_repetitions is None or rep < options.dynamics_repetitions:

            def counts(group: NDArray[np.intp]) -> NDArray[np.int64]:
                frames = [by_run[int(runs[i])] for i in group if int(runs[i]) in by_run]
                return transition_counts(pd.concat(frames), n_states, n_actions)

            dyn = compare_dynamics(counts(real), counts(sim), options.dynamics)
            row["pairs_tested"], row["pairs_flagged"] = dyn.tested, dyn.flagged
        rows.append(row)
    trials = pd.DataFrame(rows)
    dynamics = trials.dropna(subset=["pairs_tested"])
    tested = int(dynamics["pairs_tested"].sum())
    return NullCalibration(
        coverage={q: float(trials[f"{q}_covered"].mean()) for q in quantities},
        rank_test_rejections={q: float(trials[f"{q}_rank_rejected"].mean()) for q in quantities},
        flag_rate=float(trials["pairs_flagged"].sum() / tested) if tested else 0.0,
        any_flag_rate=float((dynamics["pairs_flagged"] > 0).mean()),
        visitation_rejections=float((trials["visitation_p"] < tail).mean()),
        pairs_tested=tested,
        trials=trials,
    )
