"""Segmentation of the pose stream into completed actions: the steps (s, a, s').

The paper (Dromnelle et al. 2020, section 5): "performing an action consists of going forward
along 8 equally distributed allocentric directions. As long as the robot has not changed state,
the action is not considered as completed. However, if [...] its contact sensors are activated
(it bumps into a wall), then it will move back 0.15 meters and the action is considered as
completed." And (section 4): "The current state is the closest center from the robot when its
previous action is completed."

With a recorded action topic, an action starts at its command and completes at the first of:
the first state change after it, a bump, or the next command. A bumped action is done once the
robot has backed off: at the bumper's release (kobuki BumperEvent RELEASED) or the next command,
whichever is first. The last command of a bag that none of these ends is unfinished, left out.

Reading the state. A robot that stops on entering a state stands on the boundary, within a
few millimetres of it, and the recorded localisation jitters by as much: a pose-by-pose read
would often flip the state at the stop. So (a deviation from a literal pose-by-pose read, on
purpose) the state at a decision — the next state of one action and the state of the next
one — is the nearest centre of the robot's *mean* position from the completion to the next
command, over at most ``settle`` seconds before it; and state changes are detected on the
positions smoothed by a centred moving average of ``smooth`` seconds. ``settle = smooth = 0``
gives the literal read (the state of the single pose at each instant).

Without an action topic, an action is a stretch of activity between the decision layer's pauses:
the base turns in place to the action's direction, drives, and after a bump backs off, then rests.
Its direction is the 45° sector (0 = +x, counter-clockwise) of the heading at its end (the base
drives forward along its heading and backs off without turning) -- or, with ``infer_from =
"displacement"``, of the displacement from its start to its bump or end. The states around it are
read from the pauses, as above. Such steps are marked ``inferred``. (Reading the heading rather
than the displacement matters: about a third of a random exploration's actions start on a
boundary and cross it within a few millimetres.) A robot that does not pause between actions (a
navigation stack driving on, most robots' logs) gives few stretches crossing many states: for a
bag with more than two state changes per stretch, or with ``infer_by="state-changes"``, an
action is instead the stretch between two state changes (the issue's and SPEC's rule), its
direction the sector of its displacement; stays shorter than ``dwell`` are jitter, not states.

The robot's own state labels (events of kind ``state``), where recorded, are kept beside the
map's: ``robot_state`` is the last label at or before the command, ``robot_next_state`` the last
label before the next command (the decision layer reads the state, then commands).

All of it is array work on the pose times (``np.searchsorted``, cumulative sums), one pass per
bag; no Python loop runs over poses or actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.provenance import Provenance, read_provenance, write_parquet_atomic
from metanav.schemas import EVENTS, STEPS
from pipeline.errors import StepsError
from pipeline.posetable import Poses
from pipeline.topology import StateMap

__all__ = [
    "STEPS_FILE",
    "Events",
    "SegmentOptions",
    "SegmentSummary",
    "by_session",
    "read_events",
    "sector",
    "segment",
    "write_steps",
]

STEPS_FILE = "steps.parquet"
_NEVER = np.iinfo(np.int64).max
#: What may delimit inferred actions (``SegmentOptions.infer_by``).
INFER_BY = ("auto", "pauses", "state-changes")
#: ``infer_by="auto"`` cuts at state changes when a bag has more than this many state changes
#: per stretch of activity between pauses: its robot does not pause between actions.
_CHANGES_PER_STRETCH = 2.0
_NS = 1_000_000_000
_CHUNK = 1 << 17  # rows at a time in the large array steps


@dataclass(frozen=True)
class SegmentOptions:
    """How the pose stream is cut into actions (see the module docstring)."""

    infer: bool = False
    """Ignore recorded action commands; infer every action from the displacement."""
    smooth: float = 0.5
    """Seconds of the centred moving average of positions on which state changes are found."""
    settle: float = 3.0
    """At most this many seconds before a command are averaged to read the state there."""
    band: float = 0.003
    """Metres: a stop without a bump this close to the boundary ahead has crossed it."""
    dwell: float = 0.5
    """Seconds: without an action topic, a shorter pause does not end an action (and, cut at
    state changes, a shorter stay in a state is not one)."""
    rest_speed: float = 0.02
    """Metres per second under which the base is not driving (inferred actions only)."""
    rest_turn: float = 0.05
    """Radians per second under which the base is not turning (inferred actions only)."""
    infer_from: str = "heading"
    """Inferred direction: "heading" (the base's yaw as it crosses) or "displacement"."""
    infer_by: str = "auto"
    """What delimits an inferred action: "pauses" (the decision layer's), "state-changes", or
    "auto": state changes for a bag whose robot crosses states mostly without pausing."""

    def __post_init__(self) -> None:
        if self.infer_from not in ("heading", "displacement"):
            msg = f"--infer-from must be heading or displacement, not {self.infer_from!r}"
            raise StepsError(msg)
        if self.infer_by not in INFER_BY:
            msg = f"--infer-by must be one of {', '.join(INFER_BY)}, not {self.infer_by!r}"
            raise StepsError(msg)
        for name in ("smooth", "settle", "band", "dwell", "rest_speed", "rest_turn"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                msg = f"--{name.replace('_', '-')} must be a number >= 0, not {value!r}"
                raise StepsError(msg)


@dataclass(frozen=True)
class Events:
    """Events of ingest: time, kind, value and bag (as names), time-ordered within a bag."""

    t: NDArray[np.int64]
    kind: NDArray[np.str_]
    value: NDArray[np.float64]
    bag: NDArray[np.str_]

    @classmethod
    def empty(cls) -> Events:
        return cls(
            np.zeros(0, np.int64), np.zeros(0, "U1"), np.zeros(0, np.float64), np.zeros(0, "U1")
        )

    def select(self, kind: str, bag: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Times and values of one kind in one bag, sorted by time (stable)."""
        mask = (self.kind == kind) & (self.bag == bag)
        t, v = self.t[mask], self.value[mask]
        order = np.argsort(t, kind="stable")
        return t[order], v[order]


def read_events(path: Path) -> Events:
    """Read an ``events.parquet`` of ingest (refuses other schemas and newer versions)."""
    path = Path(path)
    read_provenance(path, EVENTS.name, EVENTS.version)
    table = pq.read_table(path, columns=["t", "kind", "value", "bag"])
    return Events(
        t=table.column("t").to_numpy().astype(np.int64, copy=False),
        kind=np.asarray(table.column("kind").to_pylist(), dtype=str),
        value=table.column("value").to_numpy().astype(np.float64, copy=False),
        bag=np.asarray(table.column("bag").to_pylist(), dtype=str),
    )


def sector(dx: NDArray[np.float64], dy: NDArray[np.float64]) -> NDArray[np.int8]:
    """The action 0-7 whose direction (0 = +x, 45° apart, counter-clockwise) is nearest."""
    angle = np.arctan2(dy, dx)
    return np.asarray(np.round(angle / (np.pi / 4)).astype(np.int64) % 8, dtype=np.int8)


@dataclass
class SegmentSummary:
    """What the segmentation did, for the run's summary and the steps' metadata."""

    steps: int = 0
    recorded: int = 0
    inferred: int = 0
    ended_by_state_change: int = 0
    ended_by_bump: int = 0
    ended_by_next_command: int = 0
    ended_in_place: int = 0
    unfinished: int = 0
    commands_before_first_pose: int = 0
    bad_action_values: int = 0
    boundary_stops: int = 0
    no_motion: int = 0
    inferred_bags: list[str] = field(default_factory=list)
    cut_at_state_changes: list[str] = field(default_factory=list)
    """Bags whose inferred actions were cut at state changes, not pauses."""
    actions_ignored: bool = False  # recorded actions ignored on request (``infer``)

    def as_dict(self) -> dict[str, object]:
        return dict(vars(self))


def by_session(
    poses: Poses, events: Events, sessions: Sequence[Sequence[str]]
) -> tuple[Poses, Events]:
    """Poses and events renamed so that the bags of one session share a name, ``a.bag+b.bag``.

    ``sessions`` is ingest's record of which bags make one recording session (bags on
    overlapping clocks that only together hold the poses and the events: tf in one, the
    decision topics in another); :func:`segment` then reads them as one bag.
    """
    rename = {bag: "+".join(group) for group in sessions if len(group) > 1 for bag in group}
    if not rename:
        return poses, events
    names = sorted({rename.get(b, b) for b in poses.bags})
    codes = np.array([names.index(rename.get(b, b)) for b in poses.bags], dtype=np.int32)
    renamed = replace(poses, bag=codes[poses.bag], bags=tuple(names))
    if "xy" in poses.__dict__:
        renamed.__dict__["xy"] = poses.xy  # keep the positions already made
    bag = np.array([rename.get(b, b) for b in events.bag.tolist()], dtype=str)
    return renamed, replace(events, bag=bag if len(bag) else events.bag)


def segment(
    poses: Poses,
    state_map: StateMap,
    events: Events | None = None,
    options: SegmentOptions | None = None,
) -> tuple[pd.DataFrame, SegmentSummary]:
    """The completed actions of a recording, as rows of the STEPS schema.

    A bag with action events is segmented on its commands, unless ``options.infer`` asks to
    ignore them; a bag without is segmented on its state changes, with inferred actions.
    """
    options = options or SegmentOptions()
    events = events if events is not None else Events.empty()
    state_map.check_frame(poses)
    summary = SegmentSummary(actions_ignored=options.infer)
    frames = []
    for code, name in enumerate(poses.bags):
        found = np.flatnonzero(poses.bag == code)
        if len(found) == 0:
            continue
        # one bag: views, not copies
        rows: NDArray[np.intp] | slice = slice(None) if len(found) == len(poses) else found
        t = poses.t[rows]
        if len(t) > 1 and (np.diff(t) < 0).any():
            order = np.argsort(t, kind="stable")
            rows = np.arange(len(poses))[rows][order]
            t = poses.t[rows]
        xy = poses.xy[rows]
        presses, releases = _bump_intervals(*events.select("bump", name))
        bag = _Bag(
            name=name,
            t=t,
            xy=xy,
            yaw=None if poses.yaw is None else poses.yaw[rows],
            states=state_map.assign(*_moving_average(t, xy, options.smooth).T),
            commands=events.select("action", name),
            presses=presses,
            releases=releases,
            labels=events.select("state", name),
        )
        if len(bag.commands[0]) and not options.infer:
            frames.append(_recorded(bag, state_map, options, summary))
        else:
            stretches = _stretches(bag, options)
            if _by_state_changes(bag, stretches, options):
                frames.append(_between_state_changes(bag, options, summary))
                summary.cut_at_state_changes.append(name)
            else:
                frames.append(_inferred(bag, state_map, options, summary, stretches))
            summary.inferred_bags.append(name)
    steps = pd.concat(frames, ignore_index=True) if frames else _frame({}, "")
    steps = steps.sort_values(["t_start", "bag"], kind="stable", ignore_index=True)
    summary.steps = len(steps)
    summary.recorded = int((steps["action_source"] == "recorded").sum())
    summary.inferred = int((steps["action_source"] == "inferred").sum())
    return steps, summary


class _Bag(NamedTuple):
    """One bag's pose stream (time-ordered), its (smoothed) states, and its events."""

    name: str
    t: NDArray[np.int64]
    xy: NDArray[np.float64]
    yaw: NDArray[np.float64] | None
    states: NDArray[np.int32]
    commands: tuple[NDArray[np.int64], NDArray[np.float64]]
    presses: NDArray[np.int64]  # bumper pressed
    releases: NDArray[np.int64]  # the end of each press's back-off (its release)
    labels: tuple[NDArray[np.int64], NDArray[np.float64]]


def _moving_average(
    t: NDArray[np.int64], xy: NDArray[np.float64], seconds: float
) -> NDArray[np.float64]:
    """Each position averaged with those within ``seconds / 2`` of it (cumulative sums)."""
    if seconds <= 0 or len(t) < 2:
        return xy
    half = round(seconds * _NS / 2)
    total = _running_total(xy)
    out = np.empty_like(xy)
    for start in range(0, len(t), _CHUNK):  # in chunks: the index arrays stay small
        part = t[start : start + _CHUNK]
        lo = np.searchsorted(t, part - half, side="left")
        hi = np.searchsorted(t, part + half, side="right")
        out[start : start + _CHUNK] = _window_means(xy, lo, hi, total)
    return out


def _running_total(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative sums of the positions relative to the first (row 0: zeros)."""
    total = np.zeros((len(xy) + 1, 2))
    np.cumsum(xy - xy[0], axis=0, out=total[1:])
    return total


def _window_means(
    xy: NDArray[np.float64],
    lo: NDArray[np.intp],
    hi: NDArray[np.intp],
    total: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Mean of rows ``lo:hi`` for each window (an empty window: the row at ``lo``, clipped)."""
    total = _running_total(xy) if total is None else total
    count = (hi - lo)[:, None]
    single = xy[np.clip(lo, 0, len(xy) - 1)]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (total[hi] - total[lo]) / count + xy[0]
    return np.where(count > 0, mean, single)


def _bump_intervals(
    t: NDArray[np.int64], value: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each press, and the first release after it (before the next press; else the press).

    The robot backs off while the bumper is held and releases it when done (kobuki_msgs
    BumperEvent RELEASED), so the release marks the end of a bumped action.
    """
    presses, released = t[value == 1], t[value == 0]
    nxt = np.append(presses[1:], _NEVER)
    release = _first_after(released, presses - 1)  # at or after the press
    return presses, np.where(release < nxt, release, presses)


def _state_at(
    t: NDArray[np.int64], states: NDArray[np.int32], at: NDArray[np.int64]
) -> NDArray[np.int32]:
    """The state of the last pose at or before each time (times before the first pose: -1)."""
    index = np.searchsorted(t, at, side="right") - 1
    return np.asarray(np.where(index >= 0, states[np.maximum(index, 0)], -1), dtype=np.int32)


def _first_after(times: NDArray[np.int64], at: NDArray[np.int64]) -> NDArray[np.int64]:
    """The first of ``times`` strictly after each of ``at`` (never: the int64 maximum)."""
    padded = np.append(times, _NEVER)
    return padded[np.searchsorted(times, at, side="right")]


def _recorded(
    bag: _Bag, state_map: StateMap, options: SegmentOptions, summary: SegmentSummary
) -> pd.DataFrame:
    t, states = bag.t, bag.states
    command_t, command_v = bag.commands
    valid = np.isfinite(command_v) & (command_v == np.round(command_v))
    valid &= (command_v >= 0) & (command_v <= 7)
    summary.bad_action_values += int((~valid).sum())
    command_t, command_v = command_t[valid], command_v[valid]
    early = command_t < t[0]
    summary.commands_before_first_pose += int(early.sum())

    # completion: the first change of the (smoothed) state, a bump, or the next command
    pose_at = np.searchsorted(t, command_t, side="right") - 1  # the pose at each command
    change = np.flatnonzero(states[1:] != states[:-1]) + 1  # poses where the state changes
    t_change = _first_after(t[change], t[np.maximum(pose_at, 0)])
    press = np.searchsorted(bag.presses, command_t, side="right")  # first press after
    t_bump = np.append(bag.presses, _NEVER)[press]
    t_next = np.append(command_t[1:], _NEVER)[: len(command_t)]
    t_end = np.minimum(np.minimum(t_change, t_bump), t_next)
    # a bumped action is done once it has backed off: at the release, or at the next command
    bumped = (t_bump < _NEVER) & (t_bump <= np.minimum(t_change, t_next))
    t_release = np.append(bag.releases, _NEVER)[press]
    t_end = np.where(bumped, np.minimum(np.maximum(t_release, t_bump), t_next), t_end)
    done = (t_end < _NEVER) & ~early & (t_end > command_t)
    summary.unfinished += int(((t_end == _NEVER) & ~early).sum())
    by_bump = done & bumped
    by_change = done & ~bumped & (t_change <= t_next)
    summary.ended_by_bump += int(by_bump.sum())
    summary.ended_by_state_change += int(by_change.sum())
    summary.ended_by_next_command += int((done & ~by_bump & ~by_change).sum())

    # The state at a command: the mean position from the previous completion to the command,
    # over at most `settle` s. The next state: the mean position from the completion to the
    # next command, over at most `settle` s before it (after the last command: `settle` s from
    # its completion) -- the same window as the next action's start, so the two agree.
    # settle = 0: the single pose at the command, and at the completion.
    window = round(options.settle * _NS)
    prev_end = np.concatenate([[np.iinfo(np.int64).min], t_end[:-1]])
    start_lo = np.maximum(np.minimum(prev_end, command_t), command_t - window)
    end_at = np.where(t_end < _NEVER, t_end, t[-1])
    if window > 0:
        end_hi = np.where(t_next < _NEVER, t_next, np.minimum(end_at, t[-1]) + window)
        end_lo = np.where(t_next < _NEVER, np.maximum(end_at, t_next - window), end_at)
    else:
        end_lo = end_hi = end_at
    state, next_state = _read_states(
        bag,
        state_map,
        start=(start_lo, command_t),
        end=(end_lo, end_hi),
        unbumped=done & ~bumped,
        heading=np.pi / 4 * command_v,
        band=options.band,
        summary=summary,
        shared=window > 0,
    )

    robot, robot_next = _robot_labels(bag.labels, command_t, t_next, t_end)
    return _frame(
        {
            "t_start": command_t[done],
            "t_end": t_end[done],
            "state": state[done],
            "action": command_v[done].astype(np.int8),
            "next_state": next_state[done],
            "bumped": bumped[done],
            "action_source": np.full(int(done.sum()), "recorded"),
            "robot_state": robot[done],
            "robot_next_state": robot_next[done],
        },
        bag.name,
    )


def _read_states(
    bag: _Bag,
    state_map: StateMap,
    *,
    start: tuple[NDArray[np.int64], NDArray[np.int64]],
    end: tuple[NDArray[np.int64], NDArray[np.int64]],
    unbumped: NDArray[np.bool_],
    heading: NDArray[np.float64],
    band: float,
    summary: SegmentSummary,
    shared: bool,
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """The state before and after each action, read from the mean position over its windows.

    An action without a bump ends when the robot leaves its state: a robot read as still in it,
    but standing within ``band`` of a boundary ahead of it (in the action's direction), has
    crossed that boundary -- its localisation's jitter, not its position, put it back. With
    ``shared`` windows (an action's end window is the next one's start window) the correction
    carries over to the next action's state.
    """
    start_rest = _window_mean(bag, *start)
    end_rest = _window_mean(bag, *end)
    state = state_map.assign(start_rest[:, 0], start_rest[:, 1])
    next_state = state_map.assign(end_rest[:, 0], end_rest[:, 1])
    stay = np.flatnonzero(unbumped & (next_state == state))
    others, gaps = state_map.boundary_gaps(end_rest[stay], state[stay])
    if others.shape[1] == 0:
        return state, next_state
    step = state_map.centres[others] - state_map.centres[state[stay]][:, None, :]
    ahead = np.cos(heading[stay])[:, None] * step[..., 0]
    ahead += np.sin(heading[stay])[:, None] * step[..., 1]
    near = np.where((ahead > 0) & (gaps < band), gaps, np.inf)
    best = np.argmin(near, axis=1)
    hit = np.isfinite(near[np.arange(len(stay)), best])
    crossed = stay[hit]
    next_state[crossed] = others[np.arange(len(stay)), best][hit]
    if shared:
        follows = crossed[crossed + 1 < len(state)]
        state[follows + 1] = next_state[follows]
    summary.boundary_stops += len(crossed)
    return state, next_state


def _window_mean(
    bag: _Bag, lo_t: NDArray[np.int64], hi_t: NDArray[np.int64]
) -> NDArray[np.float64]:
    """The mean position over poses with ``lo_t <= t <= hi_t`` (none: the last pose before)."""
    if len(lo_t) == 0:
        return np.zeros((0, 2))
    lo = np.searchsorted(bag.t, lo_t, side="left")
    hi = np.searchsorted(bag.t, np.minimum(hi_t, _NEVER - 1), side="right")
    lo = np.minimum(lo, np.maximum(hi - 1, 0))
    return _window_means(bag.xy, lo, np.maximum(hi, lo + 1))


def _stretches(bag: _Bag, options: SegmentOptions) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The first and last pose of each stretch of activity between pauses (see _inferred)."""
    t, xy = bag.t, bag.xy
    smooth = _moving_average(t, xy, options.smooth)
    half = _NS // 4
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right") - 1
    span = np.maximum(t[hi] - t[lo], 1) / _NS
    active = np.hypot(*(smooth[hi] - smooth[lo]).T) / span > options.rest_speed
    if bag.yaw is not None and len(bag.yaw):
        heading = np.unwrap(bag.yaw)
        active |= np.abs(heading[hi] - heading[lo]) / span > options.rest_turn
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    # pauses shorter than `dwell` do not end an action (the base stops as it reverses)
    if len(first) > 1:
        joined = (t[first[1:]] - t[last[:-1]]) < round(options.dwell * _NS)
        first = first[np.concatenate([[True], ~joined])]
        last = last[np.concatenate([~joined, [True]])]
    return first, last


def _by_state_changes(
    bag: _Bag, stretches: tuple[NDArray[np.intp], NDArray[np.intp]], options: SegmentOptions
) -> bool:
    """Whether ``bag``'s inferred actions are cut at state changes (``options.infer_by``)."""
    if options.infer_by != "auto":
        return options.infer_by == "state-changes"
    changes = len(_held_entries(bag.t, bag.states, round(options.dwell * _NS)))
    return changes > _CHANGES_PER_STRETCH * max(len(stretches[0]), 1)


def _between_state_changes(
    bag: _Bag, options: SegmentOptions, summary: SegmentSummary
) -> pd.DataFrame:
    """Actions of a robot that does not pause between them: one per stretch between two state
    changes (of the smoothed positions), its direction the 45-degree sector of the displacement
    from the first to the second. A stay shorter than ``dwell`` seconds is not a state (the
    localisation's jitter across a boundary, or a corner clipped): it is merged away. The
    stretch before the first change has no known start and is left out, as is the one after the
    last."""
    entered = _held_entries(bag.t, bag.states, round(options.dwell * _NS))
    if len(entered) < 2:
        return _frame({}, bag.name)
    start, end = entered[:-1], entered[1:]
    t0, t_end = bag.t[start], bag.t[end]
    dx, dy = (bag.xy[end] - bag.xy[start]).T
    keep = np.hypot(dx, dy) > 0
    summary.no_motion += int((~keep).sum())
    start, end, t0, t_end, dx, dy = (
        start[keep],
        end[keep],
        t0[keep],
        t_end[keep],
        dx[keep],
        dy[keep],
    )
    # a press of the bumper during the stretch marks it, as with pauses
    press = np.searchsorted(bag.presses, t0, side="left")
    bumped = np.append(bag.presses, _NEVER)[press] <= t_end
    summary.ended_by_state_change += len(t0)
    next_t0 = np.append(t0[1:], _NEVER)[: len(t0)]
    robot, robot_next = _robot_labels(bag.labels, t0, next_t0, t_end)
    return _frame(
        {
            "t_start": t0,
            "t_end": t_end,
            "state": bag.states[start],
            "action": sector(dx, dy),
            "next_state": bag.states[end],
            "bumped": bumped,
            "action_source": np.full(len(t0), "inferred"),
            "robot_state": robot,
            "robot_next_state": robot_next,
        },
        bag.name,
    )


def _held_entries(
    t: NDArray[np.int64], states: NDArray[np.int32], dwell_ns: int
) -> NDArray[np.intp]:
    """Where the robot entered each state it then stayed in for at least ``dwell_ns``.

    Shorter stays are jitter across a boundary (or a corner clipped) and do not count; an entry
    is the first pose of the new state after the last stay that counted, so that jitter as the
    robot crosses does not delay it. The first stay has no entry."""
    runs = np.flatnonzero(np.concatenate([[True], states[1:] != states[:-1]]))
    until = np.append(t[runs[1:]], t[-1])
    held = (until - t[runs]) >= dwell_ns
    entries: list[int] = []
    current: int | None = None  # the state of the last stay that counted
    first_seen: dict[int, int] = {}  # since then: each state's first pose
    # one pass over the stays (about one per state change), not over the poses
    for start, state, ok in zip(runs.tolist(), states[runs].tolist(), held.tolist(), strict=True):
        if not ok:
            first_seen.setdefault(state, start)
            continue
        if state != current:
            if current is not None:
                entries.append(first_seen.get(state, start))
            current = state
        first_seen = {}
    return np.array(entries, dtype=np.intp)


def _inferred(
    bag: _Bag,
    state_map: StateMap,
    options: SegmentOptions,
    summary: SegmentSummary,
    stretches: tuple[NDArray[np.intp], NDArray[np.intp]],
) -> pd.DataFrame:
    """Actions from the motion alone: one per stretch of activity between pauses.

    The decision layer pauses between actions; an action turns the base in place, drives it,
    and after a bump backs it off. So an action is a stretch of activity -- the smoothed position
    moving faster than ``rest_speed``, or the heading turning faster than ``rest_turn`` -- between
    pauses of at least ``dwell`` seconds. Its direction is the heading at its end (the base drives
    forward along it and backs off without turning), or the displacement from its start to its
    bump or end. Its states are read as for recorded actions, from the pauses around it.
    """
    t, xy, n = bag.t, bag.xy, len(bag.t)
    smooth = _moving_average(t, xy, options.smooth)
    half = _NS // 4
    first, last = stretches
    t0, t1 = t[first], t[last]
    press = np.searchsorted(bag.presses, t0, side="left")  # first press at or after the start
    t_press = np.append(bag.presses, _NEVER)[press]
    bumped = t_press <= t1 + half
    t_release = np.append(bag.releases, _NEVER)[press]
    t_end = np.where(bumped, np.maximum(np.minimum(t_release, _NEVER - 1), t1), t1)
    # a source without orientation (every yaw the same) leaves only the displacement
    has_heading = bag.yaw is not None and len(bag.yaw) > 1 and np.ptp(bag.yaw) > 0
    if options.infer_from == "heading" and has_heading and bag.yaw is not None:
        tail_from = np.searchsorted(t, t1 - half, side="left")
        s_cos = _window_sum(np.cos(bag.yaw), tail_from, last + 1)
        s_sin = _window_sum(np.sin(bag.yaw), tail_from, last + 1)
        dx, dy = s_cos, s_sin
    else:
        until = np.where(bumped, np.searchsorted(t, t_press, side="right") - 1, last)
        dx, dy = (smooth[np.clip(until, 0, n - 1)] - smooth[first]).T
    keep = np.hypot(dx, dy) > 0
    summary.no_motion += int((~keep).sum())
    t0, t_end, bumped, dx, dy = t0[keep], t_end[keep], bumped[keep], dx[keep], dy[keep]
    action = sector(dx, dy)
    window = round(options.settle * _NS)
    prev_end = np.concatenate([[np.iinfo(np.int64).min], t_end[:-1]])
    next_t0 = np.append(t0[1:], _NEVER)[: len(t0)]
    if window > 0:
        start_lo = np.maximum(np.minimum(prev_end, t0), t0 - window)
        end_lo = np.where(next_t0 < _NEVER, np.maximum(t_end, next_t0 - window), t_end)
        end_hi = np.where(next_t0 < _NEVER, next_t0, np.minimum(t_end, t[-1]) + window)
    else:
        start_lo, end_lo, end_hi = t0, t_end, t_end
    state, next_state = _read_states(
        bag,
        state_map,
        start=(start_lo, t0),
        end=(end_lo, end_hi),
        unbumped=~bumped,
        heading=np.arctan2(dy, dx),
        band=options.band,
        summary=summary,
        shared=window > 0,
    )
    summary.ended_by_bump += int(bumped.sum())
    summary.ended_by_state_change += int((~bumped & (next_state != state)).sum())
    summary.ended_in_place += int((~bumped & (next_state == state)).sum())
    robot, robot_next = _robot_labels(bag.labels, t0, next_t0, t_end)
    return _frame(
        {
            "t_start": t0,
            "t_end": t_end,
            "state": state,
            "action": action,
            "next_state": next_state,
            "bumped": bumped,
            "action_source": np.full(len(t0), "inferred"),
            "robot_state": robot,
            "robot_next_state": robot_next,
        },
        bag.name,
    )


def _window_sum(
    values: NDArray[np.float64], lo: NDArray[np.intp], hi: NDArray[np.intp]
) -> NDArray[np.float64]:
    total = np.concatenate([[0.0], np.cumsum(values)])
    return np.asarray(total[hi] - total[lo], dtype=np.float64)


def _robot_labels(
    labels: tuple[NDArray[np.int64], NDArray[np.float64]],
    t_start: NDArray[np.int64],
    t_next: NDArray[np.int64],
    t_end: NDArray[np.int64],
) -> tuple[pd.arrays.IntegerArray, pd.arrays.IntegerArray]:
    """The robot's own label at each start, and the one it read before its next decision."""
    label_t, label_v = labels
    values = label_v.astype(np.int64)
    before = np.searchsorted(label_t, t_start, side="right") - 1
    # at or before the next command; after the last command, the last label if it came later
    horizon = np.where(t_next < _NEVER, t_next, _NEVER - 1)
    upto = np.searchsorted(label_t, horizon, side="right") - 1
    if len(label_t):
        stale = (t_next == _NEVER) & (label_t[np.maximum(upto, 0)] < t_end)
        upto = np.where(stale, -1, upto)
    return _labels(values, before), _labels(values, upto)


def _labels(values: NDArray[np.int64], index: NDArray[np.intp]) -> pd.arrays.IntegerArray:
    known = index >= 0
    picked = values[np.maximum(index, 0)] if len(values) else np.zeros(len(index), np.int64)
    return pd.arrays.IntegerArray(picked.astype(np.int32), ~known)


def _frame(columns: dict[str, object], bag: str) -> pd.DataFrame:
    """A steps frame with the STEPS columns and dtypes."""
    frame = pd.DataFrame({f.name: columns.get(f.name, []) for f in STEPS.arrow if f.name != "bag"})
    frame = frame.astype(
        {
            "t_start": "int64",
            "t_end": "int64",
            "state": "int32",
            "action": "int8",
            "next_state": "int32",
            "bumped": "bool",
            "action_source": "str",
            "robot_state": "Int32",
            "robot_next_state": "Int32",
        }
    )
    frame.insert(7, "bag", pd.Series([bag] * len(frame), dtype="str"))
    return frame


def write_steps(steps: pd.DataFrame, directory: Path, provenance: Provenance) -> Path:
    """Write ``directory/steps.parquet`` (schema STEPS) atomically; returns its path."""
    provenance.schema, provenance.schema_version = STEPS.name, STEPS.version
    table = pa.Table.from_pandas(steps[[f.name for f in STEPS.arrow]], preserve_index=False)
    path = Path(directory) / STEPS_FILE
    write_parquet_atomic(table.cast(STEPS.arrow), path, provenance)
    return path
