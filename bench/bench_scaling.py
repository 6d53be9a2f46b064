"""The scaling study (issue 14, part 3): MB's inference cost, the meta-controller's overhead and
MC-EC's total against MB-only's, on worlds of ~40, ~400 and ~4000 states (docs/scaling.md).

Worlds: ``metanav world tile`` of the real arena (``../shared/data/realisticNavWorld.json``,
imported) with the paper's task (``data/tasks/paper_real_arena.toml``), 1, 11 and 105 copies
(38, 418 and 3990 states; :mod:`metanav.sim.tiling` for the layout: start and first goal in copy 0,
the goal change one corridor away in copy 1, corridors of 4 counts each way).

Runs (the library's :func:`metanav.sim.loop.run_agent`, seeds
:func:`metanav.sim.replicate.run_seed`, root 0): the full task (6400 actions) under ``cost wall``
and ``cost ops``; every tabular agent (MF, MB, MC-EC, MC-E, MC-Rnd, MC-Rel, MC-VOI, MC-Gate), all in
the compiled engine, 10 runs at 38 and 418 states, 5 at 3990. ``--quick``: 3 runs (2 at 3990).
``PYTHON_LOOP`` (empty: every criterion is compiled) names agents to run on the Python loop instead,
3 runs at 38 and 418 states, beside 3 runs of MB-only on the Python loop
(``METANAV_ENGINE=python``), so that such a criterion's wall cost is compared with an MB timed the
same way.

Per world and agent: reward (mean), inference cost (``cost_ns``, ``cost_ops``), the MC's own
time (``mc_ns``), MB's inference per step where it ran (ns, median and mean), and the ratios to
MB-only's means: reward/MB, cost/MB (wall: inference alone and inference + arbitration; ops:
backups). Each run's wall cost is measured in a warm worker (one 200-action run of each agent
first). Workers: 2 processes at 38 and 418 states, 1 at 3990 (a run holds ~6 GB there).

The figure (cost ratio against world size, per criterion, wall and ops, break-even at 1) and a
Markdown table go to docs/scaling/ in the full run (to the temporary folder with ``--quick``).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT.parent / "shared" / "data" / "realisticNavWorld.json"
NEWGOAL = ROOT / "data" / "real-arena" / "newgoal"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"
DOCS = ROOT / "docs" / "scaling"
COPIES = (1, 11, 105)
COMPILED = ("MF", "MB", "MC-EC", "MC-E", "MC-Rnd", "MC-Rel", "MC-VOI", "MC-Gate")
PYTHON_LOOP: tuple[str, ...] = ()
COSTS = ("wall", "ops")
#: The arbitration criteria, as the results name them.
CRITERIA = (
    *(a for a in COMPILED if a.startswith("MC")),
    *(f"{a} (Python loop)" for a in PYTHON_LOOP),
)
ROOT_SEED = 0
WARM_UP_STEPS = 200
BIG = 105  # copies from which a run is big enough (memory) to take one worker
SKIP_BIG = (
    "runs on the Python loop (not compiled yet): ~9 s CPU per 1600 actions and ~4 GB at this size"
)

# A worker's world, read once.
_WORLD: dict[str, Any] = {}


#: (agent, engine): the compiled agents, and MB-only on the Python loop beside the agents that
#: take it, so that their wall costs are compared with an MB-only timed the same way.
_AGENTS = (
    *((a, "compiled") for a in COMPILED),
    *((a, "python") for a in (("MB", *PYTHON_LOOP) if PYTHON_LOOP else ())),
)


def _runs(copies: int, agent: str, engine: str, quick: bool) -> int:
    if engine == "python":
        if copies >= BIG:
            return 0
        return (1 if copies == 1 else 0) if quick else 3
    if copies >= BIG:
        return 2 if quick else 5
    return 3 if quick else 10


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _open(folder: str) -> None:
    from metanav.core.table import TransitionTable
    from metanav.sim.task import load_task

    _WORLD["table"] = TransitionTable.read(Path(folder))
    _WORLD["task"] = load_task(Path(folder) / "task.toml")
    _WORLD["warm"] = set()


def _one(job: tuple[str, str, str, int]) -> dict[str, Any]:
    """One run in a worker: its totals and per-step figures."""
    from metanav.sim.engine import ENGINE_ENV
    from metanav.sim.loop import run_agent
    from metanav.sim.replicate import run_seed

    agent, engine, cost, run = job
    os.environ[ENGINE_ENV] = engine
    table, task = _WORLD["table"], _WORLD["task"]
    if cost == "wall" and (agent, engine) not in _WORLD["warm"]:  # the kernel, numpy's first calls
        seed = np.random.SeedSequence(0)
        run_agent(table, task, agent, cost="wall", seed=seed, steps=WARM_UP_STEPS)
        _WORLD["warm"].add((agent, engine))
    began = time.process_time()
    out = run_agent(table, task, agent, cost=cost, seed=run_seed(ROOT_SEED, run, agent))
    cpu = time.process_time() - began
    row: dict[str, Any] = {
        "agent": agent,
        "engine": engine,
        "cost": cost,
        "run": run,
        "cpu_s": cpu,
        "reward": float(out["reward"].sum()),
        "cost_ops": int(out["cost_ops"].sum()),
        "states_visited": len(np.unique(out["state"])),
    }
    if cost == "wall":
        mb_steps = out["winner"] == "MB"
        mb_ns = out["cost_ns"][mb_steps]
        row.update(
            cost_ns=int(out["cost_ns"].sum()),
            mc_ns=int(out["mc_ns"].sum()),
            mc_ns_median=float(np.median(out["mc_ns"])),
            mb_steps=int(mb_steps.sum()),
            mb_ns_median=float(np.median(mb_ns)) if len(mb_ns) else None,
            mb_ns_mean=float(mb_ns.mean()) if len(mb_ns) else None,
        )
    return row


def _make_world(copies: int, folder: Path) -> dict[str, Any]:
    from metanav.sim.task import load_task, read_any_table
    from metanav.sim.tiling import tile_world, write_tiled

    began = time.perf_counter()
    world = tile_world(read_any_table(WORLD), load_task(TASK), copies)
    write_tiled(world, folder, inputs=[WORLD, TASK, NEWGOAL])
    return {
        "copies": copies,
        "states": world.table.n_states,
        "distances": {str(k): v for k, v in world.distances.items()},
        "corridor": world.corridor._asdict(),
        "tile_s": round(time.perf_counter() - began, 1),
    }


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(values)) if values else None


def _median(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(statistics.median(values)) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


def _summarise(rows: list[dict[str, Any]], steps: int) -> dict[str, Any]:
    """Per agent: means over its runs, and the ratios to MB-only's means."""
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for row in rows:
        by.setdefault((row["agent"], row["engine"], row["cost"]), []).append(row)
    agents: dict[str, Any] = {}
    for agent, engine in _AGENTS:
        wall, ops = by.get((agent, engine, "wall"), []), by.get((agent, engine, "ops"), [])
        if not wall and not ops:
            continue
        # each against MB-only run the same way: the compiled engine, or the Python loop
        mb_wall, mb_ops = by.get(("MB", engine, "wall"), []), by.get(("MB", engine, "ops"), [])
        mb_ns = _mean(mb_wall, "cost_ns")
        inference = _mean(wall, "cost_ns")
        mc = _mean(wall, "mc_ns")
        total = None if inference is None or mc is None else inference + mc
        agents[agent if engine == "compiled" else f"{agent} (Python loop)"] = {
            "engine": engine,
            "runs": {"wall": len(wall), "ops": len(ops)},
            "reward_wall": _mean(wall, "reward"),
            "reward_ops": _mean(ops, "reward"),
            "reward_per_mb_wall": _ratio(_mean(wall, "reward"), _mean(mb_wall, "reward")),
            "reward_per_mb_ops": _ratio(_mean(ops, "reward"), _mean(mb_ops, "reward")),
            "inference_ns_per_step": None if inference is None else inference / steps,
            "mc_ns_per_step_mean": None if mc is None else mc / steps,
            "mc_ns_per_step_median": _median(wall, "mc_ns_median"),
            "mb_inference_ns_median": _median(wall, "mb_ns_median"),
            "mb_inference_ns_mean": _mean(wall, "mb_ns_mean"),
            "mb_share": _ratio(_mean(wall, "mb_steps"), steps),
            "cost_per_mb_wall_inference": _ratio(inference, mb_ns),
            "cost_per_mb_wall_total": _ratio(total, mb_ns),
            "cost_per_mb_ops": _ratio(_mean(ops, "cost_ops"), _mean(mb_ops, "cost_ops")),
            "backups_per_step": _ratio(_mean(ops, "cost_ops"), steps),
            "states_visited": _mean(ops or wall, "states_visited"),
            "cpu_s_per_run": _median(wall + ops, "cpu_s"),
        }
    return agents


