"""Bad input: one-line errors naming the file and the cause; salvage; dropped rows; the CLI."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.core.errors import OptionError
from metanav.pipeline.errors import (
    BagError,
    IngestOptionError,
    NoPoseSourceError,
    TopicError,
    UnknownTypeError,
)
from metanav.pipeline.ingest.read import IngestOptions, ingest

if TYPE_CHECKING:
    from conftest import BagFactory  # the `bags` fixture's type (tests/pipeline/ingest/conftest.py)


ODOM = "nav_msgs/msg/Odometry"
T0 = 1_700_000_000_000_000_000
STEP = 50_000_000


def _odom_bag(
    bags: BagFactory,
    tmp_path: Path,
    fmt: str = "ros1",
    *,
    n: int = 30,
    xs: list[float] | None = None,
    stamps: list[int] | None = None,
) -> Path:
    ts = bags.store(fmt)
    xs = xs if xs is not None else [0.1 * i for i in range(n)]
    stamps = stamps if stamps is not None else [T0 + i * STEP for i in range(len(xs))]
    messages = [
        ("/odom", ODOM, T0 + i * STEP, bags.odometry(ts, stamp, x, 0.0, 0.0))
        for i, (x, stamp) in enumerate(zip(xs, stamps, strict=True))
    ]
    return bags.write_bag(tmp_path / f"odom_{fmt}", fmt, messages, ts)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"'.*nope\.bag' does not exist; give a ROS 1 \.bag"):
        ingest([tmp_path / "nope.bag"], tmp_path / "out")


def test_not_a_bag(tmp_path: Path) -> None:
    fake = tmp_path / "notes.bag"
    fake.write_text("hello, not a bag")
    with pytest.raises(BagError, match=r"notes\.bag' is not a ROS bag \(it starts with b'hello"):
        ingest([fake], tmp_path / "out")


def test_folder_without_metadata(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"is a folder without metadata\.yaml"):
        ingest([tmp_path], tmp_path / "out")


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_truncated_bag_fails_then_salvages(
    bags: BagFactory, tmp_path: Path, fmt: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _odom_bag(bags, tmp_path, fmt, n=3000)
    data = bag.read_bytes()
    bag.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BagError, match=r"is truncated or corrupt.*; pass salvage=True to keep"):
        ingest([bag], tmp_path / "out")
    assert not (tmp_path / "out" / "poses.parquet").exists()
    assert main(["ingest", str(bag), "-o", str(tmp_path / "out")]) == 1  # the CLI: its flag
    assert capsys.readouterr().err.endswith("; pass --salvage to keep what is readable\n")
    summary = ingest([bag], tmp_path / "out", IngestOptions(salvage=True))
    assert 0 < summary.poses_written < 3000
    (lost,) = summary.lost
    assert lost.end_ns is None
    assert lost.start_ns == T0 + (summary.poses_written - 1) * STEP
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_allclose(poses["x"], 0.1 * np.arange(len(poses)), atol=1e-12)


@pytest.mark.parametrize("fmt", ["ros1-bz2", "mcap"])
def test_corrupt_chunk_fails_with_position_then_salvages(
    bags: BagFactory, tmp_path: Path, fmt: str
) -> None:
    from metanav.pipeline.ingest.bags import open_recording

    bag = _odom_bag(bags, tmp_path, fmt, n=6000)
    with open_recording(bag) as recording:
        plan = recording.chunk_plan({"/odom"})
    assert plan is not None and len(plan.chunks) >= 3
    bad = plan.chunks[1]
    data = bytearray(bag.read_bytes())
    if fmt == "mcap":  # uncompressed records, no CRC written: break the first record's opcode
        data[bad.pos + 49] = 0
    else:  # zeros over the bz2 stream
        data[bad.pos + 200 : bad.pos + 264] = bytes(64)
    bag.write_bytes(bytes(data))
    with pytest.raises(BagError, match=rf"is corrupt at byte {bad.pos} \(the chunk of "):
        ingest([bag], tmp_path / "out", IngestOptions(pose_topic="/odom"))
    summary = ingest([bag], tmp_path / "out", IngestOptions(pose_topic="/odom", salvage=True))
    (lost,) = summary.lost
    assert (lost.start_ns, lost.end_ns, lost.byte_offset) == (bad.start_ns, bad.end_ns, bad.pos)
    assert summary.poses_written == 6000 - bad.messages


def test_no_pose_source_lists_topics(bags: BagFactory, tmp_path: Path) -> None:
    ts = bags.store("ros1")
    bag = bags.write_bag(
        tmp_path / "a",
        "ros1",
        [("/chatter", "std_msgs/msg/Int32", T0, bags.std(ts, "std_msgs/msg/Int32", 1))],
        ts,
    )
    with pytest.raises(
        NoPoseSourceError, match=r"no pose source.*'/chatter' \(std_msgs/msg/Int32, 1\)"
    ):
        ingest([bag], tmp_path / "out")


def test_missing_pose_topic_lists_topics(bags: BagFactory, tmp_path: Path) -> None:
    bag = _odom_bag(bags, tmp_path)
    with pytest.raises(
        TopicError,
        match=r"^pose_topic='/amcl_pose' is not in the recording: .*'/odom' \(nav_msgs/msg/Odom",
    ):
        ingest([bag], tmp_path / "out", IngestOptions(pose_topic="/amcl_pose"))


def test_unknown_type_says_msg_dir(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # ROS 2 sqlite3 with a type outside every typestore and no definition: give it with msg_dir
    ts = bags.store("ros2-sqlite3")
    messages = [
        ("/odom", ODOM, T0, bags.odometry(ts, T0, 0.0, 0.0, 0.0)),
        ("/mobile_base/events/bumper", bags.BUMPER, T0, bags.bumper(ts, 1, 1)),
    ]
    bag = bags.write_bag(tmp_path / "b", "ros2-sqlite3", messages, ts)
    db = next(bag.glob("*.db3"))
    import sqlite3

    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    with pytest.raises(
        UnknownTypeError,
        match=r"'kobuki_msgs/msg/BumperEvent'.*; give its definition with msg_dir=DIR "
        r"\(DIR/kobuki_msgs/msg/BumperEvent\.msg\)",
    ):
        ingest([bag], tmp_path / "out")
    assert main(["ingest", str(bag), "-o", str(tmp_path / "out")]) == 1  # the CLI: its flag
    assert "; give its definition with --msg-dir DIR (DIR/kobuki" in capsys.readouterr().err
    msgs = tmp_path / "msgs" / "kobuki_msgs" / "msg"
    msgs.mkdir(parents=True)
    (msgs / "BumperEvent.msg").write_text(bags.BUMPER_MSG)
    summary = ingest([bag], tmp_path / "out", IngestOptions(msg_dir=tmp_path / "msgs"))
    assert summary.events_by_kind == {"bump": 1}
    assert summary.poses_written == 1  # Odometry from the fallback typestore (ROS 2 Humble)
    with pytest.raises(BagError, match=r"unknown typestore 'ros3_nope'; use one of: .*ros2_humble"):
        ingest([bag], tmp_path / "out", IngestOptions(typestore="ros3_nope"))
    jazzy = IngestOptions(typestore="ros2_jazzy", msg_dir=tmp_path / "msgs")
    assert ingest([bag], tmp_path / "out", jazzy).poses_written == 1


def test_nan_duplicate_and_out_of_order_are_dropped_and_counted(
    bags: BagFactory, tmp_path: Path
) -> None:
    xs = [0.0, 1.0, math.nan, 3.0, 4.0, 5.0, 6.0]
    stamps = [T0 + k * STEP for k in (0, 1, 2, 3, 3, 2, 6)]
    bag = _odom_bag(bags, tmp_path, xs=xs, stamps=stamps)
    summary = ingest([bag], tmp_path / "out", IngestOptions(stamps="header"))
    assert summary.dropped == {"duplicate_stamp": 1, "nan": 1, "out_of_order": 1}
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_array_equal(poses["x"], [0.0, 1.0, 3.0, 6.0])


def test_several_bags_in_time_order(bags: BagFactory, tmp_path: Path) -> None:
    ts = bags.store("ros1")
    late = [
        (
            "/odom",
            ODOM,
            T0 + (10 + i) * STEP,
            bags.odometry(ts, T0 + (10 + i) * STEP, 10.0 + i, 0, 0),
        )
        for i in range(5)
    ]
    early = [
        ("/odom", ODOM, T0 + i * STEP, bags.odometry(ts, T0 + i * STEP, float(i), 0, 0))
        for i in range(5)
    ]
    a = bags.write_bag(tmp_path / "late", "ros1", late, ts)
    b = bags.write_bag(tmp_path / "early", "ros2-mcap", early, bags.store("ros2-mcap"))
    summary = ingest([a, b], tmp_path / "out")
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_array_equal(poses["x"], [0, 1, 2, 3, 4, 10, 11, 12, 13, 14])
    assert list(poses["bag"]) == [str(b)] * 5 + [str(a)] * 5
    assert [c.poses for c in summary.bags] == [5, 5]


def test_cli_exit_codes_and_messages(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _odom_bag(bags, tmp_path)
    assert main(["ingest", str(bag), "-o", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "pose source: /odom (nav_msgs/msg/Odometry)" in err
    assert "poses: 30 in frame(s) odom" in err
    assert main(["ingest", str(tmp_path / "gone.bag"), "-o", str(tmp_path / "o2")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "gone.bag' does not exist" in err
    assert not (tmp_path / "o2" / "poses.parquet").exists()
    assert main(["ingest", str(bag), "-o", str(tmp_path / "o3"), "--stamps", "x"]) == 1
    assert capsys.readouterr().err == "error: --stamps 'x' must be one of auto, header, log\n"


def test_bad_ingest_options_name_the_argument(
    bags: BagFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(IngestOptionError, match=r"^stamps='x' must be one of auto, header, log$"):
        IngestOptions(stamps="x")
    with pytest.raises(OptionError, match=r"^batch_size=0 must be at least 1$") as err:
        IngestOptions(batch_size=0)
    assert err.value.argument == "batch_size"
    bag, nowhere = _odom_bag(bags, tmp_path), tmp_path / "nowhere"
    with pytest.raises(IngestOptionError, match=r"^msg_dir='.*nowhere' is not a folder; give a"):
        ingest([bag], tmp_path / "out", IngestOptions(msg_dir=nowhere))
    assert main(["ingest", str(bag), "-o", str(tmp_path / "out"), "--msg-dir", str(nowhere)]) == 1
    assert capsys.readouterr().err.startswith(f"error: --msg-dir {str(nowhere)!r} is not a folder")


def test_bare_mcap_of_another_profile_reads_through_the_mcap_library(
    bags: BagFactory, tmp_path: Path
) -> None:
    from mcap.writer import Writer

    ts = bags.store("mcap")
    text, _ = ts.generate_msgdef(ODOM, ros_version=2)
    path = tmp_path / "other.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")  # not "ros2": rosbags refuses it
        schema = writer.register_schema(ODOM, "ros2msg", text.encode())
        channel = writer.register_channel("/odom", "cdr", schema)
        for i in range(5):
            t = T0 + i * STEP
            raw = bytes(ts.serialize_cdr(bags.odometry(ts, t, 0.5 * i, 1.0, 0.0), ODOM))
            writer.add_message(channel, log_time=t, data=raw, publish_time=t)
        writer.finish()
    from rosbags.rosbag2 import Reader, ReaderError

    with pytest.raises(ReaderError, match="Profile is not ros2"):
        Reader(path).open()
    summary = ingest([path], tmp_path / "out")
    assert summary.pose_source == "/odom"
    poses = pq.read_table(tmp_path / "out" / "poses.parquet").to_pandas()
    np.testing.assert_allclose(poses["x"], 0.5 * np.arange(5), atol=1e-12)
    np.testing.assert_array_equal(poses["t"], T0 + np.arange(5) * STEP)


def test_damaged_sqlite3_bag_says_salvage_cannot_help(bags: BagFactory, tmp_path: Path) -> None:
    bag = _odom_bag(bags, tmp_path, "ros2-sqlite3", n=300)
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    with pytest.raises(
        BagError, match=r"is truncated or corrupt: .*malformed; repair or re-record"
    ):
        ingest([bag], tmp_path / "out", IngestOptions(salvage=True))
