"""Stage 1, ingest: recordings to ``poses.parquet`` and ``events.parquet`` (SPEC, "Stage 1").

The pose source is the one named by ``pose_topic`` or, failing that, the first found in this
order: a map-frame pose (an amcl-style PoseWithCovarianceStamped topic, or the tf chain
map→…→base), then a PoseStamped topic, then an Odometry topic, then the tf chain odom→…→base.
``pose_topic`` also takes a tf topic (``/tf``: the chain is detected) or an explicit chain,
``tf:PARENT->CHILD`` (e.g. ``tf:world->turtle1``).

Times. A pose's ``t`` is its header stamp, unless the source's stamps are unusable (zero, or
coarser than the message rate so that many repeat: either more than 5 % of the first batch), in
which case the log (receive) time is used for the whole source and a warning says so; a few zero
stamps are outliers instead, dropped by the time-order rule
(:mod:`metanav.pipeline.ingest.timeorder`). Events carry no header (std_msgs,
kobuki_msgs/BumperEvent): their ``t`` is the log time. Poses with a NaN or infinite coordinate, an
isolated outlier stamp (``outlier_stamp``), or whose time repeats (``duplicate_stamp``) or goes back
(``out_of_order``) against the last kept pose, are dropped and counted. Each bag's topics read are
reconciled with the bag's own counts (:mod:`metanav.pipeline.ingest.reconcile`); a bag of several
that gives no pose is named in a warning.

Several bags are read as one stream in log-time order. Bags that make one recording -- split
into parts that follow one another within :data:`SPLIT_GAP_NS`, or with its topics written to
several bags at once (tf in one, odometry and the decision topics in another) -- are listed
together in the summary's ``sessions``, and stage 2 segments them as one. Bags whose clocks
overlap and that each hold the whole pose source are separate sessions instead (two runs of a
simulator, both on sim time from 0; two stand-in recordings): they are read one after the other,
each with its own tf chain and its own duplicate and out-of-order checks, so that no session's
poses are dropped against another's. Everything is streamed in batches, so memory stays bounded
whatever the bags' size, and both files are written atomically.
"""

from __future__ import annotations

import functools
import itertools
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from metanav.core.atomic import ParquetStream
from metanav.core.events import EVENTS_FILE, events_stream
from metanav.core.poses import POSES_FILE, poses_stream
from metanav.core.progress import progress_bar
from metanav.core.provenance import Provenance, describe_inputs, json_safe
from metanav.core.schemas import EVENTS, POSES
from metanav.pipeline.errors import NoPoseSourceError, TopicError
from metanav.pipeline.ingest.bags import merged_messages, open_recording
from metanav.pipeline.ingest.chunks import ChunkPlan, LostRange, read_blocks
from metanav.pipeline.ingest.options import IngestOptions
from metanav.pipeline.ingest.plausible import TOLERANCE
from metanav.pipeline.ingest.posemsgs import decode_pose_block, standard_layout
from metanav.pipeline.ingest.reconcile import Reconciliation, reconcile
from metanav.pipeline.ingest.recording import Recording
from metanav.pipeline.ingest.run import IngestRun
from metanav.pipeline.ingest.sources import PoseSource, carries, choose_pose_source
from metanav.pipeline.ingest.tf import decode_tf_block

__all__ = ["SPLIT_GAP_NS", "BagCount", "IngestOptions", "IngestSummary", "ingest"]

#: Bags that follow one another within this (ns) are one recording in parts (``rosbag record
#: --split``, or ROS 2's bag splitting): segmented as one, so no action is cut at a split.
SPLIT_GAP_NS = 1_000_000_000


@dataclass(frozen=True)
class BagCount:
    """What one recording gave."""

    bag: str
    format: str
    poses: int
    events: int


