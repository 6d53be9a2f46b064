"""Replications: R runs × the chosen agents on one table and task, in parallel, into traces.

Where the runs go: local processes by default (:class:`concurrent.futures.ProcessPoolExecutor`,
``workers`` of them, the machine's cores unless told; ``workers=1`` runs in this process), or an
existing Dask cluster when a scheduler address is given (``dask.distributed``, the optional extra
``metanav[dask]``). The table and the task travel once to each worker (a pool initializer, or a
broadcast ``scatter`` on Dask), each job being just (run, agent).

Seeds (SPEC, "Seeds"): run ``r`` of agent ``a`` draws everything from
``numpy.random.SeedSequence(root, spawn_key=(r, i))``, ``i`` the agent's index in
:func:`metanav.agents.registry.agent_names` (the built-in agents in their canonical order,
:data:`metanav.agents.registry.AGENTS`, then those registered later) — a pure function of the root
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

Where a run's trace goes, so that no process holds more than a few runs whatever their number:

- local workers (``workers`` > 1) convert their run to Arrow and write it, as an Arrow IPC file,
  into a scratch folder beside the staged traces (the same file system); back to this process
  comes only its name, its row count and the run's CPU time. This process takes the runs up in
  submission order, each memory-mapped, appends it to its agent's Parquet file as one row group
  and deletes it: at most a window of ``4 × workers`` runs wait on disk, none in memory;
- Dask workers may not share this file system: each returns its run's columns (compact numpy
  arrays, ~0.6 MB for 6400 actions), which this process writes as they come back, in submission
  order, with at most a window of 32 runs submitted and not yet written;
- ``workers=1`` runs in this process and writes each run as it ends.

The Parquet files are the same in every mode (same rows, row groups and metadata); the Parquet
encoding itself is done here, by one writer per agent, since Parquet files cannot be spliced
from parts written elsewhere without decoding them again.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import multiprocessing
import os
import pickle
import signal
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
import pyarrow as pa

from metanav.agents.mb import Planner
from metanav.agents.params import Preset
from metanav.agents.registry import PAPER_AGENTS, agent_names
from metanav.core.arrow_numpy import from_numpy
from metanav.core.errors import MetanavError
from metanav.core.progress import progress_bar
from metanav.core.provenance import Provenance, describe_inputs
from metanav.core.schemas import TRACES
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.core.traces import FILE_SCHEMA, TRACES_DIR, replication_staging
from metanav.sim.budget import check_request
from metanav.sim.errors import SimError, SimOptionError
from metanav.sim.loop import NOT_MEASURED, run_agent
from metanav.sim.main_guard import broken_pool_error, check_not_importing_main
from metanav.sim.phases import check_phase_options
from metanav.sim.reach import reach_warnings
from metanav.sim.replicate_dask import dask_executor
from metanav.sim.resolve import resolve_agents, resolve_preset
from metanav.sim.task import Change, Task, load_task, read_any_table, validate
from metanav.sim.world import check_model

if TYPE_CHECKING:
    from metanav.core.model import LatentModel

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
    planner: Planner = "compiled"
    model: LatentModel | None = None


#: A replication of at most this many actions in all, none of its runs longer than
#: :data:`INTERPRET_STEPS`, runs here with MB's sweeps interpreted (under ``cost="ops"``, which
#: gives the same traces): loading numba and the compiled engine costs ~1.4 s, and
#: interpreted backups ~6 us each, so a 200-action MB run costs ~0.3 s and a 500-action one
#: ~1.4 s (measured on the real arena; MB's backups per action grow with what it has learned).
INTERPRET_ACTIONS = 1000
INTERPRET_STEPS = 200
#: A replication of at most this many actions in all runs in this process, whatever the cost
#: model, unless its workers are given: starting spawned workers, each of
#: which imports the simulator and loads the compiled engine, costs ~1.5-2 s, the time of
#: ~100 000 compiled actions.
IN_PROCESS_ACTIONS = 20_000


def choose_planner(cost: str, runs: int, agents: int, steps: int) -> Planner:
    """How a replication's runs plan: ``interpreted`` for a short one under ``ops`` (see
    :data:`INTERPRET_ACTIONS`), else ``compiled``. Under ``wall`` always compiled: the costs
    measured must be the compiled inference's."""
    short = steps <= INTERPRET_STEPS and runs * agents * steps <= INTERPRET_ACTIONS
    return "interpreted" if cost == "ops" and short else "compiled"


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
        planner=setup.planner,
        model=setup.model,
    )


