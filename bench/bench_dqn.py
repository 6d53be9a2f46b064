"""One DQN run on the paper's real arena: 6400 actions through the run loop, median of 3.

Target (issue 5): one 6400-action run <= 10 s; the public implementation's DQN takes about 417 s
for one 1600-action run on these machines (0.26 s per action), so the target is >= 150x faster
per action. Reported beside the wall time: where it goes — the forward passes of inference
(``cost_ns``), the learning (``learn_ns``: storing the transition and the gradient step, the
DQN's training), the MC's bookkeeping (``mc_ns``) and the rest (world, loop) — and the one-time
cost of importing torch, which a run in a fresh process also pays. ``quick=True``: 3200 actions.

The machine is shared: the 1-minute load average at the start and end is recorded, since on two
cores a load above 2 slows every wall figure here; the process's CPU time (``cpu_s``) is what the
run costs on a core of its own. Needs ../shared/data/realisticNavWorld.json and
torch; skipped with a reason without them.
"""

from __future__ import annotations

import importlib
import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"
TARGET_S = 10.0
PUBLIC_S_PER_1600 = 417.0
REPETITIONS = 3


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    started = time.perf_counter()
    try:
        importlib.import_module("torch")
    except ImportError:
        return {"skipped": "torch is not installed: pip install torch==2.13.0"}
    import_s = time.perf_counter() - started

    from metanav.sim.loop import run_agent
    from metanav.sim.task import load_task
    from metanav.sim.worldfile import import_world

    steps = 3200 if quick else 6400
    table = import_world(WORLD)
    task = load_task(TASK)
    load_before = os.getloadavg()[0]
    # A short warm-up: torch's first optimiser step imports more of itself (not a run's cost).
    run_agent(table, task, "DQN", seed=np.random.SeedSequence(99), steps=100)
    walls: list[float] = []
    cpus: list[float] = []
    parts: list[dict[str, float]] = []
    rewards: list[float] = []
    for repetition in range(REPETITIONS):
        began, cpu_began = time.perf_counter(), time.process_time()
        out = run_agent(table, task, "DQN", seed=np.random.SeedSequence(repetition), steps=steps)
        wall = time.perf_counter() - began
        cpus.append(time.process_time() - cpu_began)
        inference, learning, mc = (
            float(out[c].sum()) * 1e-9 for c in ("cost_ns", "learn_ns", "mc_ns")
        )
        walls.append(wall)
        parts.append(
            {
                "inference_s": inference,
                "learning_s": learning,
                "mc_s": mc,
                "rest_s": wall - inference - learning - mc,
            }
        )
        rewards.append(float(out["reward"].sum()))
        print(
            f"   run {repetition}: {wall:.2f} s wall, {cpus[-1]:.2f} s CPU (inference "
            f"{inference:.2f} s, learning {learning:.2f} s, MC {mc:.2f} s), "
            f"reward {rewards[-1]:.0f}",
            flush=True,
        )
    median = statistics.median(walls)
    middle = parts[walls.index(median)]
    per_action = median / steps
    public_per_action = PUBLIC_S_PER_1600 / 1600
    return {
        "actions_per_run": steps,
        "repetitions": REPETITIONS,
        "wall_s": [round(w, 2) for w in walls],
        "wall_s_median": round(median, 2),
        "cpu_s": [round(c, 2) for c in cpus],
        "cpu_s_median": round(statistics.median(cpus), 2),
        "target_s": TARGET_S,
        "meets_target": steps != 6400 or median <= TARGET_S,
        "projected_6400_s": round(per_action * 6400, 2),
        "per_action_ms": round(per_action * 1e3, 3),
        "speedup_per_action_vs_public": round(public_per_action / per_action),
        "median_run_breakdown_s": {k: round(v, 3) for k, v in middle.items()},
        "training_share": round(middle["learning_s"] / median, 3),
        "inference_share": round(middle["inference_s"] / median, 3),
        "inference_us_per_action": round(middle["inference_s"] / steps * 1e6, 1),
        "learning_us_per_action": round(middle["learning_s"] / steps * 1e6, 1),
        "torch_import_s": round(import_s, 2),
        "rewards": rewards,
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }
