"""The parameters of the phase rule (:mod:`metanav.sim.phases`, where the rule is) and their check.

They live here, in a module of the standard library only, because the command line shows them
in its help (``--window``, ``--hold``) and checks them before a run: :mod:`metanav.sim.phases`
imports numpy. :mod:`metanav.sim.phases` re-exports all of it.
"""

from __future__ import annotations

from numbers import Integral

from metanav.sim.errors import SimOptionError

__all__ = ["HOLD", "THRESHOLD", "WINDOW", "check_phase_options"]

#: Steps of the centred moving average of the MB share.
WINDOW = 50
#: The MB share above which MB leads, below which MF does.
THRESHOLD = 0.5
#: Steps a phase must last to count (or to the segment's end).
HOLD = 100


def check_phase_options(
    *, window: int | None = None, hold: int | None = None, steps: int | None = None
) -> None:
    """Refuse a ``window`` or ``hold`` the rule cannot use, before any work: at least 1, and a
    ``window`` at most ``steps`` (a run's actions) when known. (A ``hold`` longer than the run is
    the rule's own "or to the segment's end".)"""
    for name, value in (("window", window), ("hold", hold)):
        if value is None:
            continue
        if not _whole(value) or value < 1:
            msg = f"{name}={value!r} must be a whole number of steps, at least 1"
            raise SimOptionError(name, msg)
        if name == "window" and steps is not None and value > steps:
            msg = f"{name}={value!r} is longer than a run ({steps} steps); choose at most {steps}"
            raise SimOptionError(name, msg)


def _whole(value: object) -> bool:
    """An int or a numpy integer (numpy registers its integers as :class:`numbers.Integral`, so
    they are recognised without importing numpy), not a bool."""
    return isinstance(value, Integral) and not isinstance(value, bool)
