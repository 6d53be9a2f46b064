"""A replication's size against the machine, checked before any run.

``--runs 99999999999999999999`` or ``steps = 1e11`` used to go straight to an allocation (48 s
and 6 GB before failing). :func:`check_request` refuses, in one line with the figures, a request
whose runs cannot fit: one run's columns in memory (each worker holds one run at a time), or the
traces on disk.
"""

from __future__ import annotations

from pathlib import Path

from metanav.core.capacity import free_space, machine_memory
from metanav.sim.errors import SimOptionError
from metanav.sim.loop import COLUMNS

__all__ = ["RUN_BYTES_PER_STEP", "TRACE_BYTES_PER_ROW", "check_request"]

#: A run's columns in memory, per step: float64 or int64 each (the engine's output arrays).
RUN_BYTES_PER_STEP = 8 * len(COLUMNS)
#: The traces on disk, per row (zstd Parquet): 47.9 MB for the 2.56 million rows of
#: `make replicate` (2026-12-22); a bound for the estimate, not a promise.
TRACE_BYTES_PER_ROW = 19


def _size(n: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def check_request(runs: int, agents: int, steps: int, workers: int, out_dir: Path) -> None:
    """Refuse ``runs`` x ``agents`` runs of ``steps`` steps that cannot fit here."""
    in_memory = steps * RUN_BYTES_PER_STEP * max(1, workers)
    have = machine_memory()
    one_run = steps * RUN_BYTES_PER_STEP
    if one_run <= have // 2 < in_memory:  # the runs fit one at a time: too many workers
        msg = (
            f"workers={workers!r}: {workers} runs of {steps} steps at once hold "
            f"{_size(in_memory)} of columns in memory, more than half of this machine's "
            f"{_size(have)}; give at most {max(1, (have // 2) // one_run)} workers"
        )
        raise SimOptionError("workers", msg)
    if in_memory > have // 2:
        msg = (
            f"steps={steps!r}: a run of that length holds {_size(in_memory / max(1, workers))} "
            f"of columns in memory ({max(1, workers)} at once: {_size(in_memory)}), more than "
            f"half of this machine's {_size(have)}; give fewer steps or workers"
        )
        raise SimOptionError("steps", msg)
    on_disk = float(runs) * agents * steps * TRACE_BYTES_PER_ROW
    where, free = free_space(out_dir)
    if on_disk > free:
        msg = (
            f"runs={runs!r}: {runs} runs x {agents} agents x {steps} steps make about "
            f"{_size(on_disk)} of traces, and {str(where)!r} has {_size(free)} free; give "
            "fewer runs or write elsewhere"
        )
        raise SimOptionError("runs", msg)
