"""Choosing the pose source of a set of recordings: the topic or tf chain named by the user, or
the first found in the order of preference of SPEC "Stage 1": a map-frame pose (an amcl-style
PoseWithCovarianceStamped topic, or the tf chain map→…→base), then PoseStamped, then Odometry,
then the tf chain odom→…→base.

Which tf edges exist is read from the static tf topics (in full: they are timeless and small)
and from the first :data:`TF_SCAN` messages of the tf topic.
"""

from __future__ import annotations

import itertools
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from metanav.pipeline.errors import NoPoseSourceError, TopicError
from metanav.pipeline.ingest.posemsgs import POSE_TYPES, standard_layout
from metanav.pipeline.ingest.tf import STATIC_TF_TOPICS, TF_TOPICS, TF_TYPES, decode_tf, find_chain

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from metanav.pipeline.ingest.recording import Recording

__all__ = ["TF_SCAN", "PoseSource", "carries", "choose_pose_source"]

#: How many tf messages are read to learn the tf tree's edges.
TF_SCAN = 2000
_NOT_POSES = ("/initialpose", "goal")  # rviz's initial pose and navigation goals are not the robot

Edge = tuple[str, str]
Transform = tuple["NDArray[np.float64]", "NDArray[np.float64]"]


@dataclass(frozen=True)
class PoseSource:
    """The chosen pose source: a topic, or a tf chain read from the tf topics."""

    name: str  #: the topic, or ``tf:map->odom->base_footprint``
    msgtype: str
    shape: str  #: "odometry", "pose", "pose_with_covariance" or "tf"
    topics: tuple[str, ...]  #: the topics to read
    reason: str
    chain: tuple[str, ...] = ()
    static: dict[Edge, Transform] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def _topics(recordings: Sequence[Recording]) -> dict[str, tuple[str, int]]:
    """Topic → (type, total count) over all recordings."""
    union: dict[str, tuple[str, int]] = {}
    for r in recordings:
        for info in r.topics.values():
            _, count = union.get(info.topic, (info.msgtype, 0))
            union[info.topic] = (info.msgtype, count + info.messages)
    return union


def _describe(recordings: Sequence[Recording]) -> str:
    return "; ".join(f"{r.name!r} has {r.describe_topics()}" for r in recordings)


_TfScan = tuple[set[Edge], set[Edge], dict[Edge, Transform]]
#: Each recording's tf scan, made once: choosing a source and checking each bag ask again.
_SCANS: weakref.WeakKeyDictionary[Recording, _TfScan] = weakref.WeakKeyDictionary()


def _scan_tf(recordings: Sequence[Recording]) -> _TfScan:
    """The tf edges of ``recordings`` (all, and those of the tf topic), and the static ones."""
    edges: set[Edge] = set()
    dynamic: set[Edge] = set()
    static: dict[Edge, Transform] = {}
    for r in recordings:
        if r not in _SCANS:
            _SCANS[r] = _scan_one(r)
        e, d, st = _SCANS[r]
        edges |= e
        dynamic |= d
        static.update(st)
    return edges, dynamic, static


def _scan_one(r: Recording) -> _TfScan:
    """One recording's tf edges: the static topics in full, the first TF_SCAN of /tf."""
    edges: set[Edge] = set()
    dynamic: set[Edge] = set()
    static: dict[Edge, Transform] = {}
    fast = standard_layout(r.typestore, "tf", r.encoding)
    for topics, limit in ((STATIC_TF_TOPICS, None), (TF_TOPICS, TF_SCAN)):
        names = {t for t in topics if t in r.topics and r.topics[t].msgtype in TF_TYPES}
        raws: list[bytes] = []
        stamps: list[int] = []
        types: dict[str, str] = {}
        for t, topic, raw in r.messages(names):
            raws.append(raw)
            stamps.append(t)
            types.setdefault(topic, r.topics[topic].msgtype)
            if limit is not None and len(raws) >= limit:
                break
        if not raws:
            continue
        tf = decode_tf(
            raws,
            np.array(stamps, np.int64),
            encoding=r.encoding,
            fast=fast,
            deserialize=r.deserialize,
            msgtype=next(iter(types.values())),
        )
        for i, edge in enumerate(zip(tf.parent, tf.child, strict=True)):
            edges.add(edge)
            if limit is None:
                static[edge] = (tf.translation[i], tf.rotation[i])
            else:
                dynamic.add(edge)
    return edges, dynamic, static


def _tf_source(
    recordings: Sequence[Recording], root: str, base: str | None, reason: str
) -> PoseSource | None:
    edges, dynamic, static = _scan_tf(recordings)
    chain = find_chain(edges, dynamic, root, base)
    moving = [e for e in itertools.pairwise(chain) if e not in static] if chain else []
    if chain is None or not moving or moving[-1] not in dynamic:
        return None
    topics = tuple(t for t in TF_TOPICS if any(t in r.topics for r in recordings))
    msgtype = next(r.topics[t].msgtype for r in recordings for t in topics if t in r.topics)
    name = "tf:" + "->".join(chain)
    return PoseSource(name, msgtype, "tf", topics, reason, chain, static)


