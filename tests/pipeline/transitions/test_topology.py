"""The topological map: the paper's incremental centres, k-means, grid, states, states.parquet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from metanav.core.atomic import write_parquet_atomic
from metanav.core.errors import OptionError, PosesError, SchemaError, StatesError
from metanav.core.poses import Poses, read_poses
from metanav.core.provenance import Provenance
from metanav.core.schemas import POSES, STATES
from metanav.pipeline.errors import MapError
from metanav.pipeline.transitions.topology import (
    DEFAULT_SPACING,
    EvenMap,
    GridMap,
    IncrementalMap,
    KMeansMap,
    StateMap,
    make_builder,
)
from metanav.standin.arena import default_arena, even_centres


def _poses(xy: np.ndarray, frame: str = "map") -> Poses:
    n = len(xy)
    return Poses(
        t=np.arange(n, dtype=np.int64) * 100_000_000,
        x=np.asarray(xy[:, 0], dtype=np.float64),
        y=np.asarray(xy[:, 1], dtype=np.float64),
        bag=np.zeros(n, dtype=np.int32),
        bags=("a.bag",),
        frame=frame,
    )


def _reference_centres(xy: np.ndarray, spacing: float) -> np.ndarray:
    """The paper's rule, one pose at a time (the slow, obvious version)."""
    centres = [xy[0]]
    for p in xy[1:]:
        if min(np.hypot(*(p - c)) for c in centres) > spacing:
            centres.append(p)
    return np.array(centres)


def _random_walk(seed: int, n_actions: int = 600) -> np.ndarray:
    """An 8-direction walk bouncing inside the 9.5 m x 2.6 m arena (1 cm steps)."""
    rng = np.random.default_rng(seed)
    x, y, parts = 4.0, 1.3, []
    for _ in range(n_actions):
        a = rng.integers(8) * np.pi / 4
        steps = np.arange(1, int(rng.uniform(20, 80)) + 1) * 0.01
        xs, ys = x + np.cos(a) * steps, y + np.sin(a) * steps
        ok = (xs > 0.18) & (xs < 9.32) & (ys > 0.18) & (ys < 2.42)
        stop = len(xs) if ok.all() else int(np.argmin(ok))
        if stop:
            parts.append(np.column_stack([xs[:stop], ys[:stop]]))
            x, y = xs[stop - 1], ys[stop - 1]
    return np.concatenate(parts)


def test_incremental_hand_computed() -> None:
    # along a line every 0.3 m and back: centres at the first pose > 0.8 m from all others
    line = np.arange(0, 11) * 0.3
    xy = np.column_stack([np.concatenate([line, line[::-1]]), np.zeros(22)])
    centres = IncrementalMap(0.8).centres(xy)
    np.testing.assert_allclose(centres[:, 0], [0.0, 0.9, 1.8, 2.7])


def test_incremental_matches_the_one_pose_at_a_time_rule() -> None:
    xy = _random_walk(3, 300)
    fast = IncrementalMap(0.75).centres(xy)
    np.testing.assert_array_equal(fast, _reference_centres(xy[::1], 0.75))
    # deterministic, and the spacing holds: centres > d apart, every pose within d of one
    np.testing.assert_array_equal(fast, IncrementalMap(0.75).centres(xy.copy()))
    gaps = np.hypot(*(fast[:, None, :] - fast[None, :, :]).transpose(2, 0, 1))
    assert gaps[~np.eye(len(fast), dtype=bool)].min() > 0.75
    state_map = StateMap.build(_poses(xy), IncrementalMap(0.75))
    nearest = np.hypot(*(xy - state_map.centres[state_map.assign(xy[:, 0], xy[:, 1])]).T)
    assert nearest.max() <= 0.75


def test_default_spacing_gives_the_paper_arena_about_38_states() -> None:
    xy = _random_walk(1, 4000)
    n = StateMap.build(_poses(xy), IncrementalMap(DEFAULT_SPACING)).n_states
    assert 32 <= n <= 44, n


