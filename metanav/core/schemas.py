"""The on-disk contracts between the stages, written down once.

Each Parquet file metanav writes has one of these Arrow schemas and a ``metanav`` metadata entry
(see :mod:`metanav.core.provenance`) naming the schema and its version.

Version history
---------------
poses 1, events 1, states 1, steps 1, transitions 1, traces 1
    First versions (metanav 0.1).
model 1
    A transition model with a hidden state richer than the map's (issue 20).
"""

from __future__ import annotations

from typing import NamedTuple

import pyarrow as pa

__all__ = [
    "EVENTS",
    "MODEL",
    "POSES",
    "STATES",
    "STEPS",
    "TRACES",
    "TRANSITIONS",
    "FileSchema",
]


class FileSchema(NamedTuple):
    """A file's schema name (as in its metadata), its current version and its Arrow schema."""

    name: str
    version: int
    arrow: pa.Schema


#: Robot poses in one frame, time-ordered: the pose source chosen by ingest.
POSES = FileSchema(
    "poses",
    1,
    pa.schema(
        [
            pa.field("t", pa.int64(), nullable=False),  # ns since the epoch, the message's stamp
            pa.field("x", pa.float64(), nullable=False),  # m
            pa.field("y", pa.float64(), nullable=False),  # m
            pa.field("yaw", pa.float64(), nullable=False),  # rad, (-pi, pi]
            pa.field("frame", pa.string(), nullable=False),  # the frame the pose is expressed in
            pa.field("bag", pa.string(), nullable=False),  # the recording it came from
            pa.field("topic", pa.string(), nullable=False),  # the source topic (or tf chain)
        ]
    ),
)

#: Discrete events of the decision layer and the base: kind is one of
#: "action" (value: 0-7), "bump" (value: 1 pressed, 0 released), "state" (the robot's own label),
#: "reward" (value), "expert" (value: 0 MF, 1 MB, 2 DQN), "inference_ns" (value).
EVENTS = FileSchema(
    "events",
    1,
    pa.schema(
        [
            pa.field("t", pa.int64(), nullable=False),
            pa.field("kind", pa.string(), nullable=False),
            pa.field("value", pa.float64(), nullable=False),
            pa.field("bag", pa.string(), nullable=False),
            pa.field("topic", pa.string(), nullable=False),
        ]
    ),
)

#: The topological map: one row per state, its centre and how many poses fell in it.
STATES = FileSchema(
    "states",
    1,
    pa.schema(
        [
            pa.field("state", pa.int32(), nullable=False),
            pa.field("x", pa.float64(), nullable=False),
            pa.field("y", pa.float64(), nullable=False),
            pa.field("samples", pa.int64(), nullable=False),
        ]
    ),
)

#: One row per completed action.
STEPS = FileSchema(
    "steps",
    1,
    pa.schema(
        [
            pa.field("t_start", pa.int64(), nullable=False),
            pa.field("t_end", pa.int64(), nullable=False),
            pa.field("state", pa.int32(), nullable=False),
            pa.field("action", pa.int8(), nullable=False),
            pa.field("next_state", pa.int32(), nullable=False),
            pa.field("bumped", pa.bool_(), nullable=False),
            pa.field("action_source", pa.string(), nullable=False),  # "recorded" or "inferred"
            pa.field("bag", pa.string(), nullable=False),
            pa.field("robot_state", pa.int32(), nullable=True),  # the robot's own label, if any
            pa.field("robot_next_state", pa.int32(), nullable=True),
        ]
    ),
)

#: The learned simulator: counts n(s, a, s') and P(s'|s, a). Untried pairs have no rows.
TRANSITIONS = FileSchema(
    "transitions",
    1,
    pa.schema(
        [
            pa.field("state", pa.int32(), nullable=False),
            pa.field("action", pa.int8(), nullable=False),
            pa.field("next_state", pa.int32(), nullable=False),
            pa.field("count", pa.int64(), nullable=False),
            pa.field("probability", pa.float64(), nullable=False),
        ]
    ),
)

#: A learned simulator whose hidden state h = (context, state) is richer than the map's state:
#: integer weights w(h, a, h'), P(h'|h, a) = w / sum w. Hidden states 0..S-1 have no context.
MODEL = FileSchema(
    "model",
    1,
    pa.schema(
        [
            pa.field("hidden", pa.int32(), nullable=False),
            pa.field("context", pa.int32(), nullable=False),  # -1: no context
            pa.field("state", pa.int32(), nullable=False),  # the map's state h shows
            pa.field("action", pa.int8(), nullable=False),
            pa.field("next_hidden", pa.int32(), nullable=False),
            pa.field("next_state", pa.int32(), nullable=False),
            pa.field("weight", pa.int64(), nullable=False),
            pa.field("probability", pa.float64(), nullable=False),
        ]
    ),
)

#: One row per step of a run of an agent (simulated replication or real trial).
TRACES = FileSchema(
    "traces",
    1,
    pa.schema(
        [
            pa.field("run", pa.int32(), nullable=False),
            pa.field("agent", pa.string(), nullable=False),
            pa.field("seed", pa.int64(), nullable=False),  # the root seed; streams: (run, agent)
            pa.field("step", pa.int32(), nullable=False),
            pa.field("state", pa.int32(), nullable=False),
            pa.field("action", pa.int8(), nullable=True),  # null: a trial log without actions
            pa.field("next_state", pa.int32(), nullable=False),
            pa.field("reward", pa.float64(), nullable=False),
            pa.field("winner", pa.string(), nullable=True),  # "MF", "MB" or "DQN"
            pa.field("p_mb", pa.float64(), nullable=True),  # probability of selecting MB
            pa.field("h_mf", pa.float64(), nullable=True),  # filtered entropies, bits
            pa.field("h_mb", pa.float64(), nullable=True),
            pa.field("cost_ns", pa.int64(), nullable=True),  # the winner's inference, measured
            pa.field("cost_ops", pa.int64(), nullable=True),  # the winner's inference, backups
            pa.field("mc_ns", pa.int64(), nullable=True),  # the arbitration's own overhead
            pa.field("learn_ns", pa.int64(), nullable=True),  # the experts' learning, timed apart
        ]
    ),
)
