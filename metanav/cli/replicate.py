"""`metanav replicate` and `metanav figures`: the paper's protocol on a table, its figures."""

# No `from __future__ import annotations` here: see metanav.cli.
import math
from pathlib import Path
from typing import Annotated

import typer

# The registry's names alone: building the CLI imports neither numba nor torch
# (metanav.agents.registry).
from metanav.agents.registry import AGENTS, PAPER_AGENTS
from metanav.cli._app import app, say, swapped_folder
from metanav.cli._options import PRESET, ROOT_SEED, RUN_STEPS, SCHEDULER, WORKERS
from metanav.sim.phase_options import HOLD, WINDOW, check_phase_options

#: What a replication's folder holds; anything else in ``-o`` is refused rather than deleted.
RESULT_CONTENTS = ("traces.parquet", "summary.json", "summary.md", "figures")


@app.command("replicate")
def replicate_command(  # noqa: PLR0917 - typer reads the parameters
    table: Annotated[
        Path,
        typer.Argument(
            help="The table: a directory holding transitions.parquet (from `metanav transitions` "
            "or `metanav world import`), a transitions.parquet, or a world .json."
        ),
    ],
    task: Annotated[Path, typer.Option("--task", help="The task .toml (see data/tasks/).")],
    out: Annotated[
        Path,
        typer.Option(
            "-o", "--out", help="Output folder: traces.parquet, summary.json/.md, figures/."
        ),
    ],
    agents: Annotated[
        str,
        typer.Option(
            help=f"Comma list of agents among {', '.join(AGENTS)} (the DQNs need PyTorch)."
        ),
    ] = ",".join(PAPER_AGENTS),
    runs: Annotated[int, typer.Option(help="Runs per agent.")] = 100,
    steps: Annotated[int | None, RUN_STEPS] = None,
    seed: Annotated[int, ROOT_SEED] = 0,
    preset: Annotated[str, PRESET] = "paper",
    cost: Annotated[
        str,
        typer.Option(
            help="Inference cost: `wall` (measured ns) or `ops` (counted backups; runs are "
            "then bit-for-bit repeatable)."
        ),
    ] = "wall",
    workers: Annotated[int | None, WORKERS] = None,
    scheduler: Annotated[str | None, SCHEDULER] = None,
    window: Annotated[
        int | None,
        typer.Option(
            help=f"Moving-average window (actions) of the selection phases [default: {WINDOW}, "
            "or the run's length if shorter].",
            show_default=False,
        ),
    ] = None,
    hold: Annotated[
        int, typer.Option(help="Steps a phase must last to count (selection phase timing).")
    ] = HOLD,
    draw: Annotated[
        bool,
        typer.Option(
            "--figures/--no-figures",
            help="Draw the figures after the traces and summary are written (`metanav figures` "
            "draws them later).",
        ),
    ] = True,
    model: Annotated[
        str,
        typer.Option(
            "--model",
            help="The world's transition model: auto (the model.parquet of `metanav transitions "
            "--model` beside the table, if any, else the table), first (the table), or a "
            "model.parquet's path. The agents see the table's states either way.",
        ),
    ] = "auto",
) -> None:
    """Run the chosen agents RUNS times each on TABLE and TASK; write traces, summary, figures.

    The output folder is one unit: everything is built in a hidden folder beside it and swapped
    in at the end, so that a killed run leaves the old result whole; a folder another run is
    writing is refused.
    """
    from metanav.sim.replicate import replicate
    from metanav.sim.summary import summary_from_traces  # scipy.stats: only when summarising

    # Interrupted before the swap (the block's end), the folder keeps what it held.
    with swapped_folder(out, RESULT_CONTENTS) as staging:
        result = replicate(
            table,
            task,
            staging,
            agents=agents,
            runs=runs,
            steps=steps,
            seed=seed,
            preset=preset,
            cost=cost,
            workers=workers,
            scheduler=scheduler,
            window=window,
            hold=hold,
            on_warning=lambda message: say(f"warning: {message}"),
            model=model,
        )
        if result.parameters.get("model", "first") != "first":
            say(f"world: the {result.parameters['model']} model {result.parameters['model_file']}")
        say(
            f"{result.rows} steps of {_runs(runs, len(result.parameters['agents']))} in "
            f"{result.seconds:.1f} s wall "
            f"({result.cpu_seconds:.1f} s CPU in the runs)"
        )
        if window is None:  # the default, shortened to a run shorter than it
            window = min(WINDOW, int(result.parameters["steps"]))
        summary = summary_from_traces(staging, window=window, hold=hold)
        for name, entry in summary["agents"].items():
            reward, ratio = entry["reward"]["end"], entry["ratio_to_MB"]
            # the DQN counts multiply-accumulates, MB backups (metanav.sim.summary.ops_unit)
            ops = "backups/MB" if entry["ops_unit"] == "backups" else "MACs/MB's backups"
            say(
                f"  {name:7s} reward {reward['mean']:.1f} ± {_sd(reward['sd'])}"
                f"   reward/MB {_ratio(ratio['reward'])}   cost/MB {_ratio(ratio['cost_s'])}"
                f"   {ops} {_ratio(ratio['cost_ops'])}"
            )
        if draw:
            from metanav.sim.figures import figures_from_traces  # matplotlib: only when drawing

            say("drawing the figures (about 4 s; --no-figures skips them)")
            written = figures_from_traces(staging, window=window)
    if not draw:
        say(
            f"traces -> {out / 'traces.parquet'}; summary -> {out / 'summary.md'}; "
            f"figures skipped (`metanav figures {out}` draws them)"
        )
        return
    say(
        f"traces -> {out / 'traces.parquet'}; summary -> {out / 'summary.md'}; "
        f"{len(written)} figures -> {out / 'figures'}"
    )


@app.command("figures")
def figures_command(
    out: Annotated[
        Path, typer.Argument(help="A `metanav replicate` output folder (with traces.parquet).")
    ],
    window: Annotated[
        int, typer.Option(help="Moving-average window (actions) of the selection curves.")
    ] = WINDOW,
    summary: Annotated[
        bool, typer.Option("--summary/--no-summary", help="Recompute summary.json/.md too.")
    ] = False,
    hold: Annotated[
        int, typer.Option(help="With --summary: steps a selection phase must last to count.")
    ] = HOLD,
) -> None:
    """Redraw the figures of a replication from its traces."""
    from metanav.core.outfolder import folder_lock
    from metanav.sim.figures import figures_from_traces  # matplotlib: only when drawing
    from metanav.sim.summary import summary_from_traces  # scipy.stats: only when summarising

    check_phase_options(window=window, hold=hold)
    # the replication's lock: a replicate into this folder meanwhile would mix old figures with
    # new traces
    with folder_lock(out.absolute()):
        if summary:
            summary_from_traces(out, window=window, hold=hold)
        written = figures_from_traces(out, window=window)
    say(f"{len(written)} figures -> {out / 'figures'}")


def _sd(value: float | None) -> str:
    """A standard deviation, or – where one run gives none."""
    return "–" if value is None or math.isnan(value) else f"{value:.1f}"


def _ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _runs(runs: int, agents: int) -> str:
    """``400 runs (100 x 4 agents)``: the runs done, counted whole."""
    total = runs * agents
    plural = "" if total == 1 else "s"
    return f"{total} run{plural}" + (f" ({runs} x {agents} agents)" if agents > 1 else "")
