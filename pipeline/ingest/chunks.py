"""Whole-chunk reading of a pose topic, for speed: ROS 1 chunks and MCAP chunks are read,
decompressed and sliced by their own indexes, so that no Python object is made per message.

A ROS 1 bag's chunk is followed by one index record per connection, listing each message's time
and offset inside the decompressed chunk; an MCAP chunk has one MessageIndex record per channel,
listing (log time, offset). Both are read with ``numpy.frombuffer`` and give the offsets of the
message payloads in the chunk: :class:`Block` holds a run of chunks and these offsets, and
:func:`metanav.pipeline.ingest.posemsgs.decode_pose_block` decodes the poses from it directly.

Used when every chunk holds messages in time order one after the other (no two chunks overlap
in time) and the index records are there; otherwise :func:`ros1_plan`/:func:`mcap_plan` return
None and ingest reads message by message through rosbags (same result, slower).

rosbags' ROS 1 reader keeps the whole per-message index in memory, so the ROS 1 plan reads the
bag's connections and chunk infos itself (the records at ``index_pos``): memory stays bounded.
"""

from __future__ import annotations

import bz2
import itertools
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame  # type: ignore[import-untyped]
import numpy as np
from numpy.typing import NDArray

from metanav.pipeline.errors import BagError
from metanav.pipeline.ingest.posemsgs import words

__all__ = [
    "Block",
    "ChunkPlan",
    "decompress_chunk",
    "header_fields",
    "mcap_plan",
    "read_blocks",
    "ros1_connections",
    "ros1_plan",
]

_PAD = bytes(64)
_CHUNK_ERRORS = (OSError, ValueError, EOFError, RuntimeError, struct.error, IndexError, KeyError)


class LostRange(NamedTuple):
    """A stretch of a damaged recording that could not be read (``end_ns`` None: to the end),
    and, where the bag's index tells, the messages lost in it per topic (None: not known)."""

    bag: str
    start_ns: int | None
    end_ns: int | None
    byte_offset: int
    reason: str
    messages: tuple[tuple[str, int], ...] | None = None  #: (topic, messages lost)


class Block(NamedTuple):
    """Messages of one topic over several chunks: payload offsets and lengths in ``buf``."""

    buf: NDArray[np.uint8]
    starts: NDArray[np.int64]
    lengths: NDArray[np.int64]
    t_log: NDArray[np.int64]
    ids: NDArray[np.int64]  # the connection (ROS 1) or channel (MCAP) of each message


_Part = tuple[
    bytes, "NDArray[np.int64]", "NDArray[np.int64]", "NDArray[np.int64]", "NDArray[np.int64]"
]


class _Chunk(NamedTuple):
    pos: int  # where the chunk record starts
    start_ns: int
    end_ns: int
    messages: int  # of the wanted connections
    counts: dict[int, int]  # messages per wanted connection or channel (the chunk's own count)


class ChunkPlan(NamedTuple):
    """The chunks holding a topic, in time order, and how to read them."""

    path: Path
    kind: str  # "ros1" or "mcap"
    chunks: list[_Chunk]
    ids: frozenset[int]
    topics: dict[int, str]  # connection or channel id -> topic
    extra: Any  # mcap: the chunk infos by position


def header_fields(header: bytes) -> dict[str, bytes]:
    """A ROS 1 record header (or connection header) as ``name -> value`` bytes."""
    fields: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (size,) = struct.unpack_from("<I", header, pos)
        name, _, value = header[pos + 4 : pos + 4 + size].partition(b"=")
        fields[name.decode()] = value
        pos += 4 + size
    return fields


def _record(stream: Any) -> tuple[dict[str, bytes], bytes]:
    (hlen,) = struct.unpack("<I", stream.read(4))
    header = stream.read(hlen)
    (dlen,) = struct.unpack("<I", stream.read(4))
    data = stream.read(dlen)
    if len(header) != hlen or len(data) != dlen:
        msg = "truncated record"
        raise EOFError(msg)
    return header_fields(header), data


