"""``metanav synth trials``: closed-loop agent trials on the stand-in robot, recorded as bags.

The real-robot experiment of Dromnelle et al. (2020, section 5 and figure 4): the agent decides
from the state on the map built during exploration, the robot executes the action in the arena,
and the decision layer logs the reward, the winning expert and the inference time. Here the
agent is any of the registry's (:data:`metanav.agents.registry.AGENTS`; the DQNs where PyTorch is
installed), driven by the *same* loop as the replications
(:func:`metanav.sim.loop.run_agent_in`), with the stand-in robot (:mod:`metanav.standin.robot`) in
place of the table-driven world: the continuous dynamics differ from the table's, so the trials have
a genuine reality gap.

- States are the exploration map's (``--map``, the ``states.parquet`` of ``metanav
  transitions``): the robot's action ends when the nearest of *those* centres changes (or on a
  bump), as on the paper's robot, which reused its exploration map.
- Task: the paper's rules (a reward on arrival in the rewarded state; the next action, whatever
  it is, returns the robot to an initial state: the experimenter carries it to that state's
  centre). Given as a task TOML on the map's states, or derived from the arena: the initial
  states nearest its two ends, the reward in the state nearest the goal region. ``move_reward``
  changes apply; ``block`` and ``table`` changes are the table's and are refused (use
  ``--block`` to put a wall in the arena).
- ``--block S1,S2``: a wall across the passage between the centres of S1 and S2 (an axis-aligned
  slab through their midpoint, perpendicular to the main axis between them, wall to wall), from
  the first step. ``--move-goal S`` (with ``--change-at``): the reward moves to S.
- Each trial is recorded with the exploration's topics (:data:`metanav.standin.recorder.TOPICS`)
  plus the decision layer's: ``/decision/reward`` (std_msgs/Float64, at the end of each action that
  pays), ``/decision/expert`` (std_msgs/String "MF"/"MB"/"DQN") and ``/decision/inference_ns``
  (std_msgs/Int64), both published just before the action command they decided.

Seeds: trial ``i`` uses ``SeedSequence(seed, spawn_key=(i, k))`` for k = 0 physics, 1 agent
(the run loop's own streams: decisions, MC, then the experts' own), 2 odometry noise,
3 carrying: a trial does not depend on the others.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.agents.params import Preset
from metanav.core import topics
from metanav.core.atomic import atomic_output, staged_output, write_json_atomic
from metanav.core.provenance import Provenance, describe_inputs, json_safe
from metanav.core.states import read_states
from metanav.sim.loop import run_agent_in, seed_experts
from metanav.sim.resolve import agent_setup, resolve_agent, resolve_preset
from metanav.sim.task import Change, Task, task_toml
from metanav.sim.world import Step
from metanav.standin.arena import Arena, Rect, default_arena, nearest_centre
from metanav.standin.errors import StandinError, StandinOptionError
from metanav.standin.options import check_bag_disk, parse_pair
from metanav.standin.recorder import (
    CALLERIDS,
    Extra,
    Messages,
    OdometryModel,
    check_format,
    messages,
    ros_version,
    write_bag,
)
from metanav.standin.robot import EPOCH_NS, N_ACTIONS, Outcome, Robot, RobotParams

__all__ = [
    "DECISION_TOPICS",
    "RobotFactory",
    "TrialRobot",
    "TrialsConfig",
    "TrialsRun",
    "block_wall",
    "default_task",
    "near_steps",
    "parse_pair",
    "read_centres",
    "run_trial",
    "synth_trials",
    "with_wall",
]

#: The schema name of ``trials.json``'s provenance (version 1: the first with provenance).
TRIALS_RECORD = "trials-record"

#: The decision layer's extra topics in a trial bag, and their types.
DECISION_TOPICS = {
    topics.REWARD: "std_msgs/msg/Float64",
    topics.EXPERT: "std_msgs/msg/String",
    topics.INFERENCE_NS: "std_msgs/msg/Int64",
    topics.INFERENCE_OPS: "std_msgs/msg/Int64",
}
_SLAB = 0.05  # thickness of a blocking wall (m), as the arena's internal walls
_PROBE = 0.01  # step (m) when looking for the walls a blocking slab spans between


@dataclass(frozen=True)
class TrialsConfig:
    """What ``metanav synth trials`` records."""

    agent: str = "MC-EC"
    trials: int = 10  #: the paper's real experiment: 10 runs
    steps: int | None = None  #: actions per trial (default: the task's)
    seed: int = 0
    preset: str = "paper"
    cost: str = "wall"  #: "wall": measured inference time; "ops": counted backups
    fmt: str = "ros1"
    compression: str = "none"
    block: tuple[int, int] | None = None
    move_goal: int | None = None
    change_at: int | None = None  #: step of ``move_goal`` (default: half the trial)
    rate: float = 20.0

    def __post_init__(self) -> None:
        check_format(self.fmt, self.compression)
        if self.trials < 1:
            msg = f"trials={self.trials!r} must be at least 1"
            raise StandinOptionError("trials", msg)


class TrialRobot(Robot):
    """The stand-in robot with the experimenter's hand: :meth:`carry` puts it elsewhere."""

    def carry(self, action: int, x: float, y: float) -> Outcome:
        """The reset of the task: the action is commanded, then the robot is carried to (x, y).

        Recorded as an action whose pose jumps: segmentation sees a state change, as with the
        paper's robot put back by hand (section 5: "randomly returned to one of the two initial
        positions").
        """
        tick_start, state = self.tick, self.state
        self.idle(1.0)  # the hand comes
        self.place(x, y)  # the wheels do not turn: no odometry, the SLAM estimate follows
        self.idle(1.0)  # and goes
        return self.placed_outcome(int(action), state, tick_start)

    def placed_outcome(
        self, action: int, state: int, tick_start: int, *, bumper: int = -1
    ) -> Outcome:
        """Record the action begun at ``tick_start`` in ``state`` that ends now, the robot put
        where it stands by hand (or by a table's draw: :mod:`metanav.standin.table_robot`), not
        driven: no distance, no back-off; ``bumper`` the side it bumped on, -1 for none."""
        outcome = Outcome(
            action=action,
            state=state,
            next_state=self.state,
            bumped=bumper >= 0,
            bumper=bumper,
            t_start=self._time_of(tick_start),
            t_end=self.time,
            tick_start=tick_start,
            tick_end=self.tick,
            distance=0.0,
            backed_off=0.0,
            timed_out=False,
        )
        self._outcomes.append(outcome)
        return outcome


