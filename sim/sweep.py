"""Parameter sweeps: which arbitration keeps MB-only's reward at a fraction of its cost.

A sweep runs, for each agent (a criterion: ``MC-EC``, ``MC-Gate``, ...) and each point of a grid
over the preset's parameters (``gate.on_bits=0.5,1,1.5``: a record of
:class:`metanav.agents.params.Preset`, a field, the values), one seeded replication of ``runs`` runs
(:func:`metanav.sim.replicate.replicate`, locally or on a Dask scheduler), and sets it against MB
only, the reference, run once with the same runs. The objectives of a point are its reward ratio
(mean total reward over MB-only's) and its cost ratio (mean total inference cost over MB-only's;
``cost="ops"`` by default, counted backups, so that a sweep is bit-for-bit repeatable), each
with a 95 % BCa bootstrap interval (:func:`metanav.sim.intervals.ratio_interval`). Each agent's
default (the preset's own values of the swept fields) is run as a point too, so that the figure can
mark it.

Run seeds are those of a replication (:func:`metanav.sim.replicate.run_seed`: root seed, run,
agent): every point of one agent runs on the same seeds (common random numbers across the grid).

Resuming: each point's result is ``points/<key>/point.json``, written atomically once its
replication is done, ``key`` a hash of everything that makes the point (agent, parameters,
preset, table and task files, runs, steps, seed, cost). ``steps`` equal to the task's own is
keyed as no ``steps`` (the same runs); the steps run are in the provenance (``run_steps``). A
sweep asked again in the same folder runs only the points whose result is missing, so a killed
sweep loses at most the points in progress; adding values to a grid runs only the new points. A
sweep that fails leaves its finished points and removes the rest of what it made (an unfinished
point, and ``points/`` and ``out_dir`` if they are then empty and were not there before).

Checked before anything runs: every point the grid (or the search) can make is built into the
preset's records, which refuse a value outside its domain or choices
(:mod:`metanav.agents.params`); a replication's folder (``metanav replicate -o``) is refused as
``out_dir``.

Outputs (``out_dir``), each with its provenance: ``sweep.parquet``, one row per point of this
sweep (parameters, per-run rewards and costs, the ratios and their intervals, whether it is on
the Pareto front); ``front.parquet``, the front alone; ``pareto.png``, reward ratio against cost
ratio with the front, the paper's claim (0.95 at 1/3) and each agent's default.

Search: the grid (every combination), or ``search="nsga2"``: Optuna's NSGA-II (the optional
extra ``metanav[search]``) over the same axes' values, ``trials`` points per agent, two
objectives (maximise the reward ratio, minimise the cost ratio), its study kept in
``study.db`` (SQLite) so that a killed search resumes: finished trials stay, a trial's point
already on disk is not run again, and the trial the kill interrupted, which Optuna would keep
RUNNING, is marked FAIL (the folder's lock rules out another session running it). The sampler
is seeded, but a resumed search need not propose the same points as one run in one go (the
sampler's state is rebuilt from the study, not saved); each point's result is still bit-for-bit
repeatable under ``ops``.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import shutil
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from metanav.agents.params import Preset, field_choices
from metanav.core.atomic import write_json_atomic, write_parquet_atomic
from metanav.core.outfolder import check_replaceable, folder_lock, output_folder
from metanav.core.progress import progress_bar
from metanav.core.provenance import Provenance, describe_inputs
from metanav.core.table import TABLE_FILE
from metanav.core.traces import TRACES_DIR, read_traces
from metanav.sim.errors import SimError, SimOptionError
from metanav.sim.intervals import RESAMPLES, ratio_interval
from metanav.sim.main_guard import check_not_importing_main
from metanav.sim.replicate import COSTS, replicate
from metanav.sim.resolve import agent_setup, resolve_agents, resolve_preset
from metanav.sim.sweep_figure import pareto_figure
from metanav.sim.sweep_search import nsga2, trials_to_run
from metanav.sim.task import load_task, read_any_table, validate

__all__ = [
    "PAPER_CLAIM",
    "REFERENCE",
    "Axis",
    "SweepResult",
    "apply_point",
    "grid",
    "pareto_front",
    "parse_axis",
    "pick",
    "sweep",
]

#: The paper's claim: MC-EC keeps 0.95 of MB-only's reward at a third of its cost.
PAPER_CLAIM = (1.0 / 3.0, 0.95)
#: The agent every point is set against.
REFERENCE = "MB"
SWEEP_SCHEMA, SWEEP_VERSION = "sweep", 1
POINT_FILE = "point.json"
#: What a sweep's folder holds: the results, the finished points, the search's storage (and its
#: SQLite journal while it runs).
SWEEP_CONTENTS = ("sweep.parquet", "front.parquet", "pareto.png", "points", "study.db*")
#: The multi-objective search's Optuna storage (SQLite), beside the points.
STUDY_FILE = "study.db"
#: "grid": every combination of the axes' values; "nsga2": Optuna's NSGA-II over them.
SEARCHES = ("grid", "nsga2")

Value = float | int | str | bool


class Axis(NamedTuple):
    """One swept parameter: ``record.field`` of the preset, its values, and the agent it is
    swept for (None: every agent of the sweep)."""

    path: str
    values: tuple[Value, ...]
    agent: str | None = None


class SweepResult(NamedTuple):
    """Where the sweep's outputs went, how many points it has and how many it ran now."""

    table: Path
    front: Path
    figure: Path
    points: int
    ran: int


