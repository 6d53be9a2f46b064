"""Tasks: initial states, the rewarded state, the number of steps and scheduled changes (TOML).

The paper's task (Dromnelle et al. 2020, "The experimental task"): start in state 0 or 32, reach
state 18 (reward 1), be returned to an initial state, and from action 1600 on the reward is at 34.
A task file says so in a few keys (exactly these; no others are accepted, so that a typo is
caught)::

    steps = 6400
    initial_states = [0, 32]
    [reward]
    state = 18
    value = 1.0
    [[change]]          # any number of changes, each at a step
    at = 1600
    move_reward = 34    # or: block = [20, 21]  -- or: table = "path/to/other/table"

Steps count from 0: a change ``at = 1600`` applies from the 1601st action on. A ``table`` path is
relative to the task file and names a table directory, a ``transitions.parquet`` or a world
``.json`` file of the public implementation (imported with
:func:`metanav.sim.worldfile.import_world`). A ``block`` removes the transitions between two states
in both directions in the table in force (rows renormalised); a table swapped in later replaces the
dynamics wholesale, earlier blocks included.

:func:`validate` checks a task against the table it will run on: every state exists, no block
empties a tried pair's row, and no row that encodes the paper's reset (``table.reset_rows``, see
SPEC "The paper's arena files") can be acted from while its state is not the rewarded one.
"""

from __future__ import annotations

import itertools
import math
import tomllib
import warnings
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.core.errors import MetanavWarning
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimOptionError, TableError, TaskError
from metanav.sim.worldfile import import_world

__all__ = [
    "Change",
    "Task",
    "block_counts",
    "load_task",
    "read_any_table",
    "task_toml",
    "validate",
]

_TOP_KEYS = {"steps", "initial_states", "reward", "change"}
_REWARD_KEYS = {"state", "value"}
#: The largest reward a task may pay: a run of a billion steps still sums to a finite total,
#: and its variance across runs (squares of totals) stays finite too.
MAX_REWARD = 1e100
_CHANGE_KINDS = ("move_reward", "block", "table")


@dataclass(frozen=True)
class Change:
    """A scheduled change of the world, from step ``at`` on (exactly one kind is set)."""

    at: int
    move_reward: int | None = None
    block: tuple[int, int] | None = None
    table: Path | None = None

    @property
    def kind(self) -> str:
        """ "move_reward", "block" or "table"."""
        if self.move_reward is not None:
            return "move_reward"
        return "block" if self.block is not None else "table"


@dataclass(frozen=True)
class Task:
    """A task: what the world pays, where runs start, and what changes when."""

    steps: int
    initial_states: tuple[int, ...]
    reward_state: int
    reward_value: float = 1.0
    changes: tuple[Change, ...] = ()
    source: Path | None = None

    def with_steps(self, steps: int) -> Task:
        """The same task over ``steps`` actions (changes after the end never happen)."""
        return replace(self, steps=int(steps))


def _fail(where: str, what: str) -> TaskError:
    return TaskError(f"{where}: {what}")


