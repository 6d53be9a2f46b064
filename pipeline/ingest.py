"""Stage 1, ingest: recordings to ``poses.parquet`` and ``events.parquet`` (SPEC, "Stage 1").

The pose source is the one named by ``pose_topic`` or, failing that, the first found in this
order: a map-frame pose (an amcl-style PoseWithCovarianceStamped topic, or the tf chain
map→…→base), then a PoseStamped topic, then an Odometry topic, then the tf chain odom→…→base.
``pose_topic`` also takes a tf topic (``/tf``: the chain is detected) or an explicit chain,
``tf:PARENT->CHILD`` (e.g. ``tf:world->turtle1``).

Times. A pose's ``t`` is its header stamp, unless the source's stamps are unusable (zero, or
coarser than the message rate so that many repeat: more than 5 % of the first batch), in which
case the log (receive) time is used for the whole source and a warning says so. Events carry
no header (std_msgs, kobuki_msgs/BumperEvent): their ``t`` is the log time. Poses with a NaN or
infinite coordinate, or whose time repeats (``duplicate_stamp``) or goes back
(``out_of_order``) against the last kept pose, are dropped and counted.

Several bags are read as one stream in log-time order -- a recording split into consecutive
bags, or one whose topics went to several bags at once (tf in one, odometry in another). Bags
whose clocks overlap and that each hold the whole pose source are separate sessions instead (two
runs of a simulator, both on sim time from 0; two stand-in recordings): they are read one after
the other, each with its own tf chain and its own duplicate and out-of-order checks, so that no
session's poses are dropped against another's. Everything is streamed in batches, so memory
stays bounded whatever the bags' size, and both files are written atomically.
"""

from __future__ import annotations

import functools
import itertools
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from metanav.progress import progress_bar
from metanav.provenance import ParquetStream, Provenance, describe_inputs, json_safe
from metanav.schemas import EVENTS, POSES
from pipeline.bags import LostRange, Recording, merged_messages, open_recording
from pipeline.chunks import ChunkPlan, read_blocks
from pipeline.errors import NoPoseSourceError, TopicError
from pipeline.poses import PoseBatch, decode_pose_block, decode_poses, standard_layout
from pipeline.sources import PoseSource, carries, choose_pose_source
from pipeline.tf import TfBatch, TfChain, decode_tf, decode_tf_block

__all__ = ["BagCount", "IngestOptions", "IngestSummary", "ingest"]

_EXPERTS = {"MF": 0, "MB": 1, "DQN": 2}


@dataclass(frozen=True)
class IngestOptions:
    """How to ingest: the pose source, where types come from, and the event topics."""

    pose_topic: str | None = None  #: a pose topic, a tf topic, or ``tf:PARENT->CHILD``
    typestore: str | None = None  #: standard typestore for undefined types (e.g. ros2_humble)
    msg_dir: Path | None = None  #: folder of pkg/msg/Name.msg files for custom types
    salvage: bool = False  #: keep what is readable of a damaged bag
    action_topic: str = "/decision/action"
    bump_topic: str = "/mobile_base/events/bumper"
    state_topic: str = "/decision/state"
    reward_topic: str = "/decision/reward"
    expert_topic: str = "/decision/expert"
    inference_topic: str = "/decision/inference_ns"
    stamps: str = "auto"  #: pose times: "header", "log" (receive time) or "auto" (see module)
    batch_size: int = 16_384  #: messages decoded (and rows written) at a time

    def event_topics(self) -> dict[str, str]:
        """Event topic → kind."""
        return {
            self.action_topic: "action",
            self.bump_topic: "bump",
            self.state_topic: "state",
            self.reward_topic: "reward",
            self.expert_topic: "expert",
            self.inference_topic: "inference_ns",
        }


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

    def to_dict(self) -> dict[str, Any]:
        raw = asdict(self)
        raw["lost"] = [r._asdict() for r in self.lost]
        return json_safe(raw)


#: Before any pose: every stamp is later.
_NEVER = -(2**63)