def _value(text: str) -> Value:
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text.strip()


def parse_axis(text: str, rules: Preset) -> Axis:
    """``"gate.on_bits=0.5,1,2"`` as an :class:`Axis`, its record and field checked;
    ``"MC-EC:mc.eta=1,7"`` sweeps it for that agent alone."""
    path, sep, listed = text.partition("=")
    agent, colon, path = path.rpartition(":") if ":" in path else ("", "", path)
    path = path.strip()
    record, _, name = path.partition(".")
    parts = {f.name for f in fields(Preset)} - {"name"}
    if not sep or not listed.strip() or record not in parts or not name:
        msg = (
            f"params={text!r} must read RECORD.FIELD=V1,V2,... with RECORD one of "
            f"{', '.join(sorted(parts))} (e.g. gate.on_bits=0.5,1,2)"
        )
        raise SimOptionError("params", msg)
    known = {f.name for f in fields(getattr(rules, record))}
    if name not in known:
        choices = ", ".join(sorted(known))
        msg = f"params={text!r}: {record} has no field {name!r}; choose from {choices}"
        raise SimOptionError("params", msg)
    values = tuple(_value(v) for v in listed.split(",") if v.strip())
    allowed = field_choices(type(getattr(rules, record))).get(name, ())
    for value in values:
        if allowed and value not in allowed:
            listed_choices = ", ".join(repr(c) for c in allowed)
            msg = f"params={text!r}: {path} must be one of {listed_choices}, not {value!r}"
            raise SimOptionError("params", msg)
    current = getattr(getattr(rules, record), name)
    if isinstance(current, float) and not isinstance(current, bool):
        # 1 on a float field is 1.0: the same point (and key) as the preset's own value
        values = tuple(
            float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in values
        )
    for value in values:
        _check_value(text, path, name, current, value)
    return Axis(path, values, agent.strip() if colon else None)


# Fields that must be positive whatever their record (a temperature, a window, a clock tick).
_POSITIVE = {"tau", "window", "clock_ns"}


def _check_value(text: str, path: str, name: str, current: Value, value: Value) -> None:
    """Refuse a value of the wrong kind for the field (the preset's own value says which), a
    number that is not finite, and a non-positive temperature, window or clock tick."""

    def kind(v: Value) -> str:
        if isinstance(v, bool):
            return "true or false"
        if isinstance(v, int):
            return "an integer"
        return "a number" if isinstance(v, float) else "a word"

    wanted = kind(current) if current is not None else "an integer"
    if kind(value) != wanted:
        msg = f"params={text!r}: {path} takes {wanted}, not {value!r}"
        raise SimOptionError("params", msg)
    if isinstance(value, float) and not np.isfinite(value):
        msg = f"params={text!r}: {path}={value!r} is not a finite number"
        raise SimOptionError("params", msg)
    if name in _POSITIVE and isinstance(value, int | float) and value <= 0:
        msg = f"params={text!r}: {path} must be positive, not {value!r}"
        raise SimOptionError("params", msg)


