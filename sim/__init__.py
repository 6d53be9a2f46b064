"""What runs on the tables: the transition table, tasks, the world, the Gymnasium environment,
replications and their figures, and the continuous robot stand-in."""

from __future__ import annotations

from sim.table import TABLE_FILE, TransitionTable
from sim.task import Change, Task, load_task, validate
from sim.world import Step, World
from sim.worldfile import export_world, import_world

__all__ = [
    "TABLE_FILE",
    "Change",
    "Step",
    "Task",
    "TransitionTable",
    "World",
    "export_world",
    "import_world",
    "load_task",
    "validate",
]
