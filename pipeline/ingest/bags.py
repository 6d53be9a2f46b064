"""Open any recording: a ROS 1 ``.bag``, a ROS 2 bag folder (``metadata.yaml`` with ``.db3`` or
``.mcap`` files) or a bare ``.mcap``, and stream its raw messages.

The format is told by the file's magic bytes, not its name. ROS 2 bags and MCAP files are
opened with rosbags' readers; their chunks are then read whole by
:mod:`metanav.pipeline.ingest.chunks` where the MCAP message indexes allow it (else through rosbags,
message by message). A ROS 1 bag's connections and chunk infos are read from its index section here,
and its chunks by :mod:`metanav.pipeline.ingest.chunks` too: rosbags' ROS 1 reader loads the whole
per-message index into memory (it is used only for a bag whose chunks overlap in time). A bare MCAP
that rosbags refuses (another profile, or no ``.mcap`` suffix) and damaged files under ``salvage``
go through a sequential scan instead (:mod:`metanav.pipeline.ingest.salvage`: the ``mcap`` library's
stream reader, or a scan of the ROS 1 records), which keeps whatever is readable and records the
stretches it lost.

Message definitions come from the bag itself, then from ``msg_dir``, then from a standard
typestore (:mod:`metanav.pipeline.ingest.typestores`).
"""

from __future__ import annotations

import heapq
import sqlite3
import struct
from collections.abc import Iterator, Sequence
from contextlib import suppress
from pathlib import Path
from typing import TYPE_CHECKING, Any

import apsw
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1 import ReaderError as ReaderError1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2 import ReaderError as ReaderError2
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from metanav.pipeline.errors import BagError
from metanav.pipeline.ingest.chunks import (
    ChunkPlan,
    LostRange,
    mcap_plan,
    read_blocks,
    ros1_connections,
    ros1_plan,
)
from metanav.pipeline.ingest.recording import (
    RawMessage,
    Recording,
    TopicInfo,
    nothing_to_close,
    ros1_catalogue,
)
from metanav.pipeline.ingest.salvage import open_mcap_stream, open_ros1_salvage
from metanav.pipeline.ingest.typestores import (
    Encoding,
    build_typestore,
    fallback_store,
    types_from_msg_dir,
)

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = [
    "Encoding",
    "LostRange",
    "RawMessage",
    "Recording",
    "TopicInfo",
    "merged_messages",
    "open_recording",
    "ros1_catalogue",
]

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_FORMS = "a ROS 1 .bag, a ROS 2 bag folder (with metadata.yaml) or a .mcap file"
#: What rosbags' readers (and the sqlite3 and decompression libraries under them) raise on a
#: damaged file: each becomes our one-line error naming the file and the cause.
_READ_ERRORS = (
    ReaderError1,
    ReaderError2,
    SerdeError,
    TypesysError,
    OSError,
    ValueError,
    struct.error,
    EOFError,
    KeyError,
    IndexError,
    RuntimeError,
    apsw.Error,
    sqlite3.Error,
)


def merged_messages(
    streams: Sequence[Iterator[RawMessage]],
) -> Iterator[tuple[int, int, str, bytes]]:
    """Merge per-bag streams by log time: ``(t, bag index, topic, raw)`` (bags in time order)."""
    tagged = [_tagged(i, s) for i, s in enumerate(streams)]
    return tagged[0] if len(tagged) == 1 else heapq.merge(*tagged)


def _tagged(index: int, stream: Iterator[RawMessage]) -> Iterator[tuple[int, int, str, bytes]]:
    for t, topic, raw in stream:
        yield t, index, topic, raw


