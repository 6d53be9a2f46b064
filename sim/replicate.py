"""Replications: R runs × the chosen agents on one table and task, in parallel, into traces.

Where the runs go: local processes by default (:class:`concurrent.futures.ProcessPoolExecutor`,
``workers`` of them, the machine's cores unless told; ``workers=1`` runs in this process), or an
existing Dask cluster when a scheduler address is given (``dask.distributed``, the optional extra
``metanav[dask]``). The table and the task travel once to each worker (a pool initializer, or a
broadcast ``scatter`` on Dask), each job being just (run, agent).

Seeds (SPEC, "Seeds"): run ``r`` of agent ``a`` draws everything from
``numpy.random.SeedSequence(root, spawn_key=(r, i))``, ``i`` the agent's index in
:func:`agents.registry.agent_names` (the built-in agents in their canonical order,
:data:`agents.registry.AGENTS`, then those registered later) — a pure function of the root
seed, the run index and the agent, so a run's streams do not depend on which other runs or agents
were started, in which order, or on which worker. (``SeedSequence.spawn`` is stateful: calling it
per run in a worker would give different streams.) With the ``ops`` cost model a replication is
therefore bit-for-bit repeatable whatever the number of workers or the cluster.

Output: ``traces.parquet``, a directory of Parquet files that pyarrow reads as one dataset (schema
:data:`metanav.core.schemas.TRACES`), hive-partitioned by agent — ``agent=MB/part-0.parquet`` holds
MB-only's runs, one row group per run, in run order — so reading one agent's curves (or one run)
reads only its file (or row group). As usual for hive partitions, the ``agent`` column lives in the
directory name, not in the files; :func:`read_traces` (or
``pyarrow.dataset.dataset(path, partitioning="hive")``) gives it back. Each file carries the
provenance: the table and task files with their sha256, every parameter, the root seed and the
seed scheme. The directory is written beside its final place and renamed into it at the end, so
a failed replication leaves no partial traces.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import pyarrow as pa

from agents.params import Preset
from agents.registry import PAPER_AGENTS, agent_names
from metanav.core.progress import progress_bar
from metanav.core.provenance import Provenance, describe_inputs
from metanav.core.schemas import TRACES
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.core.traces import FILE_SCHEMA, TRACES_DIR, replication_writer
from sim.errors import SimError, SimOptionError
from sim.loop import NOT_MEASURED, run_agent
from sim.resolve import resolve_agents, resolve_preset
from sim.task import Change, Task, load_task, read_any_table, validate

__all__ = [
    "COSTS",
    "SEED_SCHEME",
    "ReplicationResult",
    "replicate",
    "run_one",
    "run_seed",
]

COSTS: tuple[str, ...] = ("wall", "ops")
SEED_SCHEME = "numpy.random.SeedSequence(root, spawn_key=(run, agent_names().index(agent)))"

#: The traces files' schema: TRACES without ``agent``, which is the partition key.
_MEASURED = ("cost_ns", "mc_ns", "learn_ns")
_LOOP_COLUMNS = tuple(f.name for f in FILE_SCHEMA if f.name not in ("run", "seed"))


class ReplicationResult(NamedTuple):
    """Where the traces went, how many rows, the wall time of the runs and their summed CPU
    time in the workers (s)."""

    traces: Path
    rows: int
    seconds: float
    cpu_seconds: float
    parameters: dict[str, Any]


class _Job(NamedTuple):
    run: int
    agent: str


@dataclass(frozen=True)
class _Setup:
    """What every job of a replication shares (sent once per worker)."""

    table: TransitionTable
    task: Task
    root: int
    rules: Preset
    cost: str
    steps: int
    agents: tuple[str, ...] = ()


#: Actions of the warm-up run of each agent in a fresh worker (see :func:`_warm_up`).
WARM_UP_STEPS = 200


def run_seed(root: int, run: int, agent: str) -> np.random.SeedSequence:
    """The seed sequence of run ``run`` of ``agent``: a function of these three alone."""
    return np.random.SeedSequence(root, spawn_key=(run, agent_names().index(agent)))


def run_one(setup: _Setup, job: _Job) -> dict[str, np.ndarray]:
    """One run of one agent: the loop's per-step columns."""
    return run_agent(
        setup.table,
        setup.task,
        job.agent,
        preset=setup.rules,
        cost=setup.cost,
        seed=run_seed(setup.root, job.run, job.agent),
        steps=setup.steps,
    )


