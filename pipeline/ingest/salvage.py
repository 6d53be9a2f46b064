"""Sequential readers for what rosbags' indexed readers cannot open: a damaged (truncated or
corrupt) ROS 1 bag or MCAP file under ``salvage``, and a bare MCAP of another profile.

They walk the file's records from the start, so they need no index or summary at the end. Each
reader makes two passes: one to learn the connections (and where the damage is), one to stream
the messages. A stretch that cannot be read is recorded as a :class:`LostRange`: from the last
message read before it to the first read after it (``None``: to the end of the file), with the
byte offset where reading failed.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from metanav.pipeline.errors import BagError
from metanav.pipeline.ingest.chunks import LostRange, decompress_chunk, header_fields
from metanav.pipeline.ingest.recording import RawMessage, Recording, TopicInfo, ros1_catalogue
from metanav.pipeline.ingest.typestores import Encoding, build_typestore, full_msgtype

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = ["open_mcap_stream", "open_ros1_salvage"]

_OP_MSG, _OP_CHUNK, _OP_CONN = 0x02, 0x05, 0x07


class _Damage:
    """Collects lost stretches; the end of an open one is the next message read."""

    def __init__(self, bag: str) -> None:
        self.bag = bag
        self.lost: list[LostRange] = []
        self.last_t: int | None = None
        self._open: tuple[int | None, int, str] | None = None

    def fail(self, offset: int, reason: str) -> None:
        if self._open is None:
            self._open = (self.last_t, offset, reason)

    def seen(self, t: int) -> None:
        if self._open is not None:
            start, offset, reason = self._open
            self.lost.append(LostRange(self.bag, start, t, offset, reason))
            self._open = None
        self.last_t = t

    def finish(self) -> None:
        if self._open is not None:
            start, offset, reason = self._open
            self.lost.append(LostRange(self.bag, start, None, offset, reason))
            self._open = None


def _scan_ros1(
    path: Path,
    wanted: set[int] | None,
    connections: dict[int, dict[str, bytes]],
    damage: _Damage,
) -> Iterator[tuple[int, int, bytes]]:
    """``(t, connection id, raw)`` of the wanted connections (None: all), in file order."""
    with path.open("rb") as stream:
        stream.seek(13)  # the version line
        while True:
            offset = stream.tell()
            head = stream.read(4)
            if not head:
                break
            try:
                (hlen,) = struct.unpack("<I", head)
                header = stream.read(hlen)
                (dlen,) = struct.unpack("<I", stream.read(4))
                data = stream.read(dlen)
                complete = len(header) == hlen and len(data) == dlen
                fields = header_fields(header)
                op = fields.get("op", b"\x00")[0]
            except (struct.error, IndexError, UnicodeDecodeError):
                damage.fail(offset, "truncated record")
                break
            if op == _OP_CONN and complete:
                connections.setdefault(struct.unpack("<I", fields["conn"])[0], header_fields(data))
            elif op == _OP_CHUNK:
                try:
                    inner = decompress_chunk(fields.get("compression", b"none"), data, complete)
                except (OSError, ValueError, RuntimeError, EOFError) as err:
                    damage.fail(offset, f"unreadable chunk: {err}")
                    continue
                yield from _chunk_messages(inner, wanted, connections, damage, offset)
                if not complete:
                    damage.fail(offset, "truncated chunk")
            if not complete:
                damage.fail(offset, "truncated record")
                break
    damage.finish()


def _chunk_messages(
    inner: bytes,
    wanted: set[int] | None,
    connections: dict[int, dict[str, bytes]],
    damage: _Damage,
    offset: int,
) -> Iterator[tuple[int, int, bytes]]:
    pos = 0
    while pos + 4 <= len(inner):
        (hlen,) = struct.unpack_from("<I", inner, pos)
        if pos + 8 + hlen > len(inner):
            damage.fail(offset, "truncated chunk")
            return
        fields = header_fields(inner[pos + 4 : pos + 4 + hlen])
        (dlen,) = struct.unpack_from("<I", inner, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > len(inner):
            damage.fail(offset, "truncated chunk")
            return
        op = fields.get("op", b"\x00")[0]
        if op == _OP_MSG:
            conn = struct.unpack("<I", fields["conn"])[0]
            sec, nsec = struct.unpack("<II", fields["time"])
            t = sec * 1_000_000_000 + nsec
            damage.seen(t)
            if wanted is None or conn in wanted:
                yield t, conn, inner[start : start + dlen]
        elif op == _OP_CONN:
            conn = struct.unpack("<I", fields["conn"])[0]
            connections.setdefault(conn, header_fields(inner[start : start + dlen]))
        pos = start + dlen


def open_ros1_salvage(path: Path, fallback: Typestore, extra: Typesdict) -> Recording:
    """A damaged ROS 1 bag, read record by record."""
    connections: dict[int, dict[str, bytes]] = {}
    damage = _Damage(str(path))
    counts: dict[int, int] = {}
    first = last = None
    for t, conn, _ in _scan_ros1(path, None, connections, damage):
        counts[conn] = counts.get(conn, 0) + 1
        first = t if first is None else min(first, t)
        last = t if last is None else max(last, t)
    complete = {c: f for c, f in connections.items() if "topic" in f and "type" in f}
    topic_of, topics, store, unparsed = ros1_catalogue(path, complete, counts, fallback, extra)

    def stream(wanted: set[str]) -> Iterator[RawMessage]:
        ids = {c for c, topic in topic_of.items() if topic in wanted}
        for t, conn, raw in _scan_ros1(path, ids, {}, _Damage(str(path))):
            yield t, topic_of[conn], raw

    return _scanned(
        path,
        "ros1",
        "ros1",
        topics=topics,
        store=store,
        stream=stream,
        span=(first, last),
        damage=damage,
        unparsed=unparsed,
    )


def _scanned(
    path: Path,
    kind: str,
    encoding: Encoding,
    *,
    topics: dict[str, TopicInfo],
    store: Typestore,
    stream: Callable[[set[str]], Iterator[RawMessage]],
    span: tuple[int | None, int | None],
    damage: _Damage,
    unparsed: dict[str, str],
) -> Recording:
    """The recording a sequential scan read: what it lost, and whether the counts are the
    file's own (only when nothing was lost: else the scan counted only what it could read)."""
    recording = Recording(
        path=path,
        kind=kind,
        encoding=encoding,
        topics=topics,
        typestore=store,
        stream=stream,
        start_ns=span[0] or 0,
        end_ns=span[1] or 0,
        close=lambda: None,
    )
    recording.lost = damage.lost
    recording.indexed = not damage.lost
    recording.unparsed = unparsed
    return recording


