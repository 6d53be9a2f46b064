"""The robot stand-in: arena, robot dynamics, recorded bags in every format, ground truth."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from metanav.cli import main
from metanav.core.errors import OptionError, OutputError
from metanav.core.provenance import read_provenance
from metanav.standin.arena import DEFAULT_SPACING, default_arena, even_centres, nearest_centre
from metanav.standin.errors import StandinError
from metanav.standin.explore import ExploreConfig, synth_explore, truth_path
from metanav.standin.recorder import (
    BUMPER_MSG,
    BUMPER_TYPE,
    FORMATS,
    STREAMS,
    TOPICS,
    OdometryModel,
    make_typestore,
    messages,
    odometry,
    write_bag,
)
from metanav.standin.robot import (
    BUMPER_CENTER,
    EPOCH_NS,
    Robot,
    RobotParams,
    Timeline,
    action_heading,
    explore,
)

RADIUS = RobotParams().radius
VARIANTS = [(fmt, comp) for fmt, comps in FORMATS.items() for comp in comps]
SUFFIX = {"ros1": ".bag", "mcap": ".mcap"}


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return np.asarray((np.asarray(a) + math.pi) % (2 * math.pi) - math.pi)


@pytest.fixture(scope="module")
def centres() -> np.ndarray:
    return even_centres(default_arena(), DEFAULT_SPACING, RADIUS)


@pytest.fixture(scope="module")
def run(centres: np.ndarray) -> Timeline:
    """Twenty minutes of random exploration."""
    robot = Robot(default_arena(), centres, rng=np.random.default_rng(7))
    explore(robot, 1200.0, np.random.default_rng(8))
    return robot.timeline()


# -- the arena ----------------------------------------------------------------------------------


def test_default_arena_has_38_evenly_spaced_centres(centres: np.ndarray) -> None:
    arena = default_arena()
    assert (arena.length, arena.width) == (9.5, 2.6)
    assert centres.shape == (38, 2)
    gaps = np.sqrt(((centres[:, None] - centres[None]) ** 2).sum(axis=2))
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() > DEFAULT_SPACING  # the paper's rule: a new centre only beyond d
    free = arena.free_samples(RADIUS, 0.05)
    reach = np.sqrt(((free[:, None] - centres[None]) ** 2).sum(axis=2)).min(axis=1)
    assert reach.max() <= DEFAULT_SPACING  # and every free spot is within d of one
    assert (arena.clearance(centres) >= RADIUS).all()
    assert centres[0, 0] < 0.5 and centres[-1, 0] > 9.0  # numbered along the arena
    assert len(even_centres(arena, 0.5, RADIUS)) > 38 > len(even_centres(arena, 1.0, RADIUS))


def test_clearance_is_the_distance_to_the_nearest_wall() -> None:
    arena = default_arena()
    # (1, 1.3): open left end, nearest wall is the outer wall x = 0 at 1.0 (y walls at 1.3).
    # (5.0, 1.3): in the middle lane, walls at y = 0.90 and y = 1.70 -> 0.4.
    pts = np.array([[1.0, 1.3], [5.0, 1.3], [0.1, 0.2], [-0.05, 1.0]])
    np.testing.assert_allclose(arena.clearance(pts), [1.0, 0.4, 0.1, 0.0])
    assert arena.nearest_wall_point(5.0, 1.2) == (5.0, 0.9)


def test_spacing_must_be_positive() -> None:
    with pytest.raises(StandinError, match=r"spacing .* not -1\.0"):
        even_centres(default_arena(), -1.0, RADIUS)


# -- the robot ----------------------------------------------------------------------------------


def test_an_action_ends_at_the_first_state_change_or_a_bump(
    run: Timeline, centres: np.ndarray
) -> None:
    labels = nearest_centre(centres, np.stack([run.x, run.y], axis=1))
    assert len(run.outcomes) > 100
    assert not any(o.timed_out for o in run.outcomes)
    for o in run.outcomes:
        assert labels[o.tick_start] == o.state and labels[o.tick_end] == o.next_state
        if o.bumped:
            continue
        assert o.next_state != o.state
        # Every tick before the end is still in the start state: the action stops at the first.
        assert (labels[o.tick_start : o.tick_end] == o.state).all()
    assert 0 < sum(o.bumped for o in run.outcomes) < len(run.outcomes)
    assert any(o.bumped and o.state == o.next_state for o in run.outcomes)


def test_a_bump_touches_the_wall_then_backs_off_015_m(run: Timeline) -> None:
    arena = default_arena()
    pressed, released = run.bumps[run.bumps[:, 2] == 1], run.bumps[run.bumps[:, 2] == 0]
    assert len(pressed) == len(released) == sum(o.bumped for o in run.outcomes)
    assert (released[:, 0] > pressed[:, 0]).all()
    assert (released[:, 1] == pressed[:, 1]).all()
    xy = np.stack([run.x, run.y], axis=1)
    np.testing.assert_allclose(arena.clearance(xy[pressed[:, 0]]), RADIUS, atol=1e-6)
    assert arena.clearance(xy).min() >= RADIUS - 1e-12  # never inside a wall
    back = xy[released[:, 0]] - xy[pressed[:, 0]]
    done = np.array([o.backed_off for o in run.outcomes if o.bumped])
    np.testing.assert_allclose(np.hypot(back[:, 0], back[:, 1]), done, atol=1e-9)
    assert np.mean(np.isclose(done, 0.15)) > 0.9  # the paper's 0.15 m, barring tight corners
    # Straight back: against the heading held at the bump.
    yaw = run.yaw[pressed[:, 0]]
    along = -(back[:, 0] * np.cos(yaw) + back[:, 1] * np.sin(yaw))
    np.testing.assert_allclose(along, done, atol=1e-9)


def test_the_heading_is_the_actions_direction_within_the_noise(run: Timeline) -> None:
    limit = RobotParams().max_heading_error
    move = np.stack([np.diff(run.x), np.diff(run.y)], axis=1)  # move[k - 1]: into tick k
    facing = np.stack([np.cos(run.yaw[1:]), np.sin(run.yaw[1:])], axis=1)
    ahead = (move * facing).sum(axis=1)
    sideways = move[:, 0] * facing[:, 1] - move[:, 1] * facing[:, 0]
    np.testing.assert_allclose(sideways, 0.0, atol=1e-12)  # the base drives where it faces
    errors = []
    for o in run.outcomes:
        ticks = np.arange(o.tick_start + 1, o.tick_end + 1)
        forward = ticks[ahead[ticks - 1] > 0]  # not the turn (still), not the back-off (< 0)
        assert forward.size > 0
        errors.append(_wrap(run.yaw[forward] - action_heading(o.action)))
    err = np.abs(np.concatenate(errors))
    assert err.max() <= limit + 1e-12
    assert 0.01 < err.mean() < limit  # the noise is there, and within its bound


def test_noiseless_drive_stops_on_the_first_tick_past_the_boundary(centres: np.ndarray) -> None:
    quiet = RobotParams(speed_noise=0, speed_jitter=0, heading_bias=0, heading_wobble=0)
    robot = Robot(
        default_arena(), centres, quiet, rng=np.random.default_rng(0), start=(1.0, 1.3, 0.0)
    )
    start = robot.state
    out = robot.execute(0)
    tl = robot.timeline()
    assert not out.bumped and out.tick_start == 0 and out.t_start == EPOCH_NS
    assert (tl.y == 1.3).all() and (tl.yaw == 0).all()
    # The Voronoi boundary along y = 1.3, found by fine sampling, lies within the last tick.
    xs = np.arange(1.0, 2.5, 1e-4)
    labels = nearest_centre(centres, np.stack([xs, np.full_like(xs, 1.3)], axis=1))
    boundary = xs[np.flatnonzero(labels != start)[0]]
    step = quiet.speed / quiet.rate
    assert tl.x[-2] < boundary <= tl.x[-1] + 1e-4
    np.testing.assert_allclose(tl.x[-1] - 1.0, step * out.tick_end, rtol=1e-12)
    assert out.distance == pytest.approx(step * out.tick_end)
    assert out.t_end == EPOCH_NS + out.tick_end * 50_000_000


def test_driving_into_a_wall_presses_the_centre_bumper(centres: np.ndarray) -> None:
    robot = Robot(default_arena(), centres, rng=np.random.default_rng(3), start=(0.5, 1.3, math.pi))
    out = robot.execute(4)  # -x: straight at the outer wall x = 0, half a metre away
    tl = robot.timeline()
    press = int(tl.bumps[0, 0])
    assert out.bumped and out.bumper == BUMPER_CENTER
    assert tl.x[press] == pytest.approx(RADIUS, abs=1e-6)
    assert out.backed_off == pytest.approx(0.15)
    assert out.t_end - out.t_start == (out.tick_end - out.tick_start) * 50_000_000


def test_the_turn_leaves_the_position_alone(centres: np.ndarray) -> None:
    robot = Robot(default_arena(), centres, rng=np.random.default_rng(0), start=(1.0, 1.3, 0.0))
    robot.execute(4)  # a half turn first
    tl = robot.timeline()
    turning = np.flatnonzero(np.abs(_wrap(np.diff(tl.yaw))) > 0.02)
    assert turning.size >= math.pi / (0.8 / 20) - 2
    assert (tl.x[turning + 1] == 1.0).all()


def test_a_carried_robot_leaves_the_odometry_alone(centres: np.ndarray) -> None:
    robot = Robot(default_arena(), centres, rng=np.random.default_rng(2), start=(1.0, 1.3, 0.0))
    robot.execute(0)
    robot.place(8.0, 1.3)
    robot.execute(4)
    tl = robot.timeline()
    (k,) = tl.carried
    assert (tl.x[k], tl.y[k]) == (8.0, 1.3) and tl.yaw[k] == tl.yaw[k - 1]
    odo = odometry(tl, OdometryModel(), np.random.default_rng(0))
    assert (odo.x[k], odo.y[k], odo.yaw[k]) == (odo.x[k - 1], odo.y[k - 1], odo.yaw[k - 1])
    assert odo.v[k] == odo.w[k] == 0.0
    assert odo.x[-1] != odo.x[k]  # it drives on afterwards
    assert abs(odo.est_x[k] - 8.0) <= 0.005  # the SLAM estimate follows the robot
    with pytest.raises(StandinError, match=r"cannot place the robot at \(0.1, 0.1\): inside"):
        robot.place(0.1, 0.1)


def test_same_seed_same_run(centres: np.ndarray) -> None:
    def one() -> Timeline:
        robot = Robot(default_arena(), centres, rng=np.random.default_rng(5))
        explore(robot, 120.0, np.random.default_rng(6))
        return robot.timeline()

    a, b = one(), one()
    assert a.outcomes == b.outcomes
    np.testing.assert_array_equal(a.x, b.x)


def test_bad_actions_and_starts_are_refused(centres: np.ndarray) -> None:
    robot = Robot(default_arena(), centres, rng=np.random.default_rng(0))
    with pytest.raises(StandinError, match=r"integer 0-7, not 8"):
        robot.execute(8)
    with pytest.raises(StandinError, match=r"start pose .* inside or against a wall"):
        Robot(default_arena(), centres, rng=np.random.default_rng(0), start=(0.05, 1.0, 0.0))


def test_a_grown_map_founds_a_state_a_spacing_away_and_the_action_ends_there() -> None:
    quiet = RobotParams(speed_noise=0, speed_jitter=0, heading_bias=0, heading_wobble=0)
    robot = Robot(default_arena(), np.zeros((0, 2)), quiet, rng=np.random.default_rng(0), grow=0.75)
    np.testing.assert_array_equal(robot.centres, [[1.0, 1.3]])  # the start founds state 0
    out = robot.execute(0)  # +x along y = 1.3: open floor up to the lanes at x = 2.5
    tl = robot.timeline()
    step = quiet.speed / quiet.rate  # 4 mm a tick
    # the first tick farther than 0.75 m from (1, 1.3): x = 1 + 4 mm * ceil(0.75 / 4 mm + eps)
    ticks = math.floor(0.75 / step) + 1
    assert (out.state, out.next_state, out.bumped) == (0, 1, False)
    assert out.tick_end == ticks
    np.testing.assert_allclose(robot.centres[1], [1.0 + ticks * step, 1.3], atol=1e-12)
    assert tl.x[-1] == robot.centres[1, 0]  # it stops on the new centre
    robot.execute(4)  # back -x: the boundary of states 0 and 1 is crossed, nothing is founded
    assert len(robot.centres) == 2 and robot.state == 0


def test_a_grown_map_covers_every_tick_within_the_spacing() -> None:
    robot = Robot(default_arena(), np.zeros((0, 2)), rng=np.random.default_rng(4), grow=0.75)
    explore(robot, 1800.0, np.random.default_rng(5))
    tl = robot.timeline()
    xy = np.stack([tl.x, tl.y], axis=1)
    c = robot.centres
    nearest = np.sqrt(((xy[:, None] - c[None]) ** 2).sum(axis=2)).min(axis=1)
    assert len(c) >= 5 and nearest.max() <= 0.75
    # centres lie more than a spacing apart, in the order the robot reached them
    apart = np.sqrt(((c[:, None] - c[None]) ** 2).sum(axis=2))[np.triu_indices(len(c), 1)]
    assert apart.min() > 0.75
    founded = [int(np.flatnonzero((tl.x == x) & (tl.y == y))[0]) for x, y in c]
    assert founded == sorted(founded)
    # the states recorded are the map's at the time: never a state not founded yet
    for o in tl.outcomes:
        assert max(o.state, o.next_state) < sum(f <= o.tick_end for f in founded)


def test_grown_maps_are_refused_bad_spacings() -> None:
    with pytest.raises(StandinError, match=r"grown map must be a positive length .* not 0.0"):
        Robot(default_arena(), np.zeros((0, 2)), rng=np.random.default_rng(0), grow=0.0)
    with pytest.raises(StandinError, match=r"at least one centre, or a map to grow"):
        Robot(default_arena(), np.zeros((0, 2)), rng=np.random.default_rng(0))


# -- the messages -------------------------------------------------------------------------------


@pytest.mark.parametrize("ros", [1, 2])
def test_vectorised_serialisation_matches_rosbags(run: Timeline, ros: int) -> None:
    msgs = messages(run, OdometryModel(), np.random.default_rng(1), ros)
    store = msgs.store
    stream, times, payloads = next(iter(msgs))
    deser = store.deserialize_ros1 if ros == 1 else store.deserialize_cdr
    ser = store.serialize_ros1 if ros == 1 else store.serialize_cdr
    seen = set()
    for i in range(3000):
        key, topic = STREAMS[stream[i]].key, STREAMS[stream[i]].topic
        msg = deser(payloads[i], TOPICS[topic])
        assert bytes(ser(msg, TOPICS[topic])) == payloads[i]
        if topic in ("/odom", "/tf"):
            header = msg.header if topic == "/odom" else msg.transforms[0].header
            assert header.stamp.sec * 10**9 + header.stamp.nanosec == times[i]
            assert header.frame_id == {"map_odom": "map", "base": "odom", "odom": "odom"}[key]
        seen.add(key)
    assert {"map_odom", "base", "odom", "action"} <= seen


# -- bags of every format -----------------------------------------------------------------------


def _record(tmp_path: Path, fmt: str, comp: str, seed: int = 1, minutes: float = 3.0) -> Path:
    out = tmp_path / f"walk{SUFFIX.get(fmt, '')}"
    synth_explore(out, ExploreConfig(hours=minutes / 60, seed=seed, fmt=fmt, compression=comp))
    return out


def _read(bag: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]], str]:
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        got: dict[str, list[tuple[int, object]]] = {t: [] for t in types}
        for conn, stamp, raw in reader.messages():
            got[conn.topic].append((stamp, reader.deserialize(raw, conn.msgtype)))
        bumper = next(c for c in reader.connections if c.msgtype == BUMPER_TYPE)
        return types, got, bumper.msgdef.data


@pytest.mark.parametrize(("fmt", "comp"), VARIANTS)
def test_every_format_reads_back(tmp_path: Path, fmt: str, comp: str) -> None:
    bag = _record(tmp_path, fmt, comp)
    truth = json.loads((truth_path(bag) / "truth.json").read_text())
    types, got, bumper_def = _read(bag)
    assert types == dict(TOPICS)
    # The kobuki type decoded from the bag's own definition (the reader's typestore is empty).
    assert "uint8 bumper" in bumper_def and "uint8 PRESSED=1" in bumper_def
    assert {t: len(v) for t, v in got.items()} == truth["counts"]["messages"]
    odom = got["/odom"]
    stamps = np.array([t for t, _ in odom])
    assert np.diff(stamps).max() == 50_000_000 and stamps[0] == EPOCH_NS  # 20 Hz, no gaps
    assert len(odom) >= 20 * 60 * 3
    for t, m in odom[:50]:
        assert m.header.frame_id == "odom" and m.child_frame_id == "base_footprint"  # type: ignore[attr-defined]
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t  # type: ignore[attr-defined]
    bumps = [(m.bumper, m.state) for _, m in got["/mobile_base/events/bumper"]]  # type: ignore[attr-defined]
    assert [s for _, s in bumps] == [1, 0] * (len(bumps) // 2)
    steps = pq.read_table(truth_path(bag) / "steps.parquet").to_pandas()
    assert [m.data for _, m in got["/decision/action"]] == steps.action.tolist()  # type: ignore[attr-defined]
    assert [t for t, _ in got["/decision/action"]] == steps.t_start.tolist()
    assert [m.data for _, m in got["/decision/state"]] == steps.next_state.tolist()  # type: ignore[attr-defined]
    assert [t for t, _ in got["/decision/state"]] == steps.t_end.tolist()


def test_bags_look_recorded(tmp_path: Path) -> None:
    """ROS 1: a connection per publisher, named by its node; mcap: the mcap library reads it."""
    bag = _record(tmp_path, "ros1", "none", minutes=1)
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        tf = sorted(c.ext.callerid for c in reader.connections if c.topic == "/tf")  # type: ignore[union-attr]
        md5 = {c.msgtype: c.digest for c in reader.connections}
    assert tf == ["/mobile_base_nodelet_manager", "/slam_gmapping"]
    assert md5["nav_msgs/msg/Odometry"] == "cd5e73d190d741a2f92e81eda573aca7"  # ROS's own sums
    assert md5["tf2_msgs/msg/TFMessage"] == "94810edda583a504dfda3829e70d7eec"
    bare = _record(tmp_path / "bare", "mcap", "zstd", minutes=1)  # walk.truth is taken here
    with bare.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sc.name: sc for sc in summary.schemas.values()}
        assert schemas[BUMPER_TYPE].encoding == "ros2msg"
        assert b"uint8 bumper" in schemas[BUMPER_TYPE].data
        assert {c.topic for c in summary.channels.values()} == set(TOPICS)
        stats = summary.statistics
        assert stats is not None
        ticks = (stats.message_end_time - stats.message_start_time) // 50_000_000 + 1
        assert sum(1 for _ in reader.iter_messages(topics=["/odom"])) == ticks  # one per tick


def test_tf_composition_is_the_true_pose(tmp_path: Path) -> None:
    bag = _record(tmp_path, "ros1", "lz4", minutes=4)
    truth = pq.read_table(truth_path(bag) / "poses.parquet").to_pandas()
    true = {
        t: (x, y, yaw) for t, x, y, yaw in zip(truth.t, truth.x, truth.y, truth.yaw, strict=True)
    }
    _, got, _ = _read(bag)
    map_odom = None
    pos_err, yaw_err, drift, corrections = [], [], [], set()
    for stamp, msg in got["/tf"]:
        tf = msg.transforms[0]  # type: ignore[attr-defined]
        tr, q = tf.transform.translation, tf.transform.rotation
        pose = (tr.x, tr.y, 2 * math.atan2(q.z, q.w))
        if tf.header.frame_id == "map":
            assert tf.child_frame_id == "odom"
            map_odom = pose
            corrections.add(round(pose[2], 4))
            continue
        assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_footprint")
        assert map_odom is not None  # the first map->odom comes before the first odom->base
        mx, my, myaw = map_odom
        x = mx + math.cos(myaw) * pose[0] - math.sin(myaw) * pose[1]
        y = my + math.sin(myaw) * pose[0] + math.cos(myaw) * pose[1]
        tx, ty, tyaw = true[stamp]
        pos_err.append(math.hypot(x - tx, y - ty))
        yaw_err.append(abs(float(_wrap(myaw + pose[2] - tyaw))))
        drift.append(math.hypot(pose[0] - (tx - truth.x[0]), pose[1] - (ty - truth.y[0])))
    assert len(pos_err) == len(truth)
    assert max(pos_err) < 0.01 and max(yaw_err) < 0.01
    assert max(drift) > 0.01  # the odometry alone drifts
    assert len(corrections) > 10  # and map->odom follows it


@pytest.mark.parametrize(("fmt", "comp"), VARIANTS)
def test_same_seed_byte_identical_bag(tmp_path: Path, fmt: str, comp: str) -> None:
    def files(root: Path) -> dict[str, bytes]:
        if root.is_file():
            return {root.name: root.read_bytes()}
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))}

    a = _record(tmp_path / "a", fmt, comp, minutes=1)
    b = _record(tmp_path / "b", fmt, comp, minutes=1)
    c = _record(tmp_path / "c", fmt, comp, seed=2, minutes=1)
    assert files(a) == files(b)
    assert files(a) != files(c)
    steps = [pq.read_table(truth_path(p) / "steps.parquet").to_pandas() for p in (a, b)]
    assert steps[0].equals(steps[1])


# -- the ground truth ---------------------------------------------------------------------------


def test_ground_truth_files(tmp_path: Path) -> None:
    bag = _record(tmp_path, "ros1", "none", minutes=5)
    folder = truth_path(bag)
    assert folder == tmp_path / "walk.truth"
    assert sorted(p.name for p in folder.iterdir()) == [
        "centres.parquet",
        "poses.parquet",
        "steps.parquet",
        "truth.json",
    ]
    prov = read_provenance(folder / "centres.parquet", "states", 1)
    assert prov.parameters["spacing"] == DEFAULT_SPACING and prov.parameters["seed"] == 1
    centres = pq.read_table(folder / "centres.parquet").to_pandas()
    assert centres.state.tolist() == list(range(38))
    truth = json.loads((folder / "truth.json").read_text())
    poses = pq.read_table(folder / "poses.parquet").to_pandas()
    assert centres.samples.sum() == len(poses) == truth["counts"]["ticks"]
    steps = pq.read_table(folder / "steps.parquet").to_pandas()
    read_provenance(folder / "steps.parquet", "steps", 1)
    assert len(steps) == truth["counts"]["actions"] > 10
    assert (steps.action_source == "recorded").all() and (steps.bag == "walk.bag").all()
    assert (steps.robot_state == steps.state).all()
    assert (steps.state.iloc[1:].to_numpy() == steps.next_state.iloc[:-1].to_numpy()).all()
    assert steps.bumped.sum() == truth["counts"]["bumps"]
    assert (steps.t_end > steps.t_start).all()
    assert truth["rate"] == 20.0 and truth["states"] == 38 and truth["goal_states"]
    assert truth["arena"]["length_m"] == 9.5
    assert truth["duration_s"] >= 300


def test_bumper_definition_is_kobukis() -> None:
    store = make_typestore(1)
    assert store.generate_msgdef(BUMPER_TYPE) == (BUMPER_MSG, "ffe360cd50f14f9251d9844083e72ac5")


@pytest.mark.parametrize(
    ("config", "output", "match"),
    [
        ({"hours": 0}, "x.bag", r"^hours=0 must be more than 0 and at most 48$"),
        ({"hours": 100}, "x.bag", r"^hours=100 must be .* at most 48$"),
        ({"rate": 10}, "x.bag", r"^rate=10 must be between 20 and 200 Hz$"),
        ({"spacing": 0}, "x.bag", r"^spacing=0 must be between 0.2 and 5 m$"),
        ({"fmt": "ros3"}, "x.bag", r"^fmt='ros3' must be one of ros1, ros2-sqlite3"),
        ({"compression": "zstd"}, "x.bag", r"^compression='zstd' does not go with fmt='ros1'; "),
        ({}, "x.db", r"^output='.*x.db' must end in .bag: a ros1 recording is a file$"),
        ({"fmt": "ros2-mcap"}, "x.mcap", r"^output='.*x.mcap' must not end in .mcap: a ros2-mcap"),
        ({"robot_map": "x"}, "x.bag", r"^robot_map='x' must be one of even, incremental$"),
    ],
)
def test_bad_options_are_one_line_errors(
    tmp_path: Path, config: dict[str, object], output: str, match: str
) -> None:
    with pytest.raises(StandinError, match=match) as err:
        synth_explore(tmp_path / output, ExploreConfig(**config))  # type: ignore[arg-type]
    assert isinstance(err.value, OptionError)
    assert str(err.value).startswith(f"{err.value.argument}=")  # the argument it names
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_synth_explore_with_a_grown_map(tmp_path: Path) -> None:
    bag = tmp_path / "grown.bag"
    argv = ["synth", "explore", "--out", str(bag), "--hours", "0.25", "--robot-map", "incremental"]
    assert main(argv) == 0
    truth = json.loads((tmp_path / "grown.truth" / "truth.json").read_text())
    centres = pq.read_table(tmp_path / "grown.truth" / "centres.parquet").to_pandas()
    steps = pq.read_table(tmp_path / "grown.truth" / "steps.parquet").to_pandas()
    assert truth["robot_map"] == "incremental" and 2 <= truth["states"] < 38
    assert len(centres) == truth["states"] and truth["start_state"] == 0
    # state 0 is where the robot started; the labels name only states of the map
    assert (centres.x[0], centres.y[0]) == (1.0, 1.3)
    assert steps.next_state.max() == len(centres) - 1


def test_existing_output_needs_force(tmp_path: Path) -> None:
    config = ExploreConfig(hours=1 / 60)
    synth_explore(tmp_path / "x.bag", config)
    with pytest.raises(
        OutputError, match=r"x.bag' exists; remove it, choose .*, or pass force=True"
    ):
        synth_explore(tmp_path / "x.bag", config)
    before = (tmp_path / "x.bag").read_bytes()
    synth_explore(tmp_path / "x.bag", ExploreConfig(hours=1 / 60, seed=9), force=True)
    assert (tmp_path / "x.bag").read_bytes() != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.bag", "x.truth"]


def test_a_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(msgs: object, path: Path, *args: object, **kwargs: object) -> None:
        path.write_bytes(b"#ROSBAG V2.0\n half")
        raise OutputError("disk full")

    monkeypatch.setattr("metanav.standin.explore.write_bag", broken)
    with pytest.raises(OutputError, match="disk full"):
        synth_explore(tmp_path / "x.bag", ExploreConfig(hours=1 / 60))
    assert list(tmp_path.iterdir()) == []


def test_write_bag_refuses_an_existing_path(run: Timeline, tmp_path: Path) -> None:
    (tmp_path / "taken.bag").write_bytes(b"")
    msgs = messages(run, OdometryModel(), np.random.default_rng(1), 1)
    with pytest.raises(OutputError, match=r"cannot write the bag '.*taken.bag': .*exists"):
        write_bag(msgs, tmp_path / "taken.bag", "ros1")


# -- the command line ---------------------------------------------------------------------------


def test_cli_synth_explore(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    argv = ["synth", "explore", "--hours", "0.03", "--seed", "4", "--format", "ros2-mcap"]
    assert main([*argv, "-o", str(out), "--compression", "zstd"]) == 0
    err = capsys.readouterr().err
    assert "odometry messages at 20 Hz" in err and f"ground truth in {out}.truth" in err
    assert (out / "metadata.yaml").is_file() and (out / "cli.mcap").is_file()
    truth = json.loads((tmp_path / "cli.truth" / "truth.json").read_text())
    assert (truth["seed"], truth["format"], truth["compression"]) == (4, "ros2-mcap", "zstd")
    assert truth["provenance"]["schema"] == "truth"
    assert truth["provenance"]["parameters"]["seed"] == 4 and truth["provenance"]["metanav_version"]
    assert main([*argv, "-o", str(out)]) == 1
    assert capsys.readouterr().err.count("\n") == 1


def test_cli_bad_option_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.bag"
    assert main(["synth", "explore", "-o", str(out), "--compression", "gzip"]) == 1
    err = capsys.readouterr().err
    assert err == (
        "error: --compression 'gzip' does not go with --format 'ros1'; choose one of none, bz2, "
        "lz4\n"
    )
    assert not out.exists()


def test_cli_errors_name_the_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the library names ExploreConfig's fields and synth_explore's arguments (hours=, output=,
    # force=True); the command line, the flags its user typed
    assert main(["synth", "explore", "-o", str(tmp_path / "x.db"), "--hours", "0"]) == 1
    assert capsys.readouterr().err == "error: --hours 0.0 must be more than 0 and at most 48\n"
    assert main(["synth", "explore", "-o", str(tmp_path / "x.db")]) == 1
    err = capsys.readouterr().err
    assert re.fullmatch(
        r"error: --out '.*x\.db' must end in \.bag: a ros1 recording is a file\n", err
    )
    assert main(["synth", "explore", "-o", str(tmp_path / "x.bag"), "--hours", "0.01"]) == 0
    assert main(["synth", "explore", "-o", str(tmp_path / "x.bag"), "--hours", "0.01"]) == 1
    assert capsys.readouterr().err.endswith("choose another output, or pass --force\n")
