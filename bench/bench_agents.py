"""The agents' speed: one MB-only run, MB inference, each agent's run, the VI kernel.

Targets (issue 4): one 3200-action MB-only run <= 0.4 s (the public implementation: ~42 s);
median MB inference <= 50 us (public: ~13 ms); the protocol (100 runs x 4 agents x 6400
actions) <= 120 s on 2 cores — measured by bench_replicate; here it is extrapolated from single
runs, one core, as a check of the loop. Baseline in the same run: value iteration as numpy
synchronous sweeps over the same model, from the same warm start, against the compiled kernel.

On the paper's real arena (../shared/data/realisticNavWorld.json, task paper_real_arena.toml);
without the shared data, on a 38-state stand-in table.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from metanav.agents.base import Transition
from metanav.agents.criteria import EntropyAndCost, entropy_bits
from metanav.agents.mb import ModelBased
from metanav.agents.metacontroller import MetaController
from metanav.agents.params import PRESETS, MCParams
from metanav.agents.registry import PAPER_AGENTS
from metanav.core.table import TransitionTable
from metanav.sim.loop import run_agent
from metanav.sim.task import Task, load_task, read_any_table
from metanav.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
ARENA = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"


def _arena() -> tuple[TransitionTable, Task, str]:
    if ARENA.exists():
        return (
            read_any_table(ARENA),
            load_task(ROOT / "data" / "tasks" / "paper_real_arena.toml"),
            "realisticNavWorld.json",
        )
    rng = np.random.default_rng(0)
    counts = np.zeros((38, 8, 38), dtype=np.int64)
    for s in range(38):
        for a in range(8):
            succ = rng.choice([max(s - 1, 0), s, min(s + 1, 37)], size=3)
            np.add.at(counts[s, a], succ, rng.integers(1, 10, size=3))
    task = load_task(ROOT / "data" / "tasks" / "paper_goal_change.toml")
    return TransitionTable(counts=counts), task, "stand-in (no shared data)"


def _timed_run(
    table: TransitionTable, task: Task, agent: str, *, preset: str, steps: int, seed: int
) -> tuple[float, float, dict[str, np.ndarray]]:
    """(wall seconds, this process's CPU seconds, the columns) of one run."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = run_agent(
        table, task, agent, preset=preset, seed=np.random.SeedSequence(seed), steps=steps
    )
    return time.perf_counter() - wall, time.process_time() - cpu, out


def _numpy_sync(
    q: np.ndarray, t: np.ndarray, r: np.ndarray, pairs: np.ndarray, gamma: float
) -> int:
    """The baseline: synchronous sweeps as dense numpy products over the tried rows."""
    rows = t[pairs]
    reward = rows @ r
    flat = q.reshape(-1)
    ops = 0
    for _ in range(1000):
        new = reward + gamma * (rows @ q.max(axis=1))
        delta = float(np.abs(new - flat[pairs]).sum())
        flat[pairs] = new
        ops += len(pairs)
        if delta < 0.01:
            break
    return ops


def _trained_mb(table: TransitionTable, task: Task, preset: str, steps: int) -> ModelBased:
    rules = PRESETS[preset]
    world = World(table, task, np.random.default_rng(1), rules.run)
    mb = ModelBased(table.n_states, table.n_actions, rules.mb)
    rng = np.random.default_rng(2)
    state = world.state
    for _ in range(steps):
        action = int(rng.integers(table.n_actions))
        outcome = world.step(action)
        if not outcome.reset:
            mb.learn(Transition(state, action, outcome.next_state, outcome.reward))
        state = outcome.next_state
    return mb