def open_recording(
    path: Path, *, typestore: str | None = None, msg_dir: Path | None = None, salvage: bool = False
) -> Recording:
    """Open one recording, or raise :class:`BagError` naming the file and the cause."""
    path = Path(path)
    if not path.exists():
        msg = f"{str(path)!r} does not exist; give {_FORMS}"
        raise BagError(msg)
    extra = types_from_msg_dir(msg_dir) if msg_dir is not None else {}
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            msg = (
                f"{str(path)!r} is a folder without metadata.yaml (not a ROS 2 bag); give {_FORMS}"
            )
            raise BagError(msg)
        fallback = fallback_store(path, typestore, ros1=False)
        return _open_rosbags(path, Reader2, "ros2", fallback, extra, salvage=salvage)
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError as err:
        msg = f"cannot read {str(path)!r}: {err.strerror}"
        raise BagError(msg) from err
    fallback = fallback_store(path, typestore, ros1=head.startswith(_ROS1_MAGIC))
    if head.startswith(_ROS1_MAGIC):
        return _open_ros1(path, fallback, extra, salvage=salvage)
    if head.startswith(_MCAP_MAGIC):
        if path.suffix == ".mcap":
            with suppress(BagError):
                return _open_rosbags(path, Reader2, "mcap", fallback, extra, salvage=False)
        return open_mcap_stream(path, fallback, extra, salvage)
    if head.startswith(_SQLITE_MAGIC) and path.suffix == ".db3":
        return _open_rosbags(path, Reader2, "ros2", fallback, extra, salvage=salvage)
    msg = f"{str(path)!r} is not a ROS bag (it starts with {head[:13]!r}); give {_FORMS}"
    raise BagError(msg)


def _damaged(
    path: Path, err: BaseException, where: str = "", *, salvageable: bool = True
) -> BagError:
    cause = str(err).strip().rstrip(".") or type(err).__name__
    at = f" {where}" if where else ""
    fix = (
        "pass salvage=True to keep what is readable"
        if salvageable
        else "repair or re-record it (salvage=True reads damaged ROS 1 bags and MCAP files only)"
    )
    return BagError(f"{str(path)!r} is truncated or corrupt{at}: {cause}; {fix}")


def _open_rosbags(
    path: Path,
    reader_type: Any,
    kind: str,
    fallback: Typestore,
    extra: Typesdict,
    *,
    salvage: bool,
) -> Recording:
    reader = reader_type(path)
    try:
        reader.open()
    except FileNotFoundError as err:
        msg = f"{str(path)!r} is incomplete: {err}"
        raise BagError(msg) from err
    except _READ_ERRORS as err:
        if salvage and kind == "ros1":
            return open_ros1_salvage(path, fallback, extra)
        mcap = kind == "mcap" or _storage(path) == "mcap"
        if salvage and mcap:
            return open_mcap_stream(_mcap_file(path), fallback, extra, True)
        raise _damaged(path, err, salvageable=mcap) from err
    connections = reader.connections
    fmt = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
    definitions = [
        (c.msgtype, fmt[c.msgdef.format], c.msgdef.data)
        for c in connections
        if c.msgdef.format in fmt
    ]
    store, unparsed = build_typestore(
        definitions, fallback, extra, path, {c.msgtype for c in connections}
    )
    topics: dict[str, TopicInfo] = {}
    for c in connections:
        known = topics.get(c.topic)
        topics[c.topic] = TopicInfo(
            c.topic, c.msgtype, c.msgcount + (known.messages if known else 0)
        )
    by_topic: dict[str, list[Any]] = {}
    for c in connections:
        by_topic.setdefault(c.topic, []).append(c)

    def stream(wanted: set[str]) -> Iterator[RawMessage]:
        chosen = [c for t in sorted(wanted) for c in by_topic.get(t, [])]
        if not chosen:
            return
        try:
            for connection, t, raw in reader.messages(connections=chosen):
                yield t, connection.topic, raw
        except _READ_ERRORS as err:
            raise _damaged(path, err, "while reading messages") from err

    start = reader.start_time if connections else 0
    end = reader.end_time if connections else 0
    encoding: Encoding = "ros1" if kind == "ros1" else "cdr"
    storage = reader.storage
    if hasattr(storage, "storages"):  # a ROS 2 folder: chunk reading for one mcap file only
        storage = storage.storages[0] if len(storage.storages) == 1 else None
    planner = None
    if storage is not None and hasattr(storage, "chunks"):
        mcap = storage

        def planner(wanted: set[str]) -> ChunkPlan | None:
            return mcap_plan(Path(mcap.path), mcap, wanted)

    recording = Recording(
        path=path,
        kind=kind,
        encoding=encoding,
        topics=topics,
        typestore=store,
        stream=stream,
        start_ns=start,
        end_ns=end,
        close=reader.close,
        planner=planner,
    )
    recording.unparsed = unparsed
    return recording