def _int(where: str, key: str, value: Any, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _fail(where, f"{key} must be an integer >= {minimum}, not {value!r}")
    return value


def load_task(path: Path | str, *, steps: int | None = None) -> Task:
    """Read a task file; ``steps`` overrides the file's ``steps``."""
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        msg = f"steps={steps!r} must be an integer >= 1 (the actions of a run)"
        raise SimOptionError("steps", msg)
    path = Path(path)
    where = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        msg = f"no task file at {where!r}; give a task .toml (see data/tasks/)"
        raise TaskError(msg) from err
    except (OSError, UnicodeDecodeError) as err:
        raise _fail(where, f"cannot be read ({err}); give a readable task .toml") from err
    except tomllib.TOMLDecodeError as err:
        raise _fail(where, f"is not valid TOML ({err}); fix the syntax") from err
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise _fail(where, f"unknown keys {sorted(unknown)!r}; the keys are {sorted(_TOP_KEYS)!r}")
    for key in ("steps", "initial_states", "reward"):
        if key not in raw and not (key == "steps" and steps is not None):
            raise _fail(where, f"missing {key!r}; see data/tasks/paper_goal_change.toml")
    if "steps" in raw:  # checked even when overridden: a bad file is bad whatever the caller
        _int(where, "steps", raw["steps"], minimum=1)
    n_steps = _int(where, "steps", raw["steps"] if steps is None else steps, minimum=1)
    initial = raw["initial_states"]
    if not isinstance(initial, list) or not initial:
        raise _fail(where, f"initial_states must be a non-empty list of states, not {initial!r}")
    initial_states = tuple(_int(where, "initial_states", s) for s in initial)
    reward = raw["reward"]
    if not isinstance(reward, dict) or "state" not in reward:
        raise _fail(where, "[reward] needs state = N (and optionally value = 1.0)")
    if set(reward) - _REWARD_KEYS:
        extra = sorted(set(reward) - _REWARD_KEYS)
        raise _fail(where, f"unknown [reward] keys {extra!r}; the keys are ['state', 'value']")
    value = reward.get("value", 1.0)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(where, f"reward value must be a number, not {value!r}")
    if not math.isfinite(value):
        raise _fail(where, f"reward value must be a finite number, not {value!r}")
    if abs(value) > MAX_REWARD:  # a run's total must stay finite: 1e308 made inf and NaN
        raise _fail(where, f"reward value {value!r} is beyond +-{MAX_REWARD:g}; scale it down")
    raw_changes = raw.get("change", [])
    if not isinstance(raw_changes, list):
        raise _fail(where, "changes are written [[change]] (an array of tables)")
    longest = max(n_steps, raw.get("steps", n_steps))
    changes = [_change(where, path.parent, entry, longest) for entry in raw_changes]
    cut = [c for c in changes if c.at >= n_steps]  # past a shorter --steps: left out, and said
    if cut:
        left_out = ", ".join(f"{c.kind} at step {c.at}" for c in cut)
        many = len(cut) > 1
        warnings.warn(
            f"steps={n_steps} cuts the task {where!r} short: its change{'s' if many else ''} "
            f"{left_out} {'are' if many else 'is'} left out",
            MetanavWarning,
            stacklevel=2,
        )
        changes = [c for c in changes if c.at < n_steps]
    for before, after in itertools.pairwise(changes):  # changes at one step: in file order
        if after.at < before.at:
            raise _fail(
                where,
                f"the change at step {after.at} is listed after the one at step {before.at}; "
                "list the [[change]] tables in the order of their steps",
            )
    return Task(
        steps=n_steps,
        initial_states=initial_states,
        reward_state=_int(where, "reward state", reward["state"]),
        reward_value=float(value),
        changes=tuple(changes),
        source=path,
    )


def _change(where: str, base: Path, entry: Any, steps: int) -> Change:
    if not isinstance(entry, dict) or "at" not in entry:
        raise _fail(where, f"each [[change]] needs at = STEP, got {entry!r}")
    unknown = set(entry) - {"at", *_CHANGE_KINDS}
    if unknown:
        raise _fail(where, f"unknown [[change]] keys {sorted(unknown)!r}")
    at = _int(where, "change at", entry["at"])
    if at >= steps:
        raise _fail(
            where,
            f"a change at step {at!r} is past the end of a {steps}-step run "
            "(steps count from 0); lower `at` or raise steps",
        )
    kinds = [k for k in _CHANGE_KINDS if k in entry]
    if len(kinds) != 1:
        raise _fail(where, f"the change at {at} needs exactly one of {list(_CHANGE_KINDS)!r}")
    kind = kinds[0]
    if kind == "move_reward":
        return Change(at, move_reward=_int(where, "move_reward", entry[kind]))
    if kind == "block":
        pair = entry[kind]
        if not isinstance(pair, list) or len(pair) != 2 or pair[0] == pair[1]:
            raise _fail(where, f"block must be two different states [a, b], not {pair!r}")
        return Change(at, block=(_int(where, "block", pair[0]), _int(where, "block", pair[1])))
    table = entry[kind]
    if not isinstance(table, str) or not table:
        raise _fail(where, f"table must be a path (relative to the task file), not {table!r}")
    return Change(at, table=(base / table).resolve())


@lru_cache(maxsize=16)
def _read_cached(path: str, mtime_ns: int) -> TransitionTable:
    target = Path(path)
    if target.suffix == ".json":
        return import_world(target)
    return TransitionTable.read(target)


def read_any_table(path: Path) -> TransitionTable:
    """A table directory, a ``transitions.parquet`` or a world ``.json`` file (cached per file)."""
    path = Path(path)
    if not path.exists():
        msg = (
            f"no table at {str(path)!r}; give a table directory, a transitions.parquet "
            "or a world .json file"
        )
        raise TaskError(msg)
    try:
        return _read_cached(str(path.resolve()), path.stat().st_mtime_ns)
    except TableError as err:
        raise TaskError(f"the table {str(path)!r} cannot be used: {err}") from err


def block_counts(counts: NDArray[np.int64], a: int, b: int) -> NDArray[np.int64]:
    """Counts with the transitions a -> b and b -> a removed (any action)."""
    out = counts.copy()
    out[a, :, b] = 0
    out[b, :, a] = 0
    return out


def validate(task: Task, table: TransitionTable) -> None:
    """Refuse, with a one-line :class:`TaskError`, a task that cannot run on ``table``.

    Walks the task's timeline with the table in force at each change, as the world will.
    """
    where = str(task.source) if task.source else "task"
    n_states = table.n_states

    def check_state(state: int, role: str) -> None:
        if state >= n_states:
            raise _fail(
                where,
                f"{role} {state!r} is not a state of the table (states 0..{n_states - 1}); "
                "fix the task or give the table it was written for",
            )

    for state in task.initial_states:
        check_state(state, "initial state")
    check_state(task.reward_state, "the rewarded state")
    counts, resets, reward_state, since = table.counts, table.reset_rows, task.reward_state, 0
    name = "the table"
    for change in task.changes:
        if change.at > since:
            _check_resets(where, name, resets, reward_state, since)
        if change.move_reward is not None:
            check_state(change.move_reward, f"the reward moved at step {change.at}")
            reward_state = change.move_reward
        elif change.block is not None:
            a, b = change.block
            check_state(a, f"the blocked state at step {change.at}")
            check_state(b, f"the blocked state at step {change.at}")
            before = counts.sum(axis=2) > 0
            counts = block_counts(counts, a, b)
            emptied = np.argwhere(before & (counts.sum(axis=2) == 0))
            if len(emptied):
                s, act = (int(v) for v in emptied[0])
                raise _fail(
                    where,
                    f"blocking {a}<->{b} at step {change.at} leaves (state {s}, action {act}) "
                    "with no outcome; block another pair or use a table with that obstacle",
                )
        else:
            assert change.table is not None
            other = read_any_table(change.table)
            if other.counts.shape != table.counts.shape:
                raise _fail(
                    where,
                    f"the table swapped in at step {change.at} ({str(change.table)!r}) has shape "
                    f"{other.counts.shape!r}, the task's table {table.counts.shape!r}; swap in a "
                    "table of the same states and actions",
                )
            counts, resets, name = other.counts, other.reset_rows, repr(str(change.table))
        since = change.at
    _check_resets(where, name, resets, reward_state, since)


def _check_resets(
    where: str, name: str, resets: tuple[int, ...], reward_state: int, since: int
) -> None:
    for state in resets:
        if state != reward_state:
            raise _fail(
                where,
                f"from step {since} state {state} is not rewarded (the reward is at "
                f"{reward_state}) but its row in {name} encodes a reset, not its dynamics; "
                f"swap in a table with state {state}'s real transitions at that step "
                '([[change]] table = "...")',
            )


def task_toml(task: Task, header: str = "") -> str:
    """The text of a task file for ``task``, in the format :func:`load_task` reads, with ``header``
    as comment lines (the stand-in's trials and ``metanav world tile`` write tasks with it)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [
        f"steps = {task.steps}",
        f"initial_states = [{', '.join(str(s) for s in task.initial_states)}]",
        "",
        "[reward]",
        f"state = {task.reward_state}",
        f"value = {task.reward_value!r}",
    ]
    for change in task.changes:
        lines += ["", "[[change]]", f"at = {change.at}"]
        if change.move_reward is not None:
            lines.append(f"move_reward = {change.move_reward}")
        elif change.block is not None:
            lines.append(f"block = [{change.block[0]}, {change.block[1]}]")
        else:
            assert change.table is not None
            lines.append(f'table = "{change.table.as_posix()}"')
    return "\n".join(lines) + "\n"