@dataclass(frozen=True)
class IngestSummary:
    """The record of an ingest run (also written into both files' provenance)."""

    pose_source: str
    pose_type: str
    reason: str
    frames: tuple[str, ...]
    time_basis: str
    poses_written: int
    events_written: int
    events_by_kind: dict[str, int]
    dropped: dict[str, int]
    lost: tuple[LostRange, ...]
    bags: tuple[BagCount, ...]
    warnings: tuple[str, ...]
    sessions: tuple[tuple[str, ...], ...] = ()
    """The bags that make one recording session, to be segmented together: a bag alone, or
    bags on overlapping clocks that only together hold the pose source and the events."""
    reconciliation: tuple[Reconciliation, ...] = ()
    """Each bag's topics read: counted by the bag = read + lost by cause
    (:mod:`metanav.pipeline.ingest.reconcile`)."""
    jumps: int = 0
    """Poses that jumped faster than ``max_speed`` (kept and warned of, or dropped and counted
    under ``dropped["implausible_jump"]``)."""

    def to_dict(self) -> dict[str, Any]:
        raw = asdict(self)
        raw["lost"] = [r._asdict() for r in self.lost]
        raw["reconciliation"] = [r._asdict() for r in self.reconciliation]
        return json_safe(raw)

    def inexact(self) -> tuple[Reconciliation, ...]:
        """The reconciliations that are not exact: where messages were lost or not counted."""
        return tuple(r for r in self.reconciliation if not r.exact)


def ingest(
    bags: Sequence[Path],
    out_dir: Path,
    options: IngestOptions = IngestOptions(),
    progress: bool | None = None,
) -> IngestSummary:
    """Read ``bags`` (in time order) into ``out_dir/poses.parquet`` and ``out_dir/events.parquet``.

    Raises :class:`metanav.pipeline.errors.IngestError` (one line naming the file and the cause) for
    a missing, foreign or damaged bag (unless ``options.salvage``), a missing topic, no pose
    source, or a type without definition; nothing is written then.
    """
    if not bags:
        msg = "no bag given; give one or more recordings"
        raise TopicError(msg)
    out_dir = Path(out_dir)
    with ExitStack() as stack:
        recordings = [
            stack.enter_context(
                open_recording(
                    Path(b),
                    typestore=options.typestore,
                    msg_dir=options.msg_dir,
                    salvage=options.salvage,
                )
            )
            for b in bags
        ]
        recordings.sort(key=lambda r: r.start_ns)
        source = choose_pose_source(recordings, options)
        for recording in recordings:
            # a pose message of the standard layout is decoded without its definition
            if not standard_layout(recording.typestore, source.shape, recording.encoding):
                for topic in source.topics:
                    if topic in recording.topics:
                        recording.require_type(recording.topics[topic].msgtype, topic)
            for topic in options.event_topics():
                if topic in recording.topics:
                    recording.require_type(recording.topics[topic].msgtype, topic)
        return _stream(recordings, source, options, out_dir, progress)


def _stream(
    recordings: list[Recording],
    source: PoseSource,
    options: IngestOptions,
    out_dir: Path,
    progress: bool | None,
) -> IngestSummary:
    run = IngestRun(recordings, source, options)
    wanted = set(source.topics) | set(options.event_topics())
    parameters = json_safe(asdict(options))
    poses_prov = Provenance(POSES.name, POSES.version, [], parameters)
    events_prov = Provenance(EVENTS.name, EVENTS.version, [], parameters)
    total = sum(t.messages for r in recordings for name, t in r.topics.items() if name in wanted)
    plans = [r.chunk_plan(wanted & set(r.topics)) for r in recordings]
    apart = all(a.end_ns <= b.start_ns for a, b in itertools.pairwise(recordings))
    sessions: list[list[int]] = [list(range(len(recordings)))]  # read as one stream each
    together = _one_recording(recordings)  # segmented as one bag each
    if not apart and all(carries(r, source) for r in recordings):
        sessions = together = [[i] for i in range(len(recordings))]
        run.warnings.append(
            f"the clocks of the {len(recordings)} bags overlap and each holds {source.name!r}: "
            "read as separate sessions, one after the other"
        )
    with (
        # the inputs' sha256 is computed beside the reading (hashlib releases the GIL)
        ThreadPoolExecutor(max_workers=1) as pool,
        poses_stream(out_dir / POSES_FILE, poses_prov) as poses,
        events_stream(out_dir / EVENTS_FILE, events_prov) as events,
        progress_bar(progress) as bar,
    ):
        hashing = pool.submit(describe_inputs, [r.path for r in recordings])
        task = bar.add_task("ingest", total=total)
        advance = functools.partial(bar.advance, task)
        for session in sessions:
            run.new_session()
            if (apart or len(session) == 1) and all(plans[i] is not None for i in session):
                _by_chunks(run, plans, poses, events, advance, session=session)
            else:
                _by_messages(run, wanted, poses, events, advance, session=session)
        if poses.rows == 0:
            msg = (
                f"no pose could be read from {source.name!r} in "
                f"{', '.join(repr(r.name) for r in recordings)}; dropped: "
                f"{dict(run.dropped + run.cleaner.dropped if run.cleaner else run.dropped)}"
            )
            raise NoPoseSourceError(msg)
        summary = _summary(run, poses.rows, events.rows)
        names = tuple(tuple(recordings[i].name for i in group) for group in together)
        summary = replace(summary, sessions=names, reconciliation=_reconciliation(run, wanted))
        poses_prov.summary = events_prov.summary = summary.to_dict()
        poses_prov.inputs = events_prov.inputs = hashing.result()
    return summary


