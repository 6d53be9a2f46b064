"""``metanav synth trials``: closed-loop agent trials on the robot stand-in, recorded as bags.

Registered on the ``synth`` sub-typer of :mod:`metanav.cli.synth`.
"""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

from metanav.agents.registry import AGENTS
from metanav.cli._app import say, swapped_folder
from metanav.cli.synth import synth

#: What `metanav synth trials` makes in its folder: the trials' bags (files or ROS 2 folders),
#: the task and the record.
TRIALS_CONTENTS = ("trial_*", "task.toml", "trials.json")


@synth.command("trials")
def record_trials_command(
    *,
    map_path: Annotated[
        Path,
        typer.Option("--map", help="The exploration's states.parquet: the agent's states."),
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for trial_NNN bags, task.toml, trials.json.")
    ],
    agent: Annotated[
        str, typer.Option("--agent", help=f"One of {', '.join(AGENTS)} (the DQNs need PyTorch).")
    ] = "MC-EC",
    trials: Annotated[int, typer.Option("--trials", help="Number of trials.")] = 10,
    steps: Annotated[
        int | None, typer.Option("--steps", help="Actions per trial (default: the task's).")
    ] = None,
    task: Annotated[
        Path | None,
        typer.Option(
            "--task",
            help="A task .toml on the map's states (default: start at the arena's ends, reward "
            "in the goal region, 1600 actions).",
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Root seed of every trial.")] = 0,
    preset: Annotated[str, typer.Option("--preset", help="'paper' or 'public-code'.")] = "paper",
    cost: Annotated[
        str, typer.Option("--cost", help="'wall' (measured inference time) or 'ops' (backups).")
    ] = "wall",
    fmt: Annotated[
        str, typer.Option("--format", help="ros1, ros2-sqlite3, ros2-mcap or mcap.")
    ] = "ros1",
    compression: Annotated[
        str, typer.Option("--compression", help="none, bz2/lz4 (ros1) or zstd (mcap).")
    ] = "none",
    block: Annotated[
        str | None,
        typer.Option("--block", help="S1,S2: a wall across the passage between two states."),
    ] = None,
    move_goal: Annotated[
        int | None, typer.Option("--move-goal", help="The reward moves to this state...")
    ] = None,
    change_at: Annotated[
        int | None, typer.Option("--change-at", help="...at this step (default: mid-trial).")
    ] = None,
    dynamics: Annotated[
        str,
        typer.Option(
            "--dynamics",
            help="'physics' (the continuous stand-in) or 'table': each action's outcome drawn "
            "from --table, the exploration's own table (the null of the trial/bag/reading path).",
        ),
    ] = "physics",
    table: Annotated[
        Path | None,
        typer.Option("--table", help="With --dynamics table: the folder of transitions.parquet."),
    ] = None,
) -> None:
    """Run an agent closed-loop on the stand-in robot and record each trial as a bag."""
    # Imported here: the agents and the robot are not needed by the other commands.
    from metanav.core.progress import progress_bar
    from metanav.sim.task import load_task
    from metanav.standin.table_robot import trial_robot
    from metanav.standin.trials import TrialsConfig, parse_pair, read_centres, synth_trials

    config = TrialsConfig(
        agent=agent,
        trials=trials,
        steps=steps,
        seed=seed,
        preset=preset,
        cost=cost,
        fmt=fmt,
        compression=compression,
        block=parse_pair(block),
        move_goal=move_goal,
        change_at=change_at,
    )
    centres = read_centres(map_path)
    base = load_task(task, steps=steps) if task is not None else None
    factory, described = trial_robot(dynamics, table)
    with swapped_folder(out, TRIALS_CONTENTS) as staging, progress_bar() as bar:
        done = bar.add_task("trials", total=trials)
        record = synth_trials(
            staging,
            centres,
            config,
            base,
            lambda _: bar.advance(done),
            robot_factory=factory,
            dynamics=described,
            inputs=[p for p in (map_path, task, table) if p is not None],
        )
    for trial in record["trials"]:
        say(
            f"{trial['bag']}: {trial['actions']} actions, reward {trial['reward']:g}, "
            f"{trial['bumps']} bumps, MB won {trial['mb_share']:.0%}"
        )
    wall = record["wall"]
    if wall is not None:
        say(f"blocked: a wall at x {wall[0]:.2f}-{wall[2]:.2f}, y {wall[1]:.2f}-{wall[3]:.2f} m")
    say(f"task: {Path(out) / 'task.toml'} (give it to `metanav replicate --task`)")
