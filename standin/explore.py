"""``metanav synth explore``: a stand-in exploration recorded as a real ROS bag, with its truth.

The paper's exploration phase (Dromnelle et al. 2020, section 4: "a 13 hours exploration of the
real arena (without the reward)") replayed by the stand-in robot (:mod:`metanav.standin.robot`) in
the default arena (:mod:`metanav.standin.arena`), with actions drawn uniformly at random, and
recorded by :mod:`metanav.standin.recorder`. Beside the bag ``X.bag`` (or folder ``X/``, or
``X.mcap``) goes the stand-in's ground truth, ``X.truth/``:

- ``centres.parquet`` -- the stand-in's states (schema ``states``: state, x, y, samples = ticks
  spent nearest to the centre); it can be given to stage 2 as its map. With ``robot_map="even"``
  (the default) they are laid over the arena's free space before the run
  (:func:`metanav.standin.arena.even_centres`: all 38 at 0.75 m, whatever the robot visits); with
  ``"incremental"`` the robot builds them as it explores, as the paper's robot did in its
  preliminary exploration (:class:`metanav.standin.robot.Robot`, ``grow``), numbered in the order
  they were created;
- ``steps.parquet`` -- the actions the robot executed (schema ``steps``; t_start and t_end are
  the stamps of its /decision/action and /decision/state messages; action_source "recorded");
- ``poses.parquet`` -- the true pose in the map frame at every odometry tick (schema ``poses``,
  frame "map", topic "truth"), against which the bag's tf chain can be checked;
- ``truth.json`` -- spacing, arena, seed, rate, the robot's and the odometry's parameters, and
  the counts of every topic.

Seeds: the robot's physics, the exploration policy and the odometry noise each draw from their
own stream, ``SeedSequence(seed, spawn_key=(i,))``, so a seed fixes the whole recording: the
same seed gives byte-identical bags in every format (rosbags' writers add no wall-clock time).
Outputs appear only when complete: everything is written in a hidden folder beside the output
and moved into place at the end.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
from scipy.spatial import cKDTree

from metanav import __version__
from metanav.core.atomic import staged_outputs, write_json_atomic, write_parquet_atomic
from metanav.core.errors import OutputError
from metanav.core.progress import progress_bar
from metanav.core.provenance import Provenance, json_safe
from metanav.core.schemas import POSES, STATES, STEPS
from metanav.core.states import write_states
from metanav.standin.arena import Arena, default_arena, even_centres, nearest_centre
from metanav.standin.errors import StandinOptionError
from metanav.standin.options import (  # were defined here
    FORMATS,
    MAX_HOURS,
    ROBOT_MAPS,
    ExploreConfig,
)
from metanav.standin.recorder import (
    STREAMS,
    TOPICS,
    OdometryModel,
    messages,
    ros_version,
    write_bag,
)
from metanav.standin.robot import EPOCH_NS, Robot, RobotParams, Timeline, explore

__all__ = [
    "MAX_HOURS",
    "ROBOT_MAPS",
    "ExploreConfig",
    "ExploreResult",
    "simulate_exploration",
    "synth_explore",
    "truth_path",
]

#: The schema name of ``truth.json``'s provenance (version 1: the first with provenance).
TRUTH_RECORD = "truth"


class ExploreResult(NamedTuple):
    """What a recording produced."""

    bag: Path
    truth: Path
    counts: dict[str, int]
    actions: int
    bumps: int
    duration_s: float
    simulate_s: float
    write_s: float


def truth_path(bag: Path) -> Path:
    """``X.bag`` -> ``X.truth``; folder ``X`` -> ``X.truth``; ``X.mcap`` -> ``X.truth``."""
    bag = Path(bag)
    name = bag.stem if bag.suffix in (".bag", ".mcap") else bag.name
    return bag.with_name(f"{name}.truth")


def _check_output(output: Path, fmt: str, force: bool) -> None:
    suffix = {"ros1": ".bag", "mcap": ".mcap"}.get(fmt)
    if suffix is not None and output.suffix != suffix:
        msg = f"output={str(output)!r} must end in {suffix}: a {fmt} recording is a file"
        raise StandinOptionError("output", msg)
    if suffix is None and output.suffix in (".bag", ".mcap", ".db3"):
        msg = f"output={str(output)!r} must not end in {output.suffix}: a {fmt} bag is a folder"
        raise StandinOptionError("output", msg)
    for path in (output, truth_path(output)):
        if path.exists() and not force:
            msg = f"{str(path)!r} exists; remove it, choose another output, or pass force=True"
            raise OutputError(msg)


def simulate_exploration(
    config: ExploreConfig,
    on_progress: Callable[[float], None] | None = None,
) -> tuple[Arena, Robot, Timeline]:
    """The stand-in's random exploration for ``config.hours``: its arena, robot and timeline."""
    physics, policy = (
        np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(i,))) for i in (0, 1)
    )
    arena = default_arena()
    params = RobotParams(rate=config.rate)
    if config.robot_map == "incremental":
        robot = Robot(arena, np.zeros((0, 2)), params, rng=physics, grow=config.spacing)
    else:
        centres = even_centres(arena, config.spacing, params.radius)
        robot = Robot(arena, centres, params, rng=physics)
    explore(robot, config.hours * 3600.0, policy, on_progress)
    return arena, robot, robot.timeline()


