"""``metanav ingest BAG... -o OUT_DIR``: recordings to poses.parquet and events.parquet."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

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

_DEFAULTS = IngestOptions()


@app.command("ingest")
def ingest_command(  # noqa: PLR0917 - typer reads the parameters
    bags: Annotated[
        list[Path],
        typer.Argument(
            help="Recordings: ROS 1 .bag files, ROS 2 bag folders, .mcap files (read in time "
            "order)."
        ),
    ],
    out_dir: Annotated[
        Path,
        typer.Option("-o", "--out", help="Output folder for poses.parquet, events.parquet."),
    ],
    pose_topic: Annotated[str | None, POSE_TOPIC] = None,
    typestore: Annotated[str | None, TYPESTORE] = None,
    msg_dir: Annotated[Path | None, MSG_DIR] = None,
    salvage: Annotated[bool, SALVAGE] = False,
    max_speed: Annotated[float, MAX_SPEED] = _DEFAULTS.max_speed,
    drop_jumps: Annotated[bool, DROP_JUMPS] = False,
    stamps: Annotated[
        str,
        typer.Option(
            "--stamps", help="Pose times: header, log (receive time) or auto (header if usable)."
        ),
    ] = _DEFAULTS.stamps,
    action_topic: Annotated[str, ACTION_TOPIC] = _DEFAULTS.action_topic,
    bump_topic: Annotated[str, BUMP_TOPIC] = _DEFAULTS.bump_topic,
    state_topic: Annotated[str, STATE_TOPIC] = _DEFAULTS.state_topic,
    reward_topic: Annotated[
        str, typer.Option(help="Rewards (std_msgs/Float64).")
    ] = _DEFAULTS.reward_topic,
    expert_topic: Annotated[
        str, typer.Option(help="The winning expert (std_msgs/String: MF, MB, DQN).")
    ] = _DEFAULTS.expert_topic,
    inference_topic: Annotated[
        str, typer.Option(help="Inference time in ns (std_msgs/Int64).")
    ] = _DEFAULTS.inference_topic,
    inference_ops_topic: Annotated[
        str, typer.Option(help="Inference in counted Bellman backups (std_msgs/Int64).")
    ] = _DEFAULTS.inference_ops_topic,
) -> None:
    """Read recordings into OUT/poses.parquet and OUT/events.parquet."""
    # Here, not at the top: the readers import pandas and pyarrow, which the help does not need.
    from metanav.pipeline.ingest.read import ingest

    options = IngestOptions(
        pose_topic=pose_topic,
        typestore=typestore,
        msg_dir=msg_dir,
        salvage=salvage,
        max_speed=max_speed,
        drop_jumps=drop_jumps,
        action_topic=action_topic,
        bump_topic=bump_topic,
        state_topic=state_topic,
        reward_topic=reward_topic,
        expert_topic=expert_topic,
        inference_topic=inference_topic,
        inference_ops_topic=inference_ops_topic,
        stamps=stamps,
    )
    summary = ingest(bags, out_dir, options)
    say(f"pose source: {summary.pose_source} ({summary.pose_type}): {summary.reason}")
    say(
        f"poses: {summary.poses_written} in frame(s) {', '.join(summary.frames)}, "
        f"timed by {summary.time_basis} stamps -> {out_dir / 'poses.parquet'}"
    )
    if len(summary.bags) > 1:
        say("poses per bag: " + ", ".join(f"{b.bag} {b.poses}" for b in summary.bags))
    kinds = ", ".join(f"{k} {v}" for k, v in summary.events_by_kind.items()) or "none"
    say(f"events: {summary.events_written} ({kinds}) -> {out_dir / 'events.parquet'}")
    if summary.dropped:
        say("dropped: " + ", ".join(f"{k} {v}" for k, v in summary.dropped.items()))
    for lost in summary.lost:
        count = f", {sum(n for _, n in lost.messages)} messages" if lost.messages else ""
        say(
            f"lost: {lost.bag} from {lost.start_ns} to {lost.end_ns or 'the end'} "
            f"(byte {lost.byte_offset}{count}): {lost.reason}"
        )
    for reconciliation in summary.inexact():
        say(f"not exact: {reconciliation.describe()}")
    for warning in summary.warnings:
        say(f"warning: {warning}")
