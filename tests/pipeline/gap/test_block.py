"""The reality-gap report's known answer: a passage blocked on the robot (issue 6, "Done when").

Trials recorded in the stand-in with one passage blocked, against an exploration without the
block: every (s, a) pair that crossed the blocked passage in exploration (most of its exploration
transitions went through it) and is tried often enough in the trials is flagged at FDR 0.05. A
control without the block gives the baseline rate of flagged pairs; with the block, the rate
among the pairs the block does not touch stays within 5 points of it. The control's rate is not
zero, and is not meant to be: the map's states are not exactly Markov (where the robot stands
inside a state depends on how it came in, and a goal-directed agent comes in differently from
the random exploration).

The exploration and the trials run the stand-in robot directly (the bag round trip has its own
tests), so that the check is about the statistics, at the paper's scale: a 13-hour exploration,
10 trials of 1600 actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import pytest

from metanav.core.table import TransitionTable
from metanav.pipeline.gap.compare import dynamics_steps, transition_counts
from metanav.pipeline.gap.stats import DynamicsOptions, compare_dynamics
from metanav.standin.arena import default_arena, even_centres
from metanav.standin.robot import Robot, RobotParams, explore
from metanav.standin.trials import (
    TrialsConfig,
    block_wall,
    default_task,
    near_steps,
    run_trial,
    with_wall,
)

BLOCK = (14, 18)  # the middle lane between the left end and the goal
CROSSED_SHARE = 0.5  # a pair "crossed the passage": most of its exploration transitions did
OFTEN_ENOUGH = 20  # tried at least this often in the trials


def test_block_wall_closes_the_lane_from_wall_to_wall() -> None:
    arena = default_arena()
    centres = even_centres(arena, 0.75, RobotParams().radius)
    wall = block_wall(arena, centres, *BLOCK)
    # between x = 3.73 and 4.91 in the middle lane, whose walls are at y = 0.9 and 1.70
    assert wall.x0 == pytest.approx(4.295, abs=0.01)
    assert wall.x1 - wall.x0 == pytest.approx(0.05)
    assert wall.y0 == pytest.approx(0.90, abs=0.011)
    assert wall.y1 == pytest.approx(1.71, abs=0.011)
    t = np.arange(6, dtype=np.int64)
    xy = np.array([[4.0, 1.3], [4.2, 1.3], [4.4, 1.3], [4.6, 1.3], [4.6, 2.0], [4.0, 2.0]])
    # step 0 comes within 0.177 m of the wall (x = 4.2: 0.095 m); step 1 passes above the
    # wall's span, 0.29 m clear of it; step 2 is one pose at x = 4.2
    near = near_steps(np.array([0, 3, 1]), np.array([3, 5, 1]), t, xy, wall, radius=0.177)
    assert near.tolist() == [True, False, True]


def _explore(arena: Any, centres: np.ndarray, hours: float) -> dict[str, Any]:
    params = RobotParams()
    robot = Robot(arena, centres, params, rng=np.random.default_rng(0))
    outcomes = explore(robot, hours * 3600.0, np.random.default_rng(1))
    timeline = robot.timeline()
    counts = np.zeros((len(centres), 8, len(centres)), dtype=np.int64)
    s, a, s2 = (
        np.array([getattr(o, k) for o in outcomes]) for k in ("state", "action", "next_state")
    )
    np.add.at(counts, (s, a, s2), 1)
    return {
        "counts": counts,
        "s": s,
        "a": a,
        "t_start": np.array([o.t_start for o in outcomes]),
        "t_end": np.array([o.t_end for o in outcomes]),
        "pose_t": timeline.times(),
        "xy": np.stack([timeline.x, timeline.y], axis=1),
        "radius": params.radius,
    }


def _share(exploration: dict[str, Any], flags: np.ndarray) -> np.ndarray:
    n = exploration["counts"].shape[0]
    hits = np.zeros((n, 8))
    np.add.at(hits, (exploration["s"], exploration["a"]), flags)
    return hits / np.maximum(exploration["counts"].sum(axis=2), 1)


def _trials(arena: Any, centres: np.ndarray, n: int, steps: int) -> pd.DataFrame:
    task = default_task(arena, centres, steps)
    config = TrialsConfig(agent="MC-EC", steps=steps, seed=5, cost="ops")
    frames = []
    for trial in range(n):
        run = run_trial(config, task, arena, centres, trial)
        columns = ("step", "state", "action", "next_state", "reward")
        frame = pd.DataFrame({k: run.columns[k] for k in columns})
        frame["run"] = trial
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def test_a_blocked_passage_is_found_and_the_rest_stays_at_the_control_rate() -> None:
    arena = default_arena()
    centres = even_centres(arena, 0.75, RobotParams().radius)
    wall = block_wall(arena, centres, *BLOCK)
    exploration = _explore(arena, centres, hours=13.0)
    args = (exploration["t_start"], exploration["t_end"], exploration["pose_t"], exploration["xy"])
    # crossed: the share of a pair's exploration transitions that went through the passage,
    # from one of the two states into the other
    counts = exploration["counts"]
    a, b = BLOCK
    crossed_share = np.zeros(counts.shape[:2])
    crossed_share[a] = counts[a, :, b] / np.maximum(counts[a].sum(axis=1), 1)
    crossed_share[b] = counts[b, :, a] / np.maximum(counts[b].sum(axis=1), 1)
    # untouched: no exploration step of the pair came within the robot's radius of the wall
    near_share = _share(exploration, near_steps(*args, wall, radius=exploration["radius"]))
    table = TransitionTable(counts=exploration["counts"])
    results = {}
    for name, world in (("control", arena), ("blocked", with_wall(arena, wall))):
        kept, _ = dynamics_steps(_trials(world, centres, n=10, steps=1600), table)
        counts = transition_counts(kept, len(centres), 8)
        pairs = compare_dynamics(counts, table.counts, DynamicsOptions(seed=0)).pairs
        pairs["crossed"] = crossed_share[pairs["state"], pairs["action"]]
        pairs["near"] = near_share[pairs["state"], pairs["action"]]
        results[name] = pairs
    blocked, control = results["blocked"], results["control"]
    must = blocked[(blocked["crossed"] >= CROSSED_SHARE) & (blocked["n_trial"] >= OFTEN_ENOUGH)]
    assert len(must) >= 2, "the trials should try the blocked passage's pairs"
    assert must["flagged"].all(), must.to_string()
    untouched = {name: p[p["tested"] & (p["near"] == 0)] for name, p in results.items()}
    rates = {name: float(u["flagged"].mean()) for name, u in untouched.items()}
    print(
        "flagged among untouched pairs: "
        + ", ".join(
            f"{n} {int(u['flagged'].sum())}/{len(u)} = {rates[n]:.3f}" for n, u in untouched.items()
        )
        + f"; crossed pairs tried >= {OFTEN_ENOUGH} times flagged "
        + f"{int(must['flagged'].sum())}/{len(must)}"
    )
    assert abs(rates["blocked"] - rates["control"]) <= 0.05
    assert control.loc[control["crossed"] >= CROSSED_SHARE, "flagged"].sum() == 0
