"""The real recordings of ../shared/data/real/ (bags no one here wrote), and the stand-in's."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.pipeline.errors import NoPoseSourceError
from metanav.pipeline.ingest.read import IngestOptions, ingest
from metanav.pipeline.ingest.tf import TfBatch, TfChain

if TYPE_CHECKING:
    from conftest import BagFactory  # the `bags` fixture's type (tests/pipeline/ingest/conftest.py)


pytestmark = pytest.mark.shared


def test_husky_odometry_bz2(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "real" / "husky_odom_bz2.bag"
    summary = ingest([bag], tmp_path)
    assert summary.pose_source == "/husky_velocity_controller/odom"
    assert summary.pose_type == "nav_msgs/msg/Odometry"
    assert summary.poses_written == 3952
    assert summary.frames == ("odom",)
    assert summary.time_basis == "header"
    poses = pq.read_table(tmp_path / "poses.parquet").to_pandas()
    # the first message, read with rosbags' full deserialiser: x 8.2516, yaw from z -0.13599
    assert poses["t"].iloc[0] == 1432235498027976030
    assert poses["x"].iloc[0] == pytest.approx(8.251562792367952, abs=1e-12)
    assert poses["y"].iloc[0] == pytest.approx(-0.30489320435155026, abs=1e-12)
    z, w = -0.1359940102210928, 0.9907096593775521
    assert poses["yaw"].iloc[0] == pytest.approx(math.atan2(2 * w * z, w * w - z * z), abs=1e-12)


def test_turtlebot3_posestamped_with_empty_frame(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "real" / "turtlebot3_nav_posestamped.bag"
    summary = ingest([bag], tmp_path)
    assert summary.pose_source == "/location"
    assert summary.frames == ("unknown",)
    # its header stamps have whole seconds only: poses are timed by log time
    assert summary.time_basis == "log"
    assert summary.poses_written == 5273
    assert any("empty header.frame_id" in w for w in summary.warnings)
    poses = pq.read_table(tmp_path / "poses.parquet").to_pandas()
    assert poses["t"].iloc[0] == 1625525130357239385
    assert poses["x"].iloc[0] == pytest.approx(-0.17493332211418194, abs=1e-12)


@pytest.mark.parametrize(
    ("name", "at_least"), [("husky_odom_bz2.bag", 400), ("turtlebot3_nav_posestamped.bag", 8)]
)
def test_real_robots_that_drive_on_are_cut_at_state_changes(
    shared_data: Path, tmp_path: Path, name: str, at_least: int
) -> None:
    # neither robot pauses between actions nor records one: each state change ends an action
    from metanav.cli import main

    assert main(["transitions", str(shared_data / "real" / name), "-o", str(tmp_path)]) == 0
    steps = pq.read_table(tmp_path / "steps.parquet").to_pandas()
    print(f"\n{name}: {len(steps)} actions inferred between state changes")
    assert len(steps) >= at_least and (steps["action_source"] == "inferred").all()
    assert (steps["next_state"] != steps["state"]).all()
    # one after the other: each action starts where the last one ended, in the state it reached
    assert (steps["t_start"].to_numpy()[1:] == steps["t_end"].to_numpy()[:-1]).all()
    assert (steps["state"].to_numpy()[1:] == steps["next_state"].to_numpy()[:-1]).all()


def test_turtlesim_legacy_tf_has_no_map_chain(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "real" / "turtlesim_tf_lz4.bag"
    with pytest.raises(
        NoPoseSourceError,
        match=r"no pose source.*tf edges: turtle1->carrot, world->turtle1, world->turtle2; "
        r".*'/tf' \(tf/msg/tfMessage, 2688\).*; name one with pose_topic=TOPIC \(a topic",
    ):
        ingest([bag], tmp_path)
    assert not (tmp_path / "poses.parquet").exists()
    # an explicit chain: the legacy tf/tfMessage type on /tf, lz4 chunks
    summary = ingest([bag], tmp_path, IngestOptions(pose_topic="tf:world->turtle1"))
    assert summary.pose_source == "tf:world->turtle1"
    assert summary.poses_written == 1344
    assert summary.frames == ("world",)


@pytest.mark.parametrize("name", ["rosbag2_mcap_custom_types", "rosbag2_sqlite3_custom_types"])
def test_rosbag2_custom_types_have_no_pose_source(
    shared_data: Path, tmp_path: Path, name: str
) -> None:
    with pytest.raises(
        NoPoseSourceError,
        match=r"no pose source.*'/array_topic' \(test_msgs/msg/Arrays, 4\), "
        r"'/test_topic' \(test_msgs/msg/BasicTypes, 3\)",
    ):
        ingest([shared_data / "real" / name], tmp_path)


def test_tf_chain_hand_computed() -> None:
    # map->odom: (1, 2), yaw 90 deg; odom->base: (3, 0), yaw 30 deg; base in map: (1, 5), 120 deg
    chain = TfChain(("map", "odom", "base_link"), {})
    q = lambda yaw: [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]  # noqa: E731
    tf = TfBatch(
        np.array([10, 20, 30], np.int64),
        np.array([10, 20, 30], np.int64),
        ["odom", "map", "odom"],
        ["base_link", "odom", "base_link"],
        np.array([[3.0, 0, 0], [1.0, 2.0, 0], [3.0, 0, 0]]),
        np.array([q(math.radians(30)), q(math.radians(90)), q(math.radians(30))]),
        np.array([0, 1, 2], np.int64),
        0,
    )
    poses, incomplete = chain.compose(tf)
    assert incomplete == 1  # the first odom->base came before any map->odom
    np.testing.assert_array_equal(poses.stamp, [30])
    assert poses.x[0] == pytest.approx(1.0, abs=1e-12)
    assert poses.y[0] == pytest.approx(5.0, abs=1e-12)
    assert poses.yaw[0] == pytest.approx(math.radians(120), abs=1e-12)
    assert poses.names == ["map"]


def test_static_transforms_are_timeless(bags: BagFactory, tmp_path: Path) -> None:
    # base_footprint->base_link static, sent once at the end: it still applies to every pose
    ts = bags.store("ros1")
    t0 = 1_000_000_000
    messages = [
        (
            "/tf",
            "tf2_msgs/msg/TFMessage",
            t0 + i,
            bags.tf_message(
                ts,
                t0 + i,
                [
                    ("odom", "base_footprint", float(i), 0.0, 0.0, 0.0),
                    *([("map", "odom", 0.0, 1.0, 0.0, 0.0)] if i == 0 else []),
                ],
            ),
        )
        for i in range(5)
    ]
    messages.append(
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            t0 + 9,
            bags.tf_message(ts, t0 + 9, [("base_footprint", "base_link", 0.5, 0.0, 0.0, 0.0)]),
        )
    )
    bag = bags.write_bag(tmp_path / "s", "ros1", messages, ts)
    summary = ingest([bag], tmp_path / "out", IngestOptions(pose_topic="tf:map->base_link"))
    assert summary.pose_source == "tf:map->odom->base_footprint->base_link"
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_allclose(poses["x"], [0.5, 1.5, 2.5, 3.5, 4.5], atol=1e-12)
    np.testing.assert_allclose(poses["y"], 1.0, atol=1e-12)


def test_overlapping_bags_merge_by_time(bags: BagFactory, tmp_path: Path) -> None:
    # map->odom in one bag, odom->base in another, recorded at the same time
    ts = bags.store("ros1")
    t0 = 1_000_000_000
    base = [
        (
            "/tf",
            "tf2_msgs/msg/TFMessage",
            t0 + 10 * i + 5,
            bags.tf_message(
                ts, t0 + 10 * i + 5, [("odom", "base_footprint", float(i), 0.0, 0.0, 0.0)]
            ),
        )
        for i in range(6)
    ]
    slam = [
        (
            "/tf",
            "tf2_msgs/msg/TFMessage",
            t0 + 10 * i,
            bags.tf_message(ts, t0 + 10 * i, [("map", "odom", 0.0, 10.0 * i, 0.0, 0.0)]),
        )
        for i in range(6)
    ]
    a = bags.write_bag(tmp_path / "base", "ros1", base, ts)
    b = bags.write_bag(tmp_path / "slam", "ros1", slam, ts)
    summary = ingest([a, b], tmp_path / "out")
    assert summary.pose_source == "tf:map->odom->base_footprint"
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_allclose(poses["x"], np.arange(6.0), atol=1e-12)
    np.testing.assert_allclose(poses["y"], 10.0 * np.arange(6.0), atol=1e-12)


@pytest.mark.parametrize(
    ("fmt", "pose_topic"),
    [("ros1", None), ("ros1", "/odom"), ("ros2-sqlite3", None)],
)
def test_bags_of_separate_sessions_on_the_same_clock_are_read_apart(
    tmp_path: Path, fmt: str, pose_topic: str | None
) -> None:
    # two stand-in recordings: both start at the same instant, so their clocks overlap entirely
    from metanav.standin.explore import ExploreConfig, synth_explore

    suffix = ".bag" if fmt == "ros1" else ""
    bags = [
        synth_explore(
            tmp_path / f"s{seed}{suffix}",
            ExploreConfig(hours=0.02, seed=seed, fmt=fmt),
            show_progress=False,
        ).bag
        for seed in (1, 2)
    ]
    options = IngestOptions(pose_topic=pose_topic)
    alone = []
    for bag in bags:
        ingest([bag], tmp_path / bag.stem, options, progress=False)
        alone.append(pq.read_table(tmp_path / bag.stem / "poses.parquet").to_pandas())
    summary = ingest(bags, tmp_path / "both", options, progress=False)
    both = pq.read_table(tmp_path / "both" / "poses.parquet").to_pandas()
    assert summary.dropped == {}
    assert [b.poses for b in summary.bags] == [len(a) for a in alone]
    assert any("read as separate sessions" in w for w in summary.warnings)
    for name, poses in zip((str(b) for b in bags), alone, strict=True):
        mine = both[both["bag"] == name].reset_index(drop=True)
        np.testing.assert_array_equal(mine["t"], poses["t"])
        np.testing.assert_allclose(mine[["x", "y"]], poses[["x", "y"]], atol=1e-12)
    events = pq.read_table(tmp_path / "both" / "events.parquet").to_pandas()
    assert summary.events_written == len(events) > 0


def test_standin_recording(tmp_path: Path) -> None:
    from metanav.standin.explore import ExploreConfig, synth_explore

    made = synth_explore(
        tmp_path / "e.mcap", ExploreConfig(hours=0.02, fmt="mcap"), show_progress=False
    )
    summary = ingest([made.bag], tmp_path / "out")
    odom = ingest([made.bag], tmp_path / "odom", IngestOptions(pose_topic="/odom"))
    assert summary.pose_source == "tf:map->odom->base_footprint"
    assert summary.poses_written == odom.poses_written == made.counts["odom"]
    assert summary.events_by_kind["action"] == made.actions == made.counts["action"]
    assert summary.events_by_kind.get("bump", 0) == made.counts["bumper"]
    # the tf chain composes map->odom (SLAM) with odom->base: not the drifting odometry
    tf_poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    odom_poses = pq.read_table(tmp_path / "odom" / "poses.parquet").to_pandas()
    np.testing.assert_array_equal(tf_poses["t"], odom_poses["t"])
    assert set(tf_poses["frame"]) == {"map"} and set(odom_poses["frame"]) == {"odom"}
