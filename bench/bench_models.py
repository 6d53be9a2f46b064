"""What the learned simulator's richer models cost (issue 20, "Benchmarks").

On a stand-in 13-hour exploration (``metanav synth explore --hours 13 --seed 0``, mapped on the
robot's own centres, as ``make gap`` does), in the same run:

- ``metanav transitions BAG --map CENTRES`` (the paper's table: today's command) against the
  same with ``--model auto`` (every candidate scored by 5-fold held-out likelihood, the chosen
  model written): the median wall time of 3 runs each, as processes. Target: auto at most 2x.
- a simulated step: 100 MC-EC runs of 1600 actions in the compiled engine, under ``ops``, on the
  first-order table and on each candidate model (the richest has the most hidden states),
  warm (the engine compiled and the worlds built by a first pass), the median of 5 passes.
  Target: the richest model's step at most 1.5x a first-order step. The same with MF only,
  whose own cost does not depend on what the model makes it learn: there the world's share of
  a step shows (MC-EC's MB plans more or fewer sweeps as the model changes what it learns).

``quick``: 2 hours of exploration, 1 pass each.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _metanav(*argv: str) -> float:
    started = time.perf_counter()
    subprocess.run(
        [str(Path(sys.executable).parent / "metanav"), *argv],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    return time.perf_counter() - started


def _step_seconds(table: Any, task: Any, model: Any, runs: int, agent: str = "MC-EC") -> float:
    import numpy as np

    from metanav.sim.loop import run_agent

    started = time.perf_counter()
    for i in range(runs):
        run_agent(table, task, agent, cost="ops", seed=np.random.SeedSequence(0, spawn_key=(i,)),
                  model=model)  # fmt: skip
    return (time.perf_counter() - started) / (runs * task.steps)


def run(quick: bool = False) -> dict[str, Any]:
    import pandas as pd

    from metanav.core.model import LatentModel
    from metanav.core.table import TransitionTable
    from metanav.pipeline.transitions.models import CONTEXTS, chains_from_steps, fit, latent_counts
    from metanav.sim.task import Task

    hours, repeats, passes = (2.0, 1, 1) if quick else (13.0, 3, 5)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        bag = root / "explore.bag"
        _metanav("synth", "explore", "--hours", str(hours), "--seed", "0", "--compression", "lz4",
                 "-o", str(bag))  # fmt: skip
        centres = str(root / "explore.truth" / "centres.parquet")
        first, auto = [], []
        for _ in range(repeats):  # alternated, so a change of the machine's load hits both
            first.append(_metanav("transitions", str(bag), "--map", centres, "-o", str(root / "a")))
            auto.append(
                _metanav(
                    "transitions",
                    str(bag),
                    "--map",
                    centres,
                    "--model",
                    "auto",
                    "-o",
                    str(root / "b"),
                )
            )
        table = TransitionTable.read(root / "a")
        steps = pd.read_parquet(root / "a" / "steps.parquet")
        chains = chains_from_steps(steps, 50)
        task = Task(steps=1600, initial_states=(0, 36), reward_state=24, reward_value=1.0)
        models: dict[str, Any] = {"table": None}
        sizes = {"table": table.n_states}
        for kind in CONTEXTS[1:]:
            fitted = fit(chains, kind, table.n_states, table.n_actions, kappa=1, beta=4)
            counts, observe, context = latent_counts(fitted)
            models[kind] = LatentModel(kind, TransitionTable(counts), observe, context,
                                       table.n_states, 1, 4)  # fmt: skip
            sizes[kind] = len(observe)
        runs = 20 if quick else 100
        for model in models.values():  # warm: the engine compiled, each world built
            _step_seconds(table, task, model, 1)
        per_step: dict[str, list[float]] = {name: [] for name in models}
        mf_step: dict[str, list[float]] = {name: [] for name in models}
        for _ in range(passes):
            for name, model in models.items():
                per_step[name].append(_step_seconds(table, task, model, runs))
                mf_step[name].append(_step_seconds(table, task, model, runs, "MF"))
    richest = max((k for k in sizes if k != "table"), key=lambda k: sizes[k])
    medians = {k: statistics.median(v) for k, v in per_step.items()}
    mf_medians = {k: statistics.median(v) for k, v in mf_step.items()}
    figures = {
        "hours": hours,
        "steps": len(steps),
        "transitions_first_s": statistics.median(first),
        "transitions_auto_s": statistics.median(auto),
        "transitions_ratio": statistics.median(auto) / statistics.median(first),
        "transitions_target": "auto <= 2x first",
        "step_ns": {k: round(v * 1e9, 1) for k, v in medians.items()},
        # MF only: an agent whose own cost does not depend on what it learns, so the world's
        # share of a step shows (MC-EC's MB plans more or less as the model makes it learn)
        "mf_step_ns": {k: round(v * 1e9, 1) for k, v in mf_medians.items()},
        "mf_step_ratio_richest": mf_medians[richest] / mf_medians["table"],
        "hidden_states": sizes,
        "richest": richest,
        "step_ratio_richest": medians[richest] / medians["table"],
        "step_target": "richest <= 1.5x first order",
    }
    figures["transitions_met"] = figures["transitions_ratio"] <= 2.0
    figures["step_met"] = figures["step_ratio_richest"] <= 1.5
    print(
        f"   transitions: first {figures['transitions_first_s']:.1f} s, auto "
        f"{figures['transitions_auto_s']:.1f} s, ratio {figures['transitions_ratio']:.2f} "
        f"(target <= 2: {'met' if figures['transitions_met'] else 'NOT met'})"
    )
    for name, ns in figures["step_ns"].items():
        mf = figures["mf_step_ns"][name]
        print(f"   step on {name} ({sizes[name]} hidden states): MC-EC {ns:.0f} ns, MF {mf:.0f} ns")
    print(f"   MF only, richest / table: {figures['mf_step_ratio_richest']:.2f}")
    print(
        f"   richest ({richest}) / table: {figures['step_ratio_richest']:.2f} "
        f"(target <= 1.5: {'met' if figures['step_met'] else 'NOT met'})"
    )
    return figures
