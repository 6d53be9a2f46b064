"""tf chains: tf2_msgs/TFMessage and the legacy tf/tfMessage, on ``/tf`` or ``tf``, composed into
the pose of a base frame in a root frame (e.g. map→odom→base_footprint).

A tf chain root→…→base is composed from the latest transform of each edge: a pose is emitted at
each transform of the last edge (the base's, e.g. odom→base_footprint, published at the
odometry rate), with the upper edges (e.g. map→odom, published by a SLAM node at a lower rate)
as last received before it in the bag; static transforms (``/tf_static``) are timeless. Poses
before every edge has been seen once are dropped and counted (``tf_chain_incomplete``).

A message holding one transform (the usual case) is decoded in batches with numpy, like the pose
messages of :mod:`metanav.pipeline.ingest.posemsgs`; others are read one by one with ``struct``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from metanav.pipeline.ingest.posemsgs import (
    DECODE_ERRORS,
    PoseBatch,
    frame_names,
    u32,
    words,
    yaw_of,
)

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from metanav.pipeline.ingest.typestores import Encoding

__all__ = [
    "STATIC_TF_TOPICS",
    "TF_TOPICS",
    "TF_TYPES",
    "TfBatch",
    "TfChain",
    "decode_tf",
    "decode_tf_block",
    "find_chain",
]

TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})
TF_TOPICS = ("/tf", "tf")
STATIC_TF_TOPICS = ("/tf_static", "tf_static")
_BASE_NAMES = ("base_footprint", "base_link", "base")


class TfBatch(NamedTuple):
    """Transforms in bag order: stamp, log time, parent and child frame, translation, rotation."""

    stamp: NDArray[np.int64]
    t_log: NDArray[np.int64]
    parent: list[str]
    child: list[str]
    translation: NDArray[np.float64]  # (n, 3)
    rotation: NDArray[np.float64]  # (n, 4) x, y, z, w
    message: NDArray[np.int64]  # the index of the message each transform came in
    malformed: int


def decode_tf_block(
    buf: NDArray[np.uint8],
    starts: NDArray[np.int64],
    lengths: NDArray[np.int64],
    t_log: NDArray[np.int64],
    *,
    encoding: Encoding,
    fast: bool,
    deserialize: Any,
    msgtype: str,
) -> TfBatch:
    """Decode tf messages lying in ``buf`` (see :func:`decode_pose_block`). Messages holding
    one transform, the usual case, are decoded together; the others one by one."""
    n = len(starts)
    ends = starts + lengths
    cdr = encoding == "cdr"
    ok = np.full(n, fast) & (lengths >= 24)
    if cdr:
        ok &= buf[np.minimum(starts + 1, len(buf) - 1)] == 1
    ok &= np.where(ok, u32(buf, np.where(ok, starts + (4 if cdr else 0), 0)), 0) == 1
    single = np.flatnonzero(ok)
    s = starts[single]
    base = s + (8 if cdr else 4)  # the TransformStamped: ROS 1 has a seq first
    stamp_at = base if cdr else base + 4
    sec = (words(buf, stamp_at, "<i4") if cdr else words(buf, stamp_at, "<u4")).ravel()
    nsec = u32(buf, stamp_at + 4)
    flen = u32(buf, stamp_at + 8)
    fstart = stamp_at + 12
    cursor = np.minimum(fstart + flen, ends[single])
    if cdr:
        cursor = s + 4 + ((cursor - s - 4 + 3) // 4) * 4
    clen = u32(buf, cursor)
    cstart = cursor + 4
    cursor = np.minimum(cstart + clen, ends[single])
    if cdr:
        cursor = s + 4 + ((cursor - s - 4 + 7) // 8) * 8
    valid = cursor + 56 <= ends[single]
    cursor = np.where(valid, cursor, s)
    values = words(buf, cursor, "<f8", 7)[valid]
    trim = 1 if cdr else 0
    pcodes, pnames = frame_names(buf, fstart, np.where(valid, np.maximum(flen - trim, 0), 0))
    ccodes, cnames = frame_names(buf, cstart, np.where(valid, np.maximum(clen - trim, 0), 0))
    fast_rows = single[valid]
    parents = [pnames[c] for c in pcodes[valid].tolist()]
    children = [cnames[c] for c in ccodes[valid].tolist()]
    stamps = (sec[valid].astype(np.int64) * 1_000_000_000 + nsec[valid]).tolist()
    rest = np.ones(n, dtype=bool)
    rest[fast_rows] = False
    others = np.flatnonzero(rest)
    if len(others) == 0:
        return TfBatch(
            np.array(stamps, np.int64),
            t_log[fast_rows],
            parents,
            children,
            values[:, :3],
            values[:, 3:],
            fast_rows.astype(np.int64),
            0,
        )
    raws = [buf[starts[i] : ends[i]].tobytes() for i in others.tolist()]
    slow = decode_tf(
        raws,
        t_log[others],
        encoding=encoding,
        fast=fast,
        deserialize=deserialize,
        msgtype=msgtype,
    )
    message = np.concatenate([fast_rows, others[slow.message]]).astype(np.int64)
    order = np.argsort(message, kind="stable")
    both_p, both_c = parents + slow.parent, children + slow.child
    return TfBatch(
        np.concatenate([np.array(stamps, np.int64), slow.stamp])[order],
        np.concatenate([t_log[fast_rows], slow.t_log])[order],
        [both_p[i] for i in order.tolist()],
        [both_c[i] for i in order.tolist()],
        np.concatenate([values[:, :3], slow.translation])[order],
        np.concatenate([values[:, 3:], slow.rotation])[order],
        message[order],
        slow.malformed,
    )


def decode_tf(
    raws: Sequence[bytes],
    t_log: NDArray[np.int64],
    *,
    encoding: Encoding,
    fast: bool,
    deserialize: Any,
    msgtype: str,
) -> TfBatch:
    """Decode a batch of tf messages (tf2_msgs/TFMessage or legacy tf/tfMessage)."""
    stamps: list[int] = []
    logs: list[int] = []
    parents: list[str] = []
    children: list[str] = []
    values: list[tuple[float, ...]] = []
    message: list[int] = []
    malformed = 0
    for index, (raw, t) in enumerate(zip(raws, t_log.tolist(), strict=True)):
        try:
            if fast and (encoding == "ros1" or raw[1:2] == b"\x01"):
                rows = _tf_ros1(raw) if encoding == "ros1" else _tf_cdr(raw)
            else:
                rows = _tf_slow(deserialize(raw, msgtype))
        except DECODE_ERRORS:
            malformed += 1
            continue
        for stamp, parent, child, vals in rows:
            stamps.append(stamp)
            logs.append(t)
            parents.append(parent)
            children.append(child)
            values.append(vals)
            message.append(index)
    arr = np.array(values, dtype=np.float64).reshape(-1, 7)
    return TfBatch(
        np.array(stamps, dtype=np.int64),
        np.array(logs, dtype=np.int64),
        parents,
        children,
        arr[:, :3],
        arr[:, 3:],
        np.array(message, dtype=np.int64),
        malformed,
    )


_TF_ROW = list[tuple[int, str, str, tuple[float, ...]]]
_SEVEN = struct.Struct("<7d")


def _tf_ros1(raw: bytes) -> _TF_ROW:
    (count,) = struct.unpack_from("<I", raw, 0)
    pos = 4
    rows: _TF_ROW = []
    for _ in range(count):
        _seq, sec, nsec, flen = struct.unpack_from("<4I", raw, pos)
        pos += 16
        parent = raw[pos : pos + flen].decode()
        pos += flen
        (clen,) = struct.unpack_from("<I", raw, pos)
        child = raw[pos + 4 : pos + 4 + clen].decode()
        pos += 4 + clen
        rows.append(
            (
                sec * 1_000_000_000 + nsec,
                parent.lstrip("/"),
                child.lstrip("/"),
                _SEVEN.unpack_from(raw, pos),
            )
        )
        pos += 56
    return rows


def _tf_cdr(raw: bytes) -> _TF_ROW:
    (count,) = struct.unpack_from("<I", raw, 4)
    pos = 8
    rows: _TF_ROW = []
    for _ in range(count):
        pos = 4 + ((pos - 4 + 3) & ~3)
        sec, nsec, flen = struct.unpack_from("<iII", raw, pos)
        pos += 12
        parent = raw[pos : pos + max(flen - 1, 0)].decode()
        pos += flen
        pos = 4 + ((pos - 4 + 3) & ~3)
        (clen,) = struct.unpack_from("<I", raw, pos)
        child = raw[pos + 4 : pos + 4 + max(clen - 1, 0)].decode()
        pos += 4 + clen
        pos = 4 + ((pos - 4 + 7) & ~7)
        rows.append(
            (
                sec * 1_000_000_000 + nsec,
                parent.lstrip("/"),
                child.lstrip("/"),
                _SEVEN.unpack_from(raw, pos),
            )
        )
        pos += 56
    return rows


def _tf_slow(msg: Any) -> _TF_ROW:
    rows: _TF_ROW = []
    for tr in msg.transforms:
        s, r, v = tr.header.stamp, tr.transform.rotation, tr.transform.translation
        t = int(s.sec) * 1_000_000_000 + int(getattr(s, "nanosec", 0))
        rows.append(
            (
                t,
                tr.header.frame_id.lstrip("/"),
                tr.child_frame_id.lstrip("/"),
                (v.x, v.y, v.z, r.x, r.y, r.z, r.w),
            )
        )
    return rows


def _rotate(q: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate vectors ``v`` (n, 3) by unit quaternions ``q`` (n, 4) x, y, z, w."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return np.asarray(v + w * t + np.cross(u, t))


def _multiply(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def _normalised(q: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    return np.asarray(q / np.where(norm > 0, norm, 1.0))


class TfChain:
    """A chain of frames ``root → … → base``, composed at each transform of its last edge."""

    def __init__(
        self,
        frames: Sequence[str],
        static: dict[tuple[str, str], tuple[NDArray[np.float64], NDArray[np.float64]]],
    ) -> None:
        self.frames = tuple(frames)
        self.edges = list(zip(self.frames[:-1], self.frames[1:], strict=True))
        self.static = {e: v for e, v in static.items() if e in self.edges}
        self._last: dict[tuple[str, str], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    @property
    def name(self) -> str:
        return "tf:" + "->".join(self.frames)

    def compose(self, tf: TfBatch) -> tuple[PoseBatch, int]:
        """Poses of the base in the root frame at each transform of the last edge (``rows``:
        the transform's position in ``tf``), and the count of such transforms dropped because an
        upper edge had not been seen yet."""
        parent = np.array(tf.parent, dtype=object)
        child = np.array(tf.child, dtype=object)
        # the driver: the last edge that moves; static edges below it (e.g. base_footprint ->
        # base_link) are applied as they are
        moving = [e for e in self.edges if e not in self.static]
        last_edge = moving[-1] if moving else self.edges[-1]
        driver = np.flatnonzero((parent == last_edge[0]) & (child == last_edge[1]))
        n = len(driver)
        trans = np.zeros((n, 3))
        rot = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n, 1))
        complete = np.ones(n, dtype=bool)
        for edge in self.edges:
            if edge in self.static and edge != last_edge:
                t_e = np.tile(self.static[edge][0], (n, 1))
                q_e = np.tile(self.static[edge][1], (n, 1))
            elif edge == last_edge:
                t_e, q_e = tf.translation[driver], tf.rotation[driver]
            else:
                rows = np.flatnonzero((parent == edge[0]) & (child == edge[1]))
                # side="right" on message indices: an upper edge sent in the same message counts
                k = np.searchsorted(tf.message[rows], tf.message[driver], side="right") - 1
                carried = self._last.get(edge)
                pad_t = carried[0] if carried is not None else np.full(3, np.nan)
                pad_q = carried[1] if carried is not None else np.full(4, np.nan)
                all_t = np.vstack([pad_t[None, :], tf.translation[rows]])
                all_q = np.vstack([pad_q[None, :], tf.rotation[rows]])
                t_e, q_e = all_t[k + 1], all_q[k + 1]
                if carried is None:
                    complete &= k >= 0
                if len(rows):
                    self._last[edge] = (tf.translation[rows[-1]], tf.rotation[rows[-1]])
            q_e = _normalised(q_e)
            trans = trans + _rotate(rot, t_e)
            rot = _multiply(rot, q_e)
        if n:
            self._last[last_edge] = (tf.translation[driver[-1]], tf.rotation[driver[-1]])
        kept = driver[complete]
        batch = PoseBatch(
            tf.stamp[kept],
            tf.t_log[kept],
            trans[complete, 0],
            trans[complete, 1],
            yaw_of(rot[complete]),
            np.zeros(len(kept), dtype=np.int32),
            [self.frames[0]],
            kept.astype(np.int64),
            0,
        )
        return batch, int((~complete).sum())


def find_chain(
    edges: set[tuple[str, str]], dynamic: set[tuple[str, str]], root: str, base: str | None = None
) -> tuple[str, ...] | None:
    """The frames from ``root`` down to a base frame (``base``, or one named like base_link),
    following the tf tree's child→parent links; None when there is no such chain."""
    parent_of = {child: parent for parent, child in edges}
    if base is not None:
        candidates = [base]
    else:
        frames = {child for _, child in edges}
        candidates = sorted(
            (f for f in frames if f in _BASE_NAMES or f.startswith("base")),
            key=lambda f: (
                not any(c == f for _, c in dynamic),
                _BASE_NAMES.index(f) if f in _BASE_NAMES else len(_BASE_NAMES),
                f,
            ),
        )
    for frame in candidates:
        path = [frame]
        while path[-1] in parent_of and len(path) < 64:
            path.append(parent_of[path[-1]])
            if path[-1] == root:
                return tuple(reversed(path))
    return None
