"""An open recording, whatever its format: its topics, its typestore and a stream of its raw
messages (:mod:`metanav.pipeline.ingest.bags` opens one; :mod:`metanav.pipeline.ingest.salvage`
opens a damaged one), and the catalogue of a ROS 1 bag's connections that both build it from.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from metanav.pipeline.errors import BagError, UnknownTypeError
from metanav.pipeline.ingest.chunks import ChunkPlan, LostRange
from metanav.pipeline.ingest.typestores import Encoding, build_typestore, full_msgtype

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = ["RawMessage", "Recording", "TopicInfo", "nothing_to_close", "ros1_catalogue"]


class TopicInfo(NamedTuple):
    """A topic of a recording: its name, message type (``pkg/msg/Name``) and message count."""

    topic: str
    msgtype: str
    messages: int


#: One message as stored: (log (receive) time in ns, topic, serialised bytes). A plain tuple:
#: millions are made, and heapq merges them by time.
RawMessage = tuple[int, str, bytes]


def nothing_to_close() -> None:
    return None


class Recording:
    """An open recording: its topics, its typestore and its raw messages.

    Use :func:`open_recording`; the reader is closed when the ``with`` block ends.
    """

    def __init__(
        self,
        *,
        path: Path,
        kind: str,
        encoding: Encoding,
        topics: dict[str, TopicInfo],
        typestore: Typestore,
        stream: Callable[[set[str]], Iterator[RawMessage]],
        start_ns: int,
        end_ns: int,
        close: Callable[[], None],
        planner: Callable[[set[str]], ChunkPlan | None] | None = None,
    ) -> None:
        self.path = path
        self.kind = kind
        self.encoding: Encoding = encoding
        self.topics = topics
        self.typestore = typestore
        self._stream = stream
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.lost: list[LostRange] = []
        #: whether the topics' counts are the bag's own (index, metadata), not a salvage scan's
        self.indexed = True
        #: the types whose definition in the bag does not parse (type -> why), left out
        self.unparsed: dict[str, str] = {}
        self._close = close
        self._planner = planner

    def chunk_plan(self, topics: set[str]) -> ChunkPlan | None:
        """How to read ``topics`` chunk by chunk (:mod:`metanav.pipeline.ingest.chunks`), or
        None."""
        return self._planner(topics) if self._planner is not None else None

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the reader (idempotent)."""
        close, self._close = self._close, nothing_to_close
        close()

    @property
    def name(self) -> str:
        return str(self.path)

    def describe_topics(self) -> str:
        """The topics and types, for messages: ``'/odom' (nav_msgs/msg/Odometry, 12), ...``."""
        if not self.topics:
            return "no topics"
        return ", ".join(f"{t.topic!r} ({t.msgtype}, {t.messages})" for t in self.topics.values())

    def messages(self, topics: set[str]) -> Iterator[RawMessage]:
        """The messages of ``topics`` in log-time order (in file order for a salvaged bag)."""
        return self._stream(topics)

    def require_type(self, msgtype: str, topic: str) -> None:
        """Refuse a type the typestore cannot deserialise, saying how to supply it."""
        if msgtype in self.unparsed and msgtype not in self.typestore.types:
            msg = (
                f"{self.name!r}: the bag's definition of {msgtype!r} (topic {topic!r}) does not "
                f"parse ({self.unparsed[msgtype]}); give it with msg_dir=DIR"
            )
            raise UnknownTypeError(msg)
        if msgtype not in self.typestore.types:
            pkg, _, name = msgtype.rpartition("/msg/")
            msg = (
                f"{self.name!r}: topic {topic!r} has type {msgtype!r}, which the bag does not "
                f"define and no typestore knows; give its definition with msg_dir=DIR "
                f"(DIR/{pkg}/msg/{name}.msg)"
            )
            raise UnknownTypeError(msg)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """A full message object (for the sparse event topics and unusual pose layouts)."""
        if self.encoding == "ros1":
            return self.typestore.deserialize_ros1(raw, msgtype)
        return self.typestore.deserialize_cdr(raw, msgtype)


def ros1_catalogue(
    path: Path,
    connections: dict[int, dict[str, bytes]],
    counts: dict[int, int],
    fallback: Typestore,
    extra: Typesdict,
) -> tuple[dict[int, str], dict[str, TopicInfo], Typestore, dict[str, str]]:
    """A ROS 1 bag's topic of each connection, its topics (``counts``: messages per
    connection), its typestore and the types whose definition does not parse, from the
    connection headers. A header without topic or type (damage) raises :class:`BagError`."""
    for c, f in connections.items():
        if "topic" not in f or "type" not in f:
            missing = "topic" if "topic" not in f else "type"
            msg = (
                f"{str(path)!r} is corrupt: the header of connection {c} has no {missing!r}; "
                "pass salvage=True to skip the connection"
            )
            raise BagError(msg)
    topic_of = {c: f["topic"].decode(errors="replace") for c, f in connections.items()}
    type_of = {c: full_msgtype(f["type"].decode(errors="replace")) for c, f in connections.items()}
    definitions = [
        (type_of[c], "msg", f.get("message_definition", b"").decode(errors="replace"))
        for c, f in connections.items()
    ]
    store, unparsed = build_typestore(definitions, fallback, extra, path, set(type_of.values()))
    topics: dict[str, TopicInfo] = {}
    for c in connections:
        known = topics.get(topic_of[c])
        total = counts.get(c, 0) + (known.messages if known else 0)
        topics[topic_of[c]] = TopicInfo(topic_of[c], type_of[c], total)
    return topic_of, topics, store, unparsed
