"""Segmentation: a recording's pose stream and events -> its completed actions (the STEPS rows).

A bag with action commands is cut at them (the recorded path,
:mod:`metanav.pipeline.transitions.steps`); a bag without is cut by
:mod:`metanav.pipeline.transitions.inferred`. Both share the options, the events and the steps' rows
of :mod:`metanav.pipeline.transitions.steps`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from metanav.core.events import Events
from metanav.core.poses import Poses
from metanav.pipeline.transitions.inferred import infer_actions
from metanav.pipeline.transitions.steps import (
    Bag,
    SegmentOptions,
    SegmentSummary,
    bump_intervals,
    moving_average,
    recorded_actions,
    steps_frame,
)
from metanav.pipeline.transitions.topology import StateMap

__all__ = ["by_session", "segment"]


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
        presses, releases = bump_intervals(*events.select("bump", name))
        smooth = moving_average(t, xy, options.smooth)
        bag = Bag(
            name=name,
            t=t,
            xy=xy,
            smooth=smooth,
            yaw=None if poses.yaw is None else poses.yaw[rows],
            states=state_map.assign(*smooth.T),
            commands=events.select("action", name),
            presses=presses,
            releases=releases,
            labels=events.select("state", name),
        )
        if len(bag.commands[0]) and not options.infer:
            frames.append(recorded_actions(bag, state_map, options, summary))
        else:
            frames.append(infer_actions(bag, state_map, options, summary))
            summary.inferred_bags.append(name)
    steps = pd.concat(frames, ignore_index=True) if frames else steps_frame({}, "")
    steps = steps.sort_values(["t_start", "bag"], kind="stable", ignore_index=True)
    summary.steps = len(steps)
    summary.recorded = int((steps["action_source"] == "recorded").sum())
    summary.inferred = int((steps["action_source"] == "inferred").sum())
    return steps, summary
