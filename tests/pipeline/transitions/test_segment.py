"""Segmentation into completed actions, on hand-made pose streams with known answers."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.core.errors import OptionError
from metanav.core.events import Events, read_events
from metanav.core.poses import Poses
from metanav.core.provenance import Provenance
from metanav.core.schemas import STEPS
from metanav.pipeline.errors import StepsError
from metanav.pipeline.transitions.segment import segment
from metanav.pipeline.transitions.steps import SegmentOptions, sector, write_steps
from metanav.pipeline.transitions.topology import StateMap

MS = 1_000_000
# Two states: centres at x = 0 and x = 1, the boundary at x = 0.5.
TWO = StateMap(np.array([[0.0, 0.0], [1.0, 0.0]]), "map", np.zeros(2, np.int64), {})
# The literal read: the state of the single pose at each instant, no smoothing.
LITERAL = SegmentOptions(smooth=0.0, settle=0.0)


def _poses(t_ms: list[int], x: list[float], y: list[float] | None = None) -> Poses:
    n = len(t_ms)
    return Poses(
        t=np.array(t_ms, dtype=np.int64) * MS,
        x=np.array(x, dtype=np.float64),
        y=np.zeros(n) if y is None else np.array(y, dtype=np.float64),
        bag=np.zeros(n, dtype=np.int32),
        bags=("a.bag",),
        frame="map",
    )


def _events(*rows: tuple[int, str, float]) -> Events:
    return Events(
        t=np.array([r[0] for r in rows], dtype=np.int64) * MS,
        kind=np.array([r[1] for r in rows], dtype=str),
        value=np.array([r[2] for r in rows], dtype=np.float64),
        bag=np.array(["a.bag"] * len(rows), dtype=str),
    )


# fmt: off
T = [0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000, 1100, 1200, 1300, 1400, 1500, 1600]
X = [0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 0.7, 0.7, 0.8, 0.9, 0.95, 0.8, 0.6, 0.4, 0.4, 0.4, 0.4]
# fmt: on
BUMPS = [(1000, "bump", 1.0), (1100, "bump", 0.0)]
COMMANDS = [(50, "action", 0), (650, "action", 0), (1150, "action", 4), (1350, "action", 2)]
LABELS = [(40, "state", 10), (600, "state", 11), (1120, "state", 11), (1310, "state", 10)]


def test_recorded_actions_hand_computed() -> None:
    poses = _poses(T, X)
    events = _events(*COMMANDS, (1500, "action", 6), *BUMPS, *LABELS)
    steps, summary = segment(poses, TWO, events, LITERAL)
    rows = steps[["t_start", "t_end", "state", "action", "next_state", "bumped"]]
    assert rows.to_numpy().tolist() == [
        [50 * MS, 500 * MS, 0, 0, 1, False],  # the first state change
        [650 * MS, 1100 * MS, 1, 0, 1, True],  # a bump: done at the release, after backing off
        [1150 * MS, 1300 * MS, 1, 4, 0, False],
        [1350 * MS, 1500 * MS, 0, 2, 0, False],  # no change: ended by the next command
    ]
    assert (steps["action_source"] == "recorded").all() and (steps["bag"] == "a.bag").all()
    assert steps["robot_state"].tolist() == [10, 11, 11, 10]
    assert steps["robot_next_state"].tolist() == [11, 11, 10, 10]
    assert (summary.ended_by_state_change, summary.ended_by_bump) == (2, 1)
    assert (summary.ended_by_next_command, summary.unfinished) == (1, 1)  # the last command


def _explore_without_topic() -> tuple[Poses, Events]:
    """Three actions at 10 Hz with 1.5 s pauses: +x into state 1, -x back, +x into a bump."""
    x: list[float] = [0.2] * 10  # rest
    yaw: list[float] = [0.0] * 10
    x += [0.3, 0.4, 0.5 + 1e-3, 0.6, 0.7] + [0.7] * 15  # drive +x across the boundary, rest
    yaw += [0.0] * 20
    x += [0.7] * 3 + [0.6, 0.5 - 1e-3, 0.4, 0.3] + [0.3] * 15  # turn to pi, drive -x, rest
    yaw += [np.pi / 3, 2 * np.pi / 3, np.pi] + [np.pi] * 19
    x += [0.3] * 3 + [0.45, 0.6, 0.75, 0.9, 0.85, 0.8] + [0.8] * 15  # turn, drive, bump, back off
    yaw += [2 * np.pi / 3, np.pi / 3, 0.0] + [0.0] * 21
    t = [100 * i for i in range(len(x))]
    poses = _poses(t, x)
    poses = Poses(poses.t, poses.x, poses.y, poses.bag, poses.bags, "map", yaw=np.array(yaw))
    press, release = t[58], t[60]  # at x = 0.9, and once backed off to 0.8
    return poses, _events((press, "bump", 1.0), (release, "bump", 0.0), (30, "state", 5))


def test_inferred_actions_hand_computed() -> None:
    poses, events = _explore_without_topic()
    steps, summary = segment(poses, TWO, events)
    rows = steps[["state", "action", "next_state", "bumped"]].to_numpy().tolist()
    assert rows == [[0, 0, 1, False], [1, 4, 0, False], [0, 0, 1, True]]
    assert (steps["action_source"] == "inferred").all()
    # done once backed off: the release, or the end of the motion it is smoothed into
    assert 6000 * MS <= steps["t_end"].tolist()[2] <= 6500 * MS
    assert steps["robot_state"].tolist() == [5, 5, 5]
    assert summary.inferred == 3 and summary.inferred_bags == ["a.bag"]
    assert (summary.ended_by_state_change, summary.ended_by_bump) == (2, 1)
    # the displacement gives the same directions here
    by_motion, _ = segment(poses, TWO, events, SegmentOptions(infer_from="displacement"))
    assert by_motion["action"].tolist() == [0, 4, 0]
    # recorded actions ignored on request: the same as without them
    commands = _events((950, "action", 0), (2950, "action", 4), (5000, "action", 2))
    both = Events(
        *(
            np.concatenate([getattr(events, f), getattr(commands, f)])
            for f in ["t", "kind", "value", "bag"]
        )
    )
    again, _ = segment(poses, TWO, both, SegmentOptions(infer=True))
    assert again.equals(steps)


# Four states on a line: centres at x = 0, 1, 2, 3; boundaries at 0.5, 1.5, 2.5.
LINE = StateMap(
    np.array([[0.0, 0], [1.0, 0], [2.0, 0], [3.0, 0]]), "map", np.zeros(4, np.int64), {}
)


def _drive_on(flicker: bool = False) -> Poses:
    """A robot that never pauses: +x at 1 m/s from x = 0.05, a pose every 10 ms (1 cm), to
    x = 3.05 m, then -y to y = -1 m."""
    x = list(np.round(0.05 + 0.01 * np.arange(301), 6)) + [3.05] * 100
    y = [0.0] * 301 + list(np.round(-0.01 * np.arange(1, 101), 6))
    if flicker:  # the localisation jumps across the boundary at 2.5, for one pose at a time
        x[201] = 2.55  # into state 3 for 10 ms, before the robot gets there
        x[250] = x[252] = 2.45  # back into state 2 for 10 ms, twice, after it got there
    return _poses([10 * i for i in range(len(x))], x, y)


def test_a_robot_that_never_pauses_is_cut_at_state_changes() -> None:
    # literal read (no smoothing): state 1 is entered at x = 0.51 (pose 46, t = 460 ms), state 2
    # at 1.51 (pose 146), state 3 at 2.51 (pose 246); the first stay and the last are left out
    options = SegmentOptions(smooth=0.0, settle=0.0, dwell=0.3)
    steps, summary = segment(_drive_on(), LINE, None, options)
    rows = steps[["t_start", "t_end", "state", "action", "next_state"]].to_numpy().tolist()
    assert rows == [[460 * MS, 1460 * MS, 1, 0, 2], [1460 * MS, 2460 * MS, 2, 0, 3]]
    assert summary.cut_at_state_changes == ["a.bag"] and summary.ended_by_state_change == 2
    # stays shorter than dwell (0.3 s here) are jitter, not states: the same steps
    jittery, _ = segment(_drive_on(flicker=True), LINE, None, options)
    assert jittery[["t_start", "t_end", "state", "next_state"]].to_numpy().tolist() == [
        [460 * MS, 1460 * MS, 1, 2],
        [1460 * MS, 2460 * MS, 2, 3],
    ]
    # asked for pauses, the whole drive is one stretch: one action, from state 0 to 3
    paused, summary = segment(_drive_on(), LINE, None, replace(options, infer_by="pauses"))
    assert paused[["state", "next_state"]].to_numpy().tolist() == [[0, 3]]
    assert summary.cut_at_state_changes == []
    with pytest.raises(
        StepsError, match=r"^infer_by='bumps' must be one of auto, pauses, state-ch"
    ):
        SegmentOptions(infer_by="bumps")


def test_back_off_across_a_boundary_belongs_to_the_bumped_action() -> None:
    # the base touches the wall on the tick it enters state 1 (a bump), backs off into state 0
    poses = _poses([0, 100, 200, 300, 400, 500], [0.3, 0.4, 0.52, 0.45, 0.37, 0.37])
    bumps = [(200, "bump", 1.0), (400, "bump", 0.0)]
    recorded, _ = segment(poses, TWO, _events((50, "action", 0), *bumps), LITERAL)
    rows = recorded[["t_end", "state", "action", "next_state", "bumped"]].to_numpy().tolist()
    assert rows == [[400 * MS, 0, 0, 0, True]]


def test_sector() -> None:
    dx = np.array([1.0, 0.0, -1.0, 0.0, 1.0, 1.0, 1.0, -1.0])
    dy = np.array([0.0, 1.0, 0.0, -1.0, 1.0, 0.4, 0.42, -1.0])
    assert sector(dx, dy).tolist() == [0, 2, 4, 6, 1, 0, 1, 5]


def test_two_bags_are_segmented_apart() -> None:
    poses = _poses([0, 100, 200, 0, 100, 200], [0.0, 0.3, 0.7, 1.0, 0.7, 0.3])
    poses = Poses(
        poses.t, poses.x, poses.y, np.array([0, 0, 0, 1, 1, 1], np.int32), ("a", "b"), "map"
    )
    events = Events(
        np.array([10, 10], np.int64) * MS,
        np.array(["action", "action"]),
        np.array([0.0, 4.0]),
        np.array(["a", "b"]),
    )
    steps, _ = segment(poses, TWO, events, LITERAL)
    assert steps[["state", "action", "next_state", "bag"]].to_numpy().tolist() == [
        [0, 0, 1, "a"],
        [1, 4, 0, "b"],
    ]


def test_steps_file_is_plain_parquet(tmp_path: Path) -> None:
    poses = _poses(T, X)
    steps, _ = segment(poses, TWO, _events(*COMMANDS, *BUMPS, *LABELS), LITERAL)
    path = write_steps(steps, tmp_path, Provenance(STEPS.name, STEPS.version))
    table = pq.read_table(path)
    assert table.schema.names == STEPS.arrow.names
    assert table.schema.field("robot_state").type == STEPS.arrow.field("robot_state").type
    assert table.to_pandas()["action"].tolist() == [0, 0, 4]


def test_bad_action_values_are_dropped_and_counted() -> None:
    poses = _poses(T, X)
    events = _events((50, "action", 9), (60, "action", 0), *BUMPS)
    steps, summary = segment(poses, TWO, events, LITERAL)
    assert summary.bad_action_values == 1
    assert steps["t_start"].tolist()[0] == 60 * MS


def test_read_events_needs_an_events_file(tmp_path: Path) -> None:
    from metanav.core.errors import SchemaError

    poses = _poses(T, X)
    steps, _ = segment(poses, TWO, _events(*COMMANDS), LITERAL)
    write_steps(steps, tmp_path, Provenance(STEPS.name, STEPS.version))
    with pytest.raises(SchemaError, match=r"is a 'steps' file, not a 'events' file"):
        read_events(tmp_path / "steps.parquet")


def _stop_near_boundary(rest_x: float, jitter: float) -> Poses:
    """Drive +x from 0.30 m at 4 cm/s to `rest_x` (10 Hz), rest 3 s with alternating jitter."""
    drive = [*np.arange(0.30, rest_x, 0.004).tolist(), rest_x]
    rest = [rest_x + jitter * (-1) ** i for i in range(30)]
    x = drive + rest + [rest_x]
    return _poses([100 * i for i in range(len(x))], x)


@pytest.mark.parametrize(
    ("rest_x", "action", "expected"),
    [
        (0.5004, 0, 1),  # 0.4 mm past the boundary: read on the right side, despite the jitter
        (0.4996, 0, 1),  # 0.4 mm short, heading +x without a bump: it has crossed (band 3 mm)
        (0.4996, 4, 0),  # the same spot, but the boundary is behind: no crossing inferred
        (0.4900, 0, 0),  # 1 cm short: beyond the band, the read stands
    ],
)
def test_state_read_at_a_stop_on_the_boundary(rest_x: float, action: int, expected: int) -> None:
    poses = _stop_near_boundary(rest_x, jitter=0.003)
    t_last = int(poses.t[-1] // MS)
    events = _events((0, "action", action), (t_last, "action", 2))
    steps, summary = segment(poses, TWO, events)
    assert steps["next_state"].tolist()[0] == expected
    assert summary.boundary_stops == int(rest_x < 0.5 and expected == 1)


def test_bad_segment_options() -> None:
    with pytest.raises(StepsError, match=r"^rest_speed=-1 must be a number >= 0$"):
        SegmentOptions(rest_speed=-1)
    with pytest.raises(StepsError, match=r"^settle=nan must be a number >= 0$"):
        SegmentOptions(settle=float("nan"))
    with pytest.raises(StepsError, match=r"^infer_from='yaw' must be heading or displacement$"):
        SegmentOptions(infer_from="yaw")
    # an OptionError too, which names the Python argument (the CLI shows it as its flag)
    with pytest.raises(
        OptionError, match=r"^infer_by='x' must be one of auto, pauses, state-changes$"
    ) as err:
        SegmentOptions(infer_by="x")
    assert err.value.argument == "infer_by"
