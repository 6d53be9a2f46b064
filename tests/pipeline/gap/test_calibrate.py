"""The null calibration: simulated runs split in two show no gap, at the tests' nominal rates."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from metanav.core.table import TransitionTable
from metanav.pipeline.errors import GapOptionError
from metanav.pipeline.gap.calibrate import CalibrationOptions, null_calibration
from metanav.pipeline.gap.stats import DynamicsOptions
from metanav.sim.loop import run_agent
from metanav.sim.task import Task

# A 3 x 3 room, the paper's 8 allocentric actions: a move succeeds 3 times in 4 (else the robot
# bumps and stays); toward a wall it always stays. Start in a corner, reward in the other.
SIDE, N_ACTIONS = 3, 8
DIRECTIONS = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]


def _room() -> TransitionTable:
    n = SIDE * SIDE
    counts = np.zeros((n, N_ACTIONS, n), dtype=np.int64)
    for s in range(n):
        x, y = s % SIDE, s // SIDE
        for a, (dx, dy) in enumerate(DIRECTIONS):
            if 0 <= x + dx < SIDE and 0 <= y + dy < SIDE:
                counts[s, a, (y + dy) * SIDE + x + dx] = 15
                counts[s, a, s] = 5
            else:
                counts[s, a, s] = 20
    return TransitionTable(counts=counts)


@pytest.fixture(scope="module")
def pool() -> tuple[pd.DataFrame, TransitionTable]:
    """80 MC-EC runs of 200 actions (counted cost: bit-for-bit repeatable from the seeds)."""
    table = _room()
    task = Task(steps=200, initial_states=(0,), reward_state=SIDE * SIDE - 1)
    frames = []
    for run in range(80):
        seed = np.random.SeedSequence(15, spawn_key=(run,))
        frame = pd.DataFrame(run_agent(table, task, "MC-EC", cost="ops", seed=seed))
        frames.append(frame.assign(run=run))
    return pd.concat(frames, ignore_index=True), table


def test_two_samples_of_one_process_show_no_gap(
    pool: tuple[pd.DataFrame, TransitionTable], capsys: pytest.CaptureFixture[str]
) -> None:
    frame, table = pool
    options = CalibrationOptions(
        repetitions=200,
        real_runs=10,
        resamples=999,
        visitation_resamples=199,
        dynamics=DynamicsOptions(resamples=999, seed=1),
        dynamics_repetitions=20,
        seed=2,
    )
    calibration = null_calibration(frame, table, options, costs=("cost_ops",))
    summary = calibration.summary()
    with capsys.disabled():
        print(f"\nnull calibration (10 vs 70 of 80 MC-EC runs, 200 splits): {summary}")
    assert summary["repetitions"] == 200
    assert summary["dynamics_repetitions"] == 20
    # Coverage of 0 by the 95 % CIs of the final reward and cost: 95 % +- 4 points (200
    # splits: a binomial sd of 1.5 points). The percentile bootstrap, before, covered ~91 %.
    for quantity in ("reward", "cost_ops"):
        assert 0.91 <= calibration.coverage[quantity] <= 0.99, quantity
        assert calibration.rank_test_rejections[quantity] <= 0.09, quantity
    assert calibration.visitation_rejections <= 0.09
    # dynamics: every pair tested under the null; the share flagged at most the FDR, and so
    # is the chance of any flag in a split (Benjamini–Hochberg under the complete null)
    assert calibration.pairs_tested >= 20 * 50
    assert calibration.flag_rate <= 0.05
    assert calibration.any_flag_rate <= 0.05
    # the same seeds, the same splits and the same numbers
    again = null_calibration(
        frame, table, CalibrationOptions(**{**vars(options), "repetitions": 5}),
        costs=("cost_ops",),
    )  # fmt: skip
    pd.testing.assert_frame_equal(again.trials, calibration.trials.head(5), check_dtype=False)


def test_calibration_refuses_groups_larger_than_the_pool(
    pool: tuple[pd.DataFrame, TransitionTable],
) -> None:
    frame, table = pool
    with pytest.raises(GapOptionError, match=r"real_runs=10 and sim_runs=75 need more runs than "
                       r"the pool's 80"):  # fmt: skip
        null_calibration(frame, table, CalibrationOptions(sim_runs=75))
    with pytest.raises(GapOptionError, match=r"real_runs=1 must be at least 2"):
        CalibrationOptions(real_runs=1)