def carries(recording: Recording, source: PoseSource) -> bool:
    """Whether ``recording`` holds ``source`` on its own: its topic, or every link of its chain."""
    if not source.chain:
        return any(t in recording.topics for t in source.topics)
    root, base = source.chain[0], source.chain[-1]
    found = _tf_source([recording], root, base, source.reason)
    return found is not None and found.chain == source.chain


def _tf_edges_text(recordings: Sequence[Recording]) -> str:
    edges, _, _ = _scan_tf(recordings)
    return ", ".join(f"{p}->{c}" for p, c in sorted(edges)) or "none"


def choose_pose_source(recordings: Sequence[Recording], options: Any) -> PoseSource:
    """The pose source named by ``options.pose_topic``, or the preferred one found."""
    union = _topics(recordings)
    wanted = options.pose_topic
    if wanted:
        return _named_source(recordings, union, wanted)
    by_type: dict[str, list[str]] = {}
    for topic, (msgtype, _) in union.items():
        if msgtype in POSE_TYPES and not any(bad in topic for bad in _NOT_POSES):
            by_type.setdefault(msgtype, []).append(topic)

    def others(chosen: str = "") -> str:
        found = [f"{t!r} ({m})" for m, ts in sorted(by_type.items()) for t in ts if t != chosen]
        return f"; also found: {', '.join(sorted(found))}" if found else ""

    def pick(msgtype: str, preferred: str) -> str | None:
        topics = by_type.get(msgtype, [])
        if not topics:
            return None
        return min(topics, key=lambda t: (preferred not in t, -union[t][1], t))

    amcl = pick("geometry_msgs/msg/PoseWithCovarianceStamped", "amcl")
    if amcl is not None:
        return _topic_source(
            amcl, union, f"a map-frame pose (amcl-style) comes first{others(amcl)}"
        )
    has_tf = any(t in union and union[t][0] in TF_TYPES for t in TF_TOPICS)
    if has_tf:
        source = _tf_source(recordings, "map", None, f"a map-frame tf chain comes first{others()}")
        if source is not None:
            return source
    for msgtype, preferred, why in (
        ("geometry_msgs/msg/PoseStamped", "pose", "PoseStamped comes before Odometry"),
        ("nav_msgs/msg/Odometry", "/odom", "Odometry: no map-frame pose or PoseStamped"),
    ):
        chosen = pick(msgtype, preferred)
        if chosen is not None:
            return _topic_source(chosen, union, f"{why}{others(chosen)}")
    if has_tf:
        source = _tf_source(recordings, "odom", None, "tf chain odom->base: nothing else found")
        if source is not None:
            return source
    tf_note = f"; tf edges: {_tf_edges_text(recordings)}" if has_tf else ""
    msg = (
        f"no pose source: no Odometry, PoseStamped or PoseWithCovarianceStamped topic and no tf "
        f"chain map->odom->base{tf_note}; {_describe(recordings)}; name one with "
        "pose_topic=TOPIC (a topic, or tf:PARENT->CHILD)"
    )
    raise NoPoseSourceError(msg)


def _topic_source(topic: str, union: dict[str, tuple[str, int]], reason: str) -> PoseSource:
    msgtype = union[topic][0]
    return PoseSource(topic, msgtype, POSE_TYPES[msgtype], (topic,), reason)


def _named_source(
    recordings: Sequence[Recording], union: dict[str, tuple[str, int]], wanted: str
) -> PoseSource:
    reason = "named with --pose-topic"
    if wanted.startswith("tf:") or wanted in TF_TOPICS:
        if wanted.startswith("tf:"):
            parent, sep, child = wanted[3:].partition("->")
            if not sep or not parent or not child:
                msg = f"pose_topic={wanted!r}: write a tf chain as tf:PARENT->CHILD"
                raise TopicError(msg)
            source = _tf_source(recordings, parent.strip("/"), child.strip("/"), reason)
        else:
            source = _tf_source(recordings, "map", None, reason) or _tf_source(
                recordings, "odom", None, reason
            )
        if source is None:
            msg = (
                f"pose_topic={wanted!r}: no such tf chain; tf edges: "
                f"{_tf_edges_text(recordings)}; {_describe(recordings)}"
            )
            raise NoPoseSourceError(msg)
        return source
    if wanted not in union:
        msg = f"pose_topic={wanted!r} is not in the recording: {_describe(recordings)}"
        raise TopicError(msg)
    msgtype = union[wanted][0]
    if msgtype not in POSE_TYPES:
        kinds = ", ".join(sorted(POSE_TYPES))
        msg = f"pose_topic={wanted!r} has type {msgtype!r}, not a pose; use a topic of {kinds}"
        raise TopicError(msg)
    return _topic_source(wanted, union, reason)
