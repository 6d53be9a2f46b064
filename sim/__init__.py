"""What runs on the tables: the transition table, tasks, the world, the Gymnasium environment,
replications and their figures, and the continuous robot stand-in."""

from __future__ import annotations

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