def _study(folder: Path, copies: int, quick: bool, steps: int) -> dict[str, Any]:
    jobs = [
        (agent, engine, cost, run)
        for agent, engine in _AGENTS
        for cost in COSTS
        for run in range(_runs(copies, agent, engine, quick))
    ]
    workers = 1 if copies >= BIG else 2
    began, load = time.perf_counter(), _load()
    with ProcessPoolExecutor(workers, initializer=_open, initargs=(str(folder),)) as pool:
        rows = list(pool.map(_one, jobs))
    seconds = time.perf_counter() - began
    skipped = [a for a in PYTHON_LOOP if _runs(copies, a, "python", quick) == 0]
    return {
        "workers": workers,
        "jobs": len(jobs),
        "seconds": round(seconds, 1),
        "cpu_s": round(sum(r["cpu_s"] for r in rows), 1),
        "load_start": load,
        "load_end": _load(),
        "skipped": dict.fromkeys(skipped, SKIP_BIG if copies >= BIG else "quick run"),
        "agents": _summarise(rows, steps),
    }


def _fmt(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _table(results: dict[str, Any]) -> str:
    lines = [
        "| states | agent | runs (wall/ops) | reward/MB (wall) | reward/MB (ops) | "
        "MB inference ns (median / mean) | MC ns/step (median / mean) | "
        "cost/MB wall: inference | cost/MB wall: + arbitration | cost/MB ops | "
        "backups/step | states visited |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for world in results["worlds"]:
        for agent, a in world["agents"].items():
            lines.append(
                f"| {world['states']} | {agent} | {a['runs']['wall']}/{a['runs']['ops']} | "
                f"{_fmt(a['reward_per_mb_wall'])} | {_fmt(a['reward_per_mb_ops'])} | "
                f"{_fmt(a['mb_inference_ns_median'], 0)} / {_fmt(a['mb_inference_ns_mean'], 0)} | "
                f"{_fmt(a['mc_ns_per_step_median'], 0)} / {_fmt(a['mc_ns_per_step_mean'], 0)} | "
                f"{_fmt(a['cost_per_mb_wall_inference'])} | {_fmt(a['cost_per_mb_wall_total'])} | "
                f"{_fmt(a['cost_per_mb_ops'])} | {_fmt(a['backups_per_step'], 0)} | "
                f"{_fmt(a['states_visited'], 0)} |"
            )
    return "\n".join(lines) + "\n"


def _figure(results: dict[str, Any], path: Path) -> None:
    import matplotlib as mpl

    mpl.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=False)
    panels = (
        ("cost_per_mb_wall_total", "(inference + arbitration)", "-"),
        ("cost_per_mb_wall_inference", "(inference alone)", ":"),
    )
    for n, criterion in enumerate(CRITERIA):
        colour = f"C{n}"  # one colour per criterion in both panels
        for key, label, style in panels if criterion == "MC-EC" else panels[:1]:
            xs, ys = _series(results, criterion, key)
            if xs:
                axes[0].plot(xs, ys, style, color=colour, marker="o", label=f"{criterion} {label}")
        xs, ys = _series(results, criterion, "cost_per_mb_ops")
        if xs:
            axes[1].plot(xs, ys, "-", color=colour, marker="o", label=criterion)
    for ax, title in zip(
        axes, ("cost / MB-only's, --cost wall", "--cost ops (backups)"), strict=True
    ):
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="break-even")
        ax.set_xscale("log")
        ax.set_xlabel("world size (states)")
        ax.set_ylabel("cost / MB-only's")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _series(results: dict[str, Any], agent: str, key: str) -> tuple[list[int], list[float]]:
    xs, ys = [], []
    for world in results["worlds"]:
        value = world["agents"].get(agent, {}).get(key)
        if value is not None:
            xs.append(world["states"])
            ys.append(value)
    return xs, ys


