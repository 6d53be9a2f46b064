"""The whole protocol: 100 runs × the paper's four agents × 6400 actions on the real arena.

Target (issue 4): ≤ 120 s wall on the 2-core machine, local processes (``workers=2``), the
paper's preset and the measured-time cost model. ``quick=True`` runs 10 runs per agent. Reports
the median wall time of the repetitions (the runs alone, and end to end with the summary), the
workers' CPU time (on a shared machine, CPU time over two cores is what two idle cores would
take), the throughput in actions per second, and the mean measured cost of one inference per
expert.

Needs ../shared/data/realisticNavWorld.json (the paper's arena); skipped with a reason without it.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from metanav.agents.registry import PAPER_AGENTS
from metanav.core.provenance import Provenance
from metanav.sim.replicate import replicate
from metanav.sim.summary import summary_from_traces
from metanav.sim.worldfile import import_world

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"
TARGET_S = 120.0


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    runs = 10 if quick else 100
    repetitions = 3 if quick else 2
    with tempfile.TemporaryDirectory(prefix="bench_replicate.") as tmp:
        table_dir = Path(tmp) / "table"
        import_world(WORLD).write(table_dir, Provenance("transitions", 1))
        walls, totals, cpus = [], [], []
        summary: dict[str, Any] = {}
        for repetition in range(repetitions):
            out = Path(tmp) / f"out{repetition}"
            started = time.perf_counter()
            result = replicate(
                table_dir,
                TASK,
                out,
                agents=PAPER_AGENTS,
                runs=runs,
                seed=repetition,
                preset="paper",
                cost="wall",
                workers=2,
                progress=False,
            )
            summary = summary_from_traces(out)
            totals.append(time.perf_counter() - started)
            walls.append(result.seconds)
            cpus.append(result.cpu_seconds)
            print(
                f"   repetition {repetition}: runs {result.seconds:.1f} s wall "
                f"({result.cpu_seconds:.1f} s CPU), with summary {totals[-1]:.1f} s",
                flush=True,
            )
    steps = runs * len(PAPER_AGENTS) * 6400
    wall = statistics.median(walls)
    per_inference = {name: entry["per_inference"] for name, entry in summary["agents"].items()}
    figures = {
        "runs": runs,
        "agents": list(PAPER_AGENTS),
        "actions_per_run": 6400,
        "workers": 2,
        "repetitions": repetitions,
        "wall_s_runs": [round(w, 2) for w in walls],
        "wall_s_runs_median": round(wall, 2),
        "wall_s_with_summary_median": round(statistics.median(totals), 2),
        "actions_per_s": round(steps / wall),
        "target_s_full_protocol": TARGET_S,
        "projected_full_protocol_s": round(wall * (100 / runs), 1),
        "meets_target": wall * (100 / runs) <= TARGET_S,
        # The machine is shared: the workers' CPU time over 2 cores is what 2 idle cores take.
        "cpu_s_runs": [round(c, 2) for c in cpus],
        "projected_full_protocol_s_on_2_idle_cores": round(
            statistics.median(cpus) * (100 / runs) / 2, 1
        ),
        "meets_target_on_2_idle_cores": statistics.median(cpus) * (100 / runs) / 2 <= TARGET_S,
        "per_inference_s_last_repetition": per_inference,
    }
    print(
        f"   median {wall:.1f} s for {runs} runs -> full protocol "
        f"~{figures['projected_full_protocol_s']} s wall here, "
        f"~{figures['projected_full_protocol_s_on_2_idle_cores']} s on 2 idle cores "
        f"(target {TARGET_S:.0f} s)",
        flush=True,
    )
    return figures