@dataclass
class _Cleaner:
    """Drops NaN, duplicate and out-of-order poses, keeping its state across batches."""

    basis: str
    last_t: int = _NEVER
    dropped: Counter[str] = field(default_factory=Counter)

    def clean(self, batch: PoseBatch, t: np.ndarray) -> np.ndarray:
        finite = np.isfinite(batch.x) & np.isfinite(batch.y) & np.isfinite(batch.yaw)
        self.dropped["nan"] += int((~finite).sum())
        keep = np.flatnonzero(finite)
        tk = t[keep]
        if len(tk) == 0:
            return keep
        running = np.maximum.accumulate(np.concatenate([[self.last_t], tk]))[:-1]
        dup, back = tk == running, tk < running
        self.dropped["duplicate_stamp"] += int(dup.sum())
        self.dropped["out_of_order"] += int(back.sum())
        good: np.ndarray = keep[~(dup | back)]
        if len(good):
            self.last_t = max(self.last_t, int(t[good].max()))
        return good


def _time_basis(option: str, batch: PoseBatch, source: str, warnings: list[str]) -> str:
    if option in ("header", "log"):
        return option
    stamps = batch.stamp
    if len(stamps) == 0:
        return "header"
    zero = int((stamps == 0).sum())
    repeats = int((np.diff(stamps) <= 0).sum()) if len(stamps) > 1 else 0
    if zero or repeats > 0.05 * len(stamps):
        why = f"{zero} zero stamps" if zero else f"{repeats} of {len(stamps)} stamps repeat"
        warnings.append(
            f"{source}: header stamps are unusable ({why}); poses are timed by log time"
        )
        return "log"
    return "header"


def _event_value(kind: str, msg: Any) -> float | None:
    if kind == "bump":
        return float(msg.state)
    value = msg.data
    if kind == "expert":
        return float(_EXPERTS[value]) if value in _EXPERTS else None
    return float(value)


