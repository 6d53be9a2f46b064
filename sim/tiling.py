"""Bigger worlds with a real arena's statistics: N copies of a table in a row, joined by corridors.

For the scaling study (docs/scaling.md) and for anyone who wants a world of a few hundred or
thousand states whose every state behaves like a state of the real arena. ``metanav world tile``
is the command; :func:`tile_world` and :func:`write_tiled` the library.

Design (each choice stated because a result depends on it):

- **Copies.** Copy ``c`` of a table of ``S`` states is the states ``c*S .. c*S + S - 1``; state
  ``s`` of copy ``c`` is ``c*S + s``. The counts are laid block-diagonally: every copy has the
  original's counts exactly, but for the corridors and the reset rows below.
- **Corridors.** The copies stand in a row, west to east, copy 0 westmost. Neighbouring copies
  ``c`` and ``c+1`` are joined by one corridor through their common wall: of the counts of the
  east border state's bumps when it moves +x (action 0, ``n(e, 0, e)``), ``corridor_count`` lead
  instead to the west border state of copy ``c+1``; and as many of the west border state's bumps
  moving -x (action 4, ``n(w, 4, w)``) lead back to ``e`` of copy ``c``. Counts are moved, not
  added: every pair keeps its number of executions and its number of bumps less
  ``corridor_count``, so the statistics per state stay the arena's. The border states are, unless
  given, the states whose +x (east) and -x (west) moves bump most often (the largest fraction of
  self-transitions; ties: more executions, then the lower state); on the real arena 31 and 0.
- **The task.** The task's initial states and its first rewarded state are placed in the home
  copy, copy 0 (so the agent starts at the row's west end, as in the original arena); every
  change of the task (a moved reward, a block) is placed in the goal copy, by default copy 1, the
  home copy's neighbour: the moved goal is one corridor away, whatever the number of copies.
  Before the change the task is the original's; after it the agent must find the corridor (and
  may wander into the copies beyond). The shortest paths from the initial states to each goal
  are given in :attr:`TiledWorld.distances`.
- **Reset rows.** A public world file encodes the reward's reset in the rewarded state's own row
  (every action leads to the initial states; SPEC, "The paper's arena files"). A reset row stays
  one only in the copy where that state is rewarded while the table is in force, and there its
  targets are the initial states of the home copy (where the world sends the agent). In every
  other copy the state needs its real dynamics: they are taken from the first table of the task
  (the table, then those it swaps in) in which that row is not a reset row (the real arena's
  ``newgoal`` table has state 18's, ``realistic`` state 34's).
- **Swapped tables** (``[[change]] table = ...``) are tiled the same way, with the same corridors.

With one copy the tiled world is the original table and task, unchanged.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.core.atomic import atomic_output
from metanav.core.outfolder import output_folder
from metanav.core.provenance import Provenance, describe_inputs
from metanav.core.schemas import TRANSITIONS
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.sim.errors import SimOptionError, TaskError
from metanav.sim.task import Change, Task, read_any_table, task_toml, validate

__all__ = [
    "EAST",
    "TASK_FILE",
    "WEST",
    "Corridor",
    "TiledWorld",
    "pick_corridor",
    "tile_world",
    "write_tiled",
]

#: The largest tiled table :func:`tile_world` makes (its dense counts; a run holds about as much
#: again while the world is prepared): 105 copies of the real arena are 1 GB.
MAX_TABLE_BYTES = 4 * 2**30

#: The actions that cross a corridor: +x (east) and -x (west).
EAST, WEST = 0, 4
#: The task file a tiled world is written with.
TASK_FILE = "task.toml"


class Corridor(NamedTuple):
    """The join between neighbouring copies: base-table states and the counts moved each way."""

    east: int  #: the state whose +x bumps lead into the next copy's ``west``
    west: int  #: the state whose -x bumps lead back into the previous copy's ``east``
    moved: int  #: counts moved from each bump to the corridor


@dataclass(frozen=True)
class TiledWorld:
    """A tiled table, its task, the tiled tables the task swaps in, and how it was laid out."""

    table: TransitionTable
    task: Task  #: its table changes name ``swap1``, ``swap2``, ... (relative to the task file)
    swaps: tuple[TransitionTable, ...]
    copies: int
    states_per_copy: int
    goal_copy: int
    corridor: Corridor
    #: shortest path (actions) from the nearest initial state to each rewarded state, by state
    distances: dict[int, int | None]

    @property
    def home_copy(self) -> int:
        return 0

    def parameters(self) -> dict[str, Any]:
        """What the layout was made with (for provenance)."""
        return {
            "copies": self.copies,
            "states_per_copy": self.states_per_copy,
            "home_copy": self.home_copy,
            "goal_copy": self.goal_copy,
            "corridor": self.corridor._asdict(),
            "distances": {str(k): v for k, v in self.distances.items()},
        }


def _bump_order(counts: NDArray[np.int64], action: int, avoid: set[int]) -> list[int]:
    n_states = counts.shape[0]
    tried = counts[:, action, :].sum(axis=1)
    bumps = counts[np.arange(n_states), action, np.arange(n_states)]
    candidates = [s for s in range(n_states) if tried[s] > 0 and s not in avoid]
    return sorted(candidates, key=lambda s: (-bumps[s] / tried[s], -tried[s], s))


def pick_corridor(
    tables: Sequence[TransitionTable],
    *,
    east: int | None = None,
    west: int | None = None,
    corridor_count: int = 4,
) -> Corridor:
    """The corridor for these tables (the task's table first): given or picked border states.

    Refuses border states that are a reset row of any table, or whose bump in any table has
    fewer than ``corridor_count`` counts to give.
    """
    if (
        isinstance(corridor_count, bool)
        or not isinstance(corridor_count, int)
        or corridor_count < 1
    ):
        msg = f"corridor_count={corridor_count!r} must be an integer >= 1 (counts moved each way)"
        raise SimOptionError("corridor_count", msg)
    first = tables[0]
    resets = {r for t in tables for r in t.reset_rows}
    for name, state in (("east", east), ("west", west)):
        if state is None:
            continue
        if isinstance(state, bool) or not isinstance(state, int) or not 0 <= state < first.n_states:
            msg = f"{name}={state!r} must be a state of the table (0..{first.n_states - 1})"
            raise SimOptionError(name, msg)
        if state in resets:
            msg = (
                f"{name}={state!r} is a reset-encoding row of the task's tables, not a state "
                "with real dynamics; choose another border state"
            )
            raise SimOptionError(name, msg)
    if first.n_actions <= WEST:
        msg = f"tiling needs the +x and -x actions (0 and 4); the table has {first.n_actions}"
        raise SimOptionError("table", msg)
    if east is None:
        avoid = resets if west is None else resets | {west}
        east = next(iter(_bump_order(first.counts, EAST, avoid)), None)
    if west is None:
        avoid = resets if east is None else resets | {east}
        west = next(iter(_bump_order(first.counts, WEST, avoid)), None)
    if east is None or west is None:
        msg = "no state of the table bumps moving +x and -x; give east= and west= border states"
        raise SimOptionError("east" if east is None else "west", msg)
    if east == west:
        msg = f"east={east!r} and west={west!r} must be two different states"
        raise SimOptionError("west", msg)
    for table in tables:
        for name, state, action in (("east", east, EAST), ("west", west, WEST)):
            bumps = int(table.counts[state, action, state])
            if bumps < corridor_count:
                msg = (
                    f"{name}={state!r} bumps {bumps} times moving action {action} in a table of "
                    f"the task, fewer than corridor_count={corridor_count!r}; lower "
                    "corridor_count or choose another border state"
                )
                raise SimOptionError("corridor_count", msg)
    return Corridor(east=east, west=west, moved=corridor_count)


def _stretches(task: Task, n_tables: int, offset: int, goal: int) -> list[set[int]]:
    """Per table of the task (the first, then each swap in order): the tiled states rewarded
    while it is in force (stretches of no steps do not count, as in
    :func:`metanav.sim.task.validate`)."""
    rewarded: list[set[int]] = [set() for _ in range(n_tables)]
    reward, table, since, swaps = task.reward_state, 0, 0, 0
    for change in task.changes:
        if change.at > since:
            rewarded[table].add(reward)
        if change.move_reward is not None:
            reward = goal * offset + change.move_reward
        elif change.table is not None:
            swaps += 1
            table = swaps
        since = change.at
    rewarded[table].add(reward)
    return rewarded


def _tile_counts(
    table: TransitionTable,
    copies: int,
    corridor: Corridor,
    rewarded: set[int],
    donors: Sequence[TransitionTable],
) -> TransitionTable:
    n, n_actions = table.n_states, table.n_actions
    base = table.counts
    counts = np.zeros((copies * n, n_actions, copies * n), dtype=np.int64)
    for c in range(copies):
        block = slice(c * n, (c + 1) * n)
        counts[block, :, block] = base
    kept: list[int] = []
    for row in table.reset_rows:
        donor = next((d for d in donors if row not in d.reset_rows), None)
        for c in range(copies):
            state = c * n + row
            counts[state] = 0
            if state in rewarded:  # the reset stays, to the home copy's initial states
                counts[state, :, :n] = base[row]
                kept.append(state)
            elif donor is None:
                msg = (
                    f"state {row}'s row encodes a reset in every table of the task, so copy {c} "
                    "has no real dynamics for it; give the task a table with its real transitions"
                )
                raise TaskError(msg)
            else:
                counts[state, :, _block_of(c, n)] = donor.counts[row]
    k = corridor.moved
    for c in range(copies - 1):
        e, w = c * n + corridor.east, (c + 1) * n + corridor.west
        counts[e, EAST, e] -= k
        counts[e, EAST, w] += k
        counts[w, WEST, w] -= k
        counts[w, WEST, e] += k
    return TransitionTable(counts=counts, reset_rows=tuple(sorted(kept)), extra=dict(table.extra))


def _block_of(copy: int, n_states: int) -> slice:
    """The tiled states of copy ``copy`` of an ``n_states``-state table."""
    return slice(copy * n_states, (copy + 1) * n_states)


def _distance(counts: NDArray[np.int64], starts: Sequence[int], goal: int) -> int | None:
    """Fewest actions from any of ``starts`` to ``goal`` through tried transitions."""
    successors = counts.sum(axis=1) > 0
    seen = dict.fromkeys(starts, 0)
    queue = deque(starts)
    while queue:
        state = queue.popleft()
        if state == goal:
            return seen[state]
        for nxt in np.flatnonzero(successors[state]):
            if int(nxt) not in seen:
                seen[int(nxt)] = seen[state] + 1
                queue.append(int(nxt))
    return None


def tile_world(
    table: TransitionTable,
    task: Task,
    copies: int,
    *,
    goal_copy: int | None = None,
    east: int | None = None,
    west: int | None = None,
    corridor_count: int = 4,
) -> TiledWorld:
    """``copies`` copies of ``table`` in a row, joined by corridors, with ``task`` laid on them.

    The initial states and the first reward are in copy 0; the task's changes in ``goal_copy``
    (default 1, or 0 with one copy). See the module docstring for every choice.
    """
    if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
        msg = f"copies={copies!r} must be an integer >= 1 (the copies of the table to lay out)"
        raise SimOptionError("copies", msg)
    # the tiled counts are dense (S, A, S) int64, one array per table: refuse what cannot fit
    size = (copies * table.n_states) ** 2 * table.n_actions * 8
    if size > MAX_TABLE_BYTES:
        most = math.isqrt(MAX_TABLE_BYTES // (table.n_actions * 8)) // table.n_states
        msg = (
            f"copies={copies!r} makes a table of {size / 2**30:.0f} GiB (dense counts of "
            f"{copies * table.n_states} states); at most {most} copies of this table fit in "
            f"{MAX_TABLE_BYTES / 2**30:.0f} GiB"
        )
        raise SimOptionError("copies", msg)
    goal = (1 if copies > 1 else 0) if goal_copy is None else goal_copy
    if isinstance(goal, bool) or not isinstance(goal, int) or not 0 <= goal < copies:
        msg = f"goal_copy={goal!r} must be a copy, 0..{copies - 1}"
        raise SimOptionError("goal_copy", msg)
    validate(task, table)
    swapped = [read_any_table(c.table) for c in task.changes if c.table is not None]
    tables = [table, *swapped]
    corridor = pick_corridor(tables, east=east, west=west, corridor_count=corridor_count)
    n = table.n_states
    rewarded = _stretches(task, len(tables), n, goal)
    tiled = [_tile_counts(t, copies, corridor, rewarded[i], tables) for i, t in enumerate(tables)]
    changes: list[Change] = []
    swap = 0
    for change in task.changes:
        if change.move_reward is not None:
            changes.append(replace(change, move_reward=goal * n + change.move_reward))
        elif change.block is not None:
            a, b = change.block
            changes.append(replace(change, block=(goal * n + a, goal * n + b)))
        else:
            swap += 1
            changes.append(replace(change, table=Path(f"swap{swap}")))
    new_task = Task(
        steps=task.steps,
        initial_states=task.initial_states,  # copy 0: the same numbers
        reward_state=task.reward_state,
        reward_value=task.reward_value,
        changes=tuple(changes),
        source=None,
    )
    goals = [task.reward_state, *(c.move_reward for c in changes if c.move_reward is not None)]
    distances: dict[int, int | None] = {}
    for i, t in enumerate(tiled):
        for goal_state in sorted(rewarded[i]):
            distances[goal_state] = _distance(t.counts, task.initial_states, goal_state)
    for goal_state in goals:
        distances.setdefault(
            goal_state, _distance(tiled[0].counts, task.initial_states, goal_state)
        )
    return TiledWorld(
        table=tiled[0],
        task=new_task,
        swaps=tuple(tiled[1:]),
        copies=copies,
        states_per_copy=n,
        goal_copy=goal,
        corridor=corridor,
        distances=distances,
    )


def write_tiled(
    world: TiledWorld,
    out: Path,
    *,
    inputs: Sequence[Path] = (),
    parameters: dict[str, Any] | None = None,
    locked: bool = False,
) -> Path:
    """Write ``out/transitions.parquet``, ``out/task.toml`` and ``out/swapK/transitions.parquet``
    as one folder (all or nothing), with provenance; returns the task file's final path.
    ``locked``: the caller holds ``out``'s lock (taken before tiling, which can take a while)."""
    contents = {TABLE_FILE, TASK_FILE} | {f"swap{k + 1}" for k in range(len(world.swaps))}
    described = describe_inputs(list(inputs))
    params = {"source": "world tile", **world.parameters(), **(parameters or {})}

    def provenance() -> Provenance:
        return Provenance(
            TRANSITIONS.name, TRANSITIONS.version, inputs=list(described), parameters=dict(params)
        )

    with output_folder(Path(out), contents=contents, locked=locked) as folder:
        world.table.write(folder.staging, provenance())
        for k, swapped in enumerate(world.swaps, start=1):
            swapped.write(folder.staging / f"swap{k}", provenance())
        header = (
            f"Made by `metanav world tile` (metanav {provenance().metanav_version}): "
            f"{world.copies} copies of a table of {world.states_per_copy} states.\n"
            + "".join(f"input {i.path} sha256 {i.sha256}\n" for i in described)
            + f"home copy 0, goal copy {world.goal_copy}, corridor {world.corridor._asdict()}"
        )
        with atomic_output(folder.staging / TASK_FILE) as tmp:
            tmp.write_text(task_toml(world.task, header), encoding="utf-8")
    return Path(out) / TASK_FILE