def _time(value: bytes) -> int:
    sec, nsec = struct.unpack("<II", value)
    return int(sec * 1_000_000_000 + nsec)


def ros1_connections(
    path: Path,
) -> tuple[dict[int, dict[str, bytes]], list[tuple[int, int, int, dict[int, int]]]]:
    """A closed ROS 1 bag's connections (id -> header fields) and chunk infos
    (position, start, end, messages per connection), from its index section."""
    with path.open("rb") as stream:
        stream.seek(13)
        fields, _ = _record(stream)
        index_pos = struct.unpack("<Q", fields["index_pos"])[0]
        conn_count = struct.unpack("<I", fields["conn_count"])[0]
        chunk_count = struct.unpack("<I", fields["chunk_count"])[0]
        if index_pos == 0:
            msg = "the bag has no index (it was not closed)"
            raise EOFError(msg)
        stream.seek(index_pos)
        connections: dict[int, dict[str, bytes]] = {}
        for _ in range(conn_count):
            fields, data = _record(stream)
            connections[struct.unpack("<I", fields["conn"])[0]] = {**header_fields(data), **fields}
        chunks = []
        for _ in range(chunk_count):
            fields, data = _record(stream)
            pairs = np.frombuffer(data, dtype="<u4").reshape(-1, 2)
            counts = {int(c): int(n) for c, n in pairs}
            chunk_pos = struct.unpack("<Q", fields["chunk_pos"])[0]
            chunks.append(
                (chunk_pos, _time(fields["start_time"]), _time(fields["end_time"]), counts)
            )
    return connections, chunks


def _in_order(chunks: list[_Chunk]) -> bool:
    return all(a.end_ns <= b.start_ns for a, b in itertools.pairwise(chunks))


def ros1_plan(
    path: Path,
    chunk_infos: Sequence[tuple[int, int, int, dict[int, int]]],
    topics: dict[int, str],
) -> ChunkPlan | None:
    """``topics``: the wanted connections (id -> topic)."""
    ids = set(topics)
    chunks = [
        _Chunk(
            pos,
            start,
            end,
            sum(counts.get(i, 0) for i in ids),
            {i: counts[i] for i in ids if counts.get(i, 0)},
        )
        for pos, start, end, counts in chunk_infos
        if any(counts.get(i, 0) for i in ids)
    ]
    chunks.sort(key=lambda c: (c.start_ns, c.pos))
    plan = ChunkPlan(path, "ros1", chunks, frozenset(ids), topics, None)
    return plan if _in_order(chunks) else None


def mcap_plan(path: Path, storage: Any, wanted: set[str]) -> ChunkPlan | None:
    """``storage``: rosbags' McapReader of the file (its chunk infos come from the summary)."""
    topics = {c.id: c.topic for c in storage.connections if c.topic in wanted}
    ids = set(topics)
    if not ids:
        return None
    infos = {c.chunk_start_offset: c for c in storage.chunks}
    chunks = [
        _Chunk(
            c.chunk_start_offset,
            c.message_start_time,
            c.message_end_time,
            sum(c.channel_count.get(i, 0) for i in ids),
            {i: c.channel_count[i] for i in ids if c.channel_count.get(i, 0)},
        )
        for c in storage.chunks
        if any(c.channel_count.get(i, 0) for i in ids)
    ]
    if not all(
        i in infos[c.pos].message_index_offsets
        for c in chunks
        for i in ids
        if infos[c.pos].channel_count.get(i, 0)
    ):
        return None
    chunks.sort(key=lambda c: (c.start_ns, c.pos))
    plan = ChunkPlan(path, "mcap", chunks, frozenset(ids), topics, infos)
    return plan if _in_order(chunks) else None


