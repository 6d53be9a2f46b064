"""Actions inferred from the motion, where no action topic was recorded (see
:mod:`metanav.pipeline.transitions.segment`, whose machinery this builds on).

Two ways to cut the pose stream, chosen per bag (``SegmentOptions.infer_by``):

- at the decision layer's pauses (the paper's robot, and the stand-in's, rest between actions):
  an action is a stretch of activity between pauses, its direction the heading at its end or
  its displacement, its states read from the pauses around it (the heading matters: about a
  third of a random exploration's actions start on a boundary and cross it within a few
  millimetres);
- at state changes, for a robot that drives on (a navigation stack, most robots' logs): an
  action is the stretch between two state changes, its direction the sector of its
  displacement; stays shorter than ``dwell`` in which the robot travels less than
  ``dwell_distance`` are jitter, not states (a fixed ``dwell`` alone discards the states of a
  robot that crosses them in less: a Jackal at 1.5 m/s crosses a 0.7 m state in 0.47 s).

``auto`` takes the second for a bag with more than :data:`CHANGES_PER_STRETCH` state changes per
stretch of activity between pauses.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from metanav.pipeline.transitions.steps import (
    NEVER,
    NS,
    Bag,
    SegmentOptions,
    SegmentSummary,
    robot_labels,
    sector,
    states_around,
    steps_frame,
)
from metanav.pipeline.transitions.topology import StateMap

__all__ = ["CHANGES_PER_STRETCH", "infer_actions"]

#: ``infer_by="auto"`` cuts at state changes when a bag has more than this many state changes
#: per stretch of activity between pauses: its robot does not pause between actions.
CHANGES_PER_STRETCH = 2.0


def infer_actions(
    bag: Bag, state_map: StateMap, options: SegmentOptions, summary: SegmentSummary
) -> pd.DataFrame:
    """The inferred actions of one bag, cut at its pauses or at its state changes."""
    stretches = _stretches(bag, options)
    entered = _held_entries(
        bag.t, bag.states, round(options.dwell * NS), bag.smooth, options.dwell_distance
    )
    if _by_state_changes(len(entered), len(stretches[0]), options):
        summary.cut_at_state_changes.append(bag.name)
        return _between_state_changes(bag, entered, summary)
    return _inferred(bag, state_map, options, summary, stretches)


def _stretches(bag: Bag, options: SegmentOptions) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The first and last pose of each stretch of activity between pauses (see _inferred)."""
    t, smooth = bag.t, bag.smooth
    half = NS // 4
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right") - 1
    span = np.maximum(t[hi] - t[lo], 1) / NS
    active = np.hypot(*(smooth[hi] - smooth[lo]).T) / span > options.rest_speed
    if bag.yaw is not None and len(bag.yaw):
        heading = np.unwrap(bag.yaw)
        active |= np.abs(heading[hi] - heading[lo]) / span > options.rest_turn
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    # pauses shorter than `dwell` do not end an action (the base stops as it reverses)
    if len(first) > 1:
        joined = (t[first[1:]] - t[last[:-1]]) < round(options.dwell * NS)
        first = first[np.concatenate([[True], ~joined])]
        last = last[np.concatenate([~joined, [True]])]
    return first, last


def _by_state_changes(changes: int, stretches: int, options: SegmentOptions) -> bool:
    """Whether a bag with ``changes`` (held) state changes and ``stretches`` stretches of
    activity is cut at its state changes (``options.infer_by``)."""
    if options.infer_by != "auto":
        return options.infer_by == "state-changes"
    return changes > CHANGES_PER_STRETCH * max(stretches, 1)


def _between_state_changes(
    bag: Bag, entered: NDArray[np.intp], summary: SegmentSummary
) -> pd.DataFrame:
    """Actions of a robot that does not pause between them: one per stretch between two state
    changes (of the smoothed positions), its direction the 45-degree sector of the displacement
    from the first to the second. A stay shorter than ``dwell`` seconds is not a state (the
    localisation's jitter across a boundary, or a corner clipped): it is merged away. The
    stretch before the first change has no known start and is left out, as is the one after the
    last. ``entered``: the first pose of each held stay (:func:`_held_entries`)."""
    if len(entered) < 2:
        return steps_frame({}, bag.name)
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
    bumped = np.append(bag.presses, NEVER)[press] <= t_end
    summary.ended_by_state_change += len(t0)
    next_t0 = np.append(t0[1:], NEVER)[: len(t0)]
    robot, robot_next = robot_labels(bag.labels, t0, next_t0, t_end)
    return steps_frame(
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
    t: NDArray[np.int64],
    states: NDArray[np.int32],
    dwell_ns: int,
    xy: NDArray[np.float64] | None = None,
    dwell_m: float = 0.0,
) -> NDArray[np.intp]:
    """Where the robot entered each state it then stayed in for at least ``dwell_ns``, or in
    which it travelled at least ``dwell_m`` (along ``xy``, from the stay's first pose to its
    last: the jump into the next state is not part of it).

    Shorter stays are jitter across a boundary (or a corner clipped) and do not count; an entry
    is the first pose of the new state after the last stay that counted, so that jitter as the
    robot crosses does not delay it. The first stay has no entry."""
    runs = np.flatnonzero(np.concatenate([[True], states[1:] != states[:-1]]))
    until = np.append(t[runs[1:]], t[-1])
    held = (until - t[runs]) >= dwell_ns
    if xy is not None and dwell_m > 0 and len(t) > 1:
        path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        last = np.append(runs[1:] - 1, len(t) - 1)
        held |= (path[last] - path[runs]) >= dwell_m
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
    bag: Bag,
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
    t, smooth, n = bag.t, bag.smooth, len(bag.t)
    half = NS // 4
    first, last = stretches
    t0, t1 = t[first], t[last]
    press = np.searchsorted(bag.presses, t0, side="left")  # first press at or after the start
    t_press = np.append(bag.presses, NEVER)[press]
    bumped = t_press <= t1 + half
    t_release = np.append(bag.releases, NEVER)[press]
    t_end = np.where(bumped, np.maximum(np.minimum(t_release, NEVER - 1), t1), t1)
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
    window = round(options.settle * NS)
    prev_end = np.concatenate([[np.iinfo(np.int64).min], t_end[:-1]])
    next_t0 = np.append(t0[1:], NEVER)[: len(t0)]
    if window > 0:
        start_lo = np.maximum(np.minimum(prev_end, t0), t0 - window)
        end_lo = np.where(next_t0 < NEVER, np.maximum(t_end, next_t0 - window), t_end)
        end_hi = np.where(next_t0 < NEVER, next_t0, np.minimum(t_end, t[-1]) + window)
    else:
        start_lo, end_lo, end_hi = t0, t_end, t_end
    state, next_state = states_around(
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
    robot, robot_next = robot_labels(bag.labels, t0, next_t0, t_end)
    return steps_frame(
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
