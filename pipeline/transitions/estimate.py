"""The transition table from the steps, and the stage run from ingest's Parquet files.

The paper (Dromnelle et al. 2020, section 5) derives its simulator's transition probabilities
from a 13-hour exploration of the arena: n(s, a, s') counted over every completed action, and
P(s'|s, a) = n(s, a, s') / sum_s'' n(s, a, s''). A pair (s, a) the robot never tried has no row:
it is listed (table metadata and the run's summary), never invented.

:func:`build_tables` runs map -> segmentation -> estimate on a poses file (and events file) and
writes ``states.parquet``, ``steps.parquet`` and ``transitions.parquet``. Every check runs before
the first file is written, so a run that fails leaves nothing behind.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from metanav.core.capacity import machine_memory
from metanav.core.events import EVENTS_FILE, Events, read_events
from metanav.core.model import MODEL_FILE
from metanav.core.outfolder import output_folder
from metanav.core.poses import POSES_FILE, Poses, read_poses
from metanav.core.provenance import (
    InputFile,
    Provenance,
    describe_inputs,
    json_safe,
    read_provenance,
    sibling,
)
from metanav.core.schemas import POSES, STATES, STEPS, TRANSITIONS
from metanav.core.states import STATES_FILE
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.pipeline.errors import MapOptionError, StepsError
from metanav.pipeline.ingest.read import IngestOptions, IngestSummary, ingest
from metanav.pipeline.transitions.choose import SCORES_FILE
from metanav.pipeline.transitions.segment import by_session, segment
from metanav.pipeline.transitions.steps import (
    STEPS_FILE,
    SegmentOptions,
    SegmentSummary,
    write_steps,
)
from metanav.pipeline.transitions.topology import DEFAULT_SPACING, StateMap, make_builder

if TYPE_CHECKING:
    from metanav.pipeline.transitions.choose import ModelOptions, ModelResult

__all__ = [
    "LabelAgreement",
    "MapOptions",
    "TablesResult",
    "build_map",
    "build_tables",
    "compare_labels",
    "estimate",
    "transitions_from_bags",
]

N_ACTIONS = 8


def estimate(
    steps: pd.DataFrame,
    n_states: int,
    n_actions: int = N_ACTIONS,
    extra: Mapping[str, Any] | None = None,
) -> TransitionTable:
    """Counts n(s, a, s') over the completed actions of ``steps``, as a :class:`TransitionTable`."""
    if len(steps) == 0:
        msg = (
            "no completed action in the recording: no command was followed by a state change, "
            "a bump or another command, and without commands the robot never went from one "
            "state to another; check the action topic and the poses (or record a longer "
            "exploration)"
        )
        raise StepsError(msg)
    frame = pd.DataFrame(
        {
            "state": steps["state"].to_numpy(np.int64),
            "action": steps["action"].to_numpy(np.int64),
            "next_state": steps["next_state"].to_numpy(np.int64),
            "count": np.ones(len(steps), dtype=np.int64),
        }
    )
    return TransitionTable.from_frame(frame, n_states=n_states, n_actions=n_actions, extra=extra)


@dataclass(frozen=True)
class MapOptions:
    """How to get the map: reuse ``map_path``, or build one with ``method``.

    Options that cannot make a map are refused here, whether or not a map is reused.
    """

    method: str = "incremental"
    spacing: float = DEFAULT_SPACING
    states: int | None = None
    seed: int = 0
    map_path: Path | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            msg = (
                f"spacing={self.spacing!r} must be a positive distance in metres "
                f"(the default, {DEFAULT_SPACING} m, gives the paper's arena about 38 states)"
            )
            raise MapOptionError("spacing", msg)
        make_builder(self.method, self.spacing, self.states, self.seed)

    def used(self) -> dict[str, Any]:
        """The options that made the map, for the provenance: a reused map's path, or these."""
        if self.map_path is not None:
            return {"map_path": str(self.map_path)}
        return json_safe(asdict(self))


@dataclass(frozen=True)
class LabelAgreement:
    """How the map's states compare with the robot's own labels, at each recorded decision.

    ``same``: the share of decisions where the robot's label is the map's state (meaningful when
    the map is the robot's, or was built by its rule from the same poses: the same numbering).
    ``matched``: the same share once each robot label is paired with one map state so that the
    most decisions agree (a one-to-one assignment, :func:`scipy.optimize.linear_sum_assignment`):
    how far the two maps cut the arena alike, whatever their numbering.
    """

    decisions: int
    robot_states: int
    same: float
    matched: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def compare_labels(steps: pd.DataFrame) -> LabelAgreement | None:
    """The map's states against the robot's labels (``robot_next_state`` against
    ``next_state``, the state read at each decision); None where no label was recorded."""
    from scipy.optimize import linear_sum_assignment  # only where labels were recorded

    labelled = steps["robot_next_state"].notna().to_numpy()
    if not labelled.any():
        return None
    robot = steps["robot_next_state"].to_numpy()[labelled].astype(np.int64)
    ours = steps["next_state"].to_numpy()[labelled].astype(np.int64)
    robot_ids, robot_index = np.unique(robot, return_inverse=True)
    our_ids, our_index = np.unique(ours, return_inverse=True)
    together = np.zeros((len(robot_ids), len(our_ids)), dtype=np.int64)
    np.add.at(together, (robot_index, our_index), 1)
    rows, cols = linear_sum_assignment(together, maximize=True)
    n = len(robot)
    return LabelAgreement(
        decisions=n,
        robot_states=len(robot_ids),
        same=float((robot == ours).mean()),
        matched=float(together[rows, cols].sum() / n),
    )


@dataclass(frozen=True)
class TablesResult:
    """Where the tables went and what the run found."""

    states_path: Path
    steps_path: Path
    table_path: Path
    table: TransitionTable
    state_map: StateMap
    segments: SegmentSummary
    map_reused: bool
    labels: LabelAgreement | None = None
    events_given: bool = True
    folded: Mapping[str, int] | None = None  #: trial transitions added, per trials file
    model: ModelResult | None = None  #: the transition model written beside the table

    def summary_lines(self) -> list[str]:
        """The run's short summary, one line each."""
        seg = self.segments
        untried = self.table.untried_pairs()
        how = (
            "all recorded"
            if not seg.inferred
            else f"{seg.inferred} INFERRED from the motion ("
            + (
                "recorded actions ignored on request"
                if seg.actions_ignored
                else f"no action topic in {', '.join(seg.inferred_bags)}"
                if self.events_given
                else "no events file given"
            )
            + ")"
        )
        if seg.inferred and seg.recorded:
            how = f"{seg.recorded} recorded, " + how
        if seg.cut_at_state_changes:
            how += (
                f"; cut at state changes in {', '.join(seg.cut_at_state_changes)}, whose robot "
                "does not pause between actions"
            )
        shown = ", ".join(f"({s},{a})" for s, a in untried[:20])
        more = f" and {len(untried) - 20} more" if len(untried) > 20 else ""
        return [
            f"states: {self.states_path} ({self.state_map.n_states} states, "
            f"{'reused map' if self.map_reused else _map_text(self.state_map)})",
            f"steps: {self.steps_path} ({seg.steps} actions completed: {how})",
            f"  ended by a state change {seg.ended_by_state_change}, by a bump "
            f"{seg.ended_by_bump}, by the next command {seg.ended_by_next_command}"
            + (f", in place {seg.ended_in_place}" if seg.ended_in_place else "")
            + "; "
            f"unfinished {seg.unfinished}; stops on a boundary read as crossed "
            f"{seg.boundary_stops}",
            f"transitions: {self.table_path} ({int(self.table.counts.sum())} transitions; "
            f"{int(self.table.tried.sum())} of {self.table.tried.size} (state, action) tried)",
            f"pairs never tried: {len(untried)}" + (f": {shown}{more}" if untried else ""),
            *self._labels_lines(),
        ]

    def _labels_lines(self) -> list[str]:
        if self.labels is None:
            return []
        lab = self.labels
        return [
            f"robot's own labels: {lab.robot_states} states over {lab.decisions} decisions; the "
            f"map's state is the robot's on {lab.same:.1%} (same numbers), {lab.matched:.1%} "
            "once each label is paired with one map state"
        ]


def _map_text(state_map: StateMap) -> str:
    params = state_map.parameters
    if params.get("method") == "kmeans":
        return f"k-means, {params.get('states')} states, seed {params.get('seed')}"
    return f"{params.get('method')}, spacing {params.get('spacing')} m"


def build_map(poses_path: Path, options: MapOptions) -> StateMap:
    """The map of a poses file: built with ``options``, or ``options.map_path`` reused."""
    return _map_of(read_poses(poses_path), options)


def _map_of(poses: Poses, options: MapOptions, reused: StateMap | None = None) -> StateMap:
    if options.map_path is not None:
        read = reused if reused is not None else StateMap.read(options.map_path)
        return read.with_samples(poses)
    _check_map_size(poses, options)
    builder = make_builder(options.method, options.spacing, options.states, options.seed)
    return StateMap.build(poses, builder)


#: Dense (S, A, S) float64 arrays the simulator holds at once per process, with a margin: the
#: table's counts and probabilities, and the experts' models of them.
DENSE_COPIES = 4


def _check_map_size(poses: Poses, options: MapOptions) -> None:
    """Refuse, before mapping, a spacing (or a K) that would make more states than this
    machine could simulate (:data:`DENSE_COPIES` dense tables in half its memory), naming the
    spacing that fits: ``--spacing 1e-6`` made a state of nearly every pose, and mapped for
    minutes before the table could not be held.

    The states of a spacing are bounded by the cells of that size the poses occupy (centres lie
    at least a spacing apart, each near a pose), which follows the robot's path, not the
    bounding box of a long drive."""
    limit = int(math.sqrt(machine_memory() // 2 // (DENSE_COPIES * 8 * N_ACTIONS)))
    if options.method == "kmeans":
        if (options.states or 0) > limit:
            msg = (
                f"states={options.states!r} is more than this machine can simulate: give at "
                f"most {limit}"
            )
            raise MapOptionError("states", msg)
        return
    xy = poses.xy
    if len(xy) == 0:
        return

    def cells(spacing: float) -> int:
        return len(np.unique(np.floor(xy / spacing).astype(np.int64), axis=0))

    occupied = cells(options.spacing)
    if occupied > limit:
        fits = options.spacing
        while cells(fits) > limit:  # doubling: a few dozen passes over the poses at most
            fits *= 2
        msg = (
            f"spacing={options.spacing!r} would make up to {occupied} states (the cells of that "
            f"size the poses occupy), more than the {limit} this machine can simulate: give a "
            f"spacing of at least {fits:.2g} m"
        )
        raise MapOptionError("spacing", msg)


def build_tables(
    poses_path: Path,
    events_path: Path | None,
    out_dir: Path,
    options: MapOptions | None = None,
    segment_options: SegmentOptions | None = None,
    *,
    inputs: Sequence[InputFile] | None = None,
    parameters: Mapping[str, Any] | None = None,
    reused: StateMap | None = None,
) -> TablesResult:
    """Map, segment and estimate; write the three tables into ``out_dir``.

    ``reused``: the map of ``options.map_path``, where the caller has read it already.

    ``inputs`` and ``parameters`` go into every file's provenance (the bags and ingest options
    when called by ``metanav transitions``; the Parquet inputs otherwise).
    """
    options = options or MapOptions()
    segment_options = segment_options or SegmentOptions()
    poses = read_poses(poses_path)
    events = read_events(events_path) if events_path is not None else Events.empty()
    poses, events = by_session(poses, events, poses.sessions)
    _check_same_ingest(poses, events, events_path)
    state_map = _map_of(poses, options, reused)
    steps, segments = segment(poses, state_map, events, segment_options)
    table = estimate(steps, state_map.n_states)
    labels = compare_labels(steps)

    if inputs is None:
        paths = [p for p in (poses_path, events_path, options.map_path) if p is not None]
        inputs = describe_inputs([Path(p) for p in paths])
    params: dict[str, Any] = options.used()
    params.update({"segment": asdict(segment_options), "frame": state_map.frame})
    params.update(dict(parameters or {}))

    def provenance(schema_name: str, version: int) -> Provenance:
        return Provenance(schema_name, version, inputs=list(inputs), parameters=dict(params))

    states_path = state_map.write(out_dir, provenance(STATES.name, STATES.version))
    # the steps and the table record the files beside them they were made with, so that a
    # reader refuses a folder that mixes two runs (metanav.core.provenance.unmatched_siblings)
    steps_provenance = provenance(STEPS.name, STEPS.version)
    steps_provenance.inputs.append(sibling(states_path))
    steps_provenance.summary.update(segments.as_dict())
    if labels is not None:
        steps_provenance.summary["robot_labels"] = labels.as_dict()
    steps_path = write_steps(steps, out_dir, steps_provenance)
    table_provenance = provenance(TRANSITIONS.name, TRANSITIONS.version)
    table_provenance.inputs += [sibling(states_path), sibling(steps_path)]
    table_provenance.summary.update(
        {"steps": segments.steps, "recorded": segments.recorded, "inferred": segments.inferred}
    )
    table_path = table.write(out_dir, table_provenance)
    return TablesResult(
        states_path,
        steps_path,
        table_path,
        table,
        state_map,
        segments,
        options.map_path is not None,
        labels,
        events_path is not None,
    )


def _check_same_ingest(poses: Poses, events: Events, events_path: Path | None) -> None:
    """Events of other bags than the poses' would be ignored without a word: refuse them."""
    if events_path is None or len(events.bag) == 0:
        return
    theirs = sorted(set(events.bag.tolist()))
    if not set(theirs) & set(poses.bags):
        msg = (
            f"the events of {str(events_path)!r} are of {', '.join(map(repr, theirs[:3]))}, "
            f"the poses of {', '.join(map(repr, poses.bags[:3]))}; give the events.parquet of "
            "the same ingest"
        )
        raise StepsError(msg)


#: What ``metanav transitions`` makes in its folder (and the in-folder staging names of older
#: versions, which a new run removes with the old result).
TRANSITIONS_CONTENTS = (
    POSES_FILE, EVENTS_FILE, STATES_FILE, STEPS_FILE, TABLE_FILE, MODEL_FILE, SCORES_FILE,
    ".staging.*.tmp",
)  # fmt: skip


def transitions_from_bags(
    bags: Sequence[Path],
    out_dir: Path,
    ingest_options: IngestOptions | None = None,
    options: MapOptions | None = None,
    segment_options: SegmentOptions | None = None,
    *,
    progress: bool | None = None,
    fold: Sequence[Path] = (),
    model_options: ModelOptions | None = None,
) -> tuple[IngestSummary, TablesResult]:
    """Ingest ``bags``, then map, segment and estimate: the five tables in ``out_dir``; then
    the trials ``fold`` folded into the table
    (:func:`metanav.pipeline.transitions.fold.fold_trials`) and the transition model
    (:func:`metanav.pipeline.transitions.choose.build_model`: ``model.parquet`` and ``scores.json``,
    first order by default).

    Everything is made in a hidden folder beside ``out_dir`` and swapped in whole once all of it
    succeeded (:func:`metanav.core.outfolder.output_folder`, under the folder's lock), so a
    failure or a kill at any moment leaves ``out_dir`` wholly as it was or wholly new, and a
    second run into it at once is refused. ``out_dir`` may hold only what this makes
    (:data:`TRANSITIONS_CONTENTS`): it is replaced whole.
    """
    from metanav.pipeline.transitions.choose import ModelOptions, build_model
    from metanav.pipeline.transitions.fold import fold_trials

    ingest_options = ingest_options or IngestOptions()
    options = options or MapOptions()  # checked on creation: before the ingest and the map read
    reused = StateMap.read(options.map_path) if options.map_path is not None else None
    out_dir = Path(out_dir)
    with output_folder(out_dir, contents=TRANSITIONS_CONTENTS) as folder:
        staging = folder.staging
        ingested = ingest(bags, staging, ingest_options, progress)
        poses_path, events_path = staging / POSES_FILE, staging / EVENTS_FILE
        # the bags, as ingest hashed them: no second pass over them
        inputs = list(read_provenance(poses_path, POSES.name, POSES.version).inputs)
        if options.map_path is not None:
            inputs += describe_inputs([Path(options.map_path)])
        result = build_tables(
            poses_path,
            events_path if events_path.exists() else None,
            staging,
            options,
            segment_options,
            inputs=inputs,
            parameters={"ingest": json_safe(asdict(ingest_options))},
            reused=reused,
        )
        folded = fold_trials(staging, list(fold))
        model = build_model(staging, model_options or ModelOptions(), list(fold))
    moved = replace(
        result,
        states_path=out_dir / result.states_path.name,
        steps_path=out_dir / result.steps_path.name,
        table_path=out_dir / result.table_path.name,
        table=TransitionTable.read(out_dir / result.table_path.name) if fold else result.table,
        folded=folded,
        model=replace(model, path=None if model.path is None else out_dir / model.path.name),
    )
    return ingested, moved
