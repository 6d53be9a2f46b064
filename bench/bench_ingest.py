"""Ingest throughput and peak memory against rosbags' AnyReader (issue 2, "Benchmarks").

On a stand-in exploration (``metanav synth explore``: /odom at 20 Hz, /tf with odom->base_footprint
at every tick and map->odom every other tick, actions, bumper events, state labels) of
>= 500 000 nav_msgs/Odometry messages, in ROS 1 and in ROS 2 mcap, it measures, in the same run,
medians of:

- the baseline: rosbags' AnyReader reading and deserialising every message of the bag;
- ingest (library call) with the detected pose source (the tf chain map->odom->base_footprint),
  and with ``pose_topic="/odom"``, each in a subprocess so that its peak RSS
  (``resource.getrusage``) is its own.

Throughput is the bag's message count over the wall time, for both. Targets: ingest >= 2x the
baseline's messages per second, peak RSS <= 300 MB. ``quick`` records 0.3 h (21 600 odometry
messages) and runs each once.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

ODOM = "nav_msgs/msg/Odometry"
INT32 = "std_msgs/msg/Int32"

_CHILD = """
import json, sys, time
from pathlib import Path

from bench._rss import peak_mb  # the child runs in the repository's root (cwd)
from metanav.pipeline.ingest.read import IngestOptions, ingest

imported_mb = peak_mb()
options = IngestOptions(pose_topic=sys.argv[3] or None)
started = time.perf_counter()
summary = ingest([Path(sys.argv[1])], Path(sys.argv[2]), options, progress=False)
seconds = time.perf_counter() - started
print(json.dumps({"seconds": seconds, "rss_mb": peak_mb(), "import_rss_mb": imported_mb,
                  "poses": summary.poses_written, "events": summary.events_written,
                  "source": summary.pose_source}))
"""


def write_recording(folder: Path, fmt: str, hours: float) -> Path:
    """A stand-in exploration of ``hours`` (20 Hz odometry) in ``fmt``."""
    from metanav.standin.explore import ExploreConfig, synth_explore

    name = {"ros1": "explore.bag", "mcap": "explore.mcap"}.get(fmt, "explore")
    config = ExploreConfig(hours=hours, seed=0, fmt=fmt)
    return synth_explore(folder / name, config, show_progress=False).bag


def _anyreader(path: Path) -> tuple[float, int]:
    started = time.perf_counter()
    count = 0
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return time.perf_counter() - started, count


def _ingest(path: Path, out: Path, pose_topic: str) -> dict[str, Any]:
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), str(out), pose_topic],
        check=True,
        capture_output=True,
        text=True,
        cwd=root,
    )
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def run(quick: bool = False) -> dict[str, Any]:
    hours = 0.3 if quick else 7.0  # 7 h at 20 Hz: 504 000 odometry messages
    repeats = 1 if quick else 3
    figures: dict[str, Any] = {"hours": hours, "repeats": repeats}
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as tmp:
        for fmt in ("ros1", "ros2-mcap"):
            folder = Path(tmp) / fmt
            folder.mkdir()
            bag = write_recording(folder, fmt, hours)
            base = [_anyreader(bag) for _ in range(repeats)]
            messages = base[0][1]
            base_s = statistics.median(b[0] for b in base)
            entry: dict[str, Any] = {
                "messages": messages,
                "anyreader_msgs_per_s": round(messages / base_s),
                "anyreader_s": round(base_s, 3),
            }
            for label, topic in (("detected", ""), ("odom", "/odom")):
                runs = [_ingest(bag, folder / f"out_{label}_{k}", topic) for k in range(repeats)]
                ingest_s = statistics.median(r["seconds"] for r in runs)
                entry[label] = {
                    "pose_source": runs[0]["source"],
                    "ingest_msgs_per_s": round(messages / ingest_s),
                    "ingest_s": round(ingest_s, 3),
                    "ratio": round(base_s / ingest_s, 2),
                    "peak_rss_mb": round(max(r["rss_mb"] for r in runs), 1),
                    "rss_after_imports_mb": round(max(r["import_rss_mb"] for r in runs), 1),
                    "poses_written": runs[0]["poses"],
                    "events_written": runs[0]["events"],
                }
            entry["target"] = "ratio >= 2, peak RSS <= 300 MB"
            entry["met"] = {
                label: entry[label]["ratio"] >= 2 and entry[label]["peak_rss_mb"] <= 300
                for label in ("detected", "odom")
            }
            for label, met in entry["met"].items():
                print(f"   {fmt} {label}: ratio {entry[label]['ratio']}, peak RSS "
                      f"{entry[label]['peak_rss_mb']} MB -> target "
                      f"{'met' if met else 'NOT met'}", flush=True)  # fmt: skip
            figures[fmt] = entry
            print(f"   {fmt}: {entry}", flush=True)
            shutil.rmtree(folder)
    return figures


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