class RobotWorld:
    """The world interface of the run loop (``state``, ``step``), executed by the robot."""

    def __init__(
        self, robot: TrialRobot, task: Task, centres: NDArray[np.float64], rng: np.random.Generator
    ) -> None:
        self.robot, self.task, self.centres, self.rng = robot, task, centres, rng
        self.n_states, self.n_actions = len(centres), N_ACTIONS
        self.t = 0
        self.reward_state = task.reward_state
        self._paid = False
        self.state = robot.state
        self.outcomes: list[Outcome] = []

    def step(self, action: int) -> Step:
        for change in self.task.changes:
            if change.at == self.t and change.move_reward is not None:
                self.reward_state = change.move_reward
        self.robot.idle(self.robot.params.pause)
        if self._paid:
            start = int(self.rng.choice(self.task.initial_states))
            x, y = self.centres[start]
            outcome = self.robot.carry(action, float(x), float(y))
            reward, reset = 0.0, True
        else:
            outcome = self.robot.execute(int(action))
            arrived = outcome.next_state == self.reward_state
            reward, reset = (self.task.reward_value if arrived else 0.0), False
        self._paid = reward > 0
        self.outcomes.append(outcome)
        self.state = outcome.next_state
        self.t += 1
        return Step(outcome.next_state, reward, reset)


def default_task(arena: Arena, centres: NDArray[np.float64], steps: int = 1600) -> Task:
    """The paper's task on a stand-in map: start nearest either end of the arena's middle line,
    reward in the state nearest the centre of the arena's goal region."""

    def nearest(x: float, y: float) -> int:
        return int(nearest_centre(centres, np.array([[x, y]]))[0])

    mid = arena.width / 2
    initial = sorted({nearest(0.3, mid), nearest(arena.length - 0.3, mid)})
    goal = arena.goal
    reward = nearest((goal.x0 + goal.x1) / 2, (goal.y0 + goal.y1) / 2)
    return Task(steps=steps, initial_states=tuple(initial), reward_state=reward)


