"""``metanav gap`` and ``metanav trials``: real-robot trials fed back, and the reality-gap
report."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

from metanav.cli._app import app, say, swapped_folder
from metanav.cli._options import SALVAGE, TYPESTORE
from metanav.pipeline.errors import TrialsError


def _g(value: float | None) -> str:
    return "—" if value is None else f"{value:.3g}"


@app.command("gap")
def gap_command(
    *,
    trials: Annotated[
        Path, typer.Option("--trials", help="trials.parquet of `metanav trials` (or its folder).")
    ],
    sim: Annotated[Path, typer.Option("--sim", help="The output folder of `metanav replicate`.")],
    table: Annotated[
        Path, typer.Option("--table", help="The exploration's folder holding transitions.parquet.")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for report.md, PNGs, metrics.json.")
    ],
    agent: Annotated[
        str | None,
        typer.Option("--agent", help="Agent to compare (default: the trials' only agent)."),
    ] = None,
    change: Annotated[
        int | None,
        typer.Option(
            "--change", help="Step of the task's change (default: the replications' task)."
        ),
    ] = None,
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help="Per-pair test: 'homogeneity' (two-sample, default) or 'goodness-of-fit'.",
        ),
    ] = "homogeneity",
    statistic: Annotated[
        str, typer.Option("--statistic", help="Test statistic: 'g' (likelihood ratio) or 'chi2'.")
    ] = "g",
    min_count: Annotated[
        int, typer.Option("--min-count", help="Test only pairs tried at least this often.")
    ] = 5,
    fdr: Annotated[float, typer.Option("--fdr", help="False discovery rate level.")] = 0.05,
    resamples: Annotated[
        int, typer.Option("--resamples", help="Monte Carlo resamples per pair test.")
    ] = 9999,
    seed: Annotated[int, typer.Option("--seed", help="Seed of every resampling.")] = 0,
    folds: Annotated[
        int,
        typer.Option(
            "--folds",
            help="k of the k-fold over the trials that judges folding them into the simulator "
            "(each fold's simulator fitted on the other folds' trials; 0: skip).",
        ),
    ] = 4,
    fold_runs: Annotated[
        int | None,
        typer.Option("--fold-runs", help="Simulated runs per fold (default: the replication's)."),
    ] = None,
) -> None:
    """Set real trials against the replications and the exploration table: report.md, PNGs and
    metrics.json."""
    # Imported here: matplotlib and scipy.stats are not needed by the other commands.
    from metanav.pipeline.gap.compare import GapOptions, compute_gap, load_inputs
    from metanav.pipeline.gap.report import FIGURES, write_report
    from metanav.pipeline.gap.stats import DynamicsOptions

    options = GapOptions(
        agent=agent,
        change=change,
        seed=seed,
        folds=folds,
        fold_runs=fold_runs,
        dynamics=DynamicsOptions(
            method=method,  # type: ignore[arg-type]  # DynamicsOptions checks it
            statistic=statistic,  # type: ignore[arg-type]
            min_count=min_count,
            fdr=fdr,
            resamples=resamples,
            seed=seed,
        ),
    )
    inputs = load_inputs(trials, sim, table, options)
    result = compute_gap(inputs, options, progress=None)
    # the report folder is one unit, as replicate's: built beside it, swapped in whole, locked
    with swapped_folder(out, ("report.md", "metrics.json", *FIGURES)) as staging:
        made = write_report(result, staging)
    written = {name: out / path.name for name, path in made.items()}
    m = result.metrics
    end = m["performance"]["reward"]["points"]["end"]
    dyn = m["dynamics"]
    say(f"report: {written['report.md']}")
    say(
        f"{m['agent']}: {m['real_runs']} real vs {m['sim_runs']} simulated runs, "
        f"{m['steps_compared']} steps; final reward real - sim {end['difference']['estimate']:.3g} "
        f"[{end['difference']['low']:.3g}, {end['difference']['high']:.3g}]"
    )
    ratio = end.get("ratio") or {}
    if ratio:
        say(
            f"reward ratio real / sim {_g(ratio['estimate'])} [{_g(ratio['low'])}, "
            f"{_g(ratio['high'])}] ({m['prediction']['sim_model']} model)"
        )
    for entry in m["heldout"].get("models", []):
        r = entry["ratio"]
        if r:
            say(
                f"held out ({m['heldout']['folds']}-fold over the trials, folded in): "
                f"{entry['model']} ratio {_g(r['estimate'])} [{_g(r['low'])}, {_g(r['high'])}]"
            )
    dynamics = (
        f"dynamics: {dyn['pairs_flagged']} of {dyn['pairs_tested']} pairs flagged at FDR {fdr}"
        if dyn["recorded"]
        else "dynamics: not compared"
    )
    say(
        f"{dynamics}; occupancy TV {m['visitation']['tv']:.3f} "
        f"(p {m['visitation']['permutation_p']:.3g})"
    )
    for gone in m["not_compared"]:
        say(f"not compared: {gone['section']} ({gone['reason']})")
    if m["not_recorded"]:
        say(f"not recorded in the trials: {', '.join(m['not_recorded'])}")


@app.command("trials")
def trial_traces_command(
    *,
    inputs: Annotated[
        list[Path],
        typer.Argument(help="Trial bags (one run each), or the public implementation's logs."),
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder to write trials.parquet into.")],
    map_path: Annotated[
        Path | None,
        typer.Option("--map", help="The exploration's states.parquet (required for bags)."),
    ] = None,
    agent: Annotated[
        str, typer.Option("--agent", help="The agent that ran the trials (e.g. MC-EC).")
    ] = "MC-EC",
    input_format: Annotated[
        str,
        typer.Option(
            "--format", help="'bags', 'logs' (the public implementation's), or 'auto' (detect)."
        ),
    ] = "auto",
    reward_state: Annotated[
        int | None,
        typer.Option("--reward-state", help="Bags without a reward topic: the rewarded state."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="The trials' root seed, if any.")] = 0,
    pose_topic: Annotated[
        str | None, typer.Option("--pose-topic", help="Pose topic, tf topic or tf:PARENT->CHILD.")
    ] = None,
    msg_dir: Annotated[
        Path | None, typer.Option("--msg-dir", help="Folder of .msg files for custom types.")
    ] = None,
    typestore: Annotated[str | None, TYPESTORE] = None,
    salvage: Annotated[bool, SALVAGE] = False,
) -> None:
    """Map real trials onto the exploration's states: OUT/trials.parquet, in the traces schema."""
    from metanav.pipeline.gap.trials import (
        TRIALS_FILE,
        TrialsOptions,
        is_public_log,
        trials_from_bags,
        trials_from_logs,
    )
    from metanav.pipeline.ingest.options import IngestOptions

    if input_format not in ("auto", "bags", "logs"):
        msg = f"unknown --format {input_format!r}; choose 'auto', 'bags' or 'logs'"
        raise TrialsError(msg)
    logs = [is_public_log(p) for p in inputs]
    if input_format == "auto" and any(logs) and not all(logs):
        msg = "give either bags or the public implementation's logs, not both"
        raise TrialsError(msg)
    ingest_options = IngestOptions(
        pose_topic=pose_topic, msg_dir=msg_dir, typestore=typestore, salvage=salvage
    )
    options = TrialsOptions(
        agent=agent, seed=seed, reward_state=reward_state, ingest=ingest_options
    )
    from_logs = input_format == "logs" or (input_format == "auto" and all(logs))
    if not from_logs and map_path is None:
        msg = "trial bags need the exploration's map: give --map STATES.parquet"
        raise TrialsError(msg)
    with swapped_folder(out, (TRIALS_FILE,)) as staging:
        if from_logs:
            result = trials_from_logs(inputs, staging, options, map_path)
        else:
            assert map_path is not None
            result = trials_from_bags(inputs, map_path, staging, options)
    say(f"trials: {out / TRIALS_FILE} ({result.runs} runs, {result.steps} steps)")
    if result.not_recorded:
        say(f"not recorded (null): {', '.join(result.not_recorded)}")
