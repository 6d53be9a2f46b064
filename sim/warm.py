"""Compile the run engine into numba's cache ahead of the first run: ``python -m metanav.sim.warm``.

``make install`` runs it, so that the first replication after an install loads the engine
(about a second) instead of compiling it (about 20 s). One short run is enough: every agent and
cost model runs the one kernel of one signature (:mod:`metanav.sim.kernel`).
"""

from __future__ import annotations

import numpy as np

from metanav.core.table import TransitionTable
from metanav.sim.loop import run_agent
from metanav.sim.task import Task

__all__ = ["warm"]


def warm() -> None:
    """One 10-action MC-EC run under ``ops``: the kernel compiled and cached."""
    table = TransitionTable(np.ones((3, 2, 3), dtype=np.int64))
    task = Task(steps=10, initial_states=(0,), reward_state=2, reward_value=1.0)
    run_agent(table, task, "MC-EC", cost="ops", seed=np.random.SeedSequence(0))


if __name__ == "__main__":
    warm()