def test_states_are_nearest_centres_and_samples_count_poses() -> None:
    xy = np.array([[0.0, 0.0], [0.2, 0.0], [1.0, 0.0], [1.1, 0.0], [0.45, 0.0], [0.55, 0]])
    state_map = StateMap.build(_poses(xy), IncrementalMap(0.8))
    np.testing.assert_allclose(state_map.centres, [[0, 0], [1.0, 0]])
    np.testing.assert_array_equal(state_map.assign(xy[:, 0], xy[:, 1]), [0, 0, 1, 1, 0, 1])
    np.testing.assert_array_equal(state_map.samples, [3, 3])


def test_kmeans_and_grid() -> None:
    xy = _random_walk(2, 400)
    a = StateMap.build(_poses(xy), KMeansMap(20, seed=4))
    b = StateMap.build(_poses(xy), KMeansMap(20, seed=4))
    assert a.n_states == 20
    np.testing.assert_array_equal(a.centres, b.centres)
    first = a.assign(xy[:, 0], xy[:, 1])
    _, where = np.unique(first, return_index=True)
    assert (np.diff(where) > 0).all()  # numbered by first visit
    grid = GridMap(1.0).centres(np.array([[0.2, 0.3], [1.5, 0.2], [0.9, 0.9], [-0.1, 0.5]]))
    np.testing.assert_allclose(grid, [[0.5, 0.5], [1.5, 0.5], [-0.5, 0.5]])


def test_even_map_down_a_corridor_hand_computed() -> None:
    # poses filling a 4 m x 1 m corridor on a 1 cm grid; the walls are at its edge (radius 0).
    # 2 cm cells: the widest band (clearance > 0.45 m) is x in [0.47, 3.53], y in [0.47, 0.53];
    # its first cell by x then y is (0.47, 0.47), then every 38 cells the first one farther
    # than 0.75 m (0.76 m on); the corners are then within 0.75 m (0.70 m and 0.72 m).
    xy = np.stack(
        np.meshgrid(np.arange(0.005, 4, 0.01), np.arange(0.005, 1, 0.01), indexing="ij"), -1
    ).reshape(-1, 2)
    centres = EvenMap(0.75, radius=0.0).centres(xy)
    np.testing.assert_allclose(centres, [[0.47 + 0.76 * k, 0.47] for k in range(5)], atol=1e-9)
    # the visiting order plays no part
    shuffled = xy[np.random.default_rng(0).permutation(len(xy))]
    np.testing.assert_array_equal(EvenMap(0.75, radius=0.0).centres(shuffled), centres)
    # unclosed, a hole smaller than the robot's disk (pi 0.177^2 = 0.098 m^2) is a gap, filled;
    # a larger one is an obstacle that the centres go around
    unclosed = EvenMap(0.75, closing=0.0)
    whole = unclosed.centres(xy)
    for side, same in ((0.2, True), (0.4, False)):
        hole = (np.abs(xy[:, 0] - 2.0) < side / 2) & (np.abs(xy[:, 1] - 0.5) < side / 2)
        got = unclosed.centres(xy[~hole])
        assert np.array_equal(got, whole) == same
        assert same or np.hypot(*(got - [2.0, 0.5]).T).min() > side / 2
    assert make_builder("even", 0.75).parameters() == {
        "method": "even", "spacing": 0.75, "cell": 0.02, "closing": 0.1, "band": 0.1,
        "radius": 0.177,
    }  # fmt: skip