def _open_ros1(path: Path, fallback: Typestore, extra: Typesdict, *, salvage: bool) -> Recording:
    """A ROS 1 bag: connections and chunk infos from its index section, messages chunk by
    chunk (rosbags' reader, which holds the whole message index in memory, only where the
    chunks overlap in time)."""
    try:
        connections, chunk_infos = ros1_connections(path)
    except _READ_ERRORS as err:
        if salvage:
            return open_ros1_salvage(path, fallback, extra)
        raise _damaged(path, err) from err
    counts: dict[int, int] = {}
    for _, _, _, per_conn in chunk_infos:
        for conn, n in per_conn.items():
            counts[conn] = counts.get(conn, 0) + n
    try:
        topic_of, topics, store, unparsed = ros1_catalogue(
            path, connections, counts, fallback, extra
        )
    except BagError:
        if salvage:
            return open_ros1_salvage(path, fallback, extra)
        raise

    lost: list[LostRange] = []  # the recording's, once made

    def planner(wanted: set[str]) -> ChunkPlan | None:
        chosen = {c: t for c, t in topic_of.items() if t in wanted}
        return ros1_plan(path, chunk_infos, chosen) if chosen else None

    def stream(wanted: set[str]) -> Iterator[RawMessage]:
        if not any(t in wanted for t in topic_of.values()):
            return
        plan = planner(wanted)
        if plan is None:
            yield from _rosbags_ros1(path, wanted)
            return
        try:
            for block in read_blocks(plan, 4096, lost=lost if salvage else None):
                ends = (block.starts + block.lengths).tolist()
                data = block.buf
                for t, cid, start, end in zip(
                    block.t_log.tolist(),
                    block.ids.tolist(),
                    block.starts.tolist(),
                    ends,
                    strict=True,
                ):
                    yield t, topic_of[cid], data[start:end].tobytes()
        except _READ_ERRORS as err:
            raise _damaged(path, err, "while reading messages") from err

    starts = [s for _, s, _, _ in chunk_infos]
    ends = [e for _, _, e, _ in chunk_infos]
    recording = Recording(
        path=path,
        kind="ros1",
        encoding="ros1",
        topics=topics,
        typestore=store,
        stream=stream,
        start_ns=min(starts, default=0),
        end_ns=max(ends, default=0),
        close=nothing_to_close,
        planner=planner,
    )
    recording.lost = lost
    recording.unparsed = unparsed
    return recording


def _rosbags_ros1(path: Path, wanted: set[str]) -> Iterator[RawMessage]:
    reader = Reader1(path)
    try:
        reader.open()
        chosen = [c for c in reader.connections if c.topic in wanted]
        if chosen:
            for connection, t, raw in reader.messages(connections=chosen):
                yield t, connection.topic, raw
    except _READ_ERRORS as err:
        raise _damaged(path, err, "while reading messages") from err
    finally:
        with suppress(Exception):
            reader.close()


def _storage(path: Path) -> str | None:
    if path.is_dir():
        return "mcap" if any(path.glob("*.mcap")) else "sqlite3"
    return None


def _mcap_file(path: Path) -> Path:
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            msg = f"{str(path)!r}: salvage reads a ROS 2 bag of one .mcap file; it has {len(files)}"
            raise BagError(msg)
        return files[0]
    return path