def _mcap_records(stream: IO[bytes], damage: _Damage) -> Iterator[Any]:
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader

    reader = StreamReader(stream, skip_magic=False, record_size_limit=1 << 31)
    try:
        yield from reader.records
    except (McapError, EOFError, struct.error, ValueError, OSError, RuntimeError, KeyError) as err:
        damage.fail(stream.tell(), f"{type(err).__name__}: {err}".rstrip(": "))
    damage.finish()


def open_mcap_stream(path: Path, fallback: Typestore, extra: Typesdict, salvage: bool) -> Recording:
    """An MCAP file read sequentially with the ``mcap`` library."""
    from mcap.records import Channel, Message, Schema

    damage = _Damage(str(path))
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    counts: dict[int, int] = {}
    first = last = None
    with path.open("rb") as stream:
        for record in _mcap_records(stream, damage):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                damage.seen(record.log_time)
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)
    if damage.lost and not salvage:
        where = damage.lost[0]
        msg = (
            f"{str(path)!r} is truncated or corrupt at byte {where.byte_offset}: {where.reason}; "
            "pass salvage=True to keep what is readable"
        )
        raise BagError(msg)
    encodings = {c.message_encoding for c in channels.values()}
    if not encodings <= {"cdr", "ros1"} or len(encodings) > 1:
        msg = f"{str(path)!r}: MCAP message encodings {sorted(encodings)!r} are not cdr or ros1"
        raise BagError(msg)
    encoding: Encoding = "ros1" if encodings == {"ros1"} else "cdr"
    forms = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl", "omgidl": "idl"}
    type_of = {
        c.id: full_msgtype(schemas[c.schema_id].name)
        if c.schema_id in schemas
        else "unknown/msg/Unknown"
        for c in channels.values()
    }
    definitions = [
        (type_of[c.id], forms[s.encoding], s.data.decode(errors="replace"))
        for c in channels.values()
        if (s := schemas.get(c.schema_id)) is not None and s.encoding in forms
    ]
    store, unparsed = build_typestore(definitions, fallback, extra, path, set(type_of.values()))
    topics: dict[str, TopicInfo] = {}
    for c in channels.values():
        known = topics.get(c.topic)
        total = counts.get(c.id, 0) + (known.messages if known else 0)
        topics[c.topic] = TopicInfo(c.topic, type_of[c.id], total)

    def stream_messages(wanted: set[str]) -> Iterator[RawMessage]:
        ids = {c.id: c.topic for c in channels.values() if c.topic in wanted}
        with path.open("rb") as stream:
            for record in _mcap_records(stream, _Damage(str(path))):
                if isinstance(record, Message) and record.channel_id in ids:
                    yield record.log_time, ids[record.channel_id], bytes(record.data)

    return _scanned(
        path,
        "mcap",
        encoding,
        topics=topics,
        store=store,
        stream=stream_messages,
        span=(first, last),
        damage=damage,
        unparsed=unparsed,
    )
