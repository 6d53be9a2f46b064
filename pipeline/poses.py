"""Pose sources: nav_msgs/Odometry, geometry_msgs/PoseStamped,
geometry_msgs/PoseWithCovarianceStamped (amcl), and tf chains such as map→odom→base_footprint.

Only the fields a pose needs are decoded: the stamp, the frame id, the position and the
orientation. They sit at known offsets once the variable-length frame id strings are skipped,
so a batch of raw messages is decoded at once with numpy (ROS 1 serialisation, and CDR with its
alignment rule: offsets counted from the end of the 4-byte encapsulation header). A message
whose layout is not the standard one (a big-endian CDR message, or a bag whose definition of the
type differs from the standard one) goes through full deserialisation instead.

A tf chain root→…→base is composed from the latest transform of each edge: a pose is emitted at
each transform of the last edge (the base's, e.g. odom→base_footprint, published at the
odometry rate), with the upper edges (e.g. map→odom, published by a SLAM node at a lower rate)
as last received before it in the bag; static transforms (``/tf_static``) are timeless. Poses
before every edge has been seen once are dropped and counted (``tf_chain_incomplete``).
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from numpy.typing import NDArray
    from rosbags.typesys.store import Typestore

    from pipeline.bags import Encoding

__all__ = [
    "POSE_TYPES",
    "TF_TOPICS",
    "TF_TYPES",
    "PoseBatch",
    "TfBatch",
    "TfChain",
    "decode_pose_block",
    "decode_poses",
    "decode_tf",
    "decode_tf_block",
    "find_chain",
    "yaw_of",
]

#: Pose message types and where the pose sits: after the header (and the child frame id).
POSE_TYPES = {
    "nav_msgs/msg/Odometry": "odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "pose_with_covariance",
    "geometry_msgs/msg/PoseStamped": "pose",
}
TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})
TF_TOPICS = ("/tf", "tf")
STATIC_TF_TOPICS = ("/tf_static", "tf_static")
_BASE_NAMES = ("base_footprint", "base_link", "base")
_LAYOUT_TYPES = {
    "odometry": ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovariance"),
    "pose_with_covariance": (
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/PoseWithCovariance",
    ),
    "pose": ("geometry_msgs/msg/PoseStamped",),
    "tf": ("geometry_msgs/msg/TransformStamped", "geometry_msgs/msg/Transform"),
}
_COMMON = (
    "std_msgs/msg/Header",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Vector3",
)
_REFERENCE: dict[str, Typestore] = {}
_PAD = bytes(64)


class PoseBatch(NamedTuple):
    """Decoded poses: header stamps and log times (ns), x, y, yaw (rad), and frame names
    (``frames[i]`` indexes ``names``)."""

    stamp: NDArray[np.int64]
    t_log: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    yaw: NDArray[np.float64]
    frames: NDArray[np.int32]
    names: list[str]
    rows: NDArray[np.int64]  # the position of each pose's message in the decoded batch
    malformed: int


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


def yaw_of(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw of quaternions (x, y, z, w), rows; the form is invariant to the quaternion's scale."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.asarray(np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


def standard_layout(store: Typestore, shape: str, encoding: Encoding) -> bool:
    """Whether the bag's definitions of the pose types are the standard ones (fast decode)."""
    ref_name = Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE
    ref = _REFERENCE.get(ref_name.value)
    if ref is None:
        ref = _REFERENCE.setdefault(ref_name.value, get_typestore(ref_name))
    for name in (*_LAYOUT_TYPES[shape], *_COMMON):
        have = store.fielddefs.get(name)
        want = ref.fielddefs.get(name)
        if have is None and name in _COMMON:
            continue  # not used by this type (a store holds only what the bag defines)
        if have is None or want is None:
            return False
        if [f[0] for f in have[1]] != [f[0] for f in want[1]]:
            return False
    return True


