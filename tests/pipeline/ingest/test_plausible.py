"""Pose plausibility: a pose that jumps faster than a ground robot is flagged and counted, or
dropped, and the stream around it is kept."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.pipeline.errors import IngestOptionError
from metanav.pipeline.ingest.plausible import TOLERANCE, JumpCheck
from metanav.pipeline.ingest.read import IngestOptions, ingest

if TYPE_CHECKING:
    from conftest import BagFactory  # the `bags` fixture's type (tests/pipeline/ingest/conftest.py)

ODOM = "nav_msgs/msg/Odometry"
T0 = 1_700_000_000_000_000_000
STEP = 50_000_000  # 20 Hz


def _walk(n: int, flipped: int | None = None) -> list[float]:
    """x of a robot driving at 0.5 m/s (2.5 cm a tick); ``flipped``: that pose's x doubled
    and then some, as a bit flip in the exponent would make it."""
    xs = [1.0 + 0.025 * i for i in range(n)]
    if flipped is not None:
        xs[flipped] = xs[flipped] * 2.0 + 3.0
    return xs


def test_jumps_by_hand() -> None:
    second = 1_000_000_000
    t = np.array([0, second, 2 * second, 3 * second], dtype=np.int64)
    # 1 m/s, then 7 m in a second (over 5 m/s x 1 s + 0.1 m), then 6 m back to the line
    x = np.array([0.0, 1.0, 8.0, 2.0])
    y = np.zeros(4)
    bag = np.zeros(4, dtype=np.int32)
    flag = JumpCheck(max_speed=5.0)
    assert not flag.check(t, x, y, bag).any()  # flagged, not dropped
    assert flag.flagged == 2  # the jump out and the jump back
    drop = JumpCheck(max_speed=5.0, drop=True)
    # dropping: pose 2 jumps; pose 3 is judged against pose 1: 1 m in 2 s, plausible
    np.testing.assert_array_equal(drop.check(t, x, y, bag), [False, False, True, False])
    assert drop.flagged == 1
    # across batches: the next batch is judged against the last pose kept (2.0 at 3 s)
    more = drop.check(
        np.array([4 * second]), np.array([2.0 + 5.0 + TOLERANCE + 0.01]), y[:1], bag[:1]
    )
    assert more.tolist() == [True]
    # another bag has its own last pose
    other = drop.check(np.array([5 * second]), np.array([100.0]), y[:1], np.array([1]))
    assert other.tolist() == [False]


def test_a_flipped_coordinate_is_flagged_then_dropped(bags: BagFactory, tmp_path: Path) -> None:
    ts = bags.store("ros1")
    xs = _walk(200, flipped=120)
    messages = [
        ("/odom", ODOM, T0 + i * STEP, bags.odometry(ts, T0 + i * STEP, x, 0.0, 0.0))
        for i, x in enumerate(xs)
    ]
    bag = bags.write_bag(tmp_path / "flip", "ros1", messages, ts)
    kept = ingest([bag], tmp_path / "kept")
    # by default every pose stays; the jump out and the jump back are counted and warned of
    assert (kept.poses_written, kept.jumps, kept.dropped) == (200, 2, {})
    assert any("2 pose(s) jump faster than max_speed=5 m/s" in w for w in kept.warnings)
    dropped = ingest([bag], tmp_path / "dropped", IngestOptions(drop_jumps=True))
    assert (dropped.poses_written, dropped.jumps, dropped.dropped) == (
        199,
        1,
        {"implausible_jump": 1},
    )
    x = pq.read_table(tmp_path / "dropped" / "poses.parquet").column("x").to_numpy()
    np.testing.assert_allclose(x, np.delete(np.array(_walk(200)), 120))


def test_max_speed_is_checked_and_named(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(IngestOptionError, match=r"^max_speed=0\.0 must be a speed in m/s above 0$"):
        IngestOptions(max_speed=0.0)
    ts = bags.store("ros1")
    messages = [("/odom", ODOM, T0, bags.odometry(ts, T0, 0.0, 0.0, 0.0))]
    bag = bags.write_bag(tmp_path / "one", "ros1", messages, ts)
    assert main(["ingest", str(bag), "-o", str(tmp_path / "o"), "--max-speed", "-1"]) == 1
    assert capsys.readouterr().err == "error: --max-speed -1.0 must be a speed in m/s above 0\n"