_Result = tuple[dict[str, np.ndarray], float]


def _timed_run(setup: _Setup, job: _Job) -> _Result:
    """:func:`run_one` and the CPU seconds it took in its worker (a loaded machine's wall time
    says little about the runs' own cost)."""
    began = time.process_time()
    columns = run_one(setup, job)
    return columns, time.process_time() - began


def _warm_up(setup: _Setup) -> None:
    """Run each agent briefly, once per worker, before the measured runs (cost ``wall`` only).

    The first inference in a process pays one-time costs — loading the compiled MB kernel,
    first calls into numpy — that would otherwise be measured as the first run's inference
    (tens of milliseconds, against tens of microseconds for a warm one). The warm-up's results
    are dropped; the measured runs are unaffected otherwise (each builds its agent afresh).
    """
    if setup.cost != "wall":
        return
    for agent in setup.agents:
        run_agent(
            setup.table,
            setup.task,
            agent,
            preset=setup.rules,
            cost=setup.cost,
            seed=np.random.SeedSequence(0),
            steps=min(setup.steps, WARM_UP_STEPS),
        )


# A worker process's copy of the setup, set once by the pool's initializer.
_WORKER_SETUP: list[_Setup] = []


def _init_worker(setup: _Setup) -> None:
    _WORKER_SETUP[:] = [setup]
    _warm_up(setup)


def _run_in_worker(job: _Job) -> _Result:
    return _timed_run(_WORKER_SETUP[0], job)


def _check(cost: str, runs: int, seed: int, workers: int | None) -> None:
    if cost not in COSTS:
        msg = f"cost={cost!r} must be one of {', '.join(COSTS)} (the inference cost model)"
        raise SimOptionError("cost", msg)
    if runs < 1:
        msg = f"runs={runs!r} must be at least 1"
        raise SimOptionError("runs", msg)
    if not 0 <= seed < 2**63:
        msg = f"seed={seed!r} must be a non-negative integer below 2**63"
        raise SimOptionError("seed", msg)
    if workers is not None and workers < 1:
        msg = f"workers={workers!r} must be at least 1"
        raise SimOptionError("workers", msg)


def _to_arrow(columns: dict[str, np.ndarray], run: int, root: int) -> pa.Table:
    missing = [c for c in _LOOP_COLUMNS if c not in columns]
    if missing:
        msg = f"the run loop returned no column {missing[0]!r}; the loop and TRACES disagree"
        raise SimError(msg)
    n = len(columns["step"])
    arrays = {
        "run": pa.array(np.full(n, run, dtype=np.int32)),
        "seed": pa.array(np.full(n, root, dtype=np.int64)),
    }
    for name in _LOOP_COLUMNS:
        values = np.asarray(columns[name])
        # The loop marks a clock it did not read (cost "ops") with NOT_MEASURED: null on disk.
        unmeasured = values == NOT_MEASURED if name in _MEASURED else None
        arrays[name] = pa.array(
            values, type=FILE_SCHEMA.field(name).type, mask=unmeasured, from_pandas=True
        )
    return pa.table(arrays, schema=FILE_SCHEMA)


# ------------------------------------------------------------------------------ executors


class _Pending(Protocol):
    """A job's future: a concurrent.futures or a dask.distributed one."""

    def result(self) -> _Result: ...


_Submit = Callable[[_Job], _Pending]


@contextmanager
def _local(setup: _Setup, workers: int) -> Iterator[_Submit]:
    if workers == 1:
        _warm_up(setup)

        def submit_here(job: _Job) -> Future[_Result]:
            done: Future[_Result] = Future()
            done.set_result(_timed_run(setup, job))
            return done

        yield submit_here
        return
    # spawn, not fork: the parent may hold threads (the progress bar), which fork does not copy.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(setup,)
    )
    try:
        yield lambda job: pool.submit(_run_in_worker, job)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


@contextmanager
def _dask(setup: _Setup, address: str) -> Iterator[_Submit]:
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
    except (OSError, TimeoutError) as err:
        msg = f"cannot reach the Dask scheduler {address!r} ({err}); check the address"
        raise SimError(msg) from err
    try:
        [shared] = client.scatter([setup], broadcast=True)
        client.run(_warm_up, setup)
        yield lambda job: client.submit(_timed_run, shared, job, pure=False)
    finally:
        client.close()


