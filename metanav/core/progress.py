"""Progress bars for long work: shown on a terminal, silent elsewhere (CI, pipes, tests)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(enabled: bool | None = None) -> Iterator[Progress]:
    """A rich progress bar on stderr; ``enabled=None`` shows it only when stderr is a terminal.

    Use as ``with progress_bar() as bar:``, then ``task = bar.add_task("ingest", total=n)`` and
    ``bar.advance(task)``.
    """
    show = sys.stderr.isatty() if enabled is None else enabled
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
