"""The replications' runs on a Dask cluster (``replicate(scheduler=...)``).

:func:`dask_executor` connects to a scheduler, scatters the run setup to the workers and
submits each run; every fault of the cluster (no workers, a lost scheduler, a run that kills
its workers) becomes one line saying what to do. dask.distributed is the optional ``dask``
extra, imported only here.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError
from contextlib import contextmanager
from typing import Any

from metanav.sim.errors import SimError, SimOptionError

__all__ = ["NO_WORKERS_WAIT", "DaskPending", "dask_executor", "dask_fault"]

#: How long a scheduler may be without workers before the replication gives up.
NO_WORKERS_WAIT = "10s"


def dask_fault(address: str, err: BaseException, client: Any = None) -> SimError:
    """A one-line error for a fault of the cluster (not of a run), saying what to do."""
    import distributed

    connected = client is None or getattr(client, "status", "running") == "running"
    if not connected:
        what = f"the connection to the Dask scheduler {address!r} was lost"
        fix = "check that the scheduler is running and run again"
    elif isinstance(err, distributed.KilledWorker):
        what = f"a run killed every Dask worker that tried it ({err})"
        fix = "check the workers' memory and logs"
    elif isinstance(err, CancelledError):
        what = "the runs were cancelled: the Dask cluster lost its workers"
        fix = "restart the workers and run again"
    elif isinstance(err, OSError | TimeoutError):
        what = f"the Dask scheduler {address!r} stopped answering ({type(err).__name__}: {err})"
        fix = "check that it is running and run again"
    else:
        what = f"the Dask cluster failed ({type(err).__name__}: {err})"
        fix = "check the scheduler and workers and run again"
    return SimError(f"{what}; {fix} (nothing was written)")


class DaskPending:
    """A Dask future whose cluster faults become one-line SimErrors."""

    def __init__(self, future: Any, address: str, client: Any) -> None:
        self._future, self._address, self._client = future, address, client

    def result(self) -> Any:
        import distributed

        try:
            result: Any = self._future.result()
        except (CancelledError, OSError, TimeoutError, distributed.KilledWorker) as err:
            raise dask_fault(self._address, err, self._client) from err
        return result


@contextmanager
def _quiet_distributed() -> Iterator[None]:
    """dask.distributed's own log records kept off stderr for the block: a lost scheduler made
    it print a 38-line traceback before the one-line error that says the same."""
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


@contextmanager
def dask_executor(
    setup: Any, address: str, run: Callable[..., Any], warm_up: Callable[[Any], None]
) -> Iterator[Callable[[Any], DaskPending]]:
    """Submit ``run(setup, job)`` to the scheduler at ``address``, ``setup`` scattered to every
    worker and ``warm_up(setup)`` run on each first; yields the submit function. Every fault of
    the cluster is a one-line :class:`SimError`, and the library's own log stays quiet."""
    with _quiet_distributed():
        yield from _dask_client(setup, address, run, warm_up)


def _dask_client(
    setup: Any, address: str, run: Callable[..., Any], warm_up: Callable[[Any], None]
) -> Iterator[Callable[[Any], DaskPending]]:
    try:
        import distributed
    except ImportError as err:
        msg = (
            f"scheduler={address!r} needs dask.distributed, which is not installed; "
            "install it with `pip install 'metanav[dask]'`"
        )
        raise SimError(msg) from err
    try:
        connect: Any = distributed.Client  # untyped library
        client = connect(address, timeout="10s")
    except ValueError as err:
        msg = (
            f"scheduler={address!r} is not a Dask scheduler address ({err}); "
            "give one like tcp://host:8786"
        )
        raise SimOptionError("scheduler", msg) from err
    except (OSError, TimeoutError) as err:
        msg = f"cannot reach the Dask scheduler {address!r} ({err}); check the address"
        raise SimError(msg) from err
    try:
        try:
            client.wait_for_workers(1, timeout=NO_WORKERS_WAIT)
        except TimeoutError as err:
            msg = (
                f"the Dask scheduler {address!r} has no workers (none joined in "
                f"{NO_WORKERS_WAIT}); start some with `dask worker {address}`"
            )
            raise SimError(msg) from err
        try:
            [shared] = client.scatter([setup], broadcast=True)
            client.run(warm_up, setup)
        except (CancelledError, OSError, TimeoutError) as err:
            raise dask_fault(address, err, client) from err
        yield lambda job: DaskPending(client.submit(run, shared, job, pure=False), address, client)
    finally:
        with contextlib.suppress(Exception):  # a lost scheduler: closing fails too
            client.close(timeout=5)
