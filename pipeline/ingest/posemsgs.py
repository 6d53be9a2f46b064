"""Pose messages: nav_msgs/Odometry, geometry_msgs/PoseStamped and
geometry_msgs/PoseWithCovarianceStamped (amcl), decoded in batches (tf chains:
:mod:`metanav.pipeline.ingest.tf`).

Only the fields a pose needs are decoded: the stamp, the frame id, the position and the
orientation. They sit at known offsets once the variable-length frame id strings are skipped,
so a batch of raw messages is decoded at once with numpy (ROS 1 serialisation, and CDR with its
alignment rule: offsets counted from the end of the 4-byte encapsulation header). A message
whose layout is not the standard one (a big-endian CDR message, or a bag whose definition of the
type differs from the standard one) goes through full deserialisation instead.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from numpy.typing import NDArray
    from rosbags.typesys.store import Typestore

    from metanav.pipeline.ingest.typestores import Encoding

__all__ = [
    "DECODE_ERRORS",
    "POSE_TYPES",
    "PoseBatch",
    "decode_pose_block",
    "decode_poses",
    "frame_names",
    "standard_layout",
    "u32",
    "words",
    "yaw_of",
]

#: What deserialising a damaged message raises: such a message is counted ``malformed``.
DECODE_ERRORS = (SerdeError, struct.error, ValueError, IndexError, OverflowError)

#: Pose message types and where the pose sits: after the header (and the child frame id).
POSE_TYPES = {
    "nav_msgs/msg/Odometry": "odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "pose_with_covariance",
    "geometry_msgs/msg/PoseStamped": "pose",
}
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


def u32(buf: NDArray[np.uint8], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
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


def frame_names(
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
    flen = u32(buf, s + 12)
    fstart = s + 16
    if encoding == "ros1":
        sec = u32(buf, s + 4)
        cursor = fstart + flen
        name_len = flen
    else:
        sec = words(buf, s + 4, "<i4").ravel().astype(np.int64)
        cursor = fstart + flen
        name_len = np.maximum(flen - 1, 0)
    nsec = u32(buf, s + 8)
    valid = cursor <= ends[good]
    cursor = np.where(valid, cursor, s)
    if shape == "odometry":
        if encoding == "cdr":
            cursor = s + 4 + ((cursor - s - 4 + 3) // 4) * 4
        clen = u32(buf, cursor)
        cursor = cursor + 4 + clen
        valid &= cursor <= ends[good]
        cursor = np.where(valid, cursor, s)
    if encoding == "cdr":
        cursor = s + 4 + ((cursor - s - 4 + 7) // 8) * 8  # CDR aligns from byte 4
    valid &= cursor + 56 <= ends[good]
    cursor = np.where(valid, cursor, s)
    values = words(buf, cursor, "<f8", 7)
    codes, names = frame_names(buf, fstart, np.where(valid, name_len, 0))
    keep = good[valid]
    stamp = sec[valid] * 1_000_000_000 + nsec[valid]
    xs, ys = values[valid, 0], values[valid, 1]
    yaws = yaw_of(values[valid, 3:7])
    frames = codes[valid]
    malformed = int((~valid).sum())
    extra = []
    readable = []
    for i in np.flatnonzero(~ok).tolist():
        try:
            extra.append(
                _slow_pose(deserialize(buf[starts[i] : ends[i]].tobytes(), msgtype), shape)
            )
        except DECODE_ERRORS:  # a damaged message: counted, like those of the fast path
            malformed += 1
            continue
        readable.append(i)
    slow = np.array(readable, np.int64)
    if len(slow):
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
