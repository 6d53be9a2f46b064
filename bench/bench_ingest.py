"""Ingest throughput and peak memory against rosbags' AnyReader (issue 2, "Benchmarks").

On a recording of >= 500 000 nav_msgs/Odometry messages (plus action commands and bumper
events), in ROS 1 and in ROS 2 mcap, it measures, in the same run, medians of:

- the baseline: rosbags' AnyReader reading and deserialising every message of the bag;
- ``metanav ingest``'s library call on the same bag, in a subprocess so that its peak RSS
  (``resource.getrusage``) is its own.

Target: ingest >= 2x the baseline's messages per second, peak RSS <= 300 MB. The bag is written
here with rosbags' writers (the messages of a robot driving at 50 Hz); ``quick`` uses 20 000.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

ODOM = "nav_msgs/msg/Odometry"
INT32 = "std_msgs/msg/Int32"

_CHILD = """
import json, resource, sys, time
from pathlib import Path
from pipeline.ingest import IngestOptions, ingest
started = time.perf_counter()
summary = ingest([Path(sys.argv[1])], Path(sys.argv[2]), IngestOptions(), progress=False)
seconds = time.perf_counter() - started
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"seconds": seconds, "rss_mb": rss_mb, "poses": summary.poses_written,
                  "events": summary.events_written, "source": summary.pose_source}))
"""


def _odometry(ts: Any, t: int, x: float, y: float, yaw: float) -> Any:
    types = ts.types
    header = types["std_msgs/msg/Header"]
    stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    head = (
        header(seq=0, stamp=stamp, frame_id="odom")
        if "seq" in header.__dataclass_fields__
        else header(stamp=stamp, frame_id="odom")
    )
    q = types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q
    )
    v = types["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.0)
    cov = np.zeros(36)
    return types[ODOM](
        header=head,
        child_frame_id="base_footprint",
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=v, angular=v), covariance=cov
        ),
    )


def write_recording(path: Path, fmt: str, n: int) -> Path:
    """``n`` Odometry messages at 50 Hz and an action every 2 s, as ROS 1 or ROS 2 mcap."""
    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    rng = np.random.default_rng(0)
    steps = rng.normal(0.0, 0.004, size=(n, 3)).cumsum(axis=0)
    t0 = 1_700_000_000_000_000_000
    if ros1:
        writer: Any = Writer1(path)
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        odom = writer.add_connection("/odom", ODOM, typestore=ts)
        action = writer.add_connection("/decision/action", INT32, typestore=ts)
        for i in range(n):
            t = t0 + i * 20_000_000
            x, y, yaw = steps[i]
            writer.write(odom, t, serialize(_odometry(ts, t, x, y, yaw), ODOM))
            if i % 100 == 0:
                writer.write(action, t, serialize(ts.types[INT32](data=i % 8), INT32))
    return path


def _anyreader(path: Path) -> tuple[float, int]:
    started = time.perf_counter()
    count = 0
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return time.perf_counter() - started, count


def _ingest(path: Path, out: Path) -> dict[str, Any]:
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), str(out)],
        check=True,
        capture_output=True,
        text=True,
        cwd=root,
    )
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def run(quick: bool = False) -> dict[str, Any]:
    n = 20_000 if quick else 500_000
    repeats = 1 if quick else 3
    figures: dict[str, Any] = {"odometry_messages": n, "repeats": repeats}
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as tmp:
        for fmt in ("ros1", "ros2-mcap"):
            bag = write_recording(
                Path(tmp) / ("explore.bag" if fmt == "ros1" else "explore"), fmt, n
            )
            base = [_anyreader(bag) for _ in range(repeats)]
            messages = base[0][1]
            runs = [_ingest(bag, Path(tmp) / f"out_{fmt}_{k}") for k in range(repeats)]
            base_s = statistics.median(b[0] for b in base)
            ingest_s = statistics.median(r["seconds"] for r in runs)
            figures[fmt] = {
                "messages": messages,
                "anyreader_msgs_per_s": round(messages / base_s),
                "ingest_msgs_per_s": round(messages / ingest_s),
                "ratio": round(base_s / ingest_s, 2),
                "anyreader_s": round(base_s, 3),
                "ingest_s": round(ingest_s, 3),
                "ingest_peak_rss_mb": round(max(r["rss_mb"] for r in runs), 1),
                "poses_written": runs[0]["poses"],
                "events_written": runs[0]["events"],
                "pose_source": runs[0]["source"],
                "target": "ratio >= 2, peak RSS <= 300 MB",
            }
            print(f"   {fmt}: {figures[fmt]}", flush=True)
    return figures


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
