"""The learned simulator, which runs on the tables: tasks, the world, the Gymnasium environment,
replications, their summaries and figures.

The transition table itself is an artefact of the core (:mod:`metanav.core.table`); it is
read and written there, by every layer that needs it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.sim.env import ENV_ID, TableEnv
    from metanav.sim.replicate import ReplicationResult
    from metanav.sim.summary import summarize
    from metanav.sim.task import Change, Task, load_task, validate
    from metanav.sim.world import Step, World
    from metanav.sim.worldfile import export_world, import_world

_EXPORTS = {
    "Change": "task",
    "ENV_ID": "env",
    "ReplicationResult": "replicate",
    "Step": "world",
    "TableEnv": "env",
    "Task": "task",
    "World": "world",
    "export_world": "worldfile",
    "import_world": "worldfile",
    "load_task": "task",
    "summarize": "summary",
    "validate": "task",
}

__all__ = [
    "ENV_ID",
    "Change",
    "ReplicationResult",
    "Step",
    "TableEnv",
    "Task",
    "World",
    "export_world",
    "import_world",
    "load_task",
    "summarize",
    "validate",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