def _one_recording(recordings: Sequence[Recording]) -> list[list[int]]:
    """The recordings (sorted by start) in groups that make one recording each: bags on
    overlapping clocks, or each starting within :data:`SPLIT_GAP_NS` of the last one's end."""
    groups: list[list[int]] = []
    end = None
    for i, r in enumerate(recordings):
        if end is None or r.start_ns > end + SPLIT_GAP_NS:
            groups.append([i])
            end = r.end_ns
        else:
            groups[-1].append(i)
            end = max(end, r.end_ns)
    return groups


def _by_chunks(
    run: IngestRun,
    plans: Sequence[ChunkPlan | None],
    poses: ParquetStream,
    events: ParquetStream,
    advance: Callable[[int], None],
    *,
    session: Sequence[int],
) -> None:
    """The fast path: each bag read a run of whole chunks at a time; its pose messages decoded
    together from the chunks' bytes, its (few) events one by one."""
    batch = run.options.batch_size
    pose_topics = set(run.source.topics)
    for index in session:
        recording, plan = run.recordings[index], plans[index]
        assert plan is not None
        pose_ids = np.array([i for i, t in plan.topics.items() if t in pose_topics], np.int64)
        lost = recording.lost if run.options.salvage else None
        for block in read_blocks(plan, batch, lost=lost):
            ids, counts = np.unique(block.ids, return_counts=True)
            for i, n in zip(ids.tolist(), counts.tolist(), strict=True):
                run.read[index, plan.topics[i]] += n
            is_pose = np.isin(block.ids, pose_ids)
            if run.chain is not None:
                tf = decode_tf_block(
                    block.buf,
                    block.starts[is_pose],
                    block.lengths[is_pose],
                    block.t_log[is_pose],
                    encoding=recording.encoding,
                    fast=run.fast[index],
                    deserialize=recording.deserialize,
                    msgtype=run.pose_types[index],
                )
                run.dropped["malformed"] += tf.malformed
                composed, incomplete = run.chain.compose(tf)
                run.dropped["tf_chain_incomplete"] += incomplete
                poses.write(run.table(composed, np.full(len(composed.x), index, np.int32)))
            else:
                decoded = decode_pose_block(
                    block.buf,
                    block.starts[is_pose],
                    block.lengths[is_pose],
                    block.t_log[is_pose],
                    shape=run.source.shape,
                    encoding=recording.encoding,
                    fast=run.fast[index],
                    deserialize=recording.deserialize,
                    msgtype=run.pose_types[index],
                )
                run.dropped["malformed"] += decoded.malformed
                poses.write(run.table(decoded, np.full(len(decoded.x), index, np.int32)))
            for k in np.flatnonzero(~is_pose).tolist():
                start, length = int(block.starts[k]), int(block.lengths[k])
                raw = block.buf[start : start + length].tobytes()
                run.add_event(int(block.t_log[k]), index, plan.topics[int(block.ids[k])], raw)
            events.write(run.flush_events())
            advance(len(block.starts))