class _Run:
    """One ingest run's state: the pose source, cleaning, pending rows, counters."""

    def __init__(
        self, recordings: list[Recording], source: PoseSource, options: IngestOptions
    ) -> None:
        self.recordings = recordings
        self.source = source
        self.options = options
        self.warnings: list[str] = list(source.warnings)
        self.cleaner: _Cleaner | None = None
        self.frames: set[str] = set()
        self.chain = TfChain(source.chain, source.static) if source.chain else None
        self.event_kinds = options.event_topics()
        self.dropped: Counter[str] = Counter()
        self.events_by_kind: Counter[str] = Counter()
        self.bag_poses = [0] * len(recordings)
        self.bag_events = [0] * len(recordings)
        self.fast = [standard_layout(r.typestore, source.shape, r.encoding) for r in recordings]
        # pending pose messages, per bag: raw bytes, log times, arrival numbers
        self.raws: list[list[bytes]] = [[] for _ in recordings]
        self.t_logs: list[list[int]] = [[] for _ in recordings]
        self.seqs: list[list[int]] = [[] for _ in recordings]
        self.pose_types = [
            next((r.topics[t].msgtype for t in source.topics if t in r.topics), "")
            for r in recordings
        ]
        self.events: list[tuple[int, str, float, int, str]] = []

    def new_session(self) -> None:
        """Start a separate session: no tf transform or pose time carries over from the last."""
        if self.chain is not None:
            self.chain = TfChain(self.source.chain, self.source.static)
        if self.cleaner is not None:
            self.cleaner.last_t = _NEVER

    def add_event(self, t: int, index: int, topic: str, raw: bytes) -> None:
        kind = self.event_kinds.get(topic)
        if kind is not None:
            recording = self.recordings[index]
            msgtype = recording.topics[topic].msgtype
            try:
                value = _event_value(kind, recording.deserialize(raw, msgtype))
            except (AttributeError, ValueError, KeyError, TypeError):
                value = None
            if (
                value is None
                or not np.isfinite(value)
                or (kind == "action" and not (0 <= value <= 7 and value == int(value)))
            ):
                self.dropped[f"{kind}_invalid"] += 1
                return
            self.events.append((t, kind, value, index, topic))

    def flush_poses(self) -> pa.Table:
        """Decode the pending pose messages of every bag, in arrival order, and clean them."""
        seqs: list[np.ndarray] = []
        batches: list[PoseBatch] = []
        tf_parts: list[tuple[int, TfBatch]] = []
        bags: list[np.ndarray] = []
        for index, raws in enumerate(self.raws):
            if not raws:
                continue
            recording = self.recordings[index]
            t_log = np.array(self.t_logs[index], np.int64)
            seq = np.array(self.seqs[index], np.int64)
            msgtype = self.pose_types[index]
            self.raws[index], self.t_logs[index], self.seqs[index] = [], [], []
            fast = self.fast[index]
            if self.chain is not None:
                tf = decode_tf(
                    raws,
                    t_log,
                    encoding=recording.encoding,
                    fast=fast,
                    deserialize=recording.deserialize,
                    msgtype=msgtype,
                )
                self.dropped["malformed"] += tf.malformed
                tf_parts.append((index, tf._replace(message=seq[tf.message])))
            else:
                shape = self.source.shape
                batch = decode_poses(
                    raws,
                    t_log,
                    shape=shape,
                    encoding=recording.encoding,
                    fast=fast,
                    deserialize=recording.deserialize,
                    msgtype=msgtype,
                )
                self.dropped["malformed"] += batch.malformed
                seqs.append(seq[batch.rows])
                batches.append(batch)
                bags.append(np.full(len(batch.x), index, np.int32))
        if self.chain is not None:
            merged, bag_of = _merge_tf(tf_parts)
            composed, incomplete = self.chain.compose(merged)
            self.dropped["tf_chain_incomplete"] += incomplete
            return self._table(composed, bag_of[composed.rows])
        if not batches:
            return POSES.arrow.empty_table()
        order = np.argsort(np.concatenate(seqs), kind="stable")
        return self._table(_concat(batches, order), np.concatenate(bags)[order])

    def _table(self, batch: PoseBatch, bag: np.ndarray) -> pa.Table:
        if self.cleaner is None:
            basis = _time_basis(self.options.stamps, batch, self.source.name, self.warnings)
            self.cleaner = _Cleaner(basis)
        t = batch.stamp if self.cleaner.basis == "header" else batch.t_log
        keep = self.cleaner.clean(batch, t)
        names = [n or "unknown" for n in batch.names]
        if "" in batch.names:
            note = f"{self.source.name}: empty header.frame_id; poses recorded in frame 'unknown'"
            if note not in self.warnings:
                self.warnings.append(note)
        frames = pa.DictionaryArray.from_arrays(
            pa.array(batch.frames[keep], pa.int32()), pa.array(names, pa.string())
        )
        self.frames.update(names[i] for i in np.unique(batch.frames[keep]))
        bags = pa.DictionaryArray.from_arrays(
            pa.array(bag[keep], pa.int32()), pa.array([r.name for r in self.recordings])
        )
        counts = np.bincount(bag[keep], minlength=len(self.recordings))
        for i, c in enumerate(counts.tolist()):
            self.bag_poses[i] += c
        n = len(keep)
        return pa.table(
            {
                "t": pa.array(t[keep], pa.int64()),
                "x": pa.array(batch.x[keep], pa.float64()),
                "y": pa.array(batch.y[keep], pa.float64()),
                "yaw": pa.array(batch.yaw[keep], pa.float64()),
                "frame": frames.cast(pa.string()),
                "bag": bags.cast(pa.string()),
                "topic": pa.DictionaryArray.from_arrays(
                    pa.array(np.zeros(n, np.int32)), pa.array([self.source.name])
                ).cast(pa.string()),
            }
        )

    def flush_events(self) -> pa.Table:
        rows, self.events = self.events, []
        for _, kind, _, index, _ in rows:
            self.events_by_kind[kind] += 1
            self.bag_events[index] += 1
        return pa.table(
            {
                "t": pa.array([r[0] for r in rows], pa.int64()),
                "kind": pa.array([r[1] for r in rows], pa.string()),
                "value": pa.array([r[2] for r in rows], pa.float64()),
                "bag": pa.array([self.recordings[r[3]].name for r in rows], pa.string()),
                "topic": pa.array([r[4] for r in rows], pa.string()),
            }
        )


def _merge_tf(parts: list[tuple[int, TfBatch]]) -> tuple[TfBatch, np.ndarray]:
    """Transforms of several bags in arrival order, and each transform's bag."""
    if not parts:
        empty = np.zeros(0, np.int64)
        return TfBatch(empty, empty, [], [], np.zeros((0, 3)), np.zeros((0, 4)), empty, 0), empty
    seq = np.concatenate([b.message for _, b in parts])
    order = np.argsort(seq, kind="stable")
    parent = [x for _, b in parts for x in b.parent]
    child = [x for _, b in parts for x in b.child]
    bag_of = np.concatenate([np.full(len(b.stamp), i, np.int32) for i, b in parts])
    merged = TfBatch(
        np.concatenate([b.stamp for _, b in parts])[order],
        np.concatenate([b.t_log for _, b in parts])[order],
        [parent[i] for i in order],
        [child[i] for i in order],
        np.concatenate([b.translation for _, b in parts])[order],
        np.concatenate([b.rotation for _, b in parts])[order],
        seq[order],
        0,
    )
    return merged, bag_of[order]