def _reads(thing: object, depth: int = 2) -> list[str]:
    """The parameters ``thing`` (an expert or a criterion) was built with: its records and
    scalars, and those of the agents' objects it holds (a Watched MF's MF), ``depth`` deep."""
    found: list[str] = []
    for name, value in sorted(vars(thing).items()):
        record = is_dataclass(value) and not isinstance(value, type)
        if record or isinstance(value, bool | int | float | str):
            found.append(f"{name}={value!r}")
        elif depth and type(value).__module__.startswith("agents.") and hasattr(value, "__dict__"):
            found += [f"{name}.{inner}" for inner in _reads(value, depth - 1)]
    return found


def _what_runs_read(agent: str, rules: Preset) -> str:
    """What of ``rules`` a run of ``agent`` reads: what its experts and criterion were built
    with, the meta-controller's record where it arbitrates (its eta reaches the run only
    through the criterion), and the run's rules."""
    setup = agent_setup(agent, 2, 8, rules)  # the sizes do not change what is read
    parts = [_reads(e) for e in setup.experts] + [_reads(setup.criterion)]
    if len(setup.experts) > 1:
        parts.append([repr(replace(rules.mc, eta=0.0))])
    parts.append([repr(rules.run)])
    return repr(parts)


def _check_read(
    axes: Sequence[Axis], agents: Sequence[str], rules: Preset, texts: Sequence[str]
) -> None:
    """Refuse an axis that an agent it is swept for does not read (its points would repeat one
    run under several names), or that would apply to the reference, MB, which is not swept."""
    for axis, text in zip(axes, texts, strict=True):
        for agent in agents:
            if axis.agent not in (None, agent):
                continue
            if agent == REFERENCE:
                msg = (
                    f"params={text!r}: {REFERENCE} is the reference every point is measured "
                    "against, run once at the preset's values, so no axis is swept for it; name "
                    f"the agents to sweep, as 'AGENT:{axis.path}=...'"
                )
                raise SimOptionError("params", msg)
            seen = {_what_runs_read(agent, apply_point(rules, {axis.path: v})) for v in axis.values}
            if len(axis.values) > 1 and len(seen) == 1:
                msg = (
                    f"params={text!r}: {agent} does not read {axis.path} (its runs would be the "
                    f"same at every value); sweep it for the agents that do, as "
                    f"'AGENT:{axis.path}=...'"
                )
                raise SimOptionError("params", msg)


