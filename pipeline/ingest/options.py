"""The options of an ingest run (:func:`metanav.pipeline.ingest.read.ingest`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from metanav.core import topics
from metanav.pipeline.errors import IngestOptionError

__all__ = ["DEFAULT_MAX_SPEED", "STAMPS", "IngestOptions"]

#: m/s: a pose reached faster is a jump (:mod:`metanav.pipeline.ingest.plausible`): faster than any
#: ground robot this is meant for (a TurtleBot 2 drives at 0.7, a Jackal at 2, a Husky at 1).
#: Defined here, where numpy is not imported, for the command line's help.
DEFAULT_MAX_SPEED = 5.0

#: How pose times are read (``IngestOptions.stamps``).
STAMPS = ("auto", "header", "log")


@dataclass(frozen=True)
class IngestOptions:
    """How to ingest: the pose source, where types come from, and the event topics."""

    pose_topic: str | None = None  #: a pose topic, a tf topic, or ``tf:PARENT->CHILD``
    typestore: str | None = None  #: standard typestore for undefined types (e.g. ros2_humble)
    msg_dir: Path | None = None  #: folder of pkg/msg/Name.msg files for custom types
    salvage: bool = False  #: keep what is readable of a damaged bag
    action_topic: str = topics.ACTION
    bump_topic: str = topics.BUMPER
    state_topic: str = topics.STATE
    reward_topic: str = topics.REWARD
    expert_topic: str = topics.EXPERT
    inference_topic: str = topics.INFERENCE_NS
    inference_ops_topic: str = topics.INFERENCE_OPS
    stamps: str = "auto"  #: pose times: "header", "log" (receive time) or "auto" (see module)
    batch_size: int = 16_384  #: messages decoded (and rows written) at a time
    max_speed: float = DEFAULT_MAX_SPEED  #: m/s; a pose reached faster is a jump (plausible.py)
    drop_jumps: bool = False  #: drop the poses that jump, instead of flagging and counting them

    def __post_init__(self) -> None:
        if self.stamps not in STAMPS:
            msg = f"stamps={self.stamps!r} must be one of {', '.join(STAMPS)}"
            raise IngestOptionError("stamps", msg)
        if self.batch_size < 1:
            msg = f"batch_size={self.batch_size!r} must be at least 1"
            raise IngestOptionError("batch_size", msg)
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            msg = f"max_speed={self.max_speed!r} must be a speed in m/s above 0"
            raise IngestOptionError("max_speed", msg)

    def event_topics(self) -> dict[str, str]:
        """Event topic → kind."""
        return {
            self.action_topic: "action",
            self.bump_topic: "bump",
            self.state_topic: "state",
            self.reward_topic: "reward",
            self.expert_topic: "expert",
            self.inference_topic: "inference_ns",
            self.inference_ops_topic: "inference_ops",
        }
