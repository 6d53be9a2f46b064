"""Every pose, bag and state accounted for (issue 11): the count reconciliation, the time-order
rule for outlier stamps, definitions that do not parse, and bags that give no pose."""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.rosbag1 import Writer as Writer1

from metanav.cli import main
from metanav.pipeline.errors import BagError, UnknownTypeError
from metanav.pipeline.ingest.bags import open_recording
from metanav.pipeline.ingest.read import IngestOptions, ingest

if TYPE_CHECKING:
    from conftest import BagFactory  # the `bags` fixture's type (tests/pipeline/ingest/conftest.py)

ODOM = "nav_msgs/msg/Odometry"
T0 = 1_700_000_000_000_000_000
STEP = 50_000_000
DAY = 86_400 * 10**9


def _odom_bag(
    bags: BagFactory, path: Path, fmt: str, n: int, stamps: list[int] | None = None
) -> Path:
    ts = bags.store(fmt)
    stamps = stamps if stamps is not None else [T0 + i * STEP for i in range(n)]
    messages = [
        ("/odom", ODOM, T0 + i * STEP, bags.odometry(ts, stamp, 0.01 * i, 0.0, 0.0))
        for i, stamp in enumerate(stamps)
    ]
    return bags.write_bag(path, fmt, messages, ts)


def test_an_intact_bag_reconciles_exactly(bags: BagFactory, tmp_path: Path, fmt: str) -> None:
    summary = ingest([_odom_bag(bags, tmp_path / "a", fmt, 40)], tmp_path / "out")
    (odom,) = summary.reconciliation
    assert (odom.topic, odom.indexed, odom.read, odom.lost, odom.exact) == (
        "/odom",
        40,
        40,
        {},
        True,
    )
    assert summary.inexact() == ()


