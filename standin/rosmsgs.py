"""The ROS messages of the stand-in: its topics and types, and serialising many at once.

rosbags' serialisers take one message object at a time, about 10 microseconds each; a 13-hour
recording has 2.4 million messages. The three high-rate streams (/odom and the two /tf
broadcasts) have a fixed size, so :class:`FixedLayout` serialises a template once with rosbags,
finds where each varying field (stamps, poses) lands by serialising distinct sentinel values,
and then writes whole numpy columns at those offsets. The tests check the result byte for byte
against rosbags' own serialiser, for ROS 1 and CDR.

kobuki_msgs/BumperEvent is not in the standard typestores: :func:`make_typestore` registers it
(and, for ROS 1, tf2_msgs/TFMessage, which rosbags' Noetic store lacks), so that the writers put
its definition in the bag as a real recorder does.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from metanav.core import topics

__all__ = [
    "BUMPER_MSG",
    "BUMPER_TYPE",
    "TOPICS",
    "FixedLayout",
    "fixed_layouts",
    "make_typestore",
]

BUMPER_TYPE = "kobuki_msgs/msg/BumperEvent"
#: kobuki_msgs/BumperEvent as the Kobuki driver defines it.
BUMPER_MSG = (
    "uint8 LEFT=0\nuint8 CENTER=1\nuint8 RIGHT=2\n"
    "uint8 RELEASED=0\nuint8 PRESSED=1\n"
    "uint8 bumper\nuint8 state\n"
)

_TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"

#: The recorded topics and their types.
TOPICS: Mapping[str, str] = {
    topics.ODOM: "nav_msgs/msg/Odometry",
    topics.TF: "tf2_msgs/msg/TFMessage",
    topics.ACTION: "std_msgs/msg/Int32",
    topics.BUMPER: BUMPER_TYPE,
    topics.STATE: "std_msgs/msg/Int32",
}


_ODOM_COVARIANCE = (1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-3)  # x y z roll pitch yaw: Kobuki's style


def make_typestore(ros_version: int) -> Typestore:
    """The typestore bags are written with: Noetic or Humble, plus kobuki_msgs/BumperEvent.

    rosbags' Noetic store lacks tf2_msgs/TFMessage; its one-line definition is ROS's own (same
    md5sum, 94810edda583a504dfda3829e70d7eec).
    """
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    if TOPICS[topics.TF] not in store.types:
        store.register(get_types_from_msg(_TFMESSAGE_MSG, TOPICS[topics.TF]))
    store.register(get_types_from_msg(BUMPER_MSG, BUMPER_TYPE))
    return store


class FixedLayout:
    """A fixed-size message type, serialised for many messages at once.

    ``build(values)`` makes one message from named values (floats and ints); the layout finds
    where each named value lands in the serialised bytes by serialising distinct sentinels, then
    :meth:`pack` tiles the template and writes whole columns at those offsets.
    """

    _INT_FORMATS: Mapping[str, str] = {"u4": "<I", "i4": "<i"}

    def __init__(
        self,
        serialize: Callable[[Any], bytes],
        build: Callable[[Mapping[str, float]], Any],
        fields: Mapping[str, str],
    ) -> None:
        self.fields = dict(fields)  # name -> "f8", "u4" or "i4"
        sentinels: dict[str, float] = {}
        for i, (name, kind) in enumerate(self.fields.items()):
            sentinels[name] = 123456.789125 + 1000.0 * i if kind == "f8" else 1_234_560_011 + i
        template = bytes(serialize(build(sentinels)))
        self.offsets: dict[str, int] = {}
        for name, kind in self.fields.items():
            value = sentinels[name]
            raw = (
                struct.pack("<d", value)
                if kind == "f8"
                else struct.pack(self._INT_FORMATS[kind], int(value))
            )
            if template.count(raw) != 1:
                msg = f"cannot locate field {name!r} in the serialised template"
                raise AssertionError(msg)
            self.offsets[name] = template.index(raw)
        self.template = np.frombuffer(template, dtype=np.uint8)
        self.size = len(template)

    def pack(self, columns: Mapping[str, NDArray[Any]]) -> list[bytes]:
        """One serialised message per row of the columns."""
        n = len(next(iter(columns.values())))
        buf = np.tile(self.template, (n, 1))
        for name, kind in self.fields.items():
            col = np.asarray(columns[name]).astype("<" + kind, copy=False)
            start = self.offsets[name]
            buf[:, start : start + 8 if kind == "f8" else start + 4] = col.view(np.uint8).reshape(
                n, -1
            )
        blob = buf.tobytes()
        size = self.size
        return [blob[i : i + size] for i in range(0, n * size, size)]


def fixed_layouts(store: Typestore, ros_version: int) -> dict[str, FixedLayout]:
    """The fixed layouts of /odom, /tf odom->base_footprint and /tf map->odom."""
    types = store.types
    header_t, time_t = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    point_t, quat_t = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
    vec_t = types["geometry_msgs/msg/Vector3"]
    if ros_version == 1:

        def serialize(typename: str) -> Callable[[Any], bytes]:
            return lambda msg: bytes(store.serialize_ros1(msg, typename))

        def header(v: Mapping[str, float], frame: str) -> Any:
            stamp = time_t(sec=int(v["sec"]), nanosec=int(v["nanosec"]))
            return header_t(seq=int(v["seq"]), stamp=stamp, frame_id=frame)

        stamp_fields = {"seq": "u4", "sec": "u4", "nanosec": "u4"}
    else:

        def serialize(typename: str) -> Callable[[Any], bytes]:
            return lambda msg: bytes(store.serialize_cdr(msg, typename, little_endian=True))

        def header(v: Mapping[str, float], frame: str) -> Any:
            stamp = time_t(sec=int(v["sec"]), nanosec=int(v["nanosec"]))
            return header_t(stamp=stamp, frame_id=frame)

        stamp_fields = {"sec": "i4", "nanosec": "u4"}
    pose_fields = {"x": "f8", "y": "f8", "qz": "f8", "qw": "f8"}
    covariance = np.diag(_ODOM_COVARIANCE).ravel()

    def odom(v: Mapping[str, float]) -> Any:
        pose = types["geometry_msgs/msg/Pose"](
            position=point_t(x=v["x"], y=v["y"], z=0.0),
            orientation=quat_t(x=0.0, y=0.0, z=v["qz"], w=v["qw"]),
        )
        twist = types["geometry_msgs/msg/Twist"](
            linear=vec_t(x=v["v"], y=0.0, z=0.0), angular=vec_t(x=0.0, y=0.0, z=v["w"])
        )
        return types["nav_msgs/msg/Odometry"](
            header=header(v, "odom"),
            child_frame_id="base_footprint",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=covariance),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=twist, covariance=covariance
            ),
        )

    def tf(frame: str, child: str) -> Callable[[Mapping[str, float]], Any]:
        def build(v: Mapping[str, float]) -> Any:
            transform = types["geometry_msgs/msg/Transform"](
                translation=vec_t(x=v["x"], y=v["y"], z=0.0),
                rotation=quat_t(x=0.0, y=0.0, z=v["qz"], w=v["qw"]),
            )
            stamped = types["geometry_msgs/msg/TransformStamped"](
                header=header(v, frame), child_frame_id=child, transform=transform
            )
            return types["tf2_msgs/msg/TFMessage"](transforms=[stamped])

        return build

    tf_type, odom_type = TOPICS[topics.TF], TOPICS[topics.ODOM]
    return {
        "odom": FixedLayout(
            serialize(odom_type), odom, {**stamp_fields, **pose_fields, "v": "f8", "w": "f8"}
        ),
        "base": FixedLayout(
            serialize(tf_type), tf("odom", "base_footprint"), {**stamp_fields, **pose_fields}
        ),
        "map_odom": FixedLayout(
            serialize(tf_type), tf("map", "odom"), {**stamp_fields, **pose_fields}
        ),
    }