def decompress_chunk(kind: bytes, data: bytes, complete: bool = True) -> bytes:
    """A ROS 1 chunk's records from its stored bytes (``compression`` none, bz2 or lz4); a chunk
    cut short (``complete=False``, salvage) gives what its start decompresses to."""
    if kind == b"none":
        return data
    if kind == b"bz2":
        return bz2.decompress(data) if complete else bz2.BZ2Decompressor().decompress(data)
    if kind == b"lz4":
        if complete:
            return bytes(lz4.frame.decompress(data))
        return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
    msg = f"unknown chunk compression {kind!r}"
    raise ValueError(msg)


def _ros1_chunk(stream: Any, chunk: _Chunk, ids: frozenset[int]) -> _Part:
    stream.seek(chunk.pos)
    fields, data = _record(stream)
    data = decompress_chunk(fields.get("compression", b"none"), data)
    times, offsets, conns = [], [], []
    while True:  # the index records that follow the chunk, one per connection
        at = stream.tell()
        head = stream.read(4)
        if len(head) < 4:
            break
        stream.seek(at)
        fields, entries = _record(stream)
        if fields.get("op") != b"\x04":
            break
        conn = struct.unpack("<I", fields["conn"])[0]
        if conn in ids:
            rows = np.frombuffer(entries, dtype="<u4").reshape(-1, 3).astype(np.int64)
            times.append(rows[:, 0] * 1_000_000_000 + rows[:, 1])
            offsets.append(rows[:, 2])
            conns.append(np.full(len(rows), conn, np.int64))
    t = np.concatenate(times) if times else np.zeros(0, np.int64)
    off = np.concatenate(offsets) if offsets else np.zeros(0, np.int64)
    cid = np.concatenate(conns) if conns else np.zeros(0, np.int64)
    order = np.lexsort((off, t))
    t, off, cid = t[order], off[order], cid[order]
    buf = np.frombuffer(data, dtype=np.uint8)
    hlen = words(buf, off, "<u4").ravel().astype(np.int64)
    dpos = off + 4 + hlen
    dlen = words(buf, dpos, "<u4").ravel().astype(np.int64)
    first = header_fields(data[off[0] + 4 : off[0] + 4 + hlen[0]]) if len(off) else {"op": b"\x02"}
    if first.get("op") != b"\x02" or np.any(hlen != hlen[:1]) or np.any(dpos + 4 + dlen > len(buf)):
        msg = f"unexpected records in the chunk at byte {chunk.pos}"
        raise ValueError(msg)
    return data, dpos + 4, dlen, t, cid


def _mcap_chunk(stream: Any, chunk: _Chunk, plan: ChunkPlan) -> _Part:
    from rosbags.rosbag2.storage_mcap import decompress

    info = plan.extra[chunk.pos]
    stream.seek(info.chunk_start_offset + 9 + 24)  # the records' CRC: damage is caught
    (crc,) = struct.unpack("<I", stream.read(4))
    stream.seek(info.chunk_start_offset + 9 + 40 + len(info.compression))
    size = info.uncompressed_size
    data = decompress(stream.read(info.compressed_size), info.compression, size, crc)
    offsets, channels = [], []
    for cid in plan.ids:
        if not info.channel_count.get(cid, 0):
            continue
        stream.seek(info.message_index_offsets[cid])
        head = stream.read(15)  # op, length, channel id, records length
        (size,) = struct.unpack_from("<I", head, 11)
        pairs = np.frombuffer(stream.read(size), dtype="<u8").reshape(-1, 2)
        offsets.append(pairs[:, 1].astype(np.int64))
        channels.append(np.full(len(pairs), cid, np.int64))
    off = np.concatenate(offsets) if offsets else np.zeros(0, np.int64)
    chan = np.concatenate(channels) if channels else np.zeros(0, np.int64)
    buf = np.frombuffer(data, dtype=np.uint8)
    length = words(buf, off + 1, "<u8").ravel().astype(np.int64)
    t = words(buf, off + 15, "<u8").ravel().astype(np.int64)
    if np.any(buf[off] != 0x05) or np.any(off + 9 + length > len(buf)):
        msg = f"unexpected records in the MCAP chunk at byte {chunk.pos}"
        raise ValueError(msg)
    order = np.lexsort((off, t))
    return data, (off + 31)[order], (length - 22)[order], t[order], chan[order]


