"""The robot stand-in: a continuous arena and a robot that record exploration and trial bags.

It *produces* recordings for the pipeline, so it lives apart from the learned simulator
(:mod:`sim`), which runs on the tables made from them."""

from __future__ import annotations

from typing import TYPE_CHECKING

from metanav.core.lazy import lazy_exports

if TYPE_CHECKING:
    from metanav.standin.arena import Arena, default_arena, even_centres
    from metanav.standin.explore import ExploreConfig, synth_explore
    from metanav.standin.recorder import write_bag
    from metanav.standin.robot import Outcome, Robot, RobotParams, explore

_EXPORTS = {
    "Arena": "arena",
    "ExploreConfig": "explore",
    "Outcome": "robot",
    "Robot": "robot",
    "RobotParams": "robot",
    "default_arena": "arena",
    "even_centres": "arena",
    "explore": "robot",
    "synth_explore": "explore",
    "write_bag": "recorder",
}

__all__ = [
    "Arena",
    "ExploreConfig",
    "Outcome",
    "Robot",
    "RobotParams",
    "default_arena",
    "even_centres",
    "explore",
    "synth_explore",
    "write_bag",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
