"""Turn the stand-in robot's timeline into the ROS messages a TurtleBot 2 records, and write bags.

What is recorded (the topics ingest and the next stages rely on; :data:`TOPICS`):

- ``/odom`` nav_msgs/Odometry at the control rate, frame ``odom``, child ``base_footprint``: wheel
  odometry with drift (a distance scale error, a turn scale error, a gyro bias and per-tick
  noise, integrated from the true motion; :class:`OdometryModel`);
- ``/tf`` tf2_msgs/TFMessage: ``odom -> base_footprint`` at every tick (the base's broadcast, the
  same pose as ``/odom``), and ``map -> odom`` every :attr:`OdometryModel.slam_every` ticks, as a
  SLAM node publishes it: the correction that makes ``map -> odom`` composed with
  ``odom -> base_footprint`` the SLAM estimate of the pose, which is the true pose to within
  :attr:`OdometryModel.slam_bound_xy` per axis (and :attr:`OdometryModel.slam_bound_yaw`);
- ``/decision/action`` std_msgs/Int32, the chosen action, at each action's start;
- ``/mobile_base/events/bumper`` kobuki_msgs/BumperEvent, PRESSED at the bump and RELEASED once
  backed off, the bumper (LEFT/CENTER/RIGHT) on the wall's side;
- ``/decision/state`` std_msgs/Int32, the robot's own state label, at each action's end.

Header stamps equal the log times. kobuki_msgs/BumperEvent is registered in the typestore the
bag is written with, so its definition goes into the bag as a real recorder puts it there (ROS 1
connection header, ROS 2 ``message_definitions`` table or mcap schema).

The three high-rate streams (about 2.5 messages per tick) are serialised in blocks with numpy
(:class:`metanav.standin.rosmsgs.FixedLayout`), and written in log-time order with rosbags' writers
(:func:`write_bag`): ROS 1, ROS 2 with sqlite3 or mcap storage, or a bare mcap file. A caller
with topics of its own (the trials' decision layer, :mod:`metanav.standin.trials`) passes them as an
:class:`Extra`, merged in by log time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from rosbags import rosbag1, rosbag2

from metanav.core import topics
from metanav.core.atomic import staged_output
from metanav.core.errors import OutputError
from metanav.standin.options import FORMATS, check_format  # re-exported: they were defined here
from metanav.standin.robot import Timeline, wrap_angles
from metanav.standin.rosmsgs import (
    BUMPER_MSG,
    BUMPER_TYPE,
    TOPICS,
    FixedLayout,
    fixed_layouts,
    make_typestore,
)

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "BUMPER_MSG",
    "BUMPER_TYPE",
    "CALLERIDS",
    "FORMATS",
    "ROSBAG2_VERSION",
    "STREAMS",
    "TOPICS",
    "Extra",
    "FixedLayout",
    "Messages",
    "Odometry",
    "OdometryModel",
    "Stream",
    "check_format",
    "make_typestore",
    "messages",
    "odometry",
    "ros_version",
    "write_bag",
]

#: The nodes that publish each stream on a TurtleBot 2 (ROS 1 connection headers name them).
CALLERIDS: Mapping[str, str] = {
    "map_odom": "/slam_gmapping",
    "base": "/mobile_base_nodelet_manager",
    "decision": "/decision_layer",
}

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class OdometryModel:
    """How the base's odometry drifts from the truth, and how close the SLAM correction is."""

    distance_scale: float = 0.02
    """Relative error of the odometric distance (wheel radius miscalibration)."""
    turn_scale: float = -0.015
    """Relative error of the odometric rotation."""
    gyro_bias: float = 2e-4
    """Heading drift of the odometry (rad/s), at rest too."""
    distance_noise: float = 0.01
    """Per-tick noise of the distance (relative standard deviation)."""
    turn_noise: float = 0.01
    """Per-tick noise of the rotation (relative standard deviation)."""
    slam_sigma_xy: float = 0.002
    """Standard deviation of the SLAM estimate of x and y (m)."""
    slam_bound_xy: float = 0.005
    """The SLAM estimate's error is clipped to this per axis (m): below 1 cm in norm."""
    slam_sigma_yaw: float = 0.002
    """Standard deviation of the SLAM estimate of the heading (rad)."""
    slam_bound_yaw: float = 0.005
    """Clip of the heading error (rad)."""
    slam_every: int = 2
    """map -> odom is published every this many odometry ticks (gmapping publishes at a rate)."""

    def describe(self) -> dict[str, Any]:
        return asdict(self)


