"""The state of one ingest run: pose cleaning, the time basis, events, and the rows it writes.

:mod:`metanav.pipeline.ingest.read` reads the bags and feeds this: pose messages are gathered per
bag and decoded per batch (or composed through the tf chain), cleaned (:class:`Cleaner`: NaN,
isolated outlier, duplicate and out-of-order stamps dropped and counted; jumps faster than a
ground robot flagged, or dropped: :mod:`metanav.pipeline.ingest.plausible`) and turned into rows of
the ``poses`` schema; event messages are decoded one by one into rows of the ``events`` schema.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from metanav.core.schemas import POSES
from metanav.pipeline.ingest.plausible import JumpCheck
from metanav.pipeline.ingest.posemsgs import PoseBatch, decode_poses, standard_layout
from metanav.pipeline.ingest.recording import Recording
from metanav.pipeline.ingest.sources import PoseSource
from metanav.pipeline.ingest.tf import TfBatch, TfChain, decode_tf
from metanav.pipeline.ingest.timeorder import StampOutliers

if TYPE_CHECKING:
    from metanav.pipeline.ingest.options import IngestOptions

__all__ = ["Cleaner", "IngestRun"]

_EXPERTS = {"MF": 0, "MB": 1, "DQN": 2}

#: Before any pose: every stamp is later.
_NEVER = -(2**63)


@dataclass
class Cleaner:
    """Drops NaN poses, isolated outlier stamps (:mod:`metanav.pipeline.ingest.timeorder`), then
    duplicate and out-of-order ones, keeping its state across batches."""

    basis: str
    last_t: int = _NEVER
    dropped: Counter[str] = field(default_factory=Counter)
    outliers: StampOutliers = field(default_factory=StampOutliers)

    def clean(self, batch: PoseBatch, t: np.ndarray) -> np.ndarray:
        finite = np.isfinite(batch.x) & np.isfinite(batch.y) & np.isfinite(batch.yaw)
        self.dropped["nan"] += int((~finite).sum())
        keep = np.flatnonzero(finite)
        outlier = self.outliers.flag(t[keep])
        self.dropped["outlier_stamp"] += int(outlier.sum())
        keep = keep[~outlier]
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
    if zero > 0.05 * len(stamps) or repeats > 0.05 * len(stamps):  # a few: outliers (timeorder)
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


class IngestRun:
    """One ingest run's state: the pose source, cleaning, pending rows, counters."""

    def __init__(
        self, recordings: list[Recording], source: PoseSource, options: IngestOptions
    ) -> None:
        self.recordings = recordings
        self.source = source
        self.options = options
        self.warnings: list[str] = list(source.warnings)
        self.cleaner: Cleaner | None = None
        self.jumps = JumpCheck(options.max_speed, drop=options.drop_jumps)
        self.frames: set[str] = set()
        self.chain = TfChain(source.chain, source.static) if source.chain else None
        self.event_kinds = options.event_topics()
        self.dropped: Counter[str] = Counter()
        #: messages read per (bag index, topic), for the count reconciliation
        self.read: Counter[tuple[int, str]] = Counter()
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
            self.cleaner.outliers = StampOutliers()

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
            return self.table(composed, bag_of[composed.rows])
        if not batches:
            return POSES.arrow.empty_table()
        order = np.argsort(np.concatenate(seqs), kind="stable")
        return self.table(_concat(batches, order), np.concatenate(bags)[order])

    def table(self, batch: PoseBatch, bag: np.ndarray) -> pa.Table:
        if self.cleaner is None:
            basis = _time_basis(self.options.stamps, batch, self.source.name, self.warnings)
            self.cleaner = Cleaner(basis)
        t = batch.stamp if self.cleaner.basis == "header" else batch.t_log
        keep = self.cleaner.clean(batch, t)
        jumped = self.jumps.check(t[keep], batch.x[keep], batch.y[keep], bag[keep])
        if jumped.any():
            self.cleaner.dropped["implausible_jump"] += int(jumped.sum())
            keep = keep[~jumped]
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
