"""Progress for long work: a bar on a terminal; elsewhere (``make``, a log, CI) a line on stderr
every few seconds, so that a long run is never silent; none at all when asked.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

#: Seconds between two progress lines when stderr is not a terminal.
LINE_EVERY = 5.0

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(enabled: bool | None = None) -> Iterator[Progress]:
    """A rich progress bar on stderr; ``enabled=None`` shows it on a terminal, and elsewhere
    writes a line every :data:`LINE_EVERY` seconds (:class:`LineProgress`); ``False``: nothing.

    Use as ``with progress_bar() as bar:``, then ``task = bar.add_task("ingest", total=n)`` and
    ``bar.advance(task)``.
    """
    if enabled is None and not sys.stderr.isatty():
        yield LineProgress()
        return
    show = enabled is None or enabled  # None here: a terminal
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not show,
        transient=False,
    )
    with bar:
        yield bar


class LineProgress(Progress):
    """Progress as plain lines on stderr, one every ``every`` seconds of work (and a last one
    when a task that was reported finishes): for logs, pipes and ``make``.

    Work shorter than ``every`` prints nothing.
    """

    def __init__(self, every: float = LINE_EVERY) -> None:
        super().__init__(disable=True)
        self._every = every
        self._last: dict[TaskID, float] = {}
        self._reported: set[TaskID] = set()

    def add_task(self, description: str, *args: Any, **kwargs: Any) -> TaskID:
        task_id = super().add_task(description, *args, **kwargs)
        self._last[task_id] = time.monotonic()
        return task_id

    def advance(self, task_id: TaskID, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._report(task_id)

    def update(self, task_id: TaskID, *args: Any, **kwargs: Any) -> None:
        super().update(task_id, *args, **kwargs)
        self._report(task_id)

    def _report(self, task_id: TaskID) -> None:
        task = self._tasks[task_id]
        now = time.monotonic()
        finished = task.total is not None and task.completed >= task.total
        due = now - self._last.get(task_id, now) >= self._every
        if not (due or (finished and task_id in self._reported)):
            return
        if finished and task_id in self._reported and not due:
            self._reported.discard(task_id)  # the last line of a reported task
        else:
            self._reported.add(task_id)
        self._last[task_id] = now
        elapsed = task.elapsed or 0.0
        done = _count(task.completed)
        if task.total:
            done += f"/{_count(task.total)} ({100 * task.completed / task.total:.0f} %)"
        sys.stderr.write(f"{task.description}: {done}, {elapsed:.0f} s\n")
        sys.stderr.flush()


def _count(value: float) -> str:
    """A count as an integer where it is one (``2354300``, not ``2.3543e+06``)."""
    return str(int(value)) if float(value).is_integer() else f"{value:.1f}"