def _kernel_against_numpy(table: TransitionTable, task: Task, reps: int) -> dict[str, Any]:
    mb = _trained_mb(table, task, "paper", 3000)
    mb.q[:] = 1.0
    mb.infer(0)  # converge once; then perturb one pair, as one learning step does
    base_q = mb.q.copy()
    pairs = mb.sweep_pairs()
    perturbed = base_q.copy()
    perturbed.reshape(-1)[pairs[len(pairs) // 2]] += 0.5
    kernel, numpy_times = [], []
    for _ in range(reps * 20):
        mb.q[:] = perturbed
        started = time.perf_counter_ns()
        ops_kernel = mb.infer(0).ops
        kernel.append(time.perf_counter_ns() - started)
        q = perturbed.copy()
        started = time.perf_counter_ns()
        ops_numpy = _numpy_sync(q, mb.t, mb.arrival_reward, pairs, mb.params.gamma)
        numpy_times.append(time.perf_counter_ns() - started)
    return {
        "pairs": len(pairs),
        "ops_kernel": ops_kernel,
        "ops_numpy": ops_numpy,
        "kernel_us_median": round(median(kernel) / 1e3, 2),
        "numpy_sync_us_median": round(median(numpy_times) / 1e3, 2),
        "same_result": bool(np.allclose(mb.q, q, atol=1e-9)),
    }


def _mc_parts(reps: int) -> dict[str, float]:
    """The meta-controller's step in parts (us, best of ``reps`` timeit rounds of 20 000):
    the entropies of its 2 x 8 filtered probabilities, and the whole arbitration."""
    mc = MetaController(2, 38, 8, EntropyAndCost(0, 8), MCParams())
    mc.probs[3] = np.random.default_rng(0).dirichlet(np.ones(8), size=2)
    rng, n = np.random.default_rng(1), 20_000
    parts = {
        "entropy_2x8": lambda: entropy_bits(mc.probs[3]),
        "arbitrate": lambda: mc.arbitrate(3, rng),
        "filter_probabilities": lambda: mc.filter_probabilities(3, 0, mc.probs[3, 1]),
    }
    return {
        name: round(min(timeit.repeat(call, number=n, repeat=reps)) / n * 1e6, 2)
        for name, call in parts.items()
    }


def _compile_seconds() -> float:
    """First call of the kernel in a fresh process with an empty numba cache."""
    code = (
        "import time, numpy as np; t = time.perf_counter();"
        "from metanav.agents.mb import value_iteration;"
        "value_iteration(np.zeros((2, 1)), np.eye(2), np.array([0]), gamma=0.9);"
        "print(time.perf_counter() - t)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        result = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
        )
    return round(float(result.stdout.strip()), 2)


def run(quick: bool) -> dict[str, Any]:
    table, task, where = _arena()
    reps = 3 if quick else 5
    for preset in ("paper", "public-code"):  # warm-up: the compiled kernel, caches
        _timed_run(table, task, "MC-EC", preset=preset, steps=200, seed=0)
    figures: dict[str, Any] = {"table": where, "repetitions": reps, "load": os.getloadavg()[0]}
    for preset in ("paper", "public-code"):
        wall, cpu, inference = [], [], []
        for rep in range(reps):
            elapsed, used, out = _timed_run(table, task, "MB", preset=preset, steps=3200, seed=rep)
            wall.append(elapsed)
            cpu.append(used)
            inference.append(float(np.median(out["cost_ns"])))
        figures[f"mb_only_3200_s_{preset}"] = {
            "wall": round(median(wall), 3),
            "cpu": round(median(cpu), 3),
        }
        figures[f"mb_inference_median_us_{preset}"] = round(median(inference) / 1e3, 2)
        per_agent, overhead, inference_per_step = {}, {}, {}
        for agent in PAPER_AGENTS:
            runs = [
                _timed_run(table, task, agent, preset=preset, steps=6400, seed=rep)
                for rep in range(reps)
            ]
            per_agent[agent] = round(median(r[1] for r in runs), 3)
            # the meta-controller's own work per step (arbitration and filtering), against the
            # experts' inference it arbitrates: medians over the runs' step medians
            overhead[agent] = round(median(float(np.median(r[2]["mc_ns"])) for r in runs) / 1e3, 2)
            inference_per_step[agent] = round(
                median(float(np.mean(r[2]["cost_ns"])) for r in runs) / 1e3, 2
            )
        figures[f"run_6400_cpu_s_{preset}"] = per_agent
        figures[f"mc_overhead_us_per_step_median_{preset}"] = overhead
        figures[f"inference_us_per_step_mean_{preset}"] = inference_per_step
        figures[f"protocol_estimate_cpu_s_{preset}_on_2_cores"] = round(
            sum(per_agent.values()) * 100 / 2, 1
        )
    figures["kernel_vs_numpy_sync"] = _kernel_against_numpy(table, task, reps)
    figures["mc_parts_us"] = _mc_parts(reps)
    figures["numba_first_call_s"] = _compile_seconds()
    figures["targets"] = {"mb_only_3200_s": 0.4, "mb_inference_median_us": 50, "protocol_s": 120}
    for key, value in figures.items():
        print(f"   {key}: {value}", flush=True)
    return figures