class Odometry(NamedTuple):
    """Per tick: the odometry pose (odom frame), its body-frame speeds, and the SLAM estimate."""

    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    v: FloatArray
    w: FloatArray
    est_x: FloatArray
    est_y: FloatArray
    est_yaw: FloatArray


def odometry(timeline: Timeline, model: OdometryModel, rng: np.random.Generator) -> Odometry:
    """Integrate drifting odometry from the true motion; draw the SLAM estimate of each pose.

    The odom frame starts at the robot's first pose (odometry reads zero when the base starts).
    Each tick's true motion is split into a signed forward distance and a rotation, corrupted,
    and integrated at the mid-heading: vectorised with cumulative sums. Ticks the robot was
    carried to (:meth:`metanav.standin.robot.Robot.place`) add no odometric motion.
    """
    dt = 1.0 / timeline.rate
    dx, dy = np.diff(timeline.x), np.diff(timeline.y)
    turn = wrap_angles(np.diff(timeline.yaw))
    mid = timeline.yaw[:-1] + turn / 2
    forward = dx * np.cos(mid) + dy * np.sin(mid)  # the base is non-holonomic: no lateral motion
    n = forward.size
    noise = rng.standard_normal((5, n))
    d_odo = forward * (1.0 + model.distance_scale + model.distance_noise * noise[0])
    t_odo = turn * (1.0 + model.turn_scale + model.turn_noise * noise[1]) + model.gyro_bias * dt
    # Carried by hand (Robot.place): the wheels do not turn, the odometry stays put.
    lifted = timeline.carried[timeline.carried > 0] - 1
    d_odo[lifted], t_odo[lifted] = 0.0, 0.0
    yaw = np.concatenate([[0.0], np.cumsum(t_odo)])
    heading = yaw[:-1] + t_odo / 2
    x = np.concatenate([[0.0], np.cumsum(d_odo * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(d_odo * np.sin(heading))])
    v = np.concatenate([[0.0], d_odo / dt])
    w = np.concatenate([[0.0], t_odo / dt])
    bxy, byaw = model.slam_bound_xy, model.slam_bound_yaw
    ex = np.clip(model.slam_sigma_xy * noise[2], -bxy, bxy)
    ey = np.clip(model.slam_sigma_xy * noise[3], -bxy, bxy)
    eyaw = np.clip(model.slam_sigma_yaw * noise[4], -byaw, byaw)
    pad = rng.standard_normal(3) * (model.slam_sigma_xy, model.slam_sigma_xy, model.slam_sigma_yaw)
    est_x = timeline.x + np.concatenate([[np.clip(pad[0], -bxy, bxy)], ex])
    est_y = timeline.y + np.concatenate([[np.clip(pad[1], -bxy, bxy)], ey])
    est_yaw = wrap_angles(timeline.yaw + np.concatenate([[np.clip(pad[2], -byaw, byaw)], eyaw]))
    return Odometry(x, y, wrap_angles(yaw), v, w, est_x, est_y, est_yaw)


class Stream(NamedTuple):
    """One publisher's messages: topic, publishing node (ROS 1 callerid), rank within a tick."""

    key: str
    topic: str
    callerid: str
    rank: int  # order among messages of the same tick: tf before odometry before events


#: Every stream of a recording, in their order at a shared tick.
STREAMS: tuple[Stream, ...] = (
    Stream("map_odom", topics.TF, CALLERIDS["map_odom"], 0),
    Stream("base", topics.TF, CALLERIDS["base"], 1),
    Stream("odom", topics.ODOM, CALLERIDS["base"], 2),
    Stream("bumper", topics.BUMPER, CALLERIDS["base"], 3),
    Stream("state", topics.STATE, CALLERIDS["decision"], 4),
    Stream("action", topics.ACTION, CALLERIDS["decision"], 5),
)


class Messages:
    """The messages of a timeline in log-time order, serialised for one ROS version.

    Iterating yields ``(stream index, log time ns, serialised bytes)`` blocks by blocks, so memory
    stays bounded whatever the recording's length.
    """

    def __init__(
        self,
        timeline: Timeline,
        odo: Odometry,
        store: Typestore,
        ros_version: int,
        *,
        model: OdometryModel,
        block: int = 20_000,
    ) -> None:
        self.timeline, self.odo, self.store = timeline, odo, store
        self.ros_version, self.model, self.block = ros_version, model, block
        self.layouts = fixed_layouts(store, ros_version)
        n = timeline.n_ticks
        every = max(1, model.slam_every)
        self.map_ticks: IntArray = np.arange(0, n, every, dtype=np.int64)
        # Events: (tick, payload) per stream, few enough to serialise one by one.
        int32 = store.types["std_msgs/msg/Int32"]
        bumper_t = store.types[BUMPER_TYPE]
        ser = self.serialize
        out = timeline.outcomes
        self.events: dict[str, tuple[IntArray, list[bytes]]] = {
            "action": (
                np.array([o.tick_start for o in out], dtype=np.int64),
                [ser(int32(data=o.action), "std_msgs/msg/Int32") for o in out],
            ),
            "state": (
                np.array([o.tick_end for o in out], dtype=np.int64),
                [ser(int32(data=o.next_state), "std_msgs/msg/Int32") for o in out],
            ),
            "bumper": (
                timeline.bumps[:, 0].copy(),
                [
                    ser(bumper_t(bumper=int(b), state=int(s)), BUMPER_TYPE)
                    for _, b, s in timeline.bumps
                ],
            ),
        }

    def serialize(self, message: Any, typename: str) -> bytes:
        """One message serialised for this recording's ROS version (ROS 1 or little-endian CDR)."""
        if self.ros_version == 1:
            return bytes(self.store.serialize_ros1(message, typename))
        return bytes(self.store.serialize_cdr(message, typename, little_endian=True))

    @property
    def count(self) -> dict[str, int]:
        """Messages per stream."""
        counts = {"map_odom": int(self.map_ticks.size), "base": self.timeline.n_ticks}
        counts["odom"] = self.timeline.n_ticks
        counts.update({key: int(ticks.size) for key, (ticks, _) in self.events.items()})
        return counts

    @property
    def total(self) -> int:
        return sum(self.count.values())

    def _fixed(self, key: str, ticks: IntArray, times: IntArray) -> list[bytes]:
        odo = self.odo
        if key == "map_odom":
            # map->odom = estimate o odom^-1: composed with odom->base it gives the estimate.
            yaw = wrap_angles(odo.est_yaw[ticks] - odo.yaw[ticks])
            c, s = np.cos(yaw), np.sin(yaw)
            ox, oy = odo.x[ticks], odo.y[ticks]
            x = odo.est_x[ticks] - (c * ox - s * oy)
            y = odo.est_y[ticks] - (s * ox + c * oy)
        else:
            x, y, yaw = odo.x[ticks], odo.y[ticks], odo.yaw[ticks]
        columns: dict[str, NDArray[Any]] = {
            "sec": times // 1_000_000_000,
            "nanosec": times % 1_000_000_000,
            "x": x,
            "y": y,
            "qz": np.sin(yaw / 2),
            "qw": np.cos(yaw / 2),
        }
        if self.ros_version == 1:
            seq = ticks // max(1, self.model.slam_every) if key == "map_odom" else ticks
            columns["seq"] = seq.astype(np.uint32)
        if key == "odom":
            columns["v"], columns["w"] = odo.v[ticks], odo.w[ticks]
        return self.layouts[key].pack(columns)

    def __iter__(self) -> Iterator[tuple[IntArray, IntArray, list[bytes]]]:
        """Blocks of (stream index, log time, payload), in log-time order."""
        tl = self.timeline
        keys = [s.key for s in STREAMS]
        for k0 in range(0, tl.n_ticks, self.block):
            k1 = min(k0 + self.block, tl.n_ticks)
            ticks_all = np.arange(k0, k1, dtype=np.int64)
            block_times = tl.times(k0, k1)
            parts: list[tuple[int, IntArray, list[bytes]]] = []
            for index, key in enumerate(keys):
                if key in self.events:
                    ev_ticks, payloads = self.events[key]
                    lo, hi = np.searchsorted(ev_ticks, [k0, k1])
                    parts.append((index, ev_ticks[lo:hi], payloads[lo:hi]))
                    continue
                if key == "map_odom":
                    lo, hi = np.searchsorted(self.map_ticks, [k0, k1])
                    ticks = self.map_ticks[lo:hi]
                else:
                    ticks = ticks_all
                parts.append((index, ticks, self._fixed(key, ticks, block_times[ticks - k0])))
            order_key = np.concatenate([t * len(keys) + STREAMS[i].rank for i, t, _ in parts])
            order = np.argsort(order_key, kind="stable")
            stream = np.concatenate([np.full(t.size, i, dtype=np.int64) for i, t, _ in parts])
            ticks_cat = np.concatenate([t for _, t, _ in parts])
            payload = [p for _, _, ps in parts for p in ps]
            times = block_times[ticks_cat[order] - k0]
            yield stream[order], times, [payload[i] for i in order.tolist()]


def messages(
    timeline: Timeline,
    model: OdometryModel,
    rng: np.random.Generator,
    ros_version: int,
) -> Messages:
    """The recording of ``timeline`` for ROS 1 or 2; its odometry is drawn from ``rng``."""
    return Messages(
        timeline,
        odometry(timeline, model, rng),
        make_typestore(ros_version),
        ros_version,
        model=model,
    )


# -- bags ---------------------------------------------------------------------------------------

#: The rosbag2 metadata version written: rosbags writes versions 8 and 9, and both store the
#: message definitions (sqlite3 schema 4's message_definitions table; mcap schema records).
ROSBAG2_VERSION: Literal[9] = 9


def ros_version(fmt: str) -> int:
    """1 for ROS 1 bags, 2 for the others."""
    return 1 if fmt == "ros1" else 2


class Extra(NamedTuple):
    """Messages on topics beyond :data:`TOPICS`, written into the same bag by log time.

    One publisher (``callerid``) for all of them; at a log time shared with the recording's own
    messages, they come after those.
    """

    topics: Mapping[str, str]
    """Topic -> message type; their connections are added in this order, after the recording's."""
    callerid: str
    """The node publishing them (ROS 1 connection headers name it)."""
    stream: IntArray
    """Per message, the index of its topic in ``topics``."""
    time: IntArray
    """Per message, its log time (ns), non-decreasing."""
    payload: list[bytes]
    """Per message, its serialised bytes (:meth:`Messages.serialize`)."""


def write_bag(
    msgs: Messages,
    path: Path,
    fmt: str,
    compression: str = "none",
    on_progress: Callable[[int], None] | None = None,
    *,
    extra: Extra | None = None,
) -> None:
    """Write ``msgs`` (and ``extra``'s messages) as a bag of format ``fmt`` at ``path``, which
    must not exist.

    ``ros1`` writes the file ``path``; ``ros2-sqlite3`` and ``ros2-mcap`` the folder ``path``
    (metadata.yaml and ``<name>.db3`` or ``<name>.mcap``); ``mcap`` the bare file ``path``
    (a ros2 mcap bag written beside it, its single .mcap file moved out).
    """
    check_format(fmt, compression)
    try:
        if fmt == "ros1":
            _write_ros1(msgs, path, compression, on_progress, extra=extra)
        elif fmt == "mcap":
            # rosbags writes a ros2 folder: written beside, its one .mcap file becomes the bag
            with staged_output(path) as staged:
                scratch = staged.parent / ".ros2"  # apart from `staged`, whatever its name
                scratch.mkdir()
                folder = scratch / path.stem
                _write_ros2(msgs, folder, "mcap", compression, on_progress, extra=extra)
                (folder / f"{path.stem}.mcap").replace(staged)
        else:
            storage = fmt.removeprefix("ros2-")
            _write_ros2(msgs, path, storage, compression, on_progress, extra=extra)
    except (rosbag1.WriterError, rosbag2.WriterError, OSError) as err:
        msg = f"cannot write the bag {str(path)!r}: {err}"
        raise OutputError(msg) from err


def _blocks(
    msgs: Messages, extra: Extra | None
) -> Iterator[tuple[list[int], list[int], list[bytes]]]:
    """The recording's blocks, with ``extra``'s messages (stream indices after STREAMS') merged
    into the first block that reaches their log time; what is left after the last comes last."""
    if extra is None:
        for streams, stamps, payloads in msgs:
            yield streams.tolist(), stamps.tolist(), payloads
        return
    e_stream = extra.stream + len(STREAMS)
    done = 0
    for streams, stamps, payloads in msgs:
        last = int(stamps[-1]) if len(stamps) else -1
        upto = int(np.searchsorted(extra.time, last, side="right"))
        s = np.concatenate([streams, e_stream[done:upto]])
        t = np.concatenate([stamps, extra.time[done:upto]])
        p = payloads + extra.payload[done:upto]
        order = np.argsort(t, kind="stable")  # stable: the recording's own messages first
        yield s[order].tolist(), t[order].tolist(), [p[i] for i in order.tolist()]
        done = upto
    if done < len(extra.time):
        yield e_stream[done:].tolist(), extra.time[done:].tolist(), extra.payload[done:]


def _pump(
    msgs: Messages,
    extra: Extra | None,
    conns: list[Any],
    write: Callable[[Any, int, bytes], None],
    on_progress: Callable[[int], None] | None,
) -> None:
    for streams, stamps, payloads in _blocks(msgs, extra):
        for stream, stamp, payload in zip(streams, stamps, payloads, strict=True):
            write(conns[stream], stamp, payload)
        if on_progress is not None:
            on_progress(len(payloads))


def _write_ros1(
    msgs: Messages,
    path: Path,
    compression: str,
    on_progress: Callable[[int], None] | None,
    *,
    extra: Extra | None,
) -> None:
    writer = rosbag1.Writer(path)
    if compression != "none":
        writer.set_compression(rosbag1.Writer.CompressionFormat[compression.upper()])
    with writer:
        # One connection per publisher, as rosbag record makes them (both /tf broadcasters).
        conns = [
            writer.add_connection(
                s.topic, TOPICS[s.topic], typestore=msgs.store, callerid=s.callerid
            )
            for s in STREAMS
        ]
        if extra is not None:
            conns += [
                writer.add_connection(t, m, typestore=msgs.store, callerid=extra.callerid)
                for t, m in extra.topics.items()
            ]
        _pump(msgs, extra, conns, writer.write, on_progress)


def _write_ros2(
    msgs: Messages,
    path: Path,
    storage: str,
    compression: str,
    on_progress: Callable[[int], None] | None,
    *,
    extra: Extra | None,
) -> None:
    plugin = rosbag2.StoragePlugin.MCAP if storage == "mcap" else rosbag2.StoragePlugin.SQLITE3
    writer = rosbag2.Writer(path, version=ROSBAG2_VERSION, storage_plugin=plugin)
    if compression == "zstd":
        writer.set_compression(rosbag2.CompressionMode.STORAGE, rosbag2.CompressionFormat.ZSTD)
    extra_topics = extra.topics if extra is not None else {}
    with writer:
        by_topic = {
            topic: writer.add_connection(topic, msgtype, typestore=msgs.store)
            for topic, msgtype in {**TOPICS, **extra_topics}.items()
        }
        conns = [by_topic[s.topic] for s in STREAMS] + [by_topic[t] for t in extra_topics]
        _pump(msgs, extra, conns, writer.write, on_progress)
