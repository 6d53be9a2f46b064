"""Command-line options that several commands share (ingest and transitions; replicate and
sweep): one declaration each."""

from __future__ import annotations

import typer

__all__ = [
    "ACTION_TOPIC",
    "BUMP_TOPIC",
    "DROP_JUMPS",
    "MAX_SPEED",
    "MSG_DIR",
    "POSE_TOPIC",
    "PRESET",
    "ROOT_SEED",
    "RUN_STEPS",
    "SALVAGE",
    "SCHEDULER",
    "STATE_TOPIC",
    "TYPESTORE",
    "WORKERS",
]

POSE_TOPIC = typer.Option(
    "--pose-topic",
    help="Pose source: a topic (Odometry, PoseStamped, PoseWithCovarianceStamped), /tf "
    "(detect the chain), or tf:PARENT->CHILD. Default: detected.",
)
TYPESTORE = typer.Option(
    "--typestore",
    help="Standard typestore for types the bag does not define (e.g. ros2_humble, "
    "ros1_noetic). Default: from the bag's metadata.",
)
MSG_DIR = typer.Option("--msg-dir", help="Folder of custom message definitions: PKG/msg/NAME.msg.")
SALVAGE = typer.Option(
    "--salvage", help="Keep what is readable of a damaged bag and report what was lost."
)
ACTION_TOPIC = typer.Option("--action-topic", help="Action commands (std_msgs/Int32, 0-7).")
BUMP_TOPIC = typer.Option("--bump-topic", help="Bumper events (kobuki_msgs/BumperEvent).")
STATE_TOPIC = typer.Option("--state-topic", help="The robot's own state label (std_msgs/Int32).")
MAX_SPEED = typer.Option(
    "--max-speed",
    help="m/s: a pose reached faster than this from the one before it is a jump (flagged and "
    "counted; a bit flip in a coordinate shows as one).",
)
DROP_JUMPS = typer.Option("--drop-jumps", help="Drop the poses that jump, instead of keeping them.")

# replicate and sweep
RUN_STEPS = typer.Option(help="Actions per run (overrides the task's `steps`).")
ROOT_SEED = typer.Option(help="Root seed; run r of agent a uses SeedSequence(seed, (r, a)).")
PRESET = typer.Option(help="Parameters: `paper` (the paper's text) or `public-code`.")
WORKERS = typer.Option(
    help="Local worker processes (default: the machine's cores, or none, in this process, for "
    "a short replication of at most 20 000 actions in all; a number given is used as given)."
)
SCHEDULER = typer.Option(help="Run on this Dask scheduler (e.g. tcp://host:8786) instead.")
