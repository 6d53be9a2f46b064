"""What runs on the tables: the transition table, tasks, the world, the Gymnasium environment,
replications and their figures, and the continuous robot stand-in."""

from __future__ import annotations

from sim.table import TABLE_FILE, TransitionTable

__all__ = ["TABLE_FILE", "TransitionTable"]