def synth_explore(
    output: Path,
    config: ExploreConfig | None = None,
    *,
    force: bool = False,
    show_progress: bool | None = None,
) -> ExploreResult:
    """Record a stand-in exploration at ``output`` with its ground truth beside it."""
    config = config or ExploreConfig()
    output = Path(output)
    _check_output(output, config.fmt, force)
    odometry_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2,)))
    model = OdometryModel()
    with progress_bar(show_progress) as bar:
        started = time.perf_counter()
        task = bar.add_task("explore", total=config.hours * 3600.0)
        arena, robot, timeline = simulate_exploration(
            config, lambda done: bar.update(task, completed=done)
        )
        simulate_s = time.perf_counter() - started
        msgs = messages(timeline, model, odometry_rng, ros_version(config.fmt))
        write_task = bar.add_task(f"write {config.fmt}", total=msgs.total)
        started = time.perf_counter()
        # the bag and its truth are made in one staging folder beside them, moved in together
        with staged_outputs(output.parent) as staging:
            bag = staging / output.name
            truth = staging / truth_path(output).name
            write_bag(
                msgs, bag, config.fmt, config.compression, lambda n: bar.advance(write_task, n)
            )
            truth.mkdir()
            counts = msgs.count
            _write_truth(
                truth,
                output.name,
                config=config,
                arena=arena,
                robot=robot,
                timeline=timeline,
                model=model,
                counts=counts,
            )
        write_s = time.perf_counter() - started
    outcomes = timeline.outcomes
    return ExploreResult(
        bag=output,
        truth=truth_path(output),
        counts=counts,
        actions=len(outcomes),
        bumps=sum(o.bumped for o in outcomes),
        duration_s=(timeline.n_ticks - 1) / config.rate,
        simulate_s=simulate_s,
        write_s=write_s,
    )


def _topic_counts(counts: dict[str, int]) -> dict[str, int]:
    by_topic: dict[str, int] = dict.fromkeys(TOPICS, 0)
    for stream in STREAMS:
        by_topic[stream.topic] += counts[stream.key]
    return by_topic


def _write_truth(
    folder: Path,
    bag_name: str,
    *,
    config: ExploreConfig,
    arena: Arena,
    robot: Robot,
    timeline: Timeline,
    model: OdometryModel,
    counts: dict[str, int],
) -> None:
    centres = robot.centres
    xy = np.stack([timeline.x, timeline.y], axis=1)
    _, nearest = cKDTree(centres).query(xy)
    samples = np.bincount(nearest, minlength=centres.shape[0]).astype(np.int64)
    outcomes = timeline.outcomes
    parameters: dict[str, Any] = json_safe(
        {
            "command": "synth explore",
            "bag": bag_name,
            **{("format" if k == "fmt" else k): v for k, v in asdict(config).items()},
            "epoch_ns": EPOCH_NS,
            "robot": asdict(robot.params),
            "odometry": model.describe(),
            "arena": arena.describe(),
        }
    )
    summary = {
        "states": int(centres.shape[0]),
        "actions": len(outcomes),
        "bumps": int(sum(o.bumped for o in outcomes)),
        "timed_out": int(sum(o.timed_out for o in outcomes)),
        "ticks": timeline.n_ticks,
        "messages": _topic_counts(counts),
    }

    def provenance(schema: str, version: int) -> Provenance:
        return Provenance(schema, version, parameters=parameters, summary=summary)

    write_states(
        folder / "centres.parquet", centres, samples, provenance(STATES.name, STATES.version)
    )
    col = {
        name: [getattr(o, name) for o in outcomes]
        for name in ("t_start", "t_end", "state", "action", "next_state", "bumped")
    }
    n = len(outcomes)
    steps = pa.table(
        {
            **{k: pa.array(v, type=STEPS.arrow.field(k).type) for k, v in col.items()},
            "action_source": pa.repeat("recorded", n),
            "bag": pa.repeat(bag_name, n),
            "robot_state": pa.array(col["state"], type=pa.int32()),
            "robot_next_state": pa.array(col["next_state"], type=pa.int32()),
        },
        schema=STEPS.arrow,
    )
    write_parquet_atomic(steps, folder / "steps.parquet", provenance(STEPS.name, STEPS.version))
    poses = pa.table(
        {
            "t": pa.array(timeline.times()),
            "x": pa.array(timeline.x),
            "y": pa.array(timeline.y),
            "yaw": pa.array(timeline.yaw),
            "frame": pa.repeat("map", timeline.n_ticks),
            "bag": pa.repeat(bag_name, timeline.n_ticks),
            "topic": pa.repeat("truth", timeline.n_ticks),
        },
        schema=POSES.arrow,
    )
    write_parquet_atomic(
        poses,
        folder / "poses.parquet",
        provenance(POSES.name, POSES.version),
        row_group_size=1 << 18,
    )
    goal_states = [int(s) for s in np.flatnonzero([arena.goal.contains(x, y) for x, y in centres])]
    dead_end = [int(s) for s in np.flatnonzero([arena.dead_end.contains(x, y) for x, y in centres])]
    truth = {
        **parameters,
        "metanav_version": __version__,
        "formats": list(FORMATS),
        "topics": dict(TOPICS),
        "states": int(centres.shape[0]),
        "goal_states": goal_states,
        "dead_end_states": dead_end,
        "start_state": int(nearest_centre(centres, xy[:1])[0]),
        "duration_s": (timeline.n_ticks - 1) / config.rate,
        "counts": summary,
        "files": ["centres.parquet", "steps.parquet", "poses.parquet", "truth.json"],
    }
    # The provenance the Parquet files carry, in the JSON (an exploration has no inputs: its
    # parameters and seed make it).
    truth["provenance"] = json.loads(Provenance(TRUTH_RECORD, 1, parameters=parameters).to_json())
    write_json_atomic(truth, folder / "truth.json")