def grid(axes: Sequence[Axis]) -> list[dict[str, Value]]:
    """Every combination of the axes' values, the last axis varying fastest."""
    paths = [a.path for a in axes]
    return [
        dict(zip(paths, combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


def apply_point(rules: Preset, point: Mapping[str, Value]) -> Preset:
    """``rules`` with the point's fields replaced, named after them (the name goes into the
    replication's provenance)."""
    by_record: dict[str, dict[str, Value]] = {}
    for path, value in point.items():
        record, _, name = path.partition(".")
        by_record.setdefault(record, {})[name] = value
    changed: dict[str, Any] = {}
    for record, values in by_record.items():
        try:  # a record's fields at once: its checks may tie them (gate: off_bits <= on_bits)
            changed[record] = replace(getattr(rules, record), **values)
        except (TypeError, ValueError) as err:
            given = ", ".join(f"{record}.{name}={value!r}" for name, value in values.items())
            raise SimOptionError("params", f"params={given!r}: {err}") from err
    label = ",".join(f"{k}={v}" for k, v in sorted(point.items()))
    return replace(rules, name=f"{rules.name}+{label}" if label else rules.name, **changed)


def _defaults(rules: Preset, paths: Sequence[str]) -> dict[str, Value]:
    point = {}
    for path in paths:
        record, _, name = path.partition(".")
        point[path] = getattr(getattr(rules, record), name)
    return point


def pareto_front(reward: Sequence[float], cost: Sequence[float]) -> list[bool]:
    """Which points no other point beats: at least the reward at most the cost, one strictly."""
    r, c = np.asarray(reward, dtype=float), np.asarray(cost, dtype=float)
    front = []
    for i in range(len(r)):
        beaten = (r >= r[i]) & (c <= c[i]) & ((r > r[i]) | (c < c[i]))
        front.append(not bool(beaten.any()))
    return front


def pick(rows: Sequence[Mapping[str, Any]], agent: str, reward_floor: float = 0.95) -> Any:
    """The rule, stated before the sweep's results were seen, that chooses an agent's point:
    among its points whose reward ratio is at least ``reward_floor`` (the paper's 0.95), the
    cheapest; if none gets there, the one with the highest reward ratio (the cheaper on a tie).
    ``rows`` are :func:`sweep`'s table rows (``table.to_pylist()``)."""
    mine = [r for r in rows if r["agent"] == agent and not r["is_reference"]]
    if not mine:
        msg = f"agent={agent!r} has no point in this sweep"
        raise SimOptionError("agent", msg)
    enough = [r for r in mine if r["reward_ratio"] >= reward_floor]
    if enough:
        return min(enough, key=lambda r: (r["cost_ratio"], -r["reward_ratio"]))
    return max(mine, key=lambda r: (r["reward_ratio"], -r["cost_ratio"]))


def _key(agent: str, point: Mapping[str, Value], context: Mapping[str, Any]) -> str:
    made = json.dumps(
        {"agent": agent, "point": dict(point), **context}, sort_keys=True, default=str
    )
    return hashlib.sha256(made.encode()).hexdigest()[:16]


def _run_totals(traces: Path, runs: int) -> dict[str, list[float]]:
    frame = read_traces(traces)
    by_run = frame.groupby("run")
    totals = {
        "reward": by_run["reward"].sum(),
        "cost_ops": by_run["cost_ops"].sum(),
        # the measured columns are null under ops: their sums are then NaN, not 0
        "cost_s": by_run["cost_ns"].sum(min_count=1) * 1e-9,
        "mc_s": by_run["mc_ns"].sum(min_count=1) * 1e-9,
    }
    return {
        name: [float(v) for v in column.reindex(range(runs))] for name, column in totals.items()
    }


_NOTHING = " (nothing was written)"


def _run_point(
    folder: Path, agent: str, rules: Preset, keep_traces: bool, **options: Any
) -> dict[str, Any]:
    if folder.exists():
        shutil.rmtree(folder)  # an earlier attempt that did not finish
    try:
        replicate(
            options.pop("table"),
            options.pop("task"),
            folder,
            agents=agent,
            preset=rules,
            progress=False,
            **options,
        )
    except SimError as err:  # a replication's "(nothing was written)" is not the sweep's story
        said = str(err)
        if not said.endswith(_NOTHING):
            raise
        kept = sum(1 for _ in folder.parent.glob(f"*/{POINT_FILE}"))
        points = "1 finished point is" if kept == 1 else f"{kept} finished points are"
        msg = (
            f"{said.removesuffix(_NOTHING)} ({points} kept in {str(folder.parent)!r}: run it "
            "again to resume)"
        )
        raise SimError(msg) from err
    totals = _run_totals(folder / TRACES_DIR, options["runs"])
    if not keep_traces:
        shutil.rmtree(folder / TRACES_DIR)
    return totals


#: What a replication's folder holds (``metanav replicate -o``): a sweep does not go there.
_REPLICATION_OUTPUTS = (TRACES_DIR, "summary.json", "summary.md")


def _check_not_a_replication(out_dir: Path) -> None:
    """Refuse a replication's output folder as a sweep's: its files would mix with the
    sweep's, and the next ``replicate`` there would refuse the sweep's own."""
    found = [name for name in _REPLICATION_OUTPUTS if (out_dir / name).exists()]
    if found:
        msg = (
            f"out_dir={str(out_dir)!r} holds a replication's {found[0]!r}; "
            "give a sweep its own folder"
        )
        raise SimOptionError("out_dir", msg)


@contextlib.contextmanager
def _cleaned_up(made: Sequence[Path], points: Path) -> Iterator[None]:
    """On failure, remove the point left unfinished, and the folders in ``made`` (this sweep's)
    that are then empty: a failed sweep leaves its finished points (to resume), nothing else."""
    try:
        yield
    except BaseException:
        for folder in sorted(points.glob("*")) if points.is_dir() else ():
            if folder.is_dir() and not (folder / POINT_FILE).exists():
                shutil.rmtree(folder, ignore_errors=True)
        for folder in reversed(made):  # the deepest first
            with contextlib.suppress(OSError):  # not empty: it holds what must stay
                folder.rmdir()
        raise


def _warn(message: str) -> None:
    warnings.warn(message, stacklevel=3)


def sweep(
    table_dir: Path,
    task_path: Path,
    out_dir: Path,
    *,
    agents: str | Sequence[str],
    params: Sequence[str] = (),
    runs: int = 20,
    steps: int | None = None,
    seed: int = 0,
    preset: str | Preset = "paper",
    cost: str = "ops",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
    keep_traces: bool = False,
    defaults: bool = True,
    search: str = "grid",
    trials: int = 40,
    on_warning: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run the grid of ``params`` for each of ``agents``, and MB only; see the module docstring.

    ``params`` holds one ``RECORD.FIELD=V1,V2,...`` per axis; with none, each agent's default
    alone is run (``defaults=False`` leaves the defaults out when a grid is given: a
    validation of chosen points). ``keep_traces`` keeps each point's traces.parquet (large)
    beside its result. ``on_warning`` (default :func:`warnings.warn`) hears what the sweep
    wants said: that a resumed NSGA-II search draws its remaining trials anew.
    """
    check_not_importing_main("sweep()")
    names = resolve_agents(agents)
    rules = resolve_preset(preset)
    if search not in SEARCHES:
        msg = f"search={search!r} must be one of {', '.join(SEARCHES)}"
        raise SimOptionError("search", msg)
    if search == "nsga2" and (trials < 1 or not params):
        msg = f"search='nsga2' needs params to search and trials >= 1 (trials={trials!r})"
        raise SimOptionError("trials", msg)
    if cost not in COSTS:
        msg = f"cost={cost!r} must be one of {', '.join(COSTS)} (the inference cost model)"
        raise SimOptionError("cost", msg)
    axes = [parse_axis(text, rules) for text in params]
    for axis in axes:
        if axis.agent is not None and axis.agent not in names:
            msg = f"params names agent {axis.agent!r}, which agents={agents!r} does not sweep"
            raise SimOptionError("params", msg)
    for agent in names:  # every point a grid or a search can make, before anything runs
        for point in grid([a for a in axes if a.agent in (None, agent)]):
            apply_point(rules, point)
    _check_read(axes, names, rules, params)
    paths = list(dict.fromkeys(a.path for a in axes))
    _check_not_a_replication(Path(out_dir))
    # Read both at once: a missing or malformed table or task is a one-line error before anything
    # runs; the tables the task swaps in are inputs too (a point's key holds their digests).
    task_read, table_read = load_task(Path(task_path)), read_any_table(Path(table_dir))
    if steps is not None:  # checked against the task's changes too
        run_steps = int(load_task(Path(task_path), steps=steps).steps)
    else:
        run_steps = int(task_read.steps)
    validate(task_read, table_read)
    table_file = Path(table_dir) / TABLE_FILE if Path(table_dir).is_dir() else Path(table_dir)
    swapped = [c.table for c in task_read.changes if c.table is not None]
    swapped_files = [t / TABLE_FILE if t.is_dir() else t for t in swapped]
    inputs = describe_inputs([table_file, Path(task_path), *swapped_files])
    context = {
        "inputs": [i.sha256 for i in inputs],
        "preset": rules.name,
        "runs": runs,
        # the task's own steps asked for are no steps asked for: the same run, the same key
        # (None for both, which keeps the keys of sweeps run without steps; the task's digest
        # is in the key, so the steps run are still determined by it)
        "steps": None if run_steps == task_read.steps else run_steps,
        "seed": seed,
        "cost": cost,
    }
    planned: list[tuple[str, dict[str, Value], bool]] = [(REFERENCE, {}, False)]
    for agent in names:
        if agent == REFERENCE:
            continue
        mine = [a for a in axes if a.agent in (None, agent)]
        default = _defaults(rules, [a.path for a in mine])
        points = grid(mine) if mine and search == "grid" else []  # a search proposes its own
        planned.extend((agent, p, p == default) for p in points)
        if default not in points and (defaults or not points):
            planned.append((agent, default, True))
    keyed = {_key(a, p, context): (a, p, d) for a, p, d in planned}
    folder = Path(out_dir) / "points"
    options = {"table": Path(table_dir), "task": Path(task_path), "runs": runs, "steps": steps,
               "seed": seed, "cost": cost, "workers": workers, "scheduler": scheduler}  # fmt: skip
    ran: list[str] = []
    cost_column = "cost_ops" if cost == "ops" else "cost_s"
    studies: dict[str, tuple[list[Axis], dict[str, Value], str]] = {}
    for agent in names if search == "nsga2" else ():
        if agent != REFERENCE:
            mine = [a for a in axes if a.agent in (None, agent)]
            study = f"{agent}-{_key(agent, {}, {**context, 'axes': [list(a) for a in mine]})}"
            studies[agent] = (mine, _defaults(rules, [a.path for a in mine]), study)
    # Made by this sweep: removed again if it fails before leaving anything in them.
    made = [p for p in (Path(out_dir), folder) if not p.exists()]
    # One sweep at a time in a folder: a second would delete the first's points in progress.
    with (
        folder_lock(Path(out_dir).absolute()),
        _cleaned_up(made, folder),
        progress_bar(progress) as bar,
    ):
        check_replaceable(Path(out_dir).absolute(), SWEEP_CONTENTS)  # before any point runs
        # the trials this session runs (a resumed search runs only the rest); the reference,
        # evaluated again for the search, is counted once
        to_run = {
            agent: trials_to_run(Path(out_dir) / STUDY_FILE, study, trials)
            for agent, (_, _, study) in studies.items()
        }
        searched = sum(to_run.values())
        for agent, left in to_run.items():
            if 0 < left < trials:
                (on_warning or _warn)(
                    f"resuming {agent}'s NSGA-II search: its {trials - left} finished trials "
                    f"are kept and the {left} still to run are drawn anew (the sampler seeded past "
                    "the kept trials), so its points can differ from those of an "
                    "uninterrupted search with the same seed"
                )
        task = bar.add_task(f"{len(keyed) + searched} points × {runs} runs",
                            total=(len(keyed) + searched) * runs)  # fmt: skip

        def ensure(key: str, *, count: bool = True) -> dict[str, Any]:
            """The point's result, run first if it is not on disk yet."""
            path = folder / key / POINT_FILE
            if not path.is_file():
                agent, point, _ = keyed[key]
                totals = _run_point(
                    folder / key, agent, apply_point(rules, point), keep_traces, **options
                )
                write_json_atomic({"agent": agent, "parameters": point, **context, **totals}, path)
                ran.append(key)
            if count:
                bar.advance(task, runs)
            loaded: dict[str, Any] = json.loads(path.read_text())
            return loaded

        for key in list(keyed):
            ensure(key)
        if studies:
            (reference,) = [k for k, (a, p, _) in keyed.items() if a == REFERENCE and not p]
            ref = ensure(reference, count=False)
            for agent, (mine, default, study) in studies.items():

                def evaluate(
                    point: dict[str, Value], agent: str = agent, default: dict[str, Value] = default
                ) -> tuple[float, float]:
                    key = _key(agent, point, context)
                    keyed[key] = (agent, point, point == default)
                    got = ensure(key)
                    return (
                        float(np.mean(got["reward"]) / np.mean(ref["reward"])),
                        float(np.mean(got[cost_column]) / np.mean(ref[cost_column])),
                    )

                found = nsga2([(a.path, a.values) for a in mine], evaluate, trials=trials,
                              seed=seed, storage=Path(out_dir) / STUDY_FILE,
                              study_name=study)  # fmt: skip
                for point in found:  # earlier sessions' trials too: their points are on disk
                    key = _key(agent, point, context)
                    keyed.setdefault(key, (agent, point, point == default))
        results = {k: json.loads((folder / k / POINT_FILE).read_text()) for k in keyed}
        parameters = {**context, "agents": list(names), "params": list(params),
                      "reference": REFERENCE, "search": search,
                      "trials": trials if search == "nsga2" else None, "workers": workers,
                      "scheduler": scheduler, "bootstrap": RESAMPLES, "defaults": defaults,
                      "run_steps": run_steps}  # fmt: skip
        table = _table(keyed, results, paths, cost)
        provenance = Provenance(SWEEP_SCHEMA, SWEEP_VERSION, inputs=inputs, parameters=parameters,
                                summary={"points": len(keyed), "ran": len(ran)})  # fmt: skip
        # The result files are swapped in together with the points (hard links, under the lock
        # held since the start): the folder is wholly the old sweep's or wholly this one's.
        out = Path(out_dir)
        with output_folder(out, contents=SWEEP_CONTENTS, keep=("points", STUDY_FILE),
                           locked=True) as staged:  # fmt: skip
            write_parquet_atomic(table, staged.staging / "sweep.parquet", provenance)
            front = table.filter(pc.equal(table["on_front"], True))
            write_parquet_atomic(front, staged.staging / "front.parquet", provenance)
            pareto_figure(table, staged.staging / "pareto.png", cost=cost)
    figure = out / "pareto.png"
    return SweepResult(out / "sweep.parquet", out / "front.parquet", figure, len(keyed), len(ran))


def _table(
    keyed: Mapping[str, tuple[str, dict[str, Value], bool]],
    results: Mapping[str, dict[str, Any]],
    paths: Sequence[str],
    cost: str,
) -> pa.Table:
    cost_column = "cost_ops" if cost == "ops" else "cost_s"
    (reference,) = [k for k, (a, p, _) in keyed.items() if a == REFERENCE and not p]
    ref = results[reference]
    rows: dict[str, list[Any]] = {name: [] for name in (
        "agent", "key", "parameters", *paths, "is_default", "is_reference", "runs",
        "rewards", "costs", "mc_seconds", "reward_mean", "cost_mean",
        "reward_ratio", "reward_ratio_low", "reward_ratio_high",
        "cost_ratio", "cost_ratio_low", "cost_ratio_high", "total_ratio")}  # fmt: skip
    for key, (agent, point, is_default) in keyed.items():
        got = results[key]
        rewards, costs = got["reward"], got[cost_column]
        reward = ratio_interval(rewards, ref["reward"])  # seeded: repeatable
        spent = ratio_interval(costs, ref[cost_column])
        total: float | None = None  # null, not NaN, where not measured: tables compare equal
        if cost == "wall":  # inference plus the MC's own work, against MB-only's
            ours = np.add(got["cost_s"], got["mc_s"]).mean()
            total = float(ours / np.add(ref["cost_s"], ref["mc_s"]).mean())
        for name, value in (
            ("agent", agent), ("key", key), ("parameters", json.dumps(point, sort_keys=True)),
            ("is_default", is_default), ("is_reference", key == reference),
            ("runs", len(rewards)), ("rewards", rewards), ("costs", costs),
            ("mc_seconds", [None if np.isnan(v) else v for v in got["mc_s"]]),
            ("reward_mean", float(np.mean(rewards))),
            ("cost_mean", float(np.mean(costs))), ("reward_ratio", reward[0]),
            ("reward_ratio_low", reward[1]), ("reward_ratio_high", reward[2]),
            ("cost_ratio", spent[0]), ("cost_ratio_low", spent[1]),
            ("cost_ratio_high", spent[2]), ("total_ratio", total),
        ):  # fmt: skip
            rows[name].append(value)
        for path in paths:
            value = point.get(path)
            rows[path].append(float(value) if isinstance(value, int | float) else None)
    # the front among the criteria (MB only, the reference, sits at (1, 1) by definition)
    rivals = [i for i, r in enumerate(rows["is_reference"]) if not r]
    on_front = pareto_front(
        [rows["reward_ratio"][i] for i in rivals], [rows["cost_ratio"][i] for i in rivals]
    )
    rows["on_front"] = [False] * len(rows["agent"])
    for i, f in zip(rivals, on_front, strict=True):
        rows["on_front"][i] = f
    columns = {name: pa.array(values) for name, values in rows.items()}
    for path in paths:
        columns[path] = pa.array(rows[path], type=pa.float64())
    return pa.table(columns)