def read_blocks(
    plan: ChunkPlan,
    batch: int,
    max_bytes: int = 16 << 20,
    lost: list[LostRange] | None = None,
) -> Iterator[Block]:
    """The topics' messages in time order, about ``batch`` at a time (or ``max_bytes`` of
    chunks, whichever comes first, so that a sparse topic does not hold many chunks).

    A chunk that cannot be read raises :class:`BagError` (file, byte offset, time range), or,
    given a ``lost`` list (salvage), is skipped and recorded there with its message count. So is
    a chunk whose index records list fewer messages than the chunk info counts (its index
    damaged): what is listed is read, the rest is recorded as lost.
    """
    pending: list[_Part] = []
    count = size = 0
    with plan.path.open("rb") as stream:
        for chunk in plan.chunks:
            try:
                if plan.kind == "ros1":
                    part = _ros1_chunk(stream, chunk, plan.ids)
                else:
                    part = _mcap_chunk(stream, chunk, plan)
            except _CHUNK_ERRORS as err:
                cause = str(err).strip().rstrip(".") or type(err).__name__
                if lost is None:
                    msg = (
                        f"{str(plan.path)!r} is corrupt at byte {chunk.pos} (the chunk of "
                        f"{chunk.start_ns}..{chunk.end_ns} ns): {cause}; pass salvage=True to "
                        "skip it"
                    )
                    raise BagError(msg) from err
                lost.append(
                    LostRange(
                        str(plan.path),
                        chunk.start_ns,
                        chunk.end_ns,
                        chunk.pos,
                        cause,
                        _by_topic(plan, chunk.counts),
                    )
                )
                continue
            missing = _unlisted(chunk, part[4])
            if missing:
                n, total = sum(missing.values()), sum(chunk.counts.values())
                cause = f"its index lists {total - n} of the {total} messages the chunk info counts"
                if lost is None:
                    msg = (
                        f"{str(plan.path)!r} is corrupt at byte {chunk.pos} (the chunk of "
                        f"{chunk.start_ns}..{chunk.end_ns} ns): {cause}; pass salvage=True to "
                        "keep the rest"
                    )
                    raise BagError(msg)
                lost.append(
                    LostRange(
                        str(plan.path),
                        chunk.start_ns,
                        chunk.end_ns,
                        chunk.pos,
                        cause,
                        _by_topic(plan, missing),
                    )
                )
            pending.append(part)
            count += len(part[1])
            size += len(part[0])
            if count >= batch or size >= max_bytes:
                block = _join(pending)
                pending, count, size = [], 0, 0  # the chunks go before the block is used
                yield block
    if pending:
        yield _join(pending)


def _unlisted(chunk: _Chunk, ids: NDArray[np.int64]) -> dict[int, int]:
    """Messages per connection that the chunk info counts and the chunk's index does not list."""
    found = dict(zip(*(a.tolist() for a in np.unique(ids, return_counts=True)), strict=True))
    return {i: n - found.get(i, 0) for i, n in chunk.counts.items() if n > found.get(i, 0)}


def _by_topic(plan: ChunkPlan, counts: dict[int, int]) -> tuple[tuple[str, int], ...]:
    topics: dict[str, int] = {}
    for i, n in counts.items():
        topics[plan.topics[i]] = topics.get(plan.topics[i], 0) + n
    return tuple(sorted(topics.items()))


def _join(parts: list[_Part]) -> Block:
    base = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    buf = np.frombuffer(b"".join([*(p[0] for p in parts), _PAD]), dtype=np.uint8)
    return Block(
        buf,
        np.concatenate([p[1] + b for p, b in zip(parts, base, strict=True)]),
        np.concatenate([p[2] for p in parts]),
        np.concatenate([p[3] for p in parts]),
        np.concatenate([p[4] for p in parts]),
    )
