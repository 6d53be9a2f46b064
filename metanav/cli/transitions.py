"""``metanav transitions|map|estimate``: recordings to the map, the steps and the table."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from metanav.cli._app import app, say
from metanav.cli._options import (
    ACTION_TOPIC,
    BUMP_TOPIC,
    DROP_JUMPS,
    MAX_SPEED,
    MSG_DIR,
    POSE_TOPIC,
    SALVAGE,
    STATE_TOPIC,
    TYPESTORE,
)
from metanav.pipeline.ingest.options import IngestOptions
from metanav.pipeline.transitions.options import DEFAULT_SPACING, SegmentOptions

if TYPE_CHECKING:
    from metanav.pipeline.transitions.estimate import MapOptions

# The help's defaults come from light option modules above; each command imports its stages
# (pandas, pyarrow, scipy) when it runs.

_METHOD = typer.Option(
    "--method",
    help="Map builder: incremental (the paper's evenly spaced centres, in visiting order), "
    "even (the same rule over the explored space, widest first), kmeans, or grid.",
)
_SPACING = typer.Option(
    "--spacing", help="Metres between centres (incremental, even, grid maps).", show_default=True
)
_STATES = typer.Option("--states", help="Number of states (k-means).")
_SEED = typer.Option("--seed", help="Seed of the k-means start.")
_MAP = typer.Option(
    "--map", help="Reuse this states.parquet (e.g. the exploration's map for trial logs)."
)
_INFER = typer.Option(
    "--infer-actions",
    help="Ignore recorded action commands and infer each action from the motion.",
)
_INFER_FROM = typer.Option(
    "--infer-from",
    help="Inferred direction: heading (the base's yaw at the action's end) or displacement.",
)
_INFER_BY = typer.Option(
    "--infer-by",
    help="Without an action topic, what ends an action: pauses (the decision layer's, as the "
    "paper's robot makes), state-changes (a robot that drives on), or auto (state changes for a "
    "bag with more than 2 state changes per stretch of motion between pauses).",
)
_SMOOTH = typer.Option(
    "--smooth", help="Seconds of moving average of the positions on which state changes are found."
)
_BAND = typer.Option(
    "--boundary-band",
    help="Metres: a stop without a bump this close to a boundary ahead has crossed it (the "
    "robot stops on entering a state). Raise it towards the localisation error when the map "
    "is the robot's own, rebuilt from its poses (about 1 cm on the stand-in).",
)
_SETTLE = typer.Option(
    "--settle",
    help="Seconds of rest before a command averaged to read the state (0: the single pose).",
)
_DWELL = typer.Option(
    "--dwell",
    help="Seconds: without an action topic, a shorter pause does not end an action; cut at "
    "state changes, a shorter stay is jitter unless --dwell-distance is travelled in it.",
)
_DWELL_DISTANCE = typer.Option(
    "--dwell-distance",
    help="Metres: cut at state changes, a stay shorter than --dwell counts as a state if the "
    "robot travels this far in it (a robot that drives through states; 0: --dwell alone).",
)
_MODEL = typer.Option(
    "--model",
    help="The simulator's transition model: first (the paper's table P(s'|s,a), the default), "
    "auto (every candidate scored by held-out likelihood, the simplest within the best's 95 % "
    "interval kept), or a candidate: smoothed, prev-action, entry, prev-state (a hidden "
    "context the agents do not see), fine (a finer partition of the poses: scored, kept by "
    "name only). Writes model.parquet and scores.json beside the table.",
)
_FOLDS = typer.Option(
    "--folds",
    help="k of the k-fold over the exploration (contiguous stretches of time; with "
    "score --trials the trials are the held-out data and no fold is made).",
)
_BLOCKS = typer.Option(
    "--blocks", help="Stretches the exploration is cut into for the score's 95 % interval."
)
_SEG = SegmentOptions()
_INGEST = IngestOptions()


def _options(
    method: str, spacing: float, states: int | None, seed: int, map_path: Path | None
) -> "MapOptions":
    from metanav.pipeline.transitions.estimate import MapOptions

    return MapOptions(method=method, spacing=spacing, states=states, seed=seed, map_path=map_path)


@app.command("map")
def map_command(  # noqa: PLR0917 - typer reads the parameters
    poses: Annotated[Path, typer.Argument(help="poses.parquet written by `metanav ingest`.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder to write states.parquet into.")],
    method: Annotated[str, _METHOD] = "incremental",
    spacing: Annotated[float, _SPACING] = DEFAULT_SPACING,
    states: Annotated[int | None, _STATES] = None,
    seed: Annotated[int, _SEED] = 0,
) -> None:
    """Build the topological map of a pose stream: OUT/states.parquet."""
    from metanav.core.provenance import Provenance, describe_inputs
    from metanav.core.schemas import STATES
    from metanav.pipeline.transitions.estimate import build_map

    state_map = build_map(poses, _options(method, spacing, states, seed, None))
    provenance = Provenance(STATES.name, STATES.version, inputs=describe_inputs([poses]))
    path = state_map.write(out, provenance)
    say(f"states: {path} ({state_map.n_states} states, frame {state_map.frame!r})")


@app.command("estimate")
def estimate_command(  # noqa: PLR0917 - typer reads the parameters
    poses: Annotated[
        Path, typer.Option("--poses", help="poses.parquet written by `metanav ingest`.")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for states, steps, transitions.parquet.")
    ],
    events: Annotated[
        Path | None,
        typer.Option("--events", help="events.parquet of the same ingest (actions, bumps)."),
    ] = None,
    map_path: Annotated[Path | None, _MAP] = None,
    method: Annotated[str, _METHOD] = "incremental",
    spacing: Annotated[float, _SPACING] = DEFAULT_SPACING,
    states: Annotated[int | None, _STATES] = None,
    seed: Annotated[int, _SEED] = 0,
    infer: Annotated[bool, _INFER] = False,
    infer_from: Annotated[str, _INFER_FROM] = _SEG.infer_from,
    infer_by: Annotated[str, _INFER_BY] = _SEG.infer_by,
    smooth: Annotated[float, _SMOOTH] = _SEG.smooth,
    settle: Annotated[float, _SETTLE] = _SEG.settle,
    band: Annotated[float, _BAND] = _SEG.band,
    dwell: Annotated[float, _DWELL] = _SEG.dwell,
    dwell_distance: Annotated[float, _DWELL_DISTANCE] = _SEG.dwell_distance,
) -> None:
    """Segment poses and events into actions and count the transition table."""
    from metanav.pipeline.transitions.estimate import build_tables

    result = build_tables(
        poses,
        events,
        out,
        _options(method, spacing, states, seed, map_path),
        SegmentOptions(
            infer=infer,
            infer_from=infer_from,
            infer_by=infer_by,
            smooth=smooth,
            settle=settle,
            band=band,
            dwell=dwell,
            dwell_distance=dwell_distance,
        ),
    )
    for line in result.summary_lines():
        say(line)


@app.command("transitions")
def transitions_command(  # noqa: PLR0917 - typer reads the parameters
    bags: Annotated[
        list[Path],
        typer.Argument(help="Recordings: ROS 1 .bag files, ROS 2 bag folders, .mcap files."),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "-o",
            "--out",
            help="Output folder: poses, events, states, steps and transitions .parquet.",
        ),
    ],
    map_path: Annotated[Path | None, _MAP] = None,
    method: Annotated[str, _METHOD] = "incremental",
    spacing: Annotated[float, _SPACING] = DEFAULT_SPACING,
    states: Annotated[int | None, _STATES] = None,
    seed: Annotated[int, _SEED] = 0,
    infer: Annotated[bool, _INFER] = False,
    infer_from: Annotated[str, _INFER_FROM] = _SEG.infer_from,
    infer_by: Annotated[str, _INFER_BY] = _SEG.infer_by,
    smooth: Annotated[float, _SMOOTH] = _SEG.smooth,
    settle: Annotated[float, _SETTLE] = _SEG.settle,
    band: Annotated[float, _BAND] = _SEG.band,
    dwell: Annotated[float, _DWELL] = _SEG.dwell,
    dwell_distance: Annotated[float, _DWELL_DISTANCE] = _SEG.dwell_distance,
    pose_topic: Annotated[str | None, POSE_TOPIC] = None,
    typestore: Annotated[str | None, TYPESTORE] = None,
    msg_dir: Annotated[Path | None, MSG_DIR] = None,
    salvage: Annotated[bool, SALVAGE] = False,
    max_speed: Annotated[float, MAX_SPEED] = _INGEST.max_speed,
    drop_jumps: Annotated[bool, DROP_JUMPS] = False,
    action_topic: Annotated[str, ACTION_TOPIC] = _INGEST.action_topic,
    bump_topic: Annotated[str, BUMP_TOPIC] = _INGEST.bump_topic,
    state_topic: Annotated[str, STATE_TOPIC] = _INGEST.state_topic,
    fold: Annotated[
        list[Path] | None,
        typer.Option(
            "--fold-trials",
            help="trials.parquet of `metanav trials` on this map (with --map): its transitions "
            "are added to the table as more experience (resets left out; repeatable).",
        ),
    ] = None,
    model: Annotated[str, _MODEL] = "first",
    folds: Annotated[int, _FOLDS] = 5,
    blocks: Annotated[int, _BLOCKS] = 50,
) -> None:
    """Ingest recordings and make the map, the steps and the transition table in one go."""
    from metanav.pipeline.transitions.choose import ModelOptions
    from metanav.pipeline.transitions.estimate import transitions_from_bags

    model_options = ModelOptions(model=model, folds=folds, blocks=blocks)

    ingest_options = IngestOptions(
        pose_topic=pose_topic,
        typestore=typestore,
        msg_dir=msg_dir,
        salvage=salvage,
        max_speed=max_speed,
        drop_jumps=drop_jumps,
        action_topic=action_topic,
        bump_topic=bump_topic,
        state_topic=state_topic,
    )
    ingested, result = transitions_from_bags(
        bags,
        out,
        ingest_options,
        _options(method, spacing, states, seed, map_path),
        SegmentOptions(
            infer=infer,
            infer_from=infer_from,
            infer_by=infer_by,
            smooth=smooth,
            settle=settle,
            band=band,
            dwell=dwell,
            dwell_distance=dwell_distance,
        ),
        fold=fold or [],
        model_options=model_options,
    )
    say(f"poses: {out / 'poses.parquet'} ({ingested.poses_written} from {ingested.pose_source})")
    kinds = ", ".join(f"{k} {v}" for k, v in ingested.events_by_kind.items()) or "none"
    say(f"events: {out / 'events.parquet'} ({kinds})")
    if ingested.dropped:
        say("dropped poses: " + ", ".join(f"{k} {v}" for k, v in ingested.dropped.items()))
    for warning in ingested.warnings:
        say(f"warning: {warning}")
    for line in result.summary_lines():
        say(line)
    for path, added in (result.folded or {}).items():
        say(f"folded: {added} trial transitions of {path} into {out / 'transitions.parquet'}")
    if result.model is not None:
        for line in result.model.summary_lines():
            say(line)


@app.command("score")
def score_command(  # noqa: PLR0917 - typer reads the parameters
    table: Annotated[
        Path,
        typer.Argument(help="A folder of `metanav transitions` (transitions and steps.parquet)."),
    ],
    trials: Annotated[
        Path | None,
        typer.Option(
            "--trials",
            help="trials.parquet of `metanav trials` on the table's map: fit on the whole "
            "exploration, score on these held-out trials (default: k-fold over the exploration).",
        ),
    ] = None,
    folds: Annotated[int, _FOLDS] = 5,
    blocks: Annotated[int, _BLOCKS] = 50,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap.")] = 0,
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Also write the scores to this JSON file.")
    ] = None,
) -> None:
    """How well each transition model predicts the robot: the held-out log-likelihood of the
    next state, in nats per step with a 95 % interval, and the model the selection rule keeps."""
    from metanav.core.atomic import write_json_atomic
    from metanav.pipeline.errors import ModelOptionError
    from metanav.pipeline.transitions.choose import (
        ModelOptions,
        folded_into,
        score_folder,
        score_lines,
    )

    if out is not None and (out.is_symlink() or (out.exists() and not out.is_file())):
        msg = (
            f"-o {str(out)!r} is not a regular file (a folder, a device or a link): give the "
            "path of a new or existing .json file"
        )
        raise ModelOptionError("out", msg)
    options = ModelOptions(model="auto", folds=folds, blocks=blocks, seed=seed)
    _, scores = score_folder(table, options, trials)
    for line in score_lines(scores):
        say(line)
    for path in folded_into(table):
        say(f"  (trained with the trials folded into the table too: {path})")
    say(f"best: {scores.best}; kept by the rule: {scores.chosen}")
    if out is not None:
        payload = {
            "table": str(table),
            "trials": None if trials is None else str(trials),
            "options": {"folds": folds, "blocks": blocks, "seed": seed},
            **scores.as_dict(),
        }
        write_json_atomic(payload, out)
        say(f"scores: {out}")
