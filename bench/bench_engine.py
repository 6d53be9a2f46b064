"""The compiled run engine (issue 13): the issue's table re-measured in one run, medians of 3.

Rows (each against the issue's target; the 1-minute load average printed at the start and end,
since on this shared 2-core machine a load above 2 slows every wall figure):

- the paper's protocol: 100 runs x MF, MB, MC-EC, MC-Rnd x 6400 actions, real arena, ``cost
  ops``, 2 local workers — wall and the workers' CPU, and the peak memory of the parent
  process; the same once on a 2-worker local Dask cluster, with its traces compared to the
  local ones (target <= 20 s wall);
- the protocol's peak memory for 10, 50 and 100 runs (``quick``: 10 and 20) x the four paper
  agents x 6400 actions, 2 local workers, each step in a fresh process (``bench._peak_probe``):
  the replicating process and its workers, then the summary, then the figures (each of the
  last two reads the traces a chunk of runs at a time: flat in the number of runs);
- one MB-only 3200-action run, marginal (in a warm process, one worker), both presets, against
  the public implementation's 57.1 s / 56.8 s (the issue's figures; the public code is not part
  of the project) — target <= 0.057 s;
- ``metanav replicate`` of 1 run x 10 steps, ``cost ops``, the whole process (with and without
  figures; so short a replication runs without the compiled engine, docs/engine.md),
  and ``metanav --help`` (and the ``--help`` of each of :data:`HELP_COMMANDS`) — targets 1.0 s
  and 0.5 s; wall and CPU time, with the bytecode cached as in an installed metanav;
- ``replicate --agents DQN``, 1 run x 6400, whole process against the run itself (1 vs 3 runs:
  start-up = t1 - (t3 - t1) / 2, which counts torch's first-call costs in the first run) and
  the whole process of 1 run x 10 actions (an upper bound of the start-up) — target start-up
  <= 3 s (needs torch);
- the compiled step's own cost per agent (CPU per action in a warm process), and under ``cost
  wall`` the MC's own time per step against MF's inference (both read in the kernel; the clock's
  own cost, ~20-30 ns a pair of readings, is inside both);
- the criteria from the literature (MC-Rel, MC-VOI, MC-Gate): CPU per action compiled against
  the Python loop, on the full task;
- identical traces, reference Python loop against the engine, ``cost ops``: 20 seeds x every
  agent the engine compiles (the paper's five, MC-Rel, MC-VOI, MC-Gate) x both presets on the
  full task (6400 actions; ``quick``: 3 seeds, 1600 actions).

Needs ../shared/data/realisticNavWorld.json; skipped with a reason without it.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"
PUBLIC_MB_3200_S = (57.1, 56.8)  # the two measurements of the public implementation
TARGETS = {
    "protocol_wall_s": 20.0,
    "mb_only_3200_s": 0.057,
    "replicate_1x10_s": 1.0,
    "help_s": 0.5,
    "dqn_start_up_s": 3.0,
}
REPEATS = 3
METANAV = [str(Path(sys.executable).parent / "metanav")]  # the console script


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), **extra}


def _compiled_agents() -> list[str]:
    """The built-in agents the compiled engine runs under both presets, asked of the engine
    (:func:`metanav.sim.engine.parameters`): all but the DQNs, MC-Rel, MC-VOI and MC-Gate
    included."""
    from metanav.agents.params import PRESETS
    from metanav.agents.registry import AGENTS, build_agent
    from metanav.sim.engine import parameters
    from metanav.sim.task import Task

    task = Task(steps=1, initial_states=(0,), reward_state=1)

    def compiled(agent: str) -> bool:
        return all(
            parameters(build_agent(agent, 2, 2, rules), rules, task, 2) is not None
            for rules in PRESETS.values()
        )

    return [a for a in AGENTS if not a.startswith("DQN") and compiled(a)]  # no torch import


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _protocol(table_dir: Path, tmp: Path, runs: int) -> dict[str, Any]:
    from bench._rss import peak_mb
    from metanav.agents.registry import PAPER_AGENTS
    from metanav.sim.replicate import replicate

    walls, cpus = [], []
    for repeat in range(REPEATS):
        result = replicate(
            table_dir,
            TASK,
            tmp / f"protocol{repeat}",
            agents=PAPER_AGENTS,
            runs=runs,
            seed=repeat,
            cost="ops",
            workers=2,
            progress=False,
        )
        walls.append(result.seconds)
        cpus.append(result.cpu_seconds)
        print(f"   protocol {repeat}: {result.seconds:.1f} s wall, {result.cpu_seconds:.1f} s CPU")
    return {
        "runs": runs,
        "wall_s": [round(w, 2) for w in walls],
        "wall_s_median": round(statistics.median(walls), 2),
        "cpu_s_median": round(statistics.median(cpus), 2),
        "us_per_action_cpu": round(statistics.median(cpus) / (runs * 4 * 6400) * 1e6, 2),
        "parent_peak_mb": round(peak_mb(), 1),
    }


def _protocol_memory(table_dir: Path, tmp: Path, quick: bool) -> dict[str, Any]:
    """Peak resident memory (MB) of the protocol's steps, each in a fresh process, by runs.

    One measurement per size: a peak varies by a few MB between repeats, and the 100-run
    protocol is the longest row of this benchmark.
    """
    probe = [sys.executable, "-m", "bench._peak_probe"]
    figures: dict[str, Any] = {}
    for runs in (10, 20) if quick else (10, 50, 100):
        out = tmp / f"memory{runs}"
        row: dict[str, Any] = {}
        steps = {
            "replicate": [str(table_dir), str(TASK), str(out), str(runs), "2"],
            "summary": [str(out)],
            "figures": [str(out)],
        }
        for step, args in steps.items():
            done = subprocess.run(
                [*probe, step, *args], env=_env(), check=True, capture_output=True, text=True
            )
            row[step] = json.loads(done.stdout.strip().splitlines()[-1])
        drawn = row["figures"]
        print(
            f"   memory, {runs} runs: replicate {row['replicate']['parent_peak_mb']} MB "
            f"(workers {row['replicate']['worker_peak_mb']} MB), summary "
            f"{row['summary']['parent_peak_mb']} MB, figures {drawn['parent_peak_mb']} MB "
            f"({drawn['wall_s']} s wall, {drawn['parent_cpu_s']} s CPU)",
            flush=True,
        )
        figures[str(runs)] = row
        shutil.rmtree(out)
    return figures


def _dask_protocol(table_dir: Path, tmp: Path, runs: int) -> dict[str, Any]:
    try:
        import distributed
    except ImportError:
        return {"skipped": "dask.distributed is not installed (pip install 'metanav[dask]')"}
    import pyarrow.dataset as ds

    from metanav.agents.registry import PAPER_AGENTS
    from metanav.sim.replicate import replicate

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        started = time.perf_counter()
        result = replicate(
            table_dir,
            TASK,
            tmp / "dask",
            agents=PAPER_AGENTS,
            runs=runs,
            seed=0,
            cost="ops",
            scheduler=cluster.scheduler_address,
            progress=False,
        )
        wall = time.perf_counter() - started

    def frame(out: Path) -> Any:
        table = ds.dataset(out / "traces.parquet", partitioning="hive").to_table()
        return table.to_pandas().sort_values(["agent", "run", "step"]).reset_index(drop=True)

    same = frame(tmp / "dask").equals(frame(tmp / "protocol0"))
    print(f"   dask: {result.seconds:.1f} s wall, identical to local: {same}")
    return {
        "runs": runs,
        "wall_s": round(result.seconds, 2),
        "wall_s_with_connect": round(wall, 2),
        "cpu_s": round(result.cpu_seconds, 2),
        "identical_to_local": same,
    }


def _mb_only(table: Any, task: Any) -> dict[str, Any]:
    from metanav.sim.loop import run_agent

    figures: dict[str, Any] = {}
    for preset in ("paper", "public-code"):
        run_agent(table, task, "MB", preset=preset, cost="ops", seed=np.random.SeedSequence(99))
        times, cpu = [], []
        for seed in range(max(REPEATS, 5)):
            began, began_cpu = time.perf_counter(), time.process_time()
            run_agent(
                table,
                task,
                "MB",
                preset=preset,
                cost="ops",
                seed=np.random.SeedSequence(seed),
                steps=3200,
            )
            times.append(time.perf_counter() - began)
            cpu.append(time.process_time() - began_cpu)
        median, median_cpu = statistics.median(times), statistics.median(cpu)
        figures[preset] = {
            "s_median": round(median, 4),
            "cpu_s_median": round(median_cpu, 4),
            "x_public": [round(p / median) for p in PUBLIC_MB_3200_S],
            "x_public_cpu": [round(p / median_cpu) for p in PUBLIC_MB_3200_S],
        }
    return figures


def _per_step(table: Any, task: Any) -> dict[str, Any]:
    from metanav.sim.loop import run_agent

    figures: dict[str, Any] = {}
    for preset in ("paper", "public-code"):
        row = {}
        for agent in _compiled_agents():
            cpu = []
            for seed in range(REPEATS):
                began = time.process_time()
                out = run_agent(
                    table, task, agent, preset=preset, cost="ops", seed=np.random.SeedSequence(seed)
                )
                cpu.append(time.process_time() - began)
            row[agent] = {
                "us_per_action": round(statistics.median(cpu) / len(out["step"]) * 1e6, 2),
                "backups_per_action": round(float(out["cost_ops"].mean()), 1),
            }
        figures[preset] = row
    return figures


def _criteria_vs_python(table: Any, task: Any) -> dict[str, Any]:
    """MC-Rel, MC-VOI and MC-Gate (metanav.agents.arbiters): CPU per action of a full-task run, cost
    ops, compiled against the Python loop (``METANAV_ENGINE=python``), medians of 3 seeds."""
    from metanav.sim.loop import run_agent

    figures: dict[str, Any] = {}
    for preset in ("paper", "public-code"):
        row = {}
        for agent in ("MC-Rel", "MC-VOI", "MC-Gate"):
            cpu: dict[str, float] = {}
            before = os.environ.get("METANAV_ENGINE")
            for engine in ("compiled", "python"):
                os.environ["METANAV_ENGINE"] = engine
                times = []
                for seed in range(REPEATS):
                    began = time.process_time()
                    out = run_agent(
                        table,
                        task,
                        agent,
                        preset=preset,
                        cost="ops",
                        seed=np.random.SeedSequence(seed),
                    )
                    times.append(time.process_time() - began)
                cpu[engine] = statistics.median(times) / len(out["step"]) * 1e6
            if before is None:
                os.environ.pop("METANAV_ENGINE")
            else:
                os.environ["METANAV_ENGINE"] = before
            row[agent] = {
                "compiled_us_per_action": round(cpu["compiled"], 2),
                "python_us_per_action": round(cpu["python"], 2),
                "x": round(cpu["python"] / cpu["compiled"], 1),
                "backups_per_action": round(float(out["cost_ops"].mean()), 1),
            }
            print(f"   {agent} {preset}: {row[agent]}", flush=True)
        figures[preset] = row
    return figures


def _mc_overhead(table: Any, task: Any) -> dict[str, Any]:
    """Under cost "wall" in the engine: the MC's own time per step (``mc_ns``) against MF's
    inference (``cost_ns`` of the steps MF won), medians over the steps of 3 MC-EC runs."""
    from metanav.sim.loop import run_agent

    figures: dict[str, Any] = {}
    for preset in ("paper", "public-code"):
        mc, mf = [], []
        for seed in range(REPEATS):
            out = run_agent(
                table, task, "MC-EC", preset=preset, cost="wall", seed=np.random.SeedSequence(seed)
            )
            mc.append(float(np.median(out["mc_ns"])))
            mf.append(float(np.median(out["cost_ns"][out["winner"] == "MF"])))
        figures[preset] = {
            "mc_ns_per_step_median": round(statistics.median(mc)),
            "mf_inference_ns_median": round(statistics.median(mf)),
        }
    return figures


def _wall_and_cpu(args: list[str], repeats: int = REPEATS, **env: str) -> tuple[float, float]:
    """Medians of the whole process's wall time and its CPU time (user + system, from the
    children's rusage): on a loaded machine the CPU time is the steadier figure."""
    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        began = time.perf_counter()
        subprocess.run(args, env=_env(**env), check=True, capture_output=True)
        walls.append(time.perf_counter() - began)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return round(statistics.median(walls), 2), round(statistics.median(cpus), 2)


