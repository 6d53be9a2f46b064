"""The robot of the stand-in: it executes one allocentric action at a time in the continuous arena.

The action semantics are the paper's (Dromnelle et al. 2020, section 4): "performing an action
consists of going forward along 8 equally distributed allocentric directions ... As long as the
robot has not changed state, the action is not considered as completed. However, if while the
robot moves forward, its contact sensors are activated (it bumps into a wall), then it will move
back 0.15 meters and the action is considered as completed." Action ``a`` points at ``a * 45``
degrees from +x of the map frame, counter-clockwise.

One action, at the fixed control rate (:attr:`RobotParams.rate`, also the odometry rate):

1. turn in place towards the action's direction plus a heading offset drawn for this action;
2. drive forward; the heading wanders around the direction (an Ornstein-Uhlenbeck wobble, held
   within :attr:`RobotParams.max_heading_error` by the heading controller) and the speed is the
   nominal speed times a factor drawn per action and a jitter per tick;
3. stop on the first tick whose nearest centre differs from the start state; or, when the disc of
   the base touches a wall (its position is then the exact point of contact), press the bumper on
   the side of the contact, back off 0.15 m in a straight line, release it: the action is done,
   possibly in the state it started from.

The robot's map is either given (fixed for the whole run) or grown as it moves, ``grow=spacing``:
the paper's preliminary exploration, where "the robot incrementally builds a topological map by
adding evenly spaced centers" (section 4). Then the first tick on which the robot stands farther
than the spacing from every centre adds a centre there: a new state, and so a state change that
ends the action. States are numbered in the order they were created and never move.

The robot keeps its whole timeline (true pose at every tick, action, bumper and state events),
which :mod:`metanav.standin.recorder` turns into ROS messages. Its step-wise API,
:meth:`Robot.execute`, is what any policy drives: :func:`explore` is the uniformly random one of the
paper's exploration phase. All randomness comes from the generator given to the robot (the physics)
and the one given to the policy, so that a seed fixes the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.standin.arena import Arena, nearest_centre
from metanav.standin.errors import StandinError, StandinOptionError

__all__ = [
    "BUMPER_CENTER",
    "BUMPER_LEFT",
    "BUMPER_RIGHT",
    "EPOCH_NS",
    "N_ACTIONS",
    "Outcome",
    "Robot",
    "RobotParams",
    "Timeline",
    "action_heading",
    "explore",
    "wrap_angles",
]

#: The eight allocentric directions of the paper.
N_ACTIONS = 8

#: Where every recording starts (ns since the Unix epoch): fixed, so outputs are reproducible.
EPOCH_NS = 1_600_000_000 * 1_000_000_000

#: kobuki_msgs/BumperEvent's bumper constants.
BUMPER_LEFT, BUMPER_CENTER, BUMPER_RIGHT = 0, 1, 2

#: A contact within this angle of the heading presses the centre bumper (rad).
_CENTRE_BUMPER_HALF_ANGLE = math.pi / 6

#: Ticks simulated per vectorised block of a drive; blocks are fixed-size, so the draws are too.
_BLOCK = 64

#: Contact refinement: fractions of the last tick's segment tried per round, and rounds.
_REFINE, _REFINE_ROUNDS = 64, 3

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RobotParams:
    """The stand-in robot: a TurtleBot 2 (Kobuki base) driven by the paper's executive layer."""

    rate: float = 20.0
    """Control and odometry rate (Hz)."""
    radius: float = 0.177
    """Radius of the base (m), the Kobuki's."""
    speed: float = 0.08
    """Nominal forward speed (m/s)."""
    speed_noise: float = 0.10
    """Standard deviation of an action's speed factor (relative), drawn per action."""
    speed_jitter: float = 0.05
    """Standard deviation of the speed per tick (relative)."""
    turn_rate: float = 0.8
    """Speed of the in-place turn towards the action's direction (rad/s)."""
    heading_bias: float = 0.03
    """Standard deviation of an action's heading offset (rad), drawn per action."""
    heading_wobble: float = 0.02
    """Stationary standard deviation of the heading's wobble around its offset (rad)."""
    heading_tau: float = 1.0
    """Correlation time of the wobble (s)."""
    max_heading_error: float = 0.12
    """The heading controller keeps |heading - direction| within this (rad)."""
    backoff: float = 0.15
    """Distance backed off after a bump (m): the paper's 0.15 m."""
    backoff_speed: float = 0.10
    """Speed of the back-off (m/s)."""
    pause: float = 3.0
    """Time between the end of an action and the next command: the decision layer's (s)."""
    max_action_time: float = 120.0
    """An action still running after this long is stopped and marked timed out (s)."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                msg = f"{name}={value!r} must be a finite number >= 0 (a robot parameter)"
                raise StandinOptionError(name, msg)
        for name in ("rate", "radius", "speed", "turn_rate", "backoff_speed", "heading_tau"):
            if getattr(self, name) <= 0:
                msg = f"{name}={getattr(self, name)!r} must be positive (a robot parameter)"
                raise StandinOptionError(name, msg)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate


class Outcome(NamedTuple):
    """What one executed action did. Times in ns (the bag's clock); ticks index the timeline."""

    action: int
    state: int
    next_state: int
    bumped: bool
    bumper: int  # BUMPER_LEFT/CENTER/RIGHT, or -1 without a bump
    t_start: int
    t_end: int
    tick_start: int
    tick_end: int
    distance: float  # driven forward (m)
    backed_off: float  # backed off after a bump (m)
    timed_out: bool


class Timeline(NamedTuple):
    """Everything the robot did: its true pose in the map frame at every tick, and its events."""

    t0: int  # ns of tick 0
    rate: float
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    outcomes: tuple[Outcome, ...]
    bumps: NDArray[np.int64]  # (B, 3): tick, bumper, 1 pressed / 0 released
    carried: NDArray[np.int64] = np.zeros(0, dtype=np.int64)  # ticks reached by :meth:`Robot.place`

    @property
    def n_ticks(self) -> int:
        return int(self.x.shape[0])

    def times(self, start: int = 0, stop: int | None = None) -> NDArray[np.int64]:
        """Stamps (ns) of ticks ``start .. stop - 1``."""
        stop = self.n_ticks if stop is None else stop
        k = np.arange(start, stop, dtype=np.float64)
        return self.t0 + np.rint(k * (1e9 / self.rate)).astype(np.int64)


def action_heading(action: int) -> float:
    """The map-frame direction of an action (rad): 0 = +x, counter-clockwise, 45 degrees apart."""
    return float(action) * (2.0 * math.pi / N_ACTIONS)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def wrap_angles(angle: FloatArray) -> FloatArray:
    """Angles (rad) into [-pi, pi)."""
    return np.asarray((angle + math.pi) % (2.0 * math.pi) - math.pi)


class Robot:
    """The robot in its arena; :meth:`execute` runs one action, :meth:`idle` lets time pass."""

    def __init__(
        self,
        arena: Arena,
        centres: FloatArray,
        params: RobotParams | None = None,
        *,
        rng: np.random.Generator,
        start: tuple[float, float, float] = (1.0, 1.3, 0.0),
        t0: int = EPOCH_NS,
        grow: float | None = None,
    ) -> None:
        self.arena = arena
        self.centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        if grow is not None and not (math.isfinite(grow) and grow > 0):
            msg = f"the spacing of a grown map must be a positive length in metres, not {grow!r}"
            raise StandinError(msg)
        if grow is None and self.centres.shape[0] == 0:
            msg = "the robot needs at least one centre, or a map to grow (grow=spacing)"
            raise StandinError(msg)
        self.grow = grow
        self.params = params or RobotParams()
        self.rng = rng
        self.t0 = t0
        x, y, yaw = (float(v) for v in start)
        if self.arena.clearance(np.array([[x, y]]))[0] < self.params.radius:
            msg = f"the start pose {start!r} is inside or against a wall of {arena.name!r}"
            raise StandinError(msg)
        self._x, self._y, self._yaw = x, y, _wrap(yaw)
        self._chunks: list[tuple[FloatArray, FloatArray, FloatArray]] = [
            (np.array([x]), np.array([y]), np.array([self._yaw]))
        ]
        self._grow_at(np.array([x]), np.array([y]))
        self._tick = 0  # index of the last tick simulated: the robot's present
        self._outcomes: list[Outcome] = []
        self._bumps: list[tuple[int, int, int]] = []
        self._carried: list[int] = []
        # The OU wobble's per-tick coefficients.
        self._phi = math.exp(-self.params.dt / self.params.heading_tau)
        self._wobble_gain = self.params.heading_wobble * math.sqrt(1.0 - self._phi**2)

    # -- the present ---------------------------------------------------------------------------
    @property
    def tick(self) -> int:
        return self._tick

    @property
    def time(self) -> int:
        """The present (ns)."""
        return self._time_of(self._tick)

    @property
    def elapsed(self) -> float:
        """Seconds since tick 0."""
        return self._tick / self.params.rate

    @property
    def pose(self) -> tuple[float, float, float]:
        """True (x, y, yaw) in the map frame."""
        return self._x, self._y, self._yaw

    @property
    def state(self) -> int:
        """The nearest centre: the robot's own state label."""
        return int(nearest_centre(self.centres, np.array([[self._x, self._y]]))[0])

    def _time_of(self, tick: int) -> int:
        return self.t0 + round(tick * (1e9 / self.params.rate))

    def _first_beyond(self, x: FloatArray, y: FloatArray) -> int:
        """Index of the first point farther than the growth spacing from every centre, or -1."""
        if self.grow is None or x.size == 0:
            return -1
        if self.centres.shape[0] == 0:
            return 0
        dx = x[:, None] - self.centres[None, :, 0]
        dy = y[:, None] - self.centres[None, :, 1]
        beyond = (dx * dx + dy * dy).min(axis=1) > self.grow**2
        i = int(np.argmax(beyond))
        return i if beyond[i] else -1

    def _grow_at(self, x: FloatArray, y: FloatArray) -> None:
        """Grow the map along a path, in order: a centre at each point beyond every centre."""
        start = 0
        while (i := self._first_beyond(x[start:], y[start:])) >= 0:
            start += i
            self.centres = np.vstack([self.centres, [[x[start], y[start]]]])
            start += 1

    def _append(self, x: FloatArray, y: FloatArray, yaw: FloatArray, checked: int = 0) -> None:
        """Add ticks to the timeline; ``checked``: how many of the first are known to lie within
        the growth spacing of a centre (the drive has measured them)."""
        if x.size == 0:
            return
        self._grow_at(x[checked:], y[checked:])
        self._chunks.append((x, y, yaw))
        self._tick += int(x.size)
        self._x, self._y, self._yaw = float(x[-1]), float(y[-1]), float(yaw[-1])

    # -- motion --------------------------------------------------------------------------------
    def place(self, x: float, y: float, yaw: float | None = None) -> None:
        """The experimenter's hand: the robot is at (x, y) on the next tick (heading kept if None).

        Its wheels do not turn, so the odometry does not move
        (:func:`metanav.standin.recorder.odometry`); the SLAM estimate follows the robot, so ``map
        -> odom`` jumps, as after a relocalisation.
        """
        yaw = self._yaw if yaw is None else _wrap(float(yaw))
        if self.arena.clearance(np.array([[x, y]]))[0] < self.params.radius:
            msg = (
                f"cannot place the robot at {(x, y)!r}: inside or against a wall; pick a free spot"
            )
            raise StandinError(msg)
        self._append(np.array([float(x)]), np.array([float(y)]), np.array([yaw]))
        self._carried.append(self._tick)

    def idle(self, seconds: float) -> None:
        """Stand still for ``seconds`` (rounded to whole ticks)."""
        n = round(seconds * self.params.rate)
        if n > 0:
            self._append(np.full(n, self._x), np.full(n, self._y), np.full(n, self._yaw))

    def execute(self, action: int) -> Outcome:
        """Run one action to its end (state change or bump and back-off); see the module doc."""
        if isinstance(action, bool) or not isinstance(action, int | np.integer):
            msg = f"an action is an integer 0-{N_ACTIONS - 1}, not {action!r}"
            raise StandinError(msg)
        action = int(action)
        if not 0 <= action < N_ACTIONS:
            msg = f"an action is an integer 0-{N_ACTIONS - 1}, not {action!r}"
            raise StandinError(msg)
        p = self.params
        tick_start, state = self._tick, self.state
        direction = action_heading(action)
        bias = float(
            np.clip(self.rng.normal(0.0, p.heading_bias), -p.max_heading_error, p.max_heading_error)
        )
        factor = float(np.clip(1.0 + self.rng.normal(0.0, p.speed_noise), 0.5, 1.5))
        self._turn(_wrap(direction + bias))
        distance, bumper, timed_out = self._drive(state, direction, bias, factor)
        backed = self._back_off(bumper) if bumper >= 0 else 0.0
        outcome = Outcome(
            action=action,
            state=state,
            next_state=self.state,
            bumped=bumper >= 0,
            bumper=bumper,
            t_start=self._time_of(tick_start),
            t_end=self.time,
            tick_start=tick_start,
            tick_end=self._tick,
            distance=distance,
            backed_off=backed,
            timed_out=timed_out,
        )
        self._outcomes.append(outcome)
        return outcome

    def _turn(self, target: float) -> None:
        delta = _wrap(target - self._yaw)
        step = self.params.turn_rate * self.params.dt
        n = math.ceil(abs(delta) / step - 1e-9)
        if n <= 0:
            return
        yaw = wrap_angles(self._yaw + delta * (np.arange(1, n + 1) / n))
        self._append(np.full(n, self._x), np.full(n, self._y), yaw)

    def _drive(
        self, state: int, direction: float, bias: float, factor: float
    ) -> tuple[float, int, bool]:
        """Drive until the state changes or a bump; returns (distance, bumper or -1, timed out)."""
        p = self.params
        limit = max(1, round(p.max_action_time * p.rate))
        wobble = 0.0
        distance = 0.0
        driven = 0
        # imported here: scipy.signal costs a second or more; `import metanav.standin.robot` must be
        # cheap
        from scipy.signal import lfilter

        while driven < limit:
            noise = self.rng.standard_normal((2, _BLOCK))
            wob, _ = lfilter(
                [self._wobble_gain], [1.0, -self._phi], noise[0], zi=[self._phi * wobble]
            )
            error = np.clip(bias + wob, -p.max_heading_error, p.max_heading_error)
            heading = direction + error
            speed = p.speed * factor * np.clip(1.0 + p.speed_jitter * noise[1], 0.5, 1.5)
            step = speed * p.dt
            x = self._x + np.cumsum(step * np.cos(heading))
            y = self._y + np.cumsum(step * np.sin(heading))
            pts = np.stack([x, y], axis=1)
            hit = np.flatnonzero(self.arena.clearance(pts) < p.radius)
            # squared distances to every centre, once: the nearest (ties to the lower index, as
            # metanav.standin.arena.nearest_centre) and, for a grown map, whether any is within the
            # spacing
            d2 = ((pts[:, None, :] - self.centres[None, :, :]) ** 2).sum(axis=2)
            moved = np.flatnonzero(d2.argmin(axis=1) != state)
            first_hit = int(hit[0]) if hit.size else _BLOCK
            first_move = int(moved[0]) if moved.size else _BLOCK
            if self.grow is not None:  # the first tick beyond every centre founds a new state
                beyond = np.flatnonzero(d2[: first_move + 1].min(axis=1) > self.grow**2)
                first_move = int(beyond[0]) if beyond.size else first_move
            room = min(_BLOCK, limit - driven)
            yaw = wrap_angles(heading)
            if first_hit <= first_move and first_hit < room:
                # The bump tick: the base stops where its disc touches the wall (a touch on the
                # very tick the state changes is still a bump: the contact sensors fire first).
                start = (
                    (self._x, self._y) if first_hit == 0 else (x[first_hit - 1], y[first_hit - 1])
                )
                cx, cy = self._contact(start, (x[first_hit], y[first_hit]))
                x, y = x[: first_hit + 1].copy(), y[: first_hit + 1].copy()
                x[-1], y[-1] = cx, cy
                distance += float(step[:first_hit].sum()) + math.hypot(cx - start[0], cy - start[1])
                self._append(x, y, yaw[: first_hit + 1], checked=first_hit)
                return distance, self._bumper_side(), False
            n = min(first_move + 1, room)
            distance += float(step[:n].sum())
            self._append(x[:n].copy(), y[:n].copy(), yaw[:n].copy(), checked=n - 1)
            driven += n
            if first_move < room:
                return distance, -1, False
            wobble = float(wob[n - 1])
        return distance, -1, True

    def _contact(self, start: tuple[float, float], end: tuple[float, float]) -> tuple[float, float]:
        """The last point of the segment start -> end where the base is still clear of the walls."""
        lo, hi = 0.0, 1.0  # start is clear, end is not
        sx, sy = float(start[0]), float(start[1])
        dx, dy = float(end[0]) - sx, float(end[1]) - sy
        for _ in range(_REFINE_ROUNDS):
            f = np.linspace(lo, hi, _REFINE + 1)
            pts = np.stack([sx + f * dx, sy + f * dy], axis=1)
            blocked = np.flatnonzero(self.arena.clearance(pts) < self.params.radius)
            j = int(blocked[0]) if blocked.size else _REFINE
            lo, hi = float(f[max(j - 1, 0)]), float(f[j])
        return sx + lo * dx, sy + lo * dy

    def _bumper_side(self) -> int:
        """Which of the Kobuki's three front bumpers the wall touches."""
        wx, wy = self.arena.nearest_wall_point(self._x, self._y)
        bearing = _wrap(math.atan2(wy - self._y, wx - self._x) - self._yaw)
        if abs(bearing) <= _CENTRE_BUMPER_HALF_ANGLE:
            side = BUMPER_CENTER
        else:
            side = BUMPER_LEFT if bearing > 0 else BUMPER_RIGHT
        self._bumps.append((self._tick, side, 1))
        return side

    def _back_off(self, bumper: int) -> float:
        """Back off the paper's 0.15 m straight away from the heading; returns the distance done.

        The Kobuki has no rear bumper: should the back-off run into a wall behind (a tight
        corner), the base stops there and the shortfall shows in :attr:`Outcome.backed_off`.
        """
        p = self.params
        n = max(1, math.ceil(p.backoff / (p.backoff_speed * p.dt) - 1e-9))
        along: FloatArray = p.backoff / n * np.arange(1, n + 1, dtype=np.float64)
        x: FloatArray = self._x - along * math.cos(self._yaw)
        y: FloatArray = self._y - along * math.sin(self._yaw)
        blocked = np.flatnonzero(self.arena.clearance(np.stack([x, y], axis=1)) < p.radius)
        n_free = int(blocked[0]) if blocked.size else n
        if n_free == 0:  # no room at all: stand still one tick so the release has its own stamp
            x, y, n_free = np.array([self._x]), np.array([self._y]), 1
            along = np.zeros(1)
        self._append(x[:n_free].copy(), y[:n_free].copy(), np.full(n_free, self._yaw))
        self._bumps.append((self._tick, bumper, 0))
        return float(along[n_free - 1])

    # -- the record ----------------------------------------------------------------------------
    def timeline(self) -> Timeline:
        """The whole run so far, as arrays."""
        x, y, yaw = (np.concatenate([c[i] for c in self._chunks]) for i in range(3))
        bumps = np.array(self._bumps, dtype=np.int64).reshape(-1, 3)
        carried = np.array(self._carried, dtype=np.int64)
        return Timeline(self.t0, self.params.rate, x, y, yaw, tuple(self._outcomes), bumps, carried)


def explore(
    robot: Robot,
    seconds: float,
    rng: np.random.Generator,
    on_progress: Callable[[float], None] | None = None,
) -> list[Outcome]:
    """The paper's exploration: actions drawn uniformly at random, until ``seconds`` have passed.

    Each action follows the decision pause; the last one runs to its end, so the run is a little
    longer than asked, and never ends inside an action.
    """
    outcomes: list[Outcome] = []
    while robot.elapsed < seconds:
        robot.idle(robot.params.pause)
        outcomes.append(robot.execute(int(rng.integers(N_ACTIONS))))
        if on_progress is not None:
            on_progress(min(robot.elapsed, seconds))
    return outcomes