def test_even_map_finds_the_standin_centres_over_its_whole_free_space() -> None:
    arena = default_arena()
    theirs = even_centres(arena, 0.75, 0.177)
    ours = EvenMap(0.75).centres(arena.free_samples(0.177))  # every place the robot can stand
    gap = np.hypot(*(theirs[:, None] - ours[None]).transpose(2, 0, 1)).min(axis=1) / 0.75
    # measured: 36 states for 38; 17 centres exactly, 35 within 0.25 x spacing, the other three
    # at 0.30, 0.82, 0.88: two fill gaps along the top wall, where a cm of clearance (the grid's
    # distance transform against the stand-in's exact one) changes which cell comes first
    assert (len(ours), int((gap < 1e-6).sum()), int((gap <= 0.25).sum())) == (36, 17, 35)
    assert np.all(np.diff(ours[:, 0]) >= 0)  # numbered along +x


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"cell": 0.0}, r"^cell=0\.0 must be a positive length in metres \(of the even map\)$"),
        ({"closing": -0.1}, r"^closing=-0\.1 must be a length >= 0 in metres"),
        ({"radius": float("nan")}, r"^radius=nan must be a length >= 0 in metres"),
    ],
)
def test_even_map_bad_parameters(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(MapError, match=message) as err:
        EvenMap(0.75, **kwargs)
    assert isinstance(err.value, OptionError) and err.value.argument == next(iter(kwargs))


def test_even_map_refuses_a_huge_extent() -> None:
    with pytest.raises(MapError, match=r"the poses span 100 m x 100 m, 25150225 cells of 0\.02"):
        EvenMap(0.75).centres(np.array([[0.0, 0.0], [100.0, 100.0]]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"spacing": 0.0}, r"^spacing=0\.0 must be a positive distance in metres$"),
        ({"spacing": -1.0}, r"^spacing=-1\.0 must be"),
        ({"method": "kmeans"}, r"^method='kmeans' needs states=K \(the number of states"),
        ({"method": "voronoi"}, r"^method='voronoi' must be one of incremental, even, kmeans"),
    ],
)
def test_bad_map_options(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(MapError, match=message) as err:
        make_builder(**kwargs)  # type: ignore[arg-type]
    assert isinstance(err.value, OptionError)


def test_map_file_round_trip_and_frame_check(tmp_path: Path) -> None:
    xy = _random_walk(5, 200)
    state_map = StateMap.build(_poses(xy), IncrementalMap(0.75))
    path = state_map.write(tmp_path, Provenance(STATES.name, STATES.version))
    frame = pq.read_table(path).to_pandas()  # plain Parquet
    assert list(frame.columns) == ["state", "x", "y", "samples"]
    assert frame["samples"].sum() == len(xy)
    back = StateMap.read(tmp_path)
    np.testing.assert_array_equal(back.centres, state_map.centres)
    assert back.frame == "map"
    with pytest.raises(MapError, match=r"the map is in frame 'map' but the poses .* are in 'odom'"):
        back.states_of(_poses(xy, frame="odom"))


def test_empty_map_and_no_poses(tmp_path: Path) -> None:
    empty = pa.table({"state": [], "x": [], "y": [], "samples": []}, schema=STATES.arrow)
    write_parquet_atomic(empty, tmp_path / "states.parquet", Provenance(STATES.name, 1))
    with pytest.raises(StatesError, match=r"has no states; build one with `metanav map"):
        StateMap.read(tmp_path / "states.parquet")
    with pytest.raises(MapError, match=r"no poses in 'a.bag': cannot build a map"):
        StateMap.build(_poses(np.zeros((0, 2))), IncrementalMap())


def _write_poses(path: Path, frames: list[str], version: int = POSES.version) -> None:
    n = len(frames)
    table = pa.table(
        {
            "t": np.arange(n, dtype=np.int64),
            "x": np.arange(n, dtype=np.float64),
            "y": np.zeros(n),
            "yaw": np.zeros(n),
            "frame": frames,
            "bag": ["b.bag"] * n,
            "topic": ["/odom"] * n,
        },
        schema=POSES.arrow,
    )
    write_parquet_atomic(table, path, Provenance(POSES.name, version))


def test_read_poses_checks(tmp_path: Path) -> None:
    _write_poses(tmp_path / "ok.parquet", ["map"] * 3)
    poses = read_poses(tmp_path / "ok.parquet")
    assert (len(poses), poses.frame, poses.bags) == (3, "map", ("b.bag",))
    _write_poses(tmp_path / "mixed.parquet", ["map", "odom", "map"])
    with pytest.raises(PosesError, match=r"mixes poses of the frames \('map', 'odom'\)"):
        read_poses(tmp_path / "mixed.parquet")
    _write_poses(tmp_path / "new.parquet", ["map"], version=POSES.version + 1)
    with pytest.raises(SchemaError, match=r"has poses schema version 2, newer than the 1"):
        read_poses(tmp_path / "new.parquet")
    with pytest.raises(SchemaError, match=r"is a 'poses' file, not a 'states' file"):
        StateMap.read(tmp_path / "ok.parquet")