# ------------------------------------------------------------------------------ replicate


def replicate(
    table_dir: Path,
    task_path: Path,
    out_dir: Path,
    *,
    agents: str | Sequence[str] = PAPER_AGENTS,
    runs: int = 100,
    steps: int | None = None,
    seed: int = 0,
    preset: str | Preset = "paper",
    cost: str = "wall",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
) -> ReplicationResult:
    """Run ``runs`` × ``agents`` and write ``out_dir/traces.parquet``; see the module docstring.

    ``progress=None`` shows a bar on a terminal only.
    """
    names = resolve_agents(agents)
    rules = resolve_preset(preset)
    _check(cost, runs, seed, workers)
    table_file = Path(table_dir) / TABLE_FILE if Path(table_dir).is_dir() else Path(table_dir)
    table = read_any_table(Path(table_dir))
    task = load_task(Path(task_path), steps=steps)
    validate(task, table)
    n_steps = int(task.steps)
    setup = _Setup(table, task, seed, rules, cost, n_steps, names)
    workers = workers or os.cpu_count() or 1
    jobs = [_Job(run, agent) for run in range(runs) for agent in names]
    parameters: dict[str, Any] = {
        "table": str(table_dir),
        "task": str(task_path),
        "task_contents": _describe_task(task),
        "change_steps": [int(c.at) for c in task.changes],
        "agents": list(names),
        "agent_index": {a: agent_names().index(a) for a in names},
        "runs": runs,
        "steps": n_steps,
        "seed": seed,
        "seed_scheme": SEED_SCHEME,
        "preset": rules.name,
        "cost": cost,
        "workers": None if scheduler else min(workers, len(jobs)),
        "scheduler": scheduler,
        "warm_up_steps": WARM_UP_STEPS if cost == "wall" else 0,
    }
    provenance = Provenance(
        TRACES.name,
        TRACES.version,
        inputs=describe_inputs([table_file, Path(task_path), *_change_tables(task)]),
        parameters=parameters,
    )
    executor = _dask(setup, scheduler) if scheduler else _local(setup, min(workers, len(jobs)))
    started = time.perf_counter()
    with (
        replication_writer(Path(out_dir), names, provenance) as streams,
        executor as submit,
        progress_bar(progress) as bar,
    ):
        progress_task = bar.add_task(f"{len(names)} agents × {runs} runs", total=len(jobs))
        queue = iter(jobs)
        window = 4 * (8 if scheduler else workers)
        cpu_seconds = 0.0
        pending = deque((job, submit(job)) for job in itertools.islice(queue, window))
        while pending:
            # Consumed in submission order, so that each agent's file holds its runs in order
            # whichever worker finished first; the window bounds the results held in memory.
            job, future = pending.popleft()
            columns, cpu = future.result()
            cpu_seconds += cpu
            upcoming = next(queue, None)
            if upcoming is not None:
                pending.append((upcoming, submit(upcoming)))
            streams[job.agent].write(_to_arrow(columns, job.run, seed))
            bar.advance(progress_task)
        seconds = time.perf_counter() - started
        rows = sum(s.rows for s in streams.values())
        # Before the files close: the provenance is written at close.
        provenance.summary.update(
            {
                "rows": rows,
                "wall_seconds": round(seconds, 3),
                "cpu_seconds_runs": round(cpu_seconds, 3),
            }
        )
    return ReplicationResult(Path(out_dir) / TRACES_DIR, rows, seconds, cpu_seconds, parameters)


def _describe_task(task: Task) -> dict[str, Any]:
    def change(c: Change) -> dict[str, Any]:
        what: Any = c.move_reward if c.move_reward is not None else c.block or str(c.table)
        return {"at": int(c.at), "kind": c.kind, c.kind: what}

    return {
        "source": str(task.source) if task.source else None,
        "steps": int(task.steps),
        "initial_states": [int(s) for s in task.initial_states],
        "reward_state": int(task.reward_state),
        "reward_value": float(task.reward_value),
        "changes": [change(c) for c in task.changes],
    }


def _change_tables(task: Task) -> list[Path]:
    """Files of the tables a task swaps in, for the provenance (hashed like the other inputs)."""
    paths = []
    for change in task.changes:
        if change.table is not None:
            path = Path(change.table)
            paths.append(path / TABLE_FILE if path.is_dir() else path)
    return paths
