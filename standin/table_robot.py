"""A stand-in robot that moves by the exploration's own table: the null of the trial path.

``metanav synth trials --dynamics table --table DIR`` (issue 15): the trial loop, the reset, the
decision layer's topics, the bag, ``metanav trials`` and the report are the same as for the
physical stand-in, but each action's outcome is drawn from the table the simulator samples,
``P(s'|s, a) = n(s, a, s') / n(s, a)`` (an untried pair leaves the robot in place, as in
:class:`metanav.sim.world.World`). The robot then stands at the centre of the state drawn: a pose
jump, recorded as the experimenter's hand is (:meth:`metanav.standin.robot.Robot.place`), which
segmentation reads as a state change; an outcome in the same state is an action that ends, as on the
robot, with a bump: the bumper is pressed and released where the robot stands.

So the trials are samples of the simulator's own process: a report that finds a reward gap or
flags pairs beyond the FDR on them finds it in the trial loop, the recording or the reading, not
in physics.

Deviation: the motion is not continuous (no odometry moves; ``map -> odom`` jumps at every
action), and the action takes a fixed time (:data:`ACTION_SECONDS`).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.core.provenance import InputFile
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.standin.arena import Arena
from metanav.standin.errors import StandinError, StandinOptionError
from metanav.standin.robot import BUMPER_CENTER, EPOCH_NS, Outcome, RobotParams
from metanav.standin.trials import RobotFactory, TrialRobot

__all__ = ["ACTION_SECONDS", "TableRobot", "trial_robot"]

ACTION_SECONDS = 1.0  #: the duration of one table-driven action (half before the move, half after)


class TableRobot(TrialRobot):
    """:class:`metanav.standin.trials.TrialRobot` whose actions sample ``counts`` (S, A, S); give
    ``functools.partial(TableRobot, counts=...)`` to :func:`metanav.standin.trials.synth_trials`."""

    def __init__(
        self,
        arena: Arena,
        centres: NDArray[np.float64],
        params: RobotParams | None = None,
        *,
        rng: np.random.Generator,
        start: tuple[float, float, float] = (1.0, 1.3, 0.0),
        t0: int = EPOCH_NS,
        counts: NDArray[np.int64],
    ) -> None:
        super().__init__(arena, centres, params, rng=rng, start=start, t0=t0)
        counts = np.array(counts, dtype=np.int64)
        n = len(self.centres)
        if counts.ndim != 3 or counts.shape[0] != n or counts.shape[2] != n:
            msg = (
                f"a table of shape {counts.shape!r} does not match the map's {n} states: give "
                "the table made on this map (its transitions folder)"
            )
            raise StandinError(msg)
        untried = counts.sum(axis=2) == 0
        s_idx, a_idx = np.nonzero(untried)
        counts[s_idx, a_idx, s_idx] = 1  # as metanav.sim.world: an untried pair stays in place
        self._cumulative = np.cumsum(counts, axis=2)

    def execute(self, action: int) -> Outcome:
        """Draw the next state of (state, action) and stand at its centre."""
        action = int(action)
        tick_start, state = self.tick, self.state
        cumulative = self._cumulative[state, action]
        next_state = int(np.searchsorted(cumulative, self.rng.random() * cumulative[-1], "right"))
        next_state = min(next_state, len(cumulative) - 1)
        self.idle(ACTION_SECONDS / 2)
        bumped = next_state == state
        if bumped:  # no state change: the action ends on a bump, as the robot's would
            self._bumps.append((self.tick, BUMPER_CENTER, 1))
            self.idle(1.0 / self.params.rate)
            self._bumps.append((self.tick, BUMPER_CENTER, 0))
        else:
            x, y = self.centres[next_state]
            self.place(float(x), float(y))
        self.idle(ACTION_SECONDS / 2)
        return self.placed_outcome(
            action, state, tick_start, bumper=BUMPER_CENTER if bumped else -1
        )


def trial_robot(
    dynamics: str = "physics", table: Path | None = None
) -> tuple[RobotFactory, dict[str, Any]]:
    """The trials' robot and how ``trials.json`` describes it: the physical stand-in
    (``dynamics="physics"``) or the one moved by the exploration's ``table`` (``"table"``)."""
    if dynamics == "physics":
        if table is not None:
            msg = f"table={str(table)!r} is for dynamics='table'; leave it out, or set that"
            raise StandinOptionError("table", msg)
        return TrialRobot, {"kind": "physics"}
    if dynamics != "table":
        msg = f"dynamics={dynamics!r} must be 'physics' or 'table'"
        raise StandinOptionError("dynamics", msg)
    if table is None:
        msg = "dynamics='table' needs table=DIR, the exploration's transitions folder"
        raise StandinOptionError("table", msg)
    table = Path(table)
    loaded = TransitionTable.read(table)
    path = table / TABLE_FILE if table.is_dir() else table
    described = {"kind": "table", "table": vars(InputFile.of(path))}
    return partial(TableRobot, counts=loaded.counts), described