def block_wall(arena: Arena, centres: NDArray[np.float64], a: int, b: int) -> Rect:
    """A slab across the passage between centres ``a`` and ``b``, from wall to wall."""
    for s in (a, b):
        if not 0 <= s < len(centres):
            msg = f"block={(a, b)!r} names state {s!r}; the map has states 0..{len(centres) - 1}"
            raise StandinOptionError("block", msg)
    (xa, ya), (xb, yb) = centres[a], centres[b]
    mx, my = (xa + xb) / 2, (ya + yb) / 2
    across_x = abs(xb - xa) >= abs(yb - ya)  # the passage runs along x: the slab is vertical
    if arena.clearance(np.array([[mx, my]]))[0] <= 0:
        msg = f"the midpoint of states {a} and {b} lies inside a wall: they share no passage"
        raise StandinError(msg)
    limit = max(arena.length, arena.width)
    probe = np.arange(_PROBE, limit, _PROBE)

    def reach(sign: float) -> float:
        if across_x:
            pts = np.stack([np.full(probe.size, mx), my + sign * probe], axis=1)
        else:
            pts = np.stack([mx + sign * probe, np.full(probe.size, my)], axis=1)
        inside = np.flatnonzero(arena.clearance(pts) <= 0)
        return float(probe[inside[0]]) if inside.size else limit

    lo, hi = reach(-1.0), reach(1.0)
    half = _SLAB / 2
    if across_x:
        return Rect(mx - half, my - lo, mx + half, my + hi)
    return Rect(mx - lo, my - half, mx + hi, my + half)


def with_wall(arena: Arena, wall: Rect) -> Arena:
    """``arena`` with one more wall."""
    return Arena(
        arena.name + " (blocked)",
        arena.length,
        arena.width,
        (*arena.walls, wall),
        arena.goal,
        arena.dead_end,
    )


