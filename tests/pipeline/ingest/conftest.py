"""Tiny bags for the ingest tests, written with rosbags' own writers (no binary fixtures).

A test asks for the ``bags`` fixture (the factories below, as a :class:`BagFactory`) and, to run
once per bag format, for ``fmt``."""

from __future__ import annotations

import math
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

FORMATS = ("ros1", "ros1-bz2", "ros1-lz4", "ros2-sqlite3", "ros2-mcap", "mcap")
BUMPER_MSG = (
    "uint8 LEFT=0\nuint8 CENTER=1\nuint8 RIGHT=2\nuint8 RELEASED=0\nuint8 PRESSED=1\n"
    "uint8 bumper\nuint8 state\n"
)
BUMPER = "kobuki_msgs/msg/BumperEvent"


class Msg(NamedTuple):
    """A message to write: topic, type, log time (ns), and the message object builder's args."""

    topic: str
    msgtype: str
    t: int
    fields: dict[str, Any]


def store(fmt: str) -> Any:
    ts = get_typestore(Stores.ROS1_NOETIC if fmt.startswith("ros1") else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(BUMPER_MSG, BUMPER))
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # Noetic's store lacks it; real bags embed it
        tf = "geometry_msgs/TransformStamped[] transforms\n"
        ts.register(get_types_from_msg(tf, "tf2_msgs/msg/TFMessage"))
    return ts


def _time(ts: Any, t: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)


def _header(ts: Any, t: int, frame: str) -> Any:
    header = ts.types["std_msgs/msg/Header"]
    if "seq" in header.__dataclass_fields__:
        return header(seq=0, stamp=_time(ts, t), frame_id=frame)
    return header(stamp=_time(ts, t), frame_id=frame)


def _pose(ts: Any, x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    point = ts.types["geometry_msgs/msg/Point"](x=x, y=y, z=z)
    q = ts.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )
    return ts.types["geometry_msgs/msg/Pose"](position=point, orientation=q)


def odometry(ts: Any, t: int, x: float, y: float, yaw: float, *, frame: str = "odom") -> Any:
    cov = np.zeros(36)
    v = ts.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = ts.types["geometry_msgs/msg/Twist"](linear=v, angular=v)
    return ts.types["nav_msgs/msg/Odometry"](
        header=_header(ts, t, frame),
        child_frame_id="base_footprint",
        pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](
            pose=_pose(ts, x, y, yaw), covariance=cov
        ),
        twist=ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov),
    )


def pose_stamped(ts: Any, t: int, x: float, y: float, yaw: float, *, frame: str = "map") -> Any:
    return ts.types["geometry_msgs/msg/PoseStamped"](
        header=_header(ts, t, frame), pose=_pose(ts, x, y, yaw)
    )


def pose_cov(ts: Any, t: int, x: float, y: float, yaw: float, *, frame: str = "map") -> Any:
    pwc = ts.types["geometry_msgs/msg/PoseWithCovariance"](
        pose=_pose(ts, x, y, yaw), covariance=np.zeros(36)
    )
    return ts.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
        header=_header(ts, t, frame), pose=pwc
    )


def tf_message(
    ts: Any, t: int, edges: Sequence[tuple[str, str, float, float, float, float]]
) -> Any:
    """A TFMessage of (parent, child, x, y, z, yaw) transforms."""
    transforms = []
    for parent, child, x, y, z, yaw in edges:
        v = ts.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)
        q = ts.types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )
        transforms.append(
            ts.types["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, t, parent),
                child_frame_id=child,
                transform=ts.types["geometry_msgs/msg/Transform"](translation=v, rotation=q),
            )
        )
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def std(ts: Any, msgtype: str, value: Any) -> Any:
    return ts.types[msgtype](data=value)


def bumper(ts: Any, which: int, state: int) -> Any:
    return ts.types[BUMPER](bumper=which, state=state)


def write_bag(path: Path, fmt: str, messages: Iterable[tuple[str, str, int, Any]], ts: Any) -> Path:
    """Write (topic, msgtype, t, message) in format ``fmt``; returns the bag's path."""
    messages = list(messages)
    kinds = {}
    for topic, msgtype, _, _ in messages:
        kinds.setdefault(topic, msgtype)
    if fmt.startswith("ros1"):
        path = path.with_suffix(".bag")
        writer = Writer1(path)
        if fmt == "ros1-bz2":
            writer.set_compression(Writer1.CompressionFormat.BZ2)
        elif fmt == "ros1-lz4":
            writer.set_compression(Writer1.CompressionFormat.LZ4)
        with writer:
            conns = {
                topic: writer.add_connection(topic, msgtype, typestore=ts)
                for topic, msgtype in kinds.items()
            }
            for topic, msgtype, t, msg in messages:
                writer.write(conns[topic], t, ts.serialize_ros1(msg, msgtype))
        return path
    plugin = StoragePlugin.SQLITE3 if fmt == "ros2-sqlite3" else StoragePlugin.MCAP
    folder = path.with_suffix("") if fmt != "mcap" else path.parent / (path.name + "_tmp")
    with Writer2(folder, version=9, storage_plugin=plugin) as writer:
        conns = {
            topic: writer.add_connection(topic, msgtype, typestore=ts)
            for topic, msgtype in kinds.items()
        }
        for topic, msgtype, t, msg in messages:
            writer.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
    if fmt == "mcap":
        (mcap,) = folder.glob("*.mcap")
        bare = path.with_suffix(".mcap")
        shutil.move(mcap, bare)
        shutil.rmtree(folder)
        return bare
    return folder


class BagFactory:
    """The message builders and the bag writer, as the ``bags`` fixture hands them to a test."""

    FORMATS = FORMATS
    BUMPER = BUMPER
    BUMPER_MSG = BUMPER_MSG
    store = staticmethod(store)
    odometry = staticmethod(odometry)
    pose_stamped = staticmethod(pose_stamped)
    pose_cov = staticmethod(pose_cov)
    tf_message = staticmethod(tf_message)
    std = staticmethod(std)
    bumper = staticmethod(bumper)
    write_bag = staticmethod(write_bag)


@pytest.fixture(scope="session")
def bags() -> BagFactory:
    """The bag factories."""
    return BagFactory()


@pytest.fixture(params=FORMATS)
def fmt(request: pytest.FixtureRequest) -> str:
    """Each bag format in turn."""
    return str(request.param)
