"""The compiled engine on big worlds: one run's peak memory and time at ~40, 400, 4000 states.

The worlds are the real arena tiled: copy c is states 38c .. 38c+37, and a move that lands on
the arena's state 32 in copy c lands on state 32 of copy c + 1 instead (a ring), so the world is
one connected piece; the task is the paper's first phase with its reward move at 1600 (no table
swap: the swapped table is the 38-state one). Each size runs in its own process, so that each
peak (VmHWM) is that run's own:

- ``table_mb``: the transition table's dense (S, A, S) int64 counts, the project's table format;
- ``prepared_peak_mb``: the process's peak after a 10-step run (imports, the kernel loaded, the
  engine's compact world built from the table's nonzero counts);
- ``run_extra_mb``: what one 6400-action run adds to the resident memory at its peak (the peak
  is reset just before the run): the kernel's per-run arrays, O(pairs x window);
- the same run's wall and CPU time, backups per action, states visited.

``quick``: 40 and 400 states only. Needs ../shared/data/realisticNavWorld.json.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"
COPIES = (1, 10, 105)  # 38, 380, 3990 states
RUNS = (("MB", "paper"), ("MB", "public-code"), ("MC-EC", "paper"))


def _status(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def tiled(counts: np.ndarray, copies: int) -> np.ndarray:
    """``copies`` copies of an arena's counts, joined in a ring through its state 32."""
    n0 = counts.shape[0]
    size = n0 * copies
    out = np.zeros((size, counts.shape[1], size), dtype=np.int64)
    for c in range(copies):
        here, after = c * n0, ((c + 1) % copies) * n0
        out[here : here + n0, :, here : here + n0] = counts
        out[here : here + n0, :, here + 32] = 0
        out[here : here + n0, :, after + 32] += counts[:, :, 32]
    return out


def _child(copies: int, agent: str, preset: str) -> dict[str, Any]:
    """One size, one agent: in this process (a fresh one)."""
    from metanav.core.table import TransitionTable
    from metanav.sim.loop import run_agent
    from metanav.sim.task import Change, Task, read_any_table

    table = TransitionTable(counts=tiled(read_any_table(WORLD).counts, copies))
    task = Task(
        steps=6400,
        initial_states=(0, 32),
        reward_state=18,
        reward_value=1.0,
        changes=(Change(1600, move_reward=34),),
    )
    run_agent(
        table, task, agent, preset=preset, cost="ops", seed=np.random.SeedSequence(1), steps=10
    )
    prepared_peak, before = _status("VmHWM"), _status("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # reset the peak (VmHWM) to the current RSS
    began, began_cpu = time.perf_counter(), time.process_time()
    out = run_agent(table, task, agent, preset=preset, cost="ops", seed=np.random.SeedSequence(2))
    wall, cpu = time.perf_counter() - began, time.process_time() - began_cpu
    return {
        "states": table.n_states,
        "agent": agent,
        "preset": preset,
        "table_mb": round(table.counts.nbytes / 2**20, 1),
        "prepared_peak_mb": round(prepared_peak, 1),
        "run_extra_mb": round(_status("VmHWM") - before, 1),
        "run_wall_s": round(wall, 2),
        "run_cpu_s": round(cpu, 2),
        "backups_per_action": round(float(out["cost_ops"].mean()), 1),
        "states_visited": len(np.unique(out["state"])),
    }


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    if not Path("/proc/self/clear_refs").exists():
        return {"skipped": "needs Linux's /proc/self/clear_refs to reset a process's peak memory"}
    figures: dict[str, Any] = {"load_start": round(os.getloadavg()[0], 2), "runs": []}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for copies in COPIES[:2] if quick else COPIES:
        for agent, preset in RUNS:
            call = f"b._child({copies}, {agent!r}, {preset!r})"
            code = f"import json, bench.bench_big_world as b; print(json.dumps({call}))"
            done = subprocess.run(
                [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
            )
            row = json.loads(done.stdout.splitlines()[-1])
            print(f"   {row}", flush=True)
            figures["runs"].append(row)
    figures["load_end"] = round(os.getloadavg()[0], 2)
    return figures