def _break_even(results: dict[str, Any]) -> dict[str, Any]:
    """Per criterion: the sizes at which its wall total is under MB-only's."""
    found = {}
    for agent in CRITERIA:
        xs, ys = _series(results, agent, "cost_per_mb_wall_total")
        found[agent] = {str(x): y < 1.0 for x, y in zip(xs, ys, strict=True)}
    return found


def run(quick: bool = False) -> dict[str, Any]:
    if not WORLD.exists():
        return {"skipped": f"{WORLD} is absent: the paper's arena is not on this machine"}
    from metanav.sim.task import load_task

    steps = load_task(TASK).steps
    results: dict[str, Any] = {"load_start": _load(), "steps": steps, "worlds": []}
    print(f"   load average {results['load_start']}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_scaling.") as name:
        tmp = Path(name)
        for copies in COPIES:
            folder = tmp / f"tiled{copies}"
            world = _make_world(copies, folder)
            print(f"   {world['states']} states: tiled in {world['tile_s']} s", flush=True)
            world.update(_study(folder, copies, quick, steps))
            results["worlds"].append(world)
            print(f"   {world['states']} states: {world['seconds']} s wall, {world['cpu_s']} s CPU")
            for agent, a in world["agents"].items():
                print(
                    f"     {agent}: reward/MB {_fmt(a['reward_per_mb_wall'])}, cost/MB wall "
                    f"{_fmt(a['cost_per_mb_wall_inference'])} (+MC "
                    f"{_fmt(a['cost_per_mb_wall_total'])}), ops {_fmt(a['cost_per_mb_ops'])}, "
                    f"MB ns median {_fmt(a['mb_inference_ns_median'], 0)}, MC ns/step "
                    f"{_fmt(a['mc_ns_per_step_mean'], 0)}",
                    flush=True,
                )
            # free the big world's disk before the next one
            for path in sorted(folder.rglob("*"), reverse=True):
                path.unlink() if path.is_file() else path.rmdir()
        results["break_even_wall"] = _break_even(results)
        results["load_end"] = _load()
        out = tmp if quick else DOCS
        _figure(results, out / "cost_ratio.png")
        (out / "table.md").write_text(_table(results))
        print(f"   figure: {out / 'cost_ratio.png'}")
        print(_table(results))
    return results
