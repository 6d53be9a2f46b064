"""Fixtures of the CLI tests: the processes a killed or interrupted command leaves, from /proc."""

from __future__ import annotations

import time
from pathlib import Path

import pytest


class ProcessTree:
    """Descendants of a process and whether they still live, read from /proc (Linux)."""

    @staticmethod
    def children(pid: int) -> set[int]:
        """Every live descendant of ``pid``."""
        parents: dict[int, int] = {}
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(stat.parent.name)] = int(fields[1])
        found, frontier = set(), {pid}
        while frontier:
            frontier = {p for p, parent in parents.items() if parent in frontier} - found
            found |= frontier
        return found

    @staticmethod
    def alive(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return False
        return state != "Z"

    def survivors(self, pids: set[int], within: float = 5.0) -> list[int]:
        """Those of ``pids`` still alive after waiting up to ``within`` seconds for them."""
        deadline = time.monotonic() + within
        while any(self.alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        return [p for p in pids if self.alive(p)]


@pytest.fixture
def processes() -> ProcessTree:
    return ProcessTree()
