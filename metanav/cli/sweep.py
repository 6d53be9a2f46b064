"""`metanav sweep`: a grid over the criteria's parameters, each point set against MB only."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

# The registry's names alone: building the CLI imports neither numba nor torch
# (metanav.agents.registry).
from metanav.agents.registry import AGENTS
from metanav.cli._app import app, say
from metanav.cli._conduct import on_interrupt
from metanav.cli._options import PRESET, ROOT_SEED, RUN_STEPS, SCHEDULER, WORKERS


@app.command("sweep")
def sweep_command(  # noqa: PLR0917 - typer reads the parameters
    table: Annotated[
        Path,
        typer.Argument(
            help="The table: a directory holding transitions.parquet, a transitions.parquet, "
            "or a world .json."
        ),
    ],
    task: Annotated[Path, typer.Option("--task", help="The task .toml (see data/tasks/).")],
    out: Annotated[
        Path,
        typer.Option(
            "-o",
            "--out",
            help="Output folder: sweep.parquet, front.parquet, pareto.png, points/ (the "
            "finished points: run again in the same folder to resume).",
        ),
    ],
    agents: Annotated[
        str,
        typer.Option(help=f"Comma list of the criteria to sweep, among {', '.join(AGENTS)}."),
    ],
    params: Annotated[
        list[str] | None,
        typer.Option(
            "--param",
            help="One axis of the grid, RECORD.FIELD=V1,V2,... over the preset's records "
            "(mc.eta=1,3,7  gate.on_bits=0.5,1,2  voi.price=0.5,2  reliability.mb_to_mf_a=...); "
            "repeat for more axes. Without any, each agent's default alone.",
        ),
    ] = None,
    runs: Annotated[int, typer.Option(help="Runs per point (and of MB only).")] = 20,
    steps: Annotated[int | None, RUN_STEPS] = None,
    seed: Annotated[int, ROOT_SEED] = 0,
    preset: Annotated[str, PRESET] = "paper",
    cost: Annotated[
        str,
        typer.Option(
            help="Cost objective: `ops` (counted backups, bit-for-bit repeatable; default) or "
            "`wall` (measured inference time)."
        ),
    ] = "ops",
    workers: Annotated[int | None, WORKERS] = None,
    scheduler: Annotated[str | None, SCHEDULER] = None,
    keep_traces: Annotated[
        bool, typer.Option("--keep-traces", help="Keep each point's traces.parquet.")
    ] = False,
    defaults: Annotated[
        bool,
        typer.Option(
            "--defaults/--no-defaults",
            help="Also run each agent's default point (the figure marks it).",
        ),
    ] = True,
    search: Annotated[
        str,
        typer.Option(
            help="`grid` (every combination of the --param values) or `nsga2` (Optuna's "
            "NSGA-II over them, resumable from OUT/study.db; needs metanav[search])."
        ),
    ] = "grid",
    trials: Annotated[int, typer.Option(help="With --search nsga2: points per agent.")] = 40,
) -> None:
    """Sweep criteria's parameters on TABLE and TASK: every point RUNS seeded runs, its reward
    and cost as ratios to MB only's, the Pareto front and its figure. Resumable."""
    from metanav.sim.sweep import sweep  # numba and matplotlib: only when sweeping

    kept = f"the finished points are kept in {str(out / 'points')!r}: run it again to resume"
    with on_interrupt(kept):
        result = sweep(
            table,
            task,
            out,
            agents=agents,
            params=params or (),
            runs=runs,
            steps=steps,
            seed=seed,
            preset=preset,
            cost=cost,
            workers=workers,
            scheduler=scheduler,
            keep_traces=keep_traces,
            defaults=defaults,
            search=search,
            trials=trials,
            on_warning=lambda message: say(f"warning: {message}"),
        )
    say(
        f"{result.points} points ({result.ran} run now, {result.points - result.ran} "
        f"already done) -> {result.table}"
    )
    say(f"front -> {result.front}; figure -> {result.figure}")