#: The commands whose ``--help`` is timed, beside ``metanav --help`` (target 0.5 s each): all.
HELP_COMMANDS = (
    "replicate", "sweep", "transitions", "ingest", "gap", "synth explore", "figures", "map",
    "estimate", "trials", "world", "world import", "world export", "world tile", "synth",
    "synth trials",
)  # fmt: skip
#: Runs of each ``--help`` (a quarter of a second each): medians of 5.
HELP_REPEATS = 5


def _start_up(table_dir: Path, tmp: Path, quick: bool) -> dict[str, Any]:
    # As an installed metanav starts: with its bytecode cached (a shell that sets
    # PYTHONDONTWRITEBYTECODE would have every process compile the project from source, ~0.1 s
    # more per command); the first of each row's runs fills the cache, the median is of the rest.
    cached = {"PYTHONDONTWRITEBYTECODE": "", "PYTHONPYCACHEPREFIX": str(tmp / "pycache")}
    replicate = [*METANAV, "replicate", str(table_dir), "--task", str(TASK), "--workers", "1"]
    # the paper's task without its change at 1600 (a 10-step run refuses a change past its end)
    short = tmp / "short.toml"
    short.write_text("steps = 10\ninitial_states = [0, 32]\n[reward]\nstate = 18\nvalue = 1.0\n")
    tiny = [*METANAV, "replicate", str(table_dir), "--task", str(short), "--workers", "1"]
    tiny += ["--runs", "1", "--cost", "ops", "--window", "5", "-o", str(tmp / "tiny")]
    figures: dict[str, Any] = {}
    for key, args, repeats in (
        ("help", [*METANAV, "--help"], HELP_REPEATS),
        ("replicate_1x10", tiny, REPEATS),
        ("replicate_1x10_no_figures", [*tiny, "--no-figures"], REPEATS),
    ):
        figures[f"{key}_s"], figures[f"{key}_cpu_s"] = _wall_and_cpu(args, repeats, **cached)
    figures["help_of"] = {
        command: dict(
            zip(
                ("wall_s", "cpu_s"),
                _wall_and_cpu([*METANAV, *command.split(), "--help"], HELP_REPEATS, **cached),
                strict=True,
            )
        )
        for command in HELP_COMMANDS
    }
    try:
        import torch  # noqa: F401
    except ImportError:
        figures["dqn"] = {"skipped": "torch is not installed"}
        return figures
    if quick:
        figures["dqn"] = {"skipped": "quick run"}
        return figures
    dqn = [*replicate, "--agents", "DQN", "--no-figures", "-o", str(tmp / "dqn")]
    one, one_cpu = _wall_and_cpu([*dqn, "--runs", "1"], **cached)
    three, three_cpu = _wall_and_cpu([*dqn, "--runs", "3"], **cached)
    figures["dqn"] = {
        "one_run_s": one,
        "three_runs_s": three,
        "run_s": round((three - one) / 2, 2),
        "start_up_s": round(one - (three - one) / 2, 2),
        "start_up_cpu_s": round(one_cpu - (three_cpu - one_cpu) / 2, 2),
    }
    # The estimate above counts torch's first-call costs inside the first run as start-up, and
    # takes the difference of two ~10 s measurements; the whole process of a 10-action DQN run
    # bounds the start-up from above directly.
    short_dqn = [*tiny, "--agents", "DQN", "--no-figures"]
    figures["dqn"]["whole_1x10_s"], figures["dqn"]["whole_1x10_cpu_s"] = _wall_and_cpu(
        short_dqn, **cached
    )
    return figures


