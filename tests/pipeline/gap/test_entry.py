"""The entry side of a state: the last state before it, and the outcomes re-weighted to it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from metanav.pipeline.gap.entry import NOWHERE, entered_from, entry_effects


def _frame(states: list[int], rewards: list[float] | None = None, run: int = 0) -> pd.DataFrame:
    """A run's steps from the sequence of states it stood in (action 0 throughout)."""
    n = len(states) - 1
    return pd.DataFrame(
        {
            "run": run,
            "step": np.arange(n),
            "state": states[:-1],
            "action": 0,
            "next_state": states[1:],
            "reward": rewards if rewards is not None else [0.0] * n,
        }
    )


def test_entered_from_is_the_last_other_state_and_nowhere_after_a_reset() -> None:
    # 0 -> 1 -> 1 (bump) -> 2 (paid) -> 0 (the reset) -> 1
    frame = _frame([0, 1, 1, 2, 0, 1], rewards=[0, 0, 1, 0, 0])
    assert entered_from(frame).tolist() == [NOWHERE, 0, 0, 1, NOWHERE]
    two = pd.concat([_frame([0, 1, 2]), _frame([2, 1, 0], run=1)], ignore_index=True)
    assert entered_from(two).tolist() == [NOWHERE, 0, NOWHERE, 2]  # a new run enters anew


def test_outcomes_re_weighted_to_the_trials_entry_side() -> None:
    # Exploration: in state 1, entered from 0 the action leads to 2 (3 times), entered from 2
    # it leads to 0 (once) or 2 (once): pooled, 2 at 4/5, 0 at 1/5.
    exploration = pd.concat(
        [_frame([0, 1, 2]), _frame([0, 1, 2], run=1), _frame([0, 1, 2], run=2),
         _frame([2, 1, 0], run=3), _frame([2, 1, 2], run=4)],
        ignore_index=True,
    )  # fmt: skip
    # Trials: always entered from 0, always to 2
    trials = pd.concat([_frame([0, 1, 2], run=r) for r in range(4)], ignore_index=True)
    pairs = pd.DataFrame({"state": [1], "action": [0]})
    effects = entry_effects(trials, exploration, pairs, n_states=3)
    row = effects.iloc[0]
    assert (row["n_trial"], row["n_explored"]) == (4, 5)
    assert row["tv_pooled"] == pytest.approx(0.2)  # 2 at 1 against 4/5
    assert row["tv_entry"] == pytest.approx(0.0)  # from 0, the exploration went to 2 only
    assert (row["trial_side"], row["trial_side_share"]) == (0, 1.0)
    assert row["explored_side_share"] == pytest.approx(3 / 5)
    assert row["covered"] == 1.0
