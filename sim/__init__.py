"""What runs on the tables: the transition table, tasks, the world, the Gymnasium environment,
replications and their figures, and the continuous robot stand-in."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.lazy import lazy_exports

if TYPE_CHECKING:
    from sim.arena import Arena, default_arena, even_centres
    from sim.env import ENV_ID, TableEnv
    from sim.recorder import write_bag
    from sim.replicate import ReplicationResult, read_traces
    from sim.robot import Outcome, Robot, RobotParams, explore
    from sim.standin import ExploreConfig, synth_explore
    from sim.summary import summarize
    from sim.table import TABLE_FILE, TransitionTable
    from sim.task import Change, Task, load_task, validate
    from sim.world import Step, World
    from sim.worldfile import export_world, import_world

_EXPORTS = {
    "Arena": "arena",
    "Change": "task",
    "ENV_ID": "env",
    "ExploreConfig": "standin",
    "Outcome": "robot",
    "ReplicationResult": "replicate",
    "Robot": "robot",
    "RobotParams": "robot",
    "Step": "world",
    "TABLE_FILE": "table",
    "TableEnv": "env",
    "Task": "task",
    "TransitionTable": "table",
    "World": "world",
    "default_arena": "arena",
    "even_centres": "arena",
    "explore": "robot",
    "export_world": "worldfile",
    "import_world": "worldfile",
    "load_task": "task",
    "read_traces": "replicate",
    "summarize": "summary",
    "synth_explore": "standin",
    "validate": "task",
    "write_bag": "recorder",
}

__all__ = [
    "ENV_ID",
    "TABLE_FILE",
    "Arena",
    "Change",
    "ExploreConfig",
    "Outcome",
    "ReplicationResult",
    "Robot",
    "RobotParams",
    "Step",
    "TableEnv",
    "Task",
    "TransitionTable",
    "World",
    "default_arena",
    "even_centres",
    "explore",
    "export_world",
    "import_world",
    "load_task",
    "read_traces",
    "summarize",
    "synth_explore",
    "validate",
    "write_bag",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