class _RunFile(NamedTuple):
    """A run that a local worker wrote (an Arrow IPC file of :data:`FILE_SCHEMA` rows)."""

    path: str
    rows: int


#: What a job sends back: its run's columns (or the file a local worker wrote them to) and the
#: run's CPU seconds.
_Result = tuple[dict[str, np.ndarray] | _RunFile, float]


def _timed_run(setup: _Setup, job: _Job) -> tuple[dict[str, np.ndarray], float]:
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
            planner=setup.planner,
        )


_PR_SET_PDEATHSIG = 1

# A worker process's copy of the setup, set once by the pool's initializer.
_WORKER_SETUP: list[_Setup] = []


def _die_with_parent(parent: int) -> None:
    """End this worker when the process that started it (pid ``parent``, given at spawn) dies,
    even by SIGKILL.

    Without it a killed ``replicate`` leaves its workers (and, through them, multiprocessing's
    resource tracker) running. On Linux the kernel sends SIGKILL at once (``PR_SET_PDEATHSIG``);
    elsewhere, and as a fallback, a thread notices the parent change within half a second. The
    parent's pid comes from the parent itself: read here with ``getppid()``, a parent killed
    while this worker started would already be pid 1's, and the worker would live on (issue 26,
    item 3: 2 of 5 kills at spawn left orphans).
    """
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # died before the request took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="metanav-parent-watch", daemon=True).start()


def _compile_first(setup: _Setup) -> None:
    """Compile the run engine in the parent before the workers start.

    Numba caches the compiled kernel on disk; workers that start together on an empty cache
    would each compile it (a minute each on a loaded 2-core machine), while after one short run
    here they only load it. A run of two actions of one tabular agent is enough: the kernel's
    signature does not depend on the agent.
    """
    tabular = [a for a in setup.agents if not a.startswith("DQN")]  # the DQN is not compiled
    if tabular and setup.planner == "compiled":  # interpreted runs never load the engine
        run_agent(
            setup.table,
            setup.task,
            tabular[0],
            preset=setup.rules,
            cost=setup.cost,
            seed=np.random.SeedSequence(0),
            steps=2,
        )


def _init_worker(setup_file: str, parent: int) -> None:
    # Ctrl-C reaches the whole process group: the parent stops the pool and says so in one
    # line; a worker that also took it would print its own traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # blocked while it started (_local): now ignored
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _die_with_parent(parent)
    with Path(setup_file).open("rb") as stream:
        setup: _Setup = pickle.load(stream)  # written by our parent just before
    _WORKER_SETUP[:] = [setup]
    _warm_up(setup)


def _run_to_file(job: _Job, folder: str) -> _Result:
    """Run ``job`` in a local worker and write its trace into ``folder``; return the file."""
    setup = _WORKER_SETUP[0]
    columns, cpu = _timed_run(setup, job)
    table = _to_arrow(columns, job.run, setup.root)
    path = Path(folder) / f"run-{job.run}.agent-{setup.agents.index(job.agent)}.arrow"
    with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_file(sink, FILE_SCHEMA) as writer:
        writer.write_table(table)
    return _RunFile(str(path), table.num_rows), cpu


def _take_up(payload: dict[str, np.ndarray] | _RunFile, run: int, root: int) -> pa.Table:
    """A job's run as an Arrow table: converted here, or memory-mapped from a worker's file."""
    if not isinstance(payload, _RunFile):
        return _to_arrow(payload, run, root)
    with pa.memory_map(payload.path) as source:
        table = pa.ipc.open_file(source).read_all()
    if table.num_rows != payload.rows:
        msg = f"the run file {payload.path!r} holds {table.num_rows} rows, not {payload.rows}"
        raise SimError(msg)
    return table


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
        "run": from_numpy(np.full(n, run, dtype=np.int32), pa.int32()),
        "seed": from_numpy(np.full(n, root, dtype=np.int64), pa.int64()),
    }
    for name in _LOOP_COLUMNS:
        values = np.asarray(columns[name])
        # The loop marks a clock it did not read (cost "ops") with NOT_MEASURED: null on disk.
        unmeasured = values == NOT_MEASURED if name in _MEASURED else None
        arrays[name] = from_numpy(values, FILE_SCHEMA.field(name).type, unmeasured)
    return pa.table(arrays, schema=FILE_SCHEMA)


