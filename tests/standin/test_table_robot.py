"""The table-driven stand-in: trials that sample the simulator's own table, through the same
trial loop, bags and `metanav trials` path, show no gap."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from metanav.cli import main
from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance
from metanav.core.schemas import STATES
from metanav.core.table import TransitionTable
from metanav.pipeline.gap.compare import dynamics_steps, transition_counts
from metanav.pipeline.gap.stats import DynamicsOptions, bootstrap_difference, compare_dynamics
from metanav.pipeline.gap.trials import TrialsOptions, trials_from_bags
from metanav.sim.loop import run_agent
from metanav.sim.task import Task
from metanav.standin.arena import default_arena, even_centres
from metanav.standin.errors import StandinError, StandinOptionError
from metanav.standin.robot import RobotParams
from metanav.standin.table_robot import TableRobot, trial_robot
from metanav.standin.trials import TrialsConfig, synth_trials

TASK = Task(steps=200, initial_states=(0,), reward_state=5)


def _table(centres: np.ndarray) -> TransitionTable:
    """Each action moves to the nearest centre within 1 m in its direction 3 times in 4 (else
    stays); toward no centre it stays."""
    n = len(centres)
    counts = np.zeros((n, 8, n), dtype=np.int64)
    for s in range(n):
        for a in range(8):
            step = np.array([np.cos(a * np.pi / 4), np.sin(a * np.pi / 4)])
            offset = centres - centres[s]
            along = offset @ step
            near = (along > 0.3) & (np.hypot(*offset.T) < 1.0)
            if near.any():
                counts[s, a, int(np.flatnonzero(near)[np.argmin(along[near])])] = 3
                counts[s, a, s] = 1
            else:
                counts[s, a, s] = 4
    return TransitionTable(counts=counts)


@pytest.fixture
def world(tmp_path: Path) -> tuple[np.ndarray, TransitionTable, Path]:
    centres = even_centres(default_arena(), 0.75, RobotParams().radius)
    states = pa.table(
        {"state": np.arange(len(centres), dtype=np.int32), "x": centres[:, 0],
         "y": centres[:, 1], "samples": np.ones(len(centres), dtype=np.int64)},
        schema=STATES.arrow,
    )  # fmt: skip
    map_path = tmp_path / "explore" / "states.parquet"
    write_parquet_atomic(states, map_path, Provenance("states", 1, summary={"frame": "map"}))
    table = _table(centres)
    table.write(tmp_path / "explore", Provenance("transitions", 1))
    return centres, table, map_path


def test_table_driven_trials_are_samples_of_the_simulator(
    tmp_path: Path,
    world: tuple[np.ndarray, TransitionTable, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    centres, table, map_path = world
    out = tmp_path / "trials"
    config = TrialsConfig(agent="MC-EC", trials=6, steps=TASK.steps, seed=4, cost="ops")
    factory, described = trial_robot("table", tmp_path / "explore")
    record = synth_trials(out, centres, config, TASK, robot_factory=factory, dynamics=described)
    assert record["dynamics"]["kind"] == "table"
    assert record["dynamics"]["table"]["path"].endswith("transitions.parquet")
    result = trials_from_bags(sorted(out.glob("trial_*.bag")), map_path, tmp_path / "traces",
                              TrialsOptions(agent="MC-EC", seed=4))  # fmt: skip
    traces = pd.read_parquet(result.path)
    assert (result.runs, result.steps) == (6, 6 * TASK.steps)
    # the path from the robot's decisions to trials.parquet loses nothing: the rewards are the
    # loop's, to the unit
    rewards = traces.groupby("run")["reward"].sum().to_numpy()
    assert rewards.tolist() == [t["reward"] for t in record["trials"]]
    # against 60 simulated runs of the same agent on the same table: no gap
    sim = np.array(
        [
            run_agent(table, TASK, "MC-EC", cost="ops",
                      seed=np.random.SeedSequence(9, spawn_key=(r,)))["reward"].sum()
            for r in range(60)
        ]
    )  # fmt: skip
    interval = bootstrap_difference(rewards, sim, 2000, seed=0)
    with capsys.disabled():
        print(
            f"\ntable-driven trials {rewards.tolist()} vs simulated mean {sim.mean():.2f}: "
            f"{interval}"
        )
    assert interval.low <= 0.0 <= interval.high, interval
    kept, _ = dynamics_steps(traces, table)
    dynamics = compare_dynamics(
        transition_counts(kept, table.n_states, table.n_actions),
        table.counts,
        DynamicsOptions(resamples=999),
    )
    assert dynamics.tested >= 20
    assert dynamics.flagged / dynamics.tested <= 0.05  # at the FDR: here none
    # and the segmentation reads every table move as the table's own: no next state the table
    # never gave
    assert dynamics.novel.empty


def test_table_robot_refuses_a_table_of_another_map(
    tmp_path: Path, world: tuple[np.ndarray, TransitionTable, Path]
) -> None:
    centres, _, _ = world
    with pytest.raises(StandinError, match=r"does not match the map's 38 states"):
        partial(TableRobot, counts=np.ones((3, 8, 3), dtype=np.int64))(
            default_arena(), centres, rng=np.random.default_rng(0), start=(0.4, 0.4, 0.0)
        )
    with pytest.raises(StandinOptionError, match=r"dynamics='table' needs table=DIR"):
        trial_robot("table")
    with pytest.raises(StandinOptionError, match=r"dynamics='wind' must be 'physics' or"):
        trial_robot("wind")


def test_synth_trials_command_with_table_dynamics(
    tmp_path: Path, world: tuple[np.ndarray, TransitionTable, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    _, _, map_path = world
    out = tmp_path / "t"
    args = ["synth", "trials", "--map", str(map_path), "-o", str(out), "--trials", "1",
            "--steps", "20", "--cost", "ops", "--dynamics", "table"]  # fmt: skip
    assert main(args) == 1
    assert capsys.readouterr().err == (
        "error: --dynamics 'table' needs --table DIR, the exploration's transitions folder\n"
    )
    assert main([*args, "--table", str(tmp_path / "explore")]) == 0
    assert json.loads((out / "trials.json").read_text())["dynamics"]["kind"] == "table"
