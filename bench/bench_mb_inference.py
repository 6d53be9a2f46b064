"""MB's inference against the world's size (issue 21, item 2).

``python -m bench mb_inference``: MB only, compiled, ``--cost wall``, the paper's task on the
real arena (38 states) and on 105 tiled copies of it (3990 states, ``metanav world tile``'s
layout), after a warm-up run on each: 6 rounds, each a run on either world in turn; MB's median
inference time per action and its backups, and the median over rounds of the big world's median
over the small one's. Target: within 2x (an inference's work follows the pairs MB's model has
tried, not the world). ``--quick``: 2 rounds.

Measured 2026-12-22, this harness on the code before the change and after, on a loaded machine
(load ~2.9): before, medians 3.06 and 17.75 us, ratio 5.82; after, ratios 1.44 and 1.24 (medians
3.26 and 4.62 us in the first), with the same backups (median 292 and 333) and identical traces
under ``--cost ops`` (MB, MC-EC, MC-Gate, MC-VOI, 2 runs on each world).
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from bench.bench_scaling import TASK, WORLD, _make_world

COPIES = (1, 105)


def _times(table: Any, task: Any, run: int) -> tuple[Any, Any]:
    """MB's inference times (ns) and backups of one run, at the steps it inferred."""
    from metanav.sim.loop import run_agent
    from metanav.sim.replicate import run_seed

    cols = run_agent(table, task, "MB", seed=run_seed(0, run, "MB"), cost="wall")
    ns = np.asarray(cols["cost_ns"], dtype=np.float64)
    ops = np.asarray(cols["cost_ops"], dtype=np.float64)
    return ns[ops > 0], ops[ops > 0]  # not the reset actions


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    from metanav.sim.task import load_task, read_any_table

    assert TASK.exists()
    rounds = 2 if quick else 6
    with tempfile.TemporaryDirectory(prefix="bench_mb_inference.") as name:
        worlds = []
        for copies in COPIES:
            folder = Path(name) / f"x{copies}"
            _make_world(copies, folder)
            table, task = read_any_table(folder), load_task(folder / "task.toml")
            _times(table, task.with_steps(200), 0)  # warm: numba loaded, the world's arrays
            worlds.append((table, task))
        # the two worlds in turn, a run each per round: a change of the machine's load falls on
        # both, and the ratio is taken per round
        medians: list[list[float]] = [[], []]
        backups: list[list[float]] = [[], []]
        for run in range(rounds):
            for i, (table, task) in enumerate(worlds):
                ns, ops = _times(table, task, run)
                medians[i].append(float(np.median(ns)))
                backups[i].append(float(np.median(ops)))
    ratios = [big / small for small, big in zip(medians[0], medians[1], strict=True)]
    ratio = statistics.median(ratios)
    met = ratio <= 2.0
    figures: dict[str, Any] = {"rounds": rounds, "target": "ratio <= 2", "ratio": ratio,
                               "met": met, "ratios": ratios, "worlds": []}  # fmt: skip
    for i, (table, _) in enumerate(worlds):
        entry = {
            "states": table.n_states,
            "median_ns": statistics.median(medians[i]),
            "median_backups": statistics.median(backups[i]),
        }
        figures["worlds"].append(entry)
        print(f"   {entry['states']:5d} states: median {entry['median_ns'] / 1e3:.2f} us, "
              f"{entry['median_backups']:.0f} backups", flush=True)  # fmt: skip
    print(f"   ratio {figures['worlds'][1]['states']} / {figures['worlds'][0]['states']} states "
          f"(median of {rounds} rounds): {ratio:.2f} (target <= 2: {'met' if met else 'NOT met'})",
          flush=True)  # fmt: skip
    return figures