def _compare(job: tuple[str, str, int, int]) -> tuple[str, str, int, bool]:
    from metanav.sim.loop import COLUMNS, run_agent
    from metanav.sim.task import load_task, read_any_table

    agent, preset, seed, steps = job
    table, task = read_any_table(WORLD), load_task(TASK)
    runs = []
    for engine in ("python", "compiled"):
        os.environ["METANAV_ENGINE"] = engine
        seq = np.random.SeedSequence(seed)
        runs.append(run_agent(table, task, agent, preset=preset, cost="ops", seed=seq, steps=steps))
    same = all(
        runs[0][c].dtype == runs[1][c].dtype
        and np.array_equal(runs[0][c], runs[1][c], equal_nan=runs[0][c].dtype.kind == "f")
        for c in COLUMNS
    )
    return agent, preset, seed, same


def _identical(quick: bool) -> dict[str, Any]:
    tabular = _compiled_agents()
    seeds, steps = (3, 1600) if quick else (20, 6400)
    jobs = [
        (a, p, s, steps) for p in ("paper", "public-code") for a in tabular for s in range(seeds)
    ]
    began = time.perf_counter()
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(_compare, jobs))
    differ = [f"{a}/{p}/seed {s}" for a, p, s, same in results if not same]
    print(f"   identical traces: {len(results) - len(differ)} of {len(results)} runs")
    return {
        "runs_compared": len(results),
        "seeds": seeds,
        "steps": steps,
        "identical": not differ,
        "differ": differ,
        "seconds": round(time.perf_counter() - began, 1),
    }


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    from metanav.core.provenance import Provenance
    from metanav.sim.task import load_task, read_any_table
    from metanav.sim.worldfile import import_world

    figures: dict[str, Any] = {"load_start": _load(), "targets": TARGETS}
    print(f"   load average {figures['load_start']}", flush=True)
    table, task = read_any_table(WORLD), load_task(TASK)
    runs = 10 if quick else 100
    with tempfile.TemporaryDirectory(prefix="bench_engine.") as name:
        tmp = Path(name)
        table_dir = tmp / "table"
        import_world(WORLD).write(table_dir, Provenance("transitions", 1))
        figures["mb_only_3200"] = _mb_only(table, task)
        figures["per_action"] = _per_step(table, task)
        figures["criteria_vs_python_loop"] = _criteria_vs_python(table, task)
        figures["mc_overhead_wall"] = _mc_overhead(table, task)
        figures["protocol_local_2_workers"] = _protocol(table_dir, tmp, runs)
        figures["protocol_dask_2_workers"] = _dask_protocol(table_dir, tmp, runs)
        figures["protocol_peak_memory_mb"] = _protocol_memory(table_dir, tmp, quick)
        figures["start_up"] = _start_up(table_dir, tmp, quick)
    figures["identical_traces"] = _identical(quick)
    figures["load_end"] = _load()
    for key, value in figures.items():
        print(f"   {key}: {value}", flush=True)
    return figures