# ------------------------------------------------------------------------------ executors


class _Pending(Protocol):
    """A job's future: a concurrent.futures or a dask.distributed one."""

    def result(self) -> _Result: ...


_Submit = Callable[[_Job], _Pending]


@contextmanager
def _local(setup: _Setup, workers: int, scratch: Path) -> Iterator[_Submit]:
    if workers == 1:
        _warm_up(setup)

        def submit_here(job: _Job) -> Future[_Result]:
            done: Future[_Result] = Future()
            done.set_result(_timed_run(setup, job))
            return done

        yield submit_here
        return
    _compile_first(setup)
    # spawn, not fork: the parent may hold threads (the progress bar), which fork does not copy.
    context = multiprocessing.get_context("spawn")
    # The setup (the table) goes by file, not with the spawned process: CPython's parent writes
    # that to the new process's pipe while holding the pipe's other end, so a worker that ended
    # before reading it all (an unguarded script: metanav.sim.main_guard) left the parent blocked.
    setup_file = scratch / "setup.pickle"
    with setup_file.open("wb") as stream:
        pickle.dump(setup, stream, protocol=pickle.HIGHEST_PROTOCOL)
    pool = ProcessPoolExecutor(
        workers,
        mp_context=context,
        initializer=_init_worker,
        initargs=(str(setup_file), os.getpid()),
    )

    def submit(job: _Job) -> Future[_Result]:
        # A submit may start a worker, and a Ctrl-C in its start-up (before _init_worker) was a
        # "Fatal Python error" and a traceback. Blocked here, SIGINT stays blocked in the new
        # interpreter (the mask survives exec) until its initializer ignores it; here it is
        # delivered as the block ends.
        with _sigint_blocked():
            return pool.submit(_run_to_file, job, str(scratch))

    try:
        yield submit
    except BrokenProcessPool as err:
        pool.shutdown(wait=True, cancel_futures=True)
        raise broken_pool_error(err) from err
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    if not hasattr(signal, "pthread_sigmask"):  # not on Windows
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


# ------------------------------------------------------------------------------ replicate