def _by_messages(
    run: IngestRun,
    wanted: set[str],
    poses: ParquetStream,
    events: ParquetStream,
    advance: Callable[[int], None],
    *,
    session: Sequence[int],
) -> None:
    """The general path: a session's bags as one stream in log-time order, poses decoded per
    batch."""
    streams = [
        run.recordings[i].messages(wanted & set(run.recordings[i].topics))
        if i in session
        else iter(())
        for i in range(len(run.recordings))
    ]
    pose_topics = set(run.source.topics)
    batch = run.options.batch_size
    pending = 0
    raws, t_logs, seqs = run.raws, run.t_logs, run.seqs
    read = run.read
    # the hot loop: one append per pose message, decoding is done per batch
    for done, (t, index, topic, raw) in enumerate(merged_messages(streams)):
        read[index, topic] += 1
        if topic in pose_topics:
            raws[index].append(raw)
            t_logs[index].append(t)
            seqs[index].append(done)
            pending += 1
            if pending >= batch:
                poses.write(run.flush_poses())
                events.write(run.flush_events())
                advance(pending)
                raws, t_logs, seqs, pending = run.raws, run.t_logs, run.seqs, 0
        else:
            run.add_event(t, index, topic, raw)
            advance(1)
    poses.write(run.flush_poses())
    events.write(run.flush_events())
    advance(pending)


def _reconciliation(run: IngestRun, wanted: set[str]) -> tuple[Reconciliation, ...]:
    """Each bag's wanted topics: its own count against what was read and what was lost."""
    found = []
    for index, r in enumerate(run.recordings):
        lost = list(dict.fromkeys(r.lost))  # a stream read twice records its damage twice
        for topic in sorted(wanted & set(r.topics)):
            indexed = r.topics[topic].messages if r.indexed else None
            found.append(reconcile(r.name, topic, indexed, run.read[index, topic], lost))
    return tuple(found)


def _no_pose(run: IngestRun) -> list[str]:
    """A warning naming each bag that gave no pose (the pose source is one for all bags)."""
    notes = []
    for index, r in enumerate(run.recordings):
        if run.bag_poses[index]:
            continue
        if carries(r, run.source):
            why = f"every {run.source.name!r} pose of it was dropped (see 'dropped')"
        else:
            topics = " or ".join(repr(t) for t in run.source.topics)
            why = (
                f"it has no {topics} (the pose source chosen for all bags); it has "
                f"{r.describe_topics()}; ingest it on its own, or name its source with pose_topic="
            )
        notes.append(f"{r.name!r} gave no pose: {why}")
    return notes


def _summary(run: IngestRun, poses: int, events: int) -> IngestSummary:
    dropped = Counter(run.dropped)
    if run.cleaner is not None:
        dropped.update(run.cleaner.dropped)
    lost = tuple(dict.fromkeys(r for rec in run.recordings for r in rec.lost))  # read twice
    if len(run.recordings) > 1:
        run.warnings.extend(_no_pose(run))
    if lost:
        run.warnings.append(
            f"salvaged: {len(lost)} damaged stretch(es) lost; see 'lost' for their time ranges"
        )
    if run.jumps.flagged and not run.jumps.drop:
        run.warnings.append(
            f"{run.jumps.flagged} pose(s) jump faster than max_speed={run.jumps.max_speed:g} m/s "
            f"(+{TOLERANCE:g} m): kept; check the recording, or pass drop_jumps=True to drop them"
        )
    return IngestSummary(
        pose_source=run.source.name,
        pose_type=run.source.msgtype,
        reason=run.source.reason,
        frames=tuple(sorted(run.frames)),
        time_basis=run.cleaner.basis if run.cleaner else "header",
        poses_written=poses,
        events_written=events,
        events_by_kind=dict(sorted(run.events_by_kind.items())),
        dropped={k: v for k, v in sorted(dropped.items()) if v},
        lost=lost,
        bags=tuple(
            BagCount(r.name, r.kind, run.bag_poses[i], run.bag_events[i])
            for i, r in enumerate(run.recordings)
        ),
        warnings=tuple(run.warnings),
        jumps=run.jumps.flagged,
    )
