"""Where the robot stands inside a state when it acts: exploration against trials (issue 15).

``PYTHONPATH=. python docs/reality-gap/entry_positions.py GAP_OUT`` after ``make gap
GAP_OUT=...``: reruns the 10 stand-in trials of ``make gap`` in-process (same seeds, so the same
trials; no recording) to read the robot's true pose at each decision, takes the exploration's
from its ground truth (``explore.truth``), and draws ``entry_positions.png``: for the gate state
21, each decision's position, coloured by whether the action reached the goal 24. Prints the
counts behind it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from metanav.sim.resolve import resolve_preset
from metanav.standin.arena import default_arena
from metanav.standin.trials import TrialsConfig, default_task, read_centres, run_trial

PANELS = ((21, 24, "gate state 21, toward the goal 24"),)


def trial_decisions(root: Path) -> pd.DataFrame:
    centres = read_centres(root / "transitions" / "states.parquet")
    arena = default_arena()
    task = default_task(arena, centres, 1600)
    config = TrialsConfig(agent="MC-EC", trials=10, steps=1600, seed=1)
    rules = resolve_preset(config.preset)
    rows = []
    for trial in range(config.trials):
        run = run_trial(config, task, arena, centres, trial, rules=rules)
        timeline = run.robot.timeline()
        for o in run.outcomes:
            rows.append((trial, o.state, o.action, o.next_state,
                         timeline.x[o.tick_start], timeline.y[o.tick_start]))  # fmt: skip
    return pd.DataFrame(rows, columns=["run", "state", "action", "next_state", "x", "y"])


def exploration_decisions(root: Path) -> pd.DataFrame:
    steps = pd.read_parquet(root / "explore.truth" / "steps.parquet")
    poses = pd.read_parquet(root / "explore.truth" / "poses.parquet")
    at = np.minimum(np.searchsorted(poses["t"].to_numpy(), steps["t_start"].to_numpy()),
                    len(poses) - 1)  # fmt: skip
    return pd.DataFrame(
        {
            "state": steps["robot_state"].to_numpy(np.int64),
            "action": steps["action"].to_numpy(np.int64),
            "next_state": steps["robot_next_state"].to_numpy(np.int64),
            "x": poses["x"].to_numpy()[at],
            "y": poses["y"].to_numpy()[at],
        }
    )


def main(root: Path) -> None:
    centres = read_centres(root / "transitions" / "states.parquet")
    frames = {"exploration (random actions)": exploration_decisions(root),
              "trials (MC-EC's policy)": trial_decisions(root)}  # fmt: skip
    fig, axes = plt.subplots(len(PANELS), 2, figsize=(10, 4.2 * len(PANELS)), squeeze=False)
    for row, (state, target, title) in enumerate(PANELS):
        for col, (name, frame) in enumerate(frames.items()):
            ax = axes[row, col]
            here = frame[frame["state"] == state]
            hit = here["next_state"] == target
            ax.scatter(here.loc[~hit, "x"], here.loc[~hit, "y"], s=10, c="tab:gray",
                       label=f"elsewhere ({int((~hit).sum())})")  # fmt: skip
            ax.scatter(here.loc[hit, "x"], here.loc[hit, "y"], s=10, c="tab:red",
                       label=f"reached {target} ({int(hit.sum())})")  # fmt: skip
            near = np.hypot(*(centres - centres[state]).T) < 1.0
            ax.scatter(centres[near, 0], centres[near, 1], marker="x", c="k", s=30)
            for s in np.flatnonzero(near):
                ax.annotate(str(s), centres[s], textcoords="offset points", xytext=(4, 4))
            ax.set_aspect("equal")
            ax.set_title(f"{name}: {title}\n{len(here)} decisions in {state}", fontsize=9)
            ax.legend(fontsize=7, loc="lower left")
            print(f"{name}: state {state}: {len(here)} decisions, {int(hit.sum())} reached "
                  f"{target}; mean position {here['x'].mean():.2f}, {here['y'].mean():.2f} "
                  f"(centre {centres[state][0]:.2f}, {centres[state][1]:.2f})")  # fmt: skip
    fig.suptitle("Where the robot stands in a state when it acts (x: centres of the map)")
    fig.tight_layout()
    out = Path(__file__).with_name("entry_positions.png")
    fig.savefig(out, dpi=100)
    print(f"figure: {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/gap"))