def test_rows_missing_from_a_sqlite3_bag_are_reported(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _odom_bag(bags, tmp_path / "a", "ros2-sqlite3", 200)
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:  # metadata.yaml still counts 200
        db.execute("DELETE FROM messages WHERE id IN (10, 11, 150)")
    summary = ingest([bag], tmp_path / "out")
    assert summary.poses_written == 197
    (odom,) = summary.inexact()
    assert (odom.indexed, odom.read, odom.lost) == (200, 197, {"missing": 3})
    provenance = pq.read_metadata(tmp_path / "out" / "poses.parquet").metadata[b"metanav"]
    assert b'"lost": {"missing": 3}' in provenance
    assert main(["ingest", str(bag), "-o", str(tmp_path / "cli")]) == 0
    line = f"not exact: '/odom' in {str(bag)!r}: indexed 200 = read 197 + lost 3 (3 missing)"
    assert line in capsys.readouterr().err.splitlines()


def _chunk_after(path: Path, pos: int) -> int:
    """Where the record after the one at ``pos`` starts (a ROS 1 chunk's first index record)."""
    data = path.read_bytes()
    (hlen,) = struct.unpack_from("<I", data, pos)
    (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
    return pos + 8 + hlen + dlen


@pytest.mark.parametrize("damage", ["chunk", "index"])
def test_a_damaged_ros1_chunk_is_counted(bags: BagFactory, tmp_path: Path, damage: str) -> None:
    bag = _odom_bag(bags, tmp_path / "a", "ros1", 3000)
    with open_recording(bag) as recording:
        plan = recording.chunk_plan({"/odom"})
    assert plan is not None and len(plan.chunks) >= 2
    bad = plan.chunks[1]
    data = bytearray(bag.read_bytes())
    if damage == "chunk":  # zeros over the records of the (uncompressed) chunk
        data[bad.pos + 400 : bad.pos + 4496] = bytes(4096)
        cause = f"unreadable chunk at byte {bad.pos}"
    else:  # zeros over the header of the index record after the chunk: no message listed
        index = _chunk_after(bag, bad.pos)
        data[index + 4 : index + 30] = bytes(26)
        cause = f"unlisted in the index at byte {bad.pos}"
    bag.write_bytes(bytes(data))
    corrupt = rf"is corrupt at byte {bad.pos} \(the chunk of .*salvage=True"
    with pytest.raises(BagError, match=corrupt):
        ingest([bag], tmp_path / "out")
    summary = ingest([bag], tmp_path / "out", IngestOptions(salvage=True))
    assert summary.poses_written == 3000 - bad.messages
    (odom,) = summary.reconciliation
    assert (odom.indexed, odom.read, odom.lost) == (
        3000,
        3000 - bad.messages,
        {cause: bad.messages},
    )
    (lost,) = summary.lost
    assert lost.messages == (("/odom", bad.messages),)


def test_outlier_stamps_go_and_the_stream_stays(bags: BagFactory, tmp_path: Path, fmt: str) -> None:
    stamps = [T0 + i * STEP for i in range(100)]
    stamps[40] += 388 * DAY  # a flipped high bit
    stamps[70] = 0  # a zeroed stamp
    stamps[71] = 0
    summary = ingest([_odom_bag(bags, tmp_path / "a", fmt, 100, stamps)], tmp_path / "out")
    assert summary.dropped == {"outlier_stamp": 3}
    assert summary.poses_written == 97
    t = pq.read_table(tmp_path / "out" / "poses.parquet")["t"].to_numpy()
    expected = [T0 + i * STEP for i in range(100) if i not in (40, 70, 71)]
    np.testing.assert_array_equal(t, expected)


def test_a_real_jump_of_the_clock_is_kept(bags: BagFactory, tmp_path: Path) -> None:
    stamps = [T0 + i * STEP + (3600 * 10**9 if i >= 50 else 0) for i in range(100)]
    summary = ingest([_odom_bag(bags, tmp_path / "a", "ros1", 100, stamps)], tmp_path / "out")
    assert summary.dropped == {}
    assert summary.poses_written == 100


def _bag_with_bad_definition(bags: BagFactory, path: Path, topic: str, msgtype: str) -> Path:
    ts = bags.store("ros1")
    path = path.with_suffix(".bag")
    with Writer1(path) as writer:
        odom = writer.add_connection("/odom", ODOM, typestore=ts)
        bad = writer.add_connection(
            topic, msgtype, msgdef="int32 data\n{{{{ not a definition\n", md5sum="0" * 32
        )
        for i in range(20):
            writer.write(
                odom,
                T0 + i * STEP,
                ts.serialize_ros1(bags.odometry(ts, T0 + i * STEP, 0.0, 0.0, 0.0), ODOM),
            )
        writer.write(bad, T0, b"\x01\x00\x00\x00")
    return path


def test_a_definition_that_does_not_parse_matters_only_if_read(
    bags: BagFactory, tmp_path: Path
) -> None:
    unread = _bag_with_bad_definition(bags, tmp_path / "a", "/diagnostics", "my_msgs/msg/Diag")
    summary = ingest([unread], tmp_path / "out")
    assert summary.poses_written == 20
    read = _bag_with_bad_definition(bags, tmp_path / "b", "/decision/action", "my_msgs/msg/Command")
    with pytest.raises(UnknownTypeError) as caught:
        ingest([read], tmp_path / "out")
    message = str(caught.value)
    assert message == (
        f"{str(read)!r}: the bag's definition of 'my_msgs/msg/Command' (topic "
        "'/decision/action') does not parse (it cannot be parsed at character 36); give it "
        "with msg_dir=DIR"
    )


def test_a_bag_that_gives_no_pose_is_named(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ts = bags.store("ros1")
    odom = _odom_bag(bags, tmp_path / "a", "ros1", 30)
    later = T0 + 3600 * 10**9
    tf_only = bags.write_bag(
        tmp_path / "tf",
        "ros1",
        [
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                later + i * STEP,
                bags.tf_message(ts, later + i * STEP, [("world", "robot", 0.1 * i, 0, 0, 0)]),
            )
            for i in range(10)
        ],
        ts,
    )
    summary = ingest([odom, tf_only], tmp_path / "out")
    assert [b.poses for b in summary.bags] == [30, 0]
    assert any(
        w.startswith(f"{str(tf_only)!r} gave no pose: it has no '/odom' (the pose source")
        for w in summary.warnings
    )


def test_a_connection_header_without_its_type_is_one_line(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the issue's `KeyError: 'type'` in the ROS 1 connection catalogue: the field name damaged
    ts = bags.store("ros1")
    messages = [
        ("/odom", ODOM, T0 + i * STEP, bags.odometry(ts, T0, 0.1 * i, 0, 0)) for i in range(5)
    ]
    bag = bags.write_bag(tmp_path / "a", "ros1", messages, ts)
    data = bag.read_bytes()
    assert data.count(b"type=") >= 1
    bag.write_bytes(data.replace(b"type=", b"typx="))  # same length: only the name is lost
    with pytest.raises(BagError, match=r"the header of connection 0 has no 'type'; pass salvage"):
        ingest([bag], tmp_path / "out")
    assert main(["ingest", str(bag), "-o", str(tmp_path / "cli")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no 'type'; pass --salvage" in err