def _gather(buf: NDArray[np.uint8], offsets: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    gathered: NDArray[np.uint8] = buf[offsets[:, None] + np.arange(width)]
    return gathered


def words(
    buf: NDArray[np.uint8], offsets: NDArray[np.int64], dtype: str, count: int = 1
) -> NDArray[Any]:
    """``count`` values of ``dtype`` (e.g. ``<f8``) at each of ``offsets`` in ``buf``.

    Gathering whole words from views of the buffer at each byte phase is much cheaper than
    gathering their bytes one by one; a batch's offsets usually share one phase.
    """
    size = np.dtype(dtype).itemsize
    phase = offsets % size
    out = np.empty((len(offsets), count), dtype=dtype)
    for p in np.unique(phase).tolist():
        rows = np.flatnonzero(phase == p) if len(offsets) and np.any(phase != p) else slice(None)
        usable = (len(buf) - p) // size * size
        view = buf[p : p + usable].view(dtype)
        out[rows] = view[((offsets[rows] - p) // size)[:, None] + np.arange(count)]
    return out


def _u32(buf: NDArray[np.uint8], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    return words(buf, offsets, "<u4").ravel().astype(np.int64)


def _distinct_rows(rows: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """``numpy.unique(rows, axis=0, return_inverse=True)``, fast: rows are hashed to one
    64-bit word each (checked afterwards; a collision falls back to numpy's row sort)."""
    n, width = rows.shape
    padded = np.zeros((n, -(-width // 8) * 8), dtype=np.uint8)
    padded[:, :width] = rows
    packed = padded.view("<u8")
    digest = np.zeros(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for column in packed.T:
            digest = digest * np.uint64(0x100000001B3) ^ column
    _, first, inverse = np.unique(digest, return_index=True, return_inverse=True)
    distinct = rows[first]
    if not np.array_equal(distinct[inverse.ravel()], rows):
        unique_rows, inverse = np.unique(rows, axis=0, return_inverse=True)
        return unique_rows, inverse.ravel().astype(np.int64)
    return distinct, inverse.ravel().astype(np.int64)


def _frame_names(
    buf: NDArray[np.uint8], offsets: NDArray[np.int64], lengths: NDArray[np.int64]
) -> tuple[NDArray[np.int32], list[str]]:
    """Frame id strings as codes into a list of distinct names (usually one name per topic)."""
    codes = np.zeros(len(offsets), dtype=np.int32)
    names: list[str] = []
    if len(offsets) and np.all(lengths == lengths[0]):
        first = _gather(buf, offsets[:1], int(lengths[0]))
        if np.array_equal(
            _gather(buf, offsets, int(lengths[0])),
            np.broadcast_to(first, (len(offsets), int(lengths[0]))),
        ):  # the usual case: one frame id for the whole batch
            return codes, [bytes(first[0]).decode("utf-8", "replace").lstrip("/")]
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        if length == 0:
            distinct, inverse = np.zeros((1, 0), dtype=np.uint8), np.zeros(len(rows), np.int64)
        else:
            distinct, inverse = _distinct_rows(_gather(buf, offsets[rows], int(length)))
        base = len(names)
        names.extend(bytes(row).decode("utf-8", "replace").lstrip("/") for row in distinct)
        codes[rows] = base + inverse.ravel().astype(np.int32)
    return codes, names


def decode_poses(
    raws: Sequence[bytes],
    t_log: NDArray[np.int64],
    *,
    shape: str,
    encoding: Encoding,
    fast: bool,
    deserialize: Any,
    msgtype: str,
) -> PoseBatch:
    """Decode a batch of pose messages of one type (``shape``: a value of :data:`POSE_TYPES`)."""
    n = len(raws)
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    starts = np.zeros(n, dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    # one copy of the batch; the padding keeps the reads of a short message inside the buffer
    buf = np.frombuffer(b"".join(itertools.chain(raws, (_PAD,))), dtype=np.uint8)
    return decode_pose_block(
        buf,
        starts,
        lengths,
        t_log,
        shape=shape,
        encoding=encoding,
        fast=fast,
        deserialize=deserialize,
        msgtype=msgtype,
    )


def decode_pose_block(
    buf: NDArray[np.uint8],
    starts: NDArray[np.int64],
    lengths: NDArray[np.int64],
    t_log: NDArray[np.int64],
    *,
    shape: str,
    encoding: Encoding,
    fast: bool,
    deserialize: Any,
    msgtype: str,
) -> PoseBatch:
    """Decode pose messages lying at ``starts`` (``lengths`` bytes each) in ``buf``, which must
    extend at least 64 bytes past the last message."""
    ends = starts + lengths
    ok = lengths >= 16
    if encoding == "cdr":
        ok &= buf[np.minimum(starts + 1, len(buf) - 1)] == 1  # CDR little-endian only
    ok &= fast
    good = np.flatnonzero(ok)
    s = starts[good]
    flen = _u32(buf, s + 12)
    fstart = s + 16
    if encoding == "ros1":
        sec = _u32(buf, s + 4)
        cursor = fstart + flen
        name_len = flen
    else:
        sec = words(buf, s + 4, "<i4").ravel().astype(np.int64)
        cursor = fstart + flen
        name_len = np.maximum(flen - 1, 0)
    nsec = _u32(buf, s + 8)
    valid = cursor <= ends[good]
    cursor = np.where(valid, cursor, s)
    if shape == "odometry":
        if encoding == "cdr":
            cursor = s + 4 + ((cursor - s - 4 + 3) // 4) * 4
        clen = _u32(buf, cursor)
        cursor = cursor + 4 + clen
        valid &= cursor <= ends[good]
        cursor = np.where(valid, cursor, s)
    if encoding == "cdr":
        cursor = s + 4 + ((cursor - s - 4 + 7) // 8) * 8  # CDR aligns from byte 4
    valid &= cursor + 56 <= ends[good]
    cursor = np.where(valid, cursor, s)
    values = words(buf, cursor, "<f8", 7)
    codes, names = _frame_names(buf, fstart, np.where(valid, name_len, 0))
    keep = good[valid]
    stamp = sec[valid] * 1_000_000_000 + nsec[valid]
    xs, ys = values[valid, 0], values[valid, 1]
    yaws = yaw_of(values[valid, 3:7])
    frames = codes[valid]
    malformed = int((~valid).sum())
    slow = np.flatnonzero(~ok)
    if len(slow):
        extra = [
            _slow_pose(deserialize(buf[starts[i] : ends[i]].tobytes(), msgtype), shape)
            for i in slow.tolist()
        ]
        base = len(names)
        names.extend(sorted({e[4] for e in extra}))
        index = {name: base + k for k, name in enumerate(names[base:])}
        order = np.argsort(np.concatenate([keep, slow]), kind="stable")
        stamp = np.concatenate([stamp, np.array([e[0] for e in extra], np.int64)])[order]
        xs = np.concatenate([xs, np.array([e[1] for e in extra])])[order]
        ys = np.concatenate([ys, np.array([e[2] for e in extra])])[order]
        yaws = np.concatenate([yaws, np.array([e[3] for e in extra])])[order]
        frames = np.concatenate([frames, np.array([index[e[4]] for e in extra], np.int32)])[order]
        keep = np.concatenate([keep, slow])[order]
    return PoseBatch(
        stamp.astype(np.int64),
        t_log[keep],
        xs,
        ys,
        yaws,
        frames.astype(np.int32),
        names,
        keep.astype(np.int64),
        malformed,
    )


def _slow_pose(msg: Any, shape: str) -> tuple[int, float, float, float, str]:
    pose = msg.pose if shape == "pose" else msg.pose.pose
    q = pose.orientation
    yaw = float(yaw_of(np.array([[q.x, q.y, q.z, q.w]], dtype=np.float64))[0])
    stamp = msg.header.stamp
    t = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
    return t, float(pose.position.x), float(pose.position.y), yaw, msg.header.frame_id.lstrip("/")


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
    ok &= np.where(ok, _u32(buf, np.where(ok, starts + (4 if cdr else 0), 0)), 0) == 1
    single = np.flatnonzero(ok)
    s = starts[single]
    base = s + (8 if cdr else 4)  # the TransformStamped: ROS 1 has a seq first
    stamp_at = base if cdr else base + 4
    sec = (words(buf, stamp_at, "<i4") if cdr else words(buf, stamp_at, "<u4")).ravel()
    nsec = _u32(buf, stamp_at + 4)
    flen = _u32(buf, stamp_at + 8)
    fstart = stamp_at + 12
    cursor = np.minimum(fstart + flen, ends[single])
    if cdr:
        cursor = s + 4 + ((cursor - s - 4 + 3) // 4) * 4
    clen = _u32(buf, cursor)
    cstart = cursor + 4
    cursor = np.minimum(cstart + clen, ends[single])
    if cdr:
        cursor = s + 4 + ((cursor - s - 4 + 7) // 8) * 8
    valid = cursor + 56 <= ends[single]
    cursor = np.where(valid, cursor, s)
    values = words(buf, cursor, "<f8", 7)[valid]
    trim = 1 if cdr else 0
    pcodes, pnames = _frame_names(buf, fstart, np.where(valid, np.maximum(flen - trim, 0), 0))
    ccodes, cnames = _frame_names(buf, cstart, np.where(valid, np.maximum(clen - trim, 0), 0))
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
        except (struct.error, UnicodeDecodeError, IndexError):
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