def _concat(batches: list[PoseBatch], order: np.ndarray) -> PoseBatch:
    if len(batches) == 1 and np.all(order[:-1] < order[1:]):
        return batches[0]
    names: list[str] = []
    frames: list[np.ndarray] = []
    for b in batches:
        lookup = np.array([_index(names, n) for n in b.names], dtype=np.int32)
        frames.append(lookup[b.frames] if len(b.frames) else b.frames)
    return PoseBatch(
        np.concatenate([b.stamp for b in batches])[order],
        np.concatenate([b.t_log for b in batches])[order],
        np.concatenate([b.x for b in batches])[order],
        np.concatenate([b.y for b in batches])[order],
        np.concatenate([b.yaw for b in batches])[order],
        np.concatenate(frames)[order],
        names,
        np.concatenate([b.rows for b in batches])[order],
        sum(b.malformed for b in batches),
    )


def _index(names: list[str], name: str) -> int:
    if name not in names:
        names.append(name)
    return names.index(name)


def ingest(
    bags: Sequence[Path],
    out_dir: Path,
    options: IngestOptions = IngestOptions(),
    progress: bool | None = None,
) -> IngestSummary:
    """Read ``bags`` (in time order) into ``out_dir/poses.parquet`` and ``out_dir/events.parquet``.

    Raises :class:`pipeline.errors.IngestError` (one line naming the file and the cause) for a
    missing, foreign or damaged bag (unless ``options.salvage``), a missing topic, no pose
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
            for topic in source.topics:
                if topic in recording.topics and not all(
                    standard_layout(recording.typestore, source.shape, recording.encoding)
                    for _ in [0]
                ):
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
    run = _Run(recordings, source, options)
    wanted = set(source.topics) | set(options.event_topics())
    parameters = json_safe(asdict(options))
    poses_prov = Provenance(POSES.name, POSES.version, [], parameters)
    events_prov = Provenance(EVENTS.name, EVENTS.version, [], parameters)
    total = sum(t.messages for r in recordings for name, t in r.topics.items() if name in wanted)
    plans = [r.chunk_plan(wanted & set(r.topics)) for r in recordings]
    apart = all(a.end_ns <= b.start_ns for a, b in itertools.pairwise(recordings))
    sessions: list[list[int]] = [list(range(len(recordings)))]
    if not apart and all(carries(r, source) for r in recordings):
        sessions = [[i] for i in range(len(recordings))]
        run.warnings.append(
            f"the clocks of the {len(recordings)} bags overlap and each holds {source.name!r}: "
            "read as separate sessions, one after the other"
        )
    with (
        # the inputs' sha256 is computed beside the reading (hashlib releases the GIL)
        ThreadPoolExecutor(max_workers=1) as pool,
        ParquetStream(out_dir / "poses.parquet", POSES.arrow, poses_prov) as poses,
        ParquetStream(out_dir / "events.parquet", EVENTS.arrow, events_prov) as events,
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
        poses_prov.summary = events_prov.summary = summary.to_dict()
        poses_prov.inputs = events_prov.inputs = hashing.result()
    return summary


def _by_chunks(
    run: _Run,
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
                poses.write(run._table(composed, np.full(len(composed.x), index, np.int32)))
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
                poses.write(run._table(decoded, np.full(len(decoded.x), index, np.int32)))
            for k in np.flatnonzero(~is_pose).tolist():
                start, length = int(block.starts[k]), int(block.lengths[k])
                raw = block.buf[start : start + length].tobytes()
                run.add_event(int(block.t_log[k]), index, plan.topics[int(block.ids[k])], raw)
            events.write(run.flush_events())
            advance(len(block.starts))


def _by_messages(
    run: _Run,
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
    # the hot loop: one append per pose message, decoding is done per batch
    for done, (t, index, topic, raw) in enumerate(merged_messages(streams)):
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


def _summary(run: _Run, poses: int, events: int) -> IngestSummary:
    dropped = Counter(run.dropped)
    if run.cleaner is not None:
        dropped.update(run.cleaner.dropped)
    lost = tuple(dict.fromkeys(r for rec in run.recordings for r in rec.lost))  # read twice
    if lost:
        run.warnings.append(
            f"salvaged: {len(lost)} damaged stretch(es) lost; see 'lost' for their time ranges"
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
    )
