"""What this machine can hold: its memory, and the free space where an output will go.

The checks of a request's size against the machine (a table, a map, a replication, trial bags)
read these, so that each refusal names the same figures.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["free_space", "machine_memory"]


def machine_memory() -> int:
    """This machine's physical memory, in bytes."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def free_space(out: Path) -> tuple[Path, int]:
    """The folder an output ``out`` goes into (its nearest existing ancestor: the output and its
    staging folder are made there) and the bytes free on its disk."""
    where = Path(out).absolute().parent
    while not where.exists() and where != where.parent:
        where = where.parent
    return where, shutil.disk_usage(where).free
