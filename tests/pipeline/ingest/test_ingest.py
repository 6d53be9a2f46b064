"""Ingest round-trips: every writer format, every pose source, events."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.core.provenance import read_provenance
from metanav.pipeline.ingest.read import IngestOptions, ingest

if TYPE_CHECKING:
    from conftest import BagFactory  # the `bags` fixture's type (tests/pipeline/ingest/conftest.py)


ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
INT32 = "std_msgs/msg/Int32"
T0 = 1_700_000_000_000_000_000
STEP = 50_000_000


def _exploration(bags: BagFactory, fmt: str, n: int = 40) -> list[tuple[str, str, int, object]]:
    """Odometry and tf (map->odom at 1/10 of the rate, yaw pi/2) plus actions and bumps."""
    ts = bags.store(fmt)
    messages: list[tuple[str, str, int, object]] = []
    for i in range(n):
        t = T0 + i * STEP
        x, y, yaw = 0.1 * i, -0.05 * i, 0.03 * i
        messages.append(("/odom", ODOM, t, bags.odometry(ts, t, x, y, yaw)))
        edges = [("odom", "base_footprint", x, y, 0.0, yaw)]
        if i % 10 == 0:
            edges.append(("map", "odom", 1.0, 2.0, 0.0, math.pi / 2 + 0.001 * i))
        messages.append(("/tf", TF, t, bags.tf_message(ts, t, edges)))
        if i % 7 == 0:
            messages.append(("/decision/action", INT32, t, bags.std(ts, INT32, i % 8)))
            messages.append(
                ("/mobile_base/events/bumper", bags.BUMPER, t, bags.bumper(ts, 1, i % 2))
            )
            messages.append(("/decision/state", INT32, t, bags.std(ts, INT32, i)))
    return messages


def test_odometry_round_trips_in_every_format(bags: BagFactory, tmp_path: Path, fmt: str) -> None:
    bag = bags.write_bag(tmp_path / "explore", fmt, _exploration(bags, fmt), bags.store(fmt))
    summary = ingest([bag], tmp_path / "out", IngestOptions(pose_topic="/odom"))
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    i = np.arange(40)
    assert summary.pose_source == "/odom"
    assert summary.poses_written == 40
    np.testing.assert_array_equal(poses["t"], T0 + i * STEP)
    np.testing.assert_allclose(poses["x"], 0.1 * i, rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses["y"], -0.05 * i, rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses["yaw"], 0.03 * i, rtol=0, atol=1e-12)
    assert set(poses["frame"]) == {"odom"}
    assert set(poses["bag"]) == {str(bag)}


def test_tf_chain_is_detected_first_and_composed(
    bags: BagFactory, tmp_path: Path, fmt: str
) -> None:
    bag = bags.write_bag(tmp_path / "explore", fmt, _exploration(bags, fmt), bags.store(fmt))
    summary = ingest([bag], tmp_path / "out")
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    assert summary.pose_source == "tf:map->odom->base_footprint"
    assert summary.frames == ("map",)
    # last pose: odom->base (3.9, -1.95, yaw 1.17) under map->odom (1, 2, yaw pi/2 + 0.03)
    a = math.pi / 2 + 0.03
    x, y = 3.9, -1.95
    assert poses["x"].iloc[-1] == pytest.approx(1.0 + math.cos(a) * x - math.sin(a) * y, abs=1e-12)
    assert poses["y"].iloc[-1] == pytest.approx(2.0 + math.sin(a) * x + math.cos(a) * y, abs=1e-12)
    assert poses["yaw"].iloc[-1] == pytest.approx(1.17 + a, abs=1e-12)


def test_events_and_provenance(bags: BagFactory, tmp_path: Path, fmt: str) -> None:
    bag = bags.write_bag(tmp_path / "explore", fmt, _exploration(bags, fmt), bags.store(fmt))
    summary = ingest([bag], tmp_path / "out")
    events = pq.read_table(tmp_path / "out" / "events.parquet").to_pandas()
    assert summary.events_by_kind == {"action": 6, "bump": 6, "state": 6}
    actions = events[events["kind"] == "action"]
    np.testing.assert_array_equal(actions["value"], [0, 7, 6, 5, 4, 3])
    np.testing.assert_array_equal(actions["t"], T0 + np.arange(0, 40, 7) * STEP)
    bumps = events[events["kind"] == "bump"]
    np.testing.assert_array_equal(bumps["value"], [0, 1, 0, 1, 0, 1])
    provenance = read_provenance(tmp_path / "out" / "poses.parquet", "poses", 1)
    assert provenance.inputs[0].path == str(bag)
    assert len(provenance.inputs[0].sha256) == 64
    assert provenance.parameters["pose_topic"] is None
    assert provenance.summary["poses_written"] == 40


def test_pose_source_preference_and_every_pose_type(
    bags: BagFactory, tmp_path: Path, fmt: str
) -> None:
    ts = bags.store(fmt)
    messages: list[tuple[str, str, int, object]] = []
    for i in range(10):
        t = T0 + i * STEP
        messages.append(("/odom", ODOM, t, bags.odometry(ts, t, 1.0 * i, 0.0, 0.0)))
        messages.append(
            (
                "/location",
                "geometry_msgs/msg/PoseStamped",
                t,
                bags.pose_stamped(ts, t, 2.0 * i, 1.0, 0.5),
            )
        )
        messages.append(
            (
                "/amcl_pose",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                t,
                bags.pose_cov(ts, t, 3.0 * i, -1.0, -0.5),
            )
        )
    bag = bags.write_bag(tmp_path / "three", fmt, messages, ts)
    i = np.arange(10)
    for topic, scale, y, yaw in (
        ("", 3.0, -1.0, -0.5),
        ("/location", 2.0, 1.0, 0.5),
        ("/odom", 1.0, 0.0, 0.0),
    ):
        summary = ingest([bag], tmp_path / "out", IngestOptions(pose_topic=topic or None))
        assert summary.pose_source == (topic or "/amcl_pose")
        poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
        np.testing.assert_allclose(poses["x"], scale * i, atol=1e-12)
        np.testing.assert_allclose(poses["y"], y, atol=1e-12)
        np.testing.assert_allclose(poses["yaw"], yaw, atol=1e-12)
    assert (
        "also found: '/location' (geometry_msgs/msg/PoseStamped), '/odom'"
        in ingest([bag], tmp_path / "out").reason
    )


def test_trial_events_and_invalid_ones(bags: BagFactory, tmp_path: Path) -> None:
    ts = bags.store("ros2-mcap")
    messages: list[tuple[str, str, int, object]] = [
        ("/odom", ODOM, T0, bags.odometry(ts, T0, 0.0, 0.0, 0.0)),
        ("/decision/action", INT32, T0 + 1, bags.std(ts, INT32, 3)),
        ("/decision/action", INT32, T0 + 2, bags.std(ts, INT32, 9)),  # not one of the 8
        (
            "/decision/reward",
            "std_msgs/msg/Float64",
            T0 + 3,
            bags.std(ts, "std_msgs/msg/Float64", 1.0),
        ),
        (
            "/decision/expert",
            "std_msgs/msg/String",
            T0 + 4,
            bags.std(ts, "std_msgs/msg/String", "MB"),
        ),
        (
            "/decision/expert",
            "std_msgs/msg/String",
            T0 + 5,
            bags.std(ts, "std_msgs/msg/String", "??"),
        ),
        (
            "/decision/expert",
            "std_msgs/msg/String",
            T0 + 6,
            bags.std(ts, "std_msgs/msg/String", "DQN"),
        ),
        (
            "/decision/inference_ns",
            "std_msgs/msg/Int64",
            T0 + 7,
            bags.std(ts, "std_msgs/msg/Int64", 123_456),
        ),
    ]
    bag = bags.write_bag(tmp_path / "trial", "ros2-mcap", messages, ts)
    summary = ingest([bag], tmp_path / "out")
    assert summary.events_by_kind == {"action": 1, "expert": 2, "inference_ns": 1, "reward": 1}
    assert summary.dropped == {"action_invalid": 1, "expert_invalid": 1}
    events = pq.read_table(tmp_path / "out" / "events.parquet").to_pandas()
    assert list(zip(events["kind"], events["value"], strict=True)) == [
        ("action", 3.0),
        ("reward", 1.0),
        ("expert", 1.0),
        ("expert", 2.0),
        ("inference_ns", 123456.0),
    ]
    np.testing.assert_array_equal(events["t"], T0 + np.array([1, 3, 4, 6, 7]))
