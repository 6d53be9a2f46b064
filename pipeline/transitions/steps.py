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

Without an action topic, actions are inferred from the motion
(:mod:`metanav.pipeline.transitions.inferred`): cut at the decision layer's pauses, or, for a robot
that drives on, at its state changes; such steps are marked ``inferred``.

The robot's own state labels (events of kind ``state``), where recorded, are kept beside the
map's: ``robot_state`` is the last label at or before the command, ``robot_next_state`` the last
label before the next command (the decision layer reads the state, then commands).

All of it is array work on the pose times (``np.searchsorted``, cumulative sums), one pass per
bag; no Python loop runs over poses or actions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
from numpy.typing import NDArray

from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance
from metanav.core.schemas import STEPS
from metanav.pipeline.transitions.options import (  # re-exported: were defined here
    INFER_BY,
    SegmentOptions,
)
from metanav.pipeline.transitions.topology import StateMap

__all__ = [
    "INFER_BY",
    "NEVER",
    "NS",
    "STEPS_FILE",
    "Bag",
    "SegmentOptions",
    "SegmentSummary",
    "bump_intervals",
    "moving_average",
    "recorded_actions",
    "robot_labels",
    "sector",
    "states_around",
    "steps_frame",
    "write_steps",
]

STEPS_FILE = "steps.parquet"
NEVER = np.iinfo(np.int64).max
NS = 1_000_000_000
_CHUNK = 1 << 17  # rows at a time in the large array steps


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


class Bag(NamedTuple):
    """One bag's pose stream (time-ordered), its (smoothed) states, and its events."""

    name: str
    t: NDArray[np.int64]
    xy: NDArray[np.float64]
    smooth: NDArray[np.float64]  # the positions' centred moving average (``smooth`` seconds)
    yaw: NDArray[np.float64] | None
    states: NDArray[np.int32]  # of the smoothed positions
    commands: tuple[NDArray[np.int64], NDArray[np.float64]]
    presses: NDArray[np.int64]  # bumper pressed
    releases: NDArray[np.int64]  # the end of each press's back-off (its release)
    labels: tuple[NDArray[np.int64], NDArray[np.float64]]


def moving_average(
    t: NDArray[np.int64], xy: NDArray[np.float64], seconds: float
) -> NDArray[np.float64]:
    """Each position averaged with those within ``seconds / 2`` of it (cumulative sums)."""
    if seconds <= 0 or len(t) < 2:
        return xy
    half = round(seconds * NS / 2)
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


def bump_intervals(
    t: NDArray[np.int64], value: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each press, and the first release after it (before the next press; else the press).

    The robot backs off while the bumper is held and releases it when done (kobuki_msgs
    BumperEvent RELEASED), so the release marks the end of a bumped action.
    """
    presses, released = t[value == 1], t[value == 0]
    nxt = np.append(presses[1:], NEVER)
    release = _first_after(released, presses - 1)  # at or after the press
    return presses, np.where(release < nxt, release, presses)


def _first_after(times: NDArray[np.int64], at: NDArray[np.int64]) -> NDArray[np.int64]:
    """The first of ``times`` strictly after each of ``at`` (never: the int64 maximum)."""
    padded = np.append(times, NEVER)
    return padded[np.searchsorted(times, at, side="right")]


def recorded_actions(
    bag: Bag, state_map: StateMap, options: SegmentOptions, summary: SegmentSummary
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
    t_bump = np.append(bag.presses, NEVER)[press]
    t_next = np.append(command_t[1:], NEVER)[: len(command_t)]
    t_end = np.minimum(np.minimum(t_change, t_bump), t_next)
    # a bumped action is done once it has backed off: at the release, or at the next command
    bumped = (t_bump < NEVER) & (t_bump <= np.minimum(t_change, t_next))
    t_release = np.append(bag.releases, NEVER)[press]
    t_end = np.where(bumped, np.minimum(np.maximum(t_release, t_bump), t_next), t_end)
    done = (t_end < NEVER) & ~early & (t_end > command_t)
    summary.unfinished += int(((t_end == NEVER) & ~early).sum())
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
    window = round(options.settle * NS)
    prev_end = np.concatenate([[np.iinfo(np.int64).min], t_end[:-1]])
    start_lo = np.maximum(np.minimum(prev_end, command_t), command_t - window)
    end_at = np.where(t_end < NEVER, t_end, t[-1])
    if window > 0:
        end_hi = np.where(t_next < NEVER, t_next, np.minimum(end_at, t[-1]) + window)
        end_lo = np.where(t_next < NEVER, np.maximum(end_at, t_next - window), end_at)
    else:
        end_lo = end_hi = end_at
    state, next_state = states_around(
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

    robot, robot_next = robot_labels(bag.labels, command_t, t_next, t_end)
    return steps_frame(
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


def states_around(
    bag: Bag,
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


def _window_mean(bag: Bag, lo_t: NDArray[np.int64], hi_t: NDArray[np.int64]) -> NDArray[np.float64]:
    """The mean position over poses with ``lo_t <= t <= hi_t`` (none: the last pose before)."""
    if len(lo_t) == 0:
        return np.zeros((0, 2))
    lo = np.searchsorted(bag.t, lo_t, side="left")
    hi = np.searchsorted(bag.t, np.minimum(hi_t, NEVER - 1), side="right")
    lo = np.minimum(lo, np.maximum(hi - 1, 0))
    return _window_means(bag.xy, lo, np.maximum(hi, lo + 1))


def robot_labels(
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
    horizon = np.where(t_next < NEVER, t_next, NEVER - 1)
    upto = np.searchsorted(label_t, horizon, side="right") - 1
    if len(label_t):
        stale = (t_next == NEVER) & (label_t[np.maximum(upto, 0)] < t_end)
        upto = np.where(stale, -1, upto)
    return _labels(values, before), _labels(values, upto)


def _labels(values: NDArray[np.int64], index: NDArray[np.intp]) -> pd.arrays.IntegerArray:
    known = index >= 0
    picked = values[np.maximum(index, 0)] if len(values) else np.zeros(len(index), np.int64)
    return pd.arrays.IntegerArray(picked.astype(np.int32), ~known)


def steps_frame(columns: dict[str, object], bag: str) -> pd.DataFrame:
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