def _windows(
    t_start: NDArray[np.int64], t_end: NDArray[np.int64], pose_t: NDArray[np.int64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Per step, the poses ``lo .. hi - 1`` stamped within [t_start, t_end]."""
    lo = np.searchsorted(pose_t, t_start, side="left")
    hi = np.searchsorted(pose_t, t_end, side="right")
    return lo, hi


def near_steps(
    t_start: NDArray[np.int64],
    t_end: NDArray[np.int64],
    pose_t: NDArray[np.int64],
    pose_xy: NDArray[np.float64],
    wall: Rect,
    *,
    radius: float,
) -> NDArray[np.bool_]:
    """Which steps' poses came within ``radius`` of ``wall``: the steps a new wall touches."""
    x0, y0, x1, y1 = wall
    gap_x = np.maximum(np.maximum(x0 - pose_xy[:, 0], pose_xy[:, 0] - x1), 0.0)
    gap_y = np.maximum(np.maximum(y0 - pose_xy[:, 1], pose_xy[:, 1] - y1), 0.0)
    near = np.hypot(gap_x, gap_y) < radius
    cumulative = np.concatenate([[0], np.cumsum(near)])
    lo, hi = _windows(t_start, t_end, pose_t)
    return np.asarray(cumulative[hi] - cumulative[lo] > 0)


class TrialsRun(NamedTuple):
    """One trial: the loop's columns and the robot's record."""

    columns: dict[str, NDArray[np.generic]]
    robot: TrialRobot
    outcomes: list[Outcome]


def _stream(seed: int, trial: int, k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(trial, k))


#: What makes a trial's robot: :class:`TrialRobot`'s signature (the physical stand-in), or
#: another's (the table-driven one, :class:`metanav.standin.table_robot.TableRobot`).
RobotFactory = Callable[..., TrialRobot]


def run_trial(
    config: TrialsConfig,
    task: Task,
    arena: Arena,
    centres: NDArray[np.float64],
    trial: int,
    *,
    rules: Preset | None = None,
    robot_factory: RobotFactory = TrialRobot,
) -> TrialsRun:
    """Run one closed-loop trial of ``config.agent`` (no recording) under ``rules``, the preset
    ``config.preset`` resolved (by default here; :func:`synth_trials` resolves it once), on the
    robot ``robot_factory`` makes."""
    rules = resolve_preset(config.preset) if rules is None else rules
    params = RobotParams(rate=config.rate)
    carry_rng = np.random.default_rng(_stream(config.seed, trial, 3))
    start = int(carry_rng.choice(task.initial_states))
    x, y = centres[start]
    robot = robot_factory(
        arena,
        centres,
        params,
        rng=np.random.default_rng(_stream(config.seed, trial, 0)),
        start=(float(x), float(y), 0.0),
        t0=EPOCH_NS,
    )
    world = RobotWorld(robot, task, centres, carry_rng)
    # The robot's software is loaded before a trial starts: compile and warm the experts'
    # inference on a throwaway agent, so that the first measured inference is not a JIT build.
    for expert in agent_setup(config.agent, world.n_states, world.n_actions, rules).experts:
        expert.infer(start)
    setup = agent_setup(config.agent, world.n_states, world.n_actions, rules)
    agent_seed = _stream(config.seed, trial, 1)
    seed_experts(setup.experts, agent_seed, first=2)  # the DQN's weights and minibatches
    decide_rng, mc_rng = (
        np.random.default_rng(
            np.random.SeedSequence(agent_seed.entropy, spawn_key=(*agent_seed.spawn_key, i))
        )
        for i in (0, 1)
    )
    columns = run_agent_in(
        world,
        setup,
        rules,
        wall=config.cost == "wall",
        n_steps=task.steps if config.steps is None else config.steps,
        decide_rng=decide_rng,
        mc_rng=mc_rng,
    )
    robot.idle(robot.params.pause)  # the recording runs on a little after the last action
    return TrialsRun(columns, robot, world.outcomes)


# -------------------------------------------------------------------------------- recording


def _decisions(run: TrialsRun, msgs: Messages) -> Extra:
    """The decision layer's messages of a trial, on :data:`DECISION_TOPICS`, in log-time order."""
    ser, store = msgs.serialize, msgs.store
    float64, string, int64, _ = (store.types[t] for t in DECISION_TOPICS.values())
    cols = run.columns
    rows: list[tuple[int, int, int, bytes]] = []  # (tick, order, topic index, payload)
    for k, outcome in enumerate(run.outcomes):
        # Decided just before the command (one tick earlier: the command's own tick is the
        # recorder's), rewarded at the action's end.
        decided = max(0, outcome.tick_start - 1)
        winner = str(cols["winner"][k])
        rows.append((decided, 0, 1, ser(string(data=winner), "std_msgs/msg/String")))
        for topic, column in ((2, "cost_ns"), (3, "cost_ops")):  # backups: counted in either
            cost = int(cols[column][k])  # the ops cost model measures no time: -1, not published
            if cost >= 0:
                rows.append((decided, 1, topic, ser(int64(data=cost), "std_msgs/msg/Int64")))
        reward = float(cols["reward"][k])
        if reward != 0.0:
            rows.append((outcome.tick_end, 2, 0, ser(float64(data=reward), "std_msgs/msg/Float64")))
    rows.sort(key=lambda r: (r[0], r[1]))
    ticks = np.array([r[0] for r in rows], dtype=np.int64)
    return Extra(
        DECISION_TOPICS,
        CALLERIDS["decision"],
        np.array([r[2] for r in rows], dtype=np.int64),
        msgs.timeline.times()[ticks],
        [r[3] for r in rows],
    )


def _bag_name(trial: int, fmt: str) -> str:
    return f"trial_{trial:03d}" + {"ros1": ".bag", "mcap": ".mcap"}.get(fmt, "")


def synth_trials(
    out_dir: Path,
    centres: NDArray[np.float64],
    config: TrialsConfig | None = None,
    task: Task | None = None,
    on_trial: Callable[[int], None] | None = None,
    *,
    robot_factory: RobotFactory = TrialRobot,
    dynamics: Mapping[str, Any] | None = None,
    inputs: Sequence[Path] = (),
) -> dict[str, Any]:
    """Record ``config.trials`` closed-loop trials as bags in ``out_dir``, with ``task.toml``
    (the task, for `metanav replicate`) and ``trials.json`` (what was run; the blocking wall).

    ``robot_factory``: the robot of each trial (default the physical stand-in); ``dynamics``
    says what it is in ``trials.json`` (default ``{"kind": "physics"}``)."""
    config = config or TrialsConfig()
    resolve_agent(config.agent)
    rules = resolve_preset(config.preset)
    arena = default_arena()
    base = task or default_task(arena, centres, config.steps or 1600)
    steps = config.steps or base.steps
    for change in base.changes:
        if change.move_reward is None:
            msg = (
                f"the task's change at step {change.at} is a {change.kind!r} change of the table; "
                "on the robot, block a passage with block=(S1, S2)"
            )
            raise StandinError(msg)
    changes = list(base.changes)
    if config.move_goal is not None:
        if not 0 <= config.move_goal < len(centres):
            last = len(centres) - 1
            msg = f"move_goal={config.move_goal!r} names no state of the map (0..{last})"
            raise StandinOptionError("move_goal", msg)
        at = config.change_at if config.change_at is not None else steps // 2
        changes.append(Change(at=at, move_reward=config.move_goal))
    task = Task(steps, base.initial_states, base.reward_state, base.reward_value, tuple(changes))
    for s in (*task.initial_states, task.reward_state):
        if not 0 <= s < len(centres):
            msg = f"the task names state {s!r}; the map has states 0..{len(centres) - 1}"
            raise StandinError(msg)
    wall = None
    if config.block is not None:
        wall = block_wall(arena, centres, *config.block)
        arena = with_wall(arena, wall)
    out_dir = Path(out_dir)
    check_bag_disk(out_dir, config.trials, steps, config.compression)
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries = []
    for trial in range(config.trials):
        run = run_trial(
            config, task, arena, centres, trial, rules=rules, robot_factory=robot_factory
        )
        odometry_rng = np.random.default_rng(_stream(config.seed, trial, 2))
        msgs = messages(
            run.robot.timeline(), OdometryModel(), odometry_rng, ros_version(config.fmt)
        )
        path = out_dir / _bag_name(trial, config.fmt)
        # staged beside, then swapped in: an old bag of that name goes only once this one is whole
        with staged_output(path) as staged:
            write_bag(msgs, staged, config.fmt, config.compression, extra=_decisions(run, msgs))
        rewards = float(np.sum(run.columns["reward"]))
        summaries.append(
            {
                "bag": path.name,
                "actions": len(run.outcomes),
                "reward": rewards,
                "bumps": int(sum(o.bumped for o in run.outcomes)),
                "mb_share": float(np.mean(run.columns["winner"] == "MB")),
            }
        )
        if on_trial is not None:
            on_trial(trial)
    with atomic_output(out_dir / "task.toml") as tmp:
        tmp.write_text(task_toml(task))
    record = {
        "command": "synth trials",
        "config": asdict(config),
        "task": {
            "steps": task.steps,
            "initial_states": list(task.initial_states),
            "reward_state": task.reward_state,
            "changes": [[c.at, c.move_reward] for c in task.changes],
        },
        "wall": list(wall) if wall is not None else None,
        "dynamics": dict(dynamics) if dynamics is not None else {"kind": "physics"},
        "arena": arena.describe(),
        "trials": summaries,
    }
    # The provenance the Parquet files carry, in the JSON: the inputs (the map, a task file, a
    # table the robot sampled) with their sha256, every parameter, metanav's version.
    record["provenance"] = json.loads(
        Provenance(
            TRIALS_RECORD, 1, inputs=describe_inputs(inputs), parameters=json_safe(asdict(config))
        ).to_json()
    )
    write_json_atomic(record, out_dir / "trials.json")
    return record


def read_centres(map_path: Path) -> NDArray[np.float64]:
    """The centres of an exploration map (``states.parquet`` or its folder), by state."""
    return read_states(map_path).centres
