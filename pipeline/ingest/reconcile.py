"""Count reconciliation: for each bag and topic read, the messages its own index or metadata
counts = the messages read + the messages lost, by cause (issue 11).

What is read is then kept or dropped (``IngestSummary.dropped``, by cause), so that for a pose
topic of one pose per message, ``indexed = poses written + dropped + lost``. Causes of loss:

- ``unreadable chunk at byte N``: a chunk skipped under ``salvage`` (its count from the chunk
  info of a ROS 1 bag or the chunk index of an MCAP file);
- ``unlisted in the chunk index at byte N``: a chunk whose index records list fewer messages
  than its chunk info counts;
- ``missing``: the rest, which the index or metadata counts and the file does not give (a ROS 2
  sqlite3 bag with damaged rows, a message moved to another topic by damage). Negative when
  more are read than counted (a message moved *into* the topic).

A bag read by the sequential salvage scan has lost its index: ``indexed`` is None there and the
lost stretches are given by time only (:attr:`IngestSummary.lost`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from metanav.pipeline.ingest.chunks import LostRange

__all__ = ["Reconciliation", "reconcile"]


class Reconciliation(NamedTuple):
    """One topic of one bag: counted by the bag, read, and lost by cause."""

    bag: str
    topic: str
    indexed: int | None  #: messages counted by the bag's index or metadata (None: index lost)
    read: int  #: messages read
    lost: dict[str, int]  #: cause -> messages (adds up to ``indexed - read``)

    @property
    def exact(self) -> bool:
        """Whether every message counted was read (and nothing lost)."""
        return self.indexed is not None and self.indexed == self.read and not self.lost

    def describe(self) -> str:
        """One line: ``'/odom' in 'a.bag': indexed 3000 = read 2744 + lost 256 (...)``."""
        where = f"{self.topic!r} in {self.bag!r}"
        if self.indexed is None:
            return f"{where}: read {self.read}; the bag's index is lost, so its count is unknown"
        if not self.lost:
            return f"{where}: indexed {self.indexed} = read {self.read}"
        causes = ", ".join(f"{n} {cause}" for cause, n in self.lost.items())
        return (
            f"{where}: indexed {self.indexed} = read {self.read} + lost "
            f"{self.indexed - self.read} ({causes})"
        )


def reconcile(
    bag: str, topic: str, indexed: int | None, read: int, lost: Iterable[LostRange]
) -> Reconciliation:
    """The reconciliation of ``topic`` in ``bag``: the losses the reader recorded with counts,
    and the rest of the shortfall as ``missing``."""
    causes: dict[str, int] = {}
    for r in lost:
        n = dict(r.messages or ()).get(topic, 0) if r.bag == bag else 0
        if n:
            where = "unreadable chunk" if "index lists" not in r.reason else "unlisted in the index"
            cause = f"{where} at byte {r.byte_offset}"
            causes[cause] = causes.get(cause, 0) + n
    if indexed is not None:
        rest = indexed - read - sum(causes.values())
        if rest:
            causes["missing"] = rest
    return Reconciliation(bag, topic, indexed, read, causes)
