"""Can the task's reward be reached? A check of a task against its table, before any run.

A task whose rewarded state no tried transition leads to from the initial states (or whose
initial states have no way out) runs, but every agent earns 0, and nothing says why. This walks
the task's timeline as :func:`metanav.sim.task.validate` does (the table in force, its blocks, the
reward where it is) and, for each stretch of steps between changes, says which initial states cannot
reach the rewarded state through the tried transitions (n(s, a, s') > 0). These are warnings,
not errors: a task may mean to withhold the reward for a while.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from metanav.core.table import TransitionTable
from metanav.sim.task import Task, block_counts, read_any_table

__all__ = ["reach_warnings", "reachable_from"]


def reachable_from(counts: NDArray[np.int64], start: int) -> set[int]:
    """The states that tried transitions lead to from ``start`` (``start`` included)."""
    successors = counts.sum(axis=1) > 0  # (S, S'): some action leads s -> s'
    seen, queue = {start}, deque([start])
    while queue:
        state = queue.popleft()
        for nxt in np.flatnonzero(successors[state]):
            if int(nxt) not in seen:
                seen.add(int(nxt))
                queue.append(int(nxt))
    return seen


def _stretch(since: int, until: int) -> str:
    return f"steps {since}..{until - 1}"


def reach_warnings(task: Task, table: TransitionTable) -> list[str]:
    """One line per stretch of the task in which the reward cannot be reached, naming the
    states; empty when every initial state can reach the reward throughout."""
    counts, reward, since = table.counts, task.reward_state, 0
    name = "the table"
    found: list[str] = []

    def check(until: int) -> None:
        if until <= since:
            return
        for start in task.initial_states:
            reached = reachable_from(counts, start)
            if reward in reached:
                continue
            if reached == {start}:
                why = f"initial state {start} has no way out (no tried transition leaves it)"
            else:
                why = (
                    f"the rewarded state {reward} cannot be reached from initial state {start} "
                    f"(it reaches {len(reached)} states: {_few(reached)})"
                )
            found.append(
                f"{why} in {name}, {_stretch(since, until)}; every run starting there earns "
                "nothing then: check the task's states against the table"
            )

    for change in task.changes:
        check(change.at)
        if change.move_reward is not None:
            reward = change.move_reward
        elif change.block is not None:
            counts = block_counts(counts, *change.block)
        elif change.table is not None:
            counts, name = read_any_table(change.table).counts, repr(str(change.table))
        since = max(since, change.at)
    check(task.steps)
    return found


def _few(states: set[int], most: int = 8) -> str:
    shown = sorted(states)
    text = ", ".join(str(s) for s in shown[:most])
    return text + (", ..." if len(shown) > most else "")