def _unused_states(table: TransitionTable) -> list[str]:
    """A warning where most of the states a table claims appear in none of its transitions: the
    simulator holds and sweeps every state it claims."""
    counts = table.counts
    used = int(((counts.sum(axis=(1, 2)) > 0) | (counts.sum(axis=(0, 1)) > 0)).sum())
    if table.n_states <= 2 * used or table.n_states - used < 100:
        return []
    return [
        f"the table claims {table.n_states} states but only {used} appear in its transitions; "
        "the runs hold and sweep all of them (check the table's n_states)"
    ]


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
    window: int | None = None,
    hold: int | None = None,
    on_warning: Callable[[str], None] | None = None,
    planner: Planner | None = None,
    model: str | Path = "auto",
) -> ReplicationResult:
    """Run ``runs`` × ``agents`` and write ``out_dir/traces.parquet``; see the module docstring.

    ``progress=None`` shows a bar on a terminal, and a line every few seconds elsewhere.
    ``window`` and ``hold``, the phase options of the summary that will follow, are checked
    against the run's steps before any run. A task whose reward cannot be reached
    (:func:`metanav.sim.reach.reach_warnings`) is run, after a warning to ``on_warning`` (default:
    :func:`warnings.warn`).

    ``planner`` (:data:`metanav.agents.mb.Planner`): how MB's sweeps run; None chooses
    (:func:`choose_planner`). ``workers=None``: the machine's cores, or this process alone for a
    replication of at most :data:`IN_PROCESS_ACTIONS` actions.

    ``model``: the world's transition model. ``auto``: the ``model.parquet`` beside the table
    where there is one (``metanav transitions --model``), else the table; ``first``: the table;
    or the path of a ``model.parquet`` of the table's map. The agents see the table's states
    whichever runs the world.
    """
    check_not_importing_main("replicate()")
    names = resolve_agents(agents)
    rules = resolve_preset(preset)
    _check(cost, runs, seed, workers)
    table_file = Path(table_dir) / TABLE_FILE if Path(table_dir).is_dir() else Path(table_dir)
    table = read_any_table(Path(table_dir))
    task = load_task(Path(task_path), steps=steps)
    validate(task, table)
    latent, model_file = _world_model(model, table_file)
    if latent is not None:
        check_model(latent, table, task)
    n_steps = int(task.steps)
    check_phase_options(window=window, hold=hold, steps=n_steps)
    check_request(runs, len(names), n_steps, workers or os.cpu_count() or 1, Path(out_dir))
    for message in [*_unused_states(table), *reach_warnings(task, table)]:
        if on_warning is None:
            warnings.warn(message, stacklevel=2)
        else:
            on_warning(message)
    given: object = planner  # a caller's value, whatever its annotation says
    if given is not None and given not in ("compiled", "interpreted"):
        msg = f"unknown planner {given!r}; choose 'compiled' or 'interpreted'"
        raise SimOptionError("planner", msg)
    if planner is None:
        planner = choose_planner(cost, runs, len(names), n_steps)
    if planner == "compiled" and any(not a.startswith("DQN") for a in names):
        from metanav.sim.engine_cache import engine_cached

        if not engine_cached():
            message = (
                "the compiled engine of these sources is not in numba's cache yet: it is compiled "
                "first (about 20 s, once; `python -m metanav.sim.warm` does it ahead, as "
                "`make install` does)"
            )
            if on_warning is None:
                warnings.warn(message, stacklevel=2)
            else:
                on_warning(message)
    if workers is None and not scheduler and runs * len(names) * n_steps <= IN_PROCESS_ACTIONS:
        workers = 1  # a short replication: starting workers costs more than its runs
    setup = _Setup(table, task, seed, rules, cost, n_steps, names, planner, latent)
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
        "planner": planner,
        "model": "first" if latent is None else latent.kind,
        "model_file": None if model_file is None else str(model_file),
        "model_settings": None
        if latent is None
        else {"kappa": latent.kappa, "beta": latent.beta, "hidden_states": latent.n_hidden},
    }
    model_inputs = [] if model_file is None else [model_file]
    provenance = Provenance(
        TRACES.name,
        TRACES.version,
        inputs=describe_inputs([table_file, *model_inputs, Path(task_path), *_change_tables(task)]),
        parameters=parameters,
    )

    def executor(scratch: Path) -> contextlib.AbstractContextManager[_Submit]:
        """Where the runs go: a Dask cluster, or local workers that leave runs in ``scratch``."""
        if scheduler:
            return dask_executor(setup, scheduler, _timed_run, _warm_up)
        return _local(setup, pool_size, scratch)

    pool_size = min(workers, len(jobs))
    started = time.perf_counter()
    with (
        replication_staging(Path(out_dir), names, provenance) as (streams, scratch),
        executor(scratch) as submit,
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
            payload, cpu = future.result()
            cpu_seconds += cpu
            upcoming = next(queue, None)
            if upcoming is not None:
                pending.append((upcoming, submit(upcoming)))
            streams[job.agent].write(_take_up(payload, job.run, seed))
            if isinstance(payload, _RunFile):
                Path(payload.path).unlink()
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


def _world_model(model: str | Path, table_file: Path) -> tuple[LatentModel | None, Path | None]:
    """The model ``replicate(model=...)`` names, read and checked against the table."""
    from metanav.core.model import MODEL_FILE, read_model

    if str(model) == "first":
        return None, None
    path = table_file.parent / MODEL_FILE if str(model) == "auto" else Path(model)
    if str(model) == "auto" and not path.exists():
        return None, None
    if str(model) not in ("auto", "first") and not path.exists():
        msg = (
            f"model={str(model)!r}: no such file; give auto (the folder's model.parquet), first "
            "(the table) or a model.parquet's path (made by `metanav transitions --model`)"
        )
        raise SimOptionError("model", msg)
    try:
        latent = read_model(path, table_file)
    except MetanavError as err:
        raise SimOptionError("model", f"model={str(model)!r}: {err}") from err
    if latent.kind == "first":  # the table itself: run it as the table
        return None, None
    return latent, path


def _change_tables(task: Task) -> list[Path]:
    """Files of the tables a task swaps in, for the provenance (hashed like the other inputs)."""
    paths = []
    for change in task.changes:
        if change.table is not None:
            path = Path(change.table)
            paths.append(path / TABLE_FILE if path.is_dir() else path)
    return paths
