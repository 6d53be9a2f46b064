"""Where the table is wrong: a state's outcomes depend on the side it was entered from.

A topological state is a region, and a robot's action from it starts wherever in the region the
robot stands; the table averages over those positions with the weights of the exploration.
Under a policy the robot enters a state from fewer sides than under random exploration (on a
route to the goal, always from the previous state of the route; after the reset, from the
start), so its outcomes follow the exploration's *from that side*, not the average. Issue 15's
stand-in: the exploration stood in the gate state 21 mostly after stepping back from the goal
24 (where a diagonal move re-enters 24), the trials always after arriving from 18 (where only the
straight move does).

The entry side is the last state before the current one (a reset counts as entering from
nowhere, ``-1``). For each pair (s, a) this module sets the trials' outcomes against

- the exploration's pooled outcomes (what the table says), and
- the exploration's outcomes re-weighted to the trials' mix of entry sides (what the table would
  say if it kept the entry side), where the exploration saw that side;

a pair whose divergence mostly vanishes once re-weighted is a gap of the abstraction, located:
the report names it and the side. Needs the exploration's steps in order (``steps.parquet`` of
``metanav transitions``, beside the table) and the trials' actions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from metanav.pipeline.gap.stats import total_variation

__all__ = ["STEPS_FILE", "entered_from", "entry_effects", "read_exploration_steps"]

STEPS_FILE = "steps.parquet"
NOWHERE = -1  #: the entry side of a start or of a reset


def read_exploration_steps(table_dir: Path) -> pd.DataFrame | None:
    """The exploration's steps in order (state, action, next_state), or None where absent."""
    table_dir = Path(table_dir)
    path = (table_dir if table_dir.is_dir() else table_dir.parent) / STEPS_FILE
    if not path.exists():
        return None
    frame = pd.read_parquet(path, columns=["state", "action", "next_state"])
    frame = frame.dropna().astype(np.int64)
    return frame.assign(run=0, step=np.arange(len(frame)), reward=0.0)


def entered_from(frame: pd.DataFrame) -> NDArray[np.int64]:
    """Per step of ``frame`` (run, step, state, next_state, reward; sorted), the state the robot
    entered its current state from: the last different state, ``NOWHERE`` after a reset or at
    the start of a run. A reset is the step after a paid one (the experimenter's hand)."""
    states = frame["state"].to_numpy(np.int64)
    nexts = frame["next_state"].to_numpy(np.int64)
    runs = frame["run"].to_numpy(np.int64)
    paid = frame["reward"].to_numpy(np.float64) > 0
    out = np.full(len(frame), NOWHERE, dtype=np.int64)
    side = NOWHERE
    for i in range(len(frame)):
        if i == 0 or runs[i] != runs[i - 1]:
            side = NOWHERE
        out[i] = side
        if i > 0 and paid[i - 1] and runs[i] == runs[i - 1]:
            side = NOWHERE  # this step was the reset: its arrival comes from the hand
        elif nexts[i] != states[i]:
            side = int(states[i])
    return out


def entry_effects(
    trials: pd.DataFrame, exploration: pd.DataFrame, pairs: pd.DataFrame, n_states: int
) -> pd.DataFrame:
    """For the (state, action) of ``pairs``: the trials' outcomes against the exploration's,
    pooled and re-weighted to the trials' entry sides.

    Columns: state, action, n_trial, tv_pooled, tv_entry (NaN where the exploration never saw
    the trials' sides), covered (share of the trials' steps whose side the exploration saw),
    trial_side / trial_side_share (the trials' commonest side), explored_side_share (the share
    of exploration steps of the pair from that side).
    """
    trials = trials.sort_values(["run", "step"], kind="stable")
    paid_before = trials.groupby("run")["reward"].shift(1).fillna(0.0) > 0
    trials = trials.assign(side=entered_from(trials))
    # the reset is not dynamics (as metanav.pipeline.gap.compare.dynamics_steps), nor a step without
    # an action
    trials = trials[~paid_before & trials["action"].notna()]
    explored = exploration.assign(side=entered_from(exploration))
    rows = []
    for s, a in zip(
        pairs["state"].to_numpy(np.int64), pairs["action"].to_numpy(np.int64), strict=True
    ):
        t = trials[(trials["state"] == s) & (trials["action"] == a)]
        e = explored[(explored["state"] == s) & (explored["action"] == a)]
        if t.empty or e.empty:
            continue
        trial_hist = np.bincount(t["next_state"].to_numpy(np.int64), minlength=n_states)
        pooled = np.bincount(e["next_state"].to_numpy(np.int64), minlength=n_states)
        sides = t["side"].value_counts()
        matched = np.zeros(n_states)
        covered = 0
        for side, n in sides.items():
            outcomes = e.loc[e["side"] == side, "next_state"].to_numpy(np.int64)
            if outcomes.size:
                matched += n * np.bincount(outcomes, minlength=n_states) / outcomes.size
                covered += int(n)
        top = int(sides.index[0])
        rows.append(
            {
                "state": int(s),
                "action": int(a),
                "n_trial": len(t),
                "n_explored": len(e),
                "tv_pooled": float(total_variation(trial_hist, pooled)),
                "tv_entry": float(total_variation(trial_hist, matched)) if covered else np.nan,
                "covered": covered / len(t),
                "trial_side": top,
                "trial_side_share": float(sides.iloc[0] / len(t)),
                "explored_side_share": float((e["side"] == top).mean()),
            }
        )
    return pd.DataFrame(rows)
