"""A replication started from a script's top level, re-run by each spawned worker: refused.

Local workers are started with multiprocessing's ``spawn`` method (:mod:`metanav.sim.replicate`),
which re-imports the parent's main script in every worker (as ``__mp_main__``) before the worker
does anything else. A script that calls :func:`metanav.sim.replicate.replicate` (or
:func:`metanav.sim.sweep.sweep`) with ``workers > 1`` outside ``if __name__ == "__main__":`` thus
calls it again in every worker, during that import. That worker then failed (multiprocessing refuses
a new process from a process still starting), before it had read the rest of what the parent
sends a new process; the parent, which keeps the read end of that pipe open until it has
written everything, blocked for good once the setup (the table, pickled) was larger than the
pipe's buffer: a hang.

Two parts, each enough to end the hang alone:

- :mod:`metanav.sim.replicate` sends the setup by file, so what goes through the pipe is small and
  the parent sees the worker die: its pool is broken, which it reports in one line
  (:func:`broken_pool_error`);
- :func:`check_not_importing_main`, called first by ``replicate`` and ``sweep``, ends such a
  worker before it does any work, with a message naming the script. The check is
  multiprocessing's own (``multiprocessing.spawn._check_not_importing_main``): the process is
  still *inheriting*, i.e. importing its parent's main module, which a spawned or forkserver
  worker does only while it starts. The attribute is private; were it to go, the first part
  still holds.
"""

from __future__ import annotations

import multiprocessing
import sys

from metanav.sim.errors import SimError

__all__ = ["MAIN_GUARD_HINT", "broken_pool_error", "check_not_importing_main"]

MAIN_GUARD_HINT = (
    "a script that runs replications with workers > 1 must call them under "
    '`if __name__ == "__main__":` (each local worker is started by re-importing the script, '
    "which then ran the call again)"
)


def importing_main() -> bool:
    """Whether this process is a worker still importing its parent's main script."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def check_not_importing_main(call: str) -> None:
    """Refuse ``call`` while this process, a spawned worker, re-imports its parent's script."""
    if importing_main():
        # runpy's module for the script being re-imported, under multiprocessing's name for it
        main = getattr(sys.modules.get("__mp_main__"), "__file__", None) or "the main script"
        msg = f"{call} was called while a worker re-imported {main!r}: {MAIN_GUARD_HINT}"
        raise SimError(msg)


def broken_pool_error(err: BaseException) -> SimError:
    """The parent's one line when a local worker ended before its runs were done."""
    msg = (
        f"a local worker process ended before its runs were done ({err}) — if it was killed "
        f"for memory, use fewer workers; {MAIN_GUARD_HINT} (nothing was written)"
    )
    return SimError(msg)
