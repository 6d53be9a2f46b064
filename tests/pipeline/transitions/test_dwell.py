"""The jitter rule of actions cut at state changes, on a robot that drives through states faster
than one per ``dwell`` (issue 11: robot_localization's Jackal, 1.5 m/s through 0.7 m states)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from metanav.core.poses import Poses
from metanav.pipeline.errors import StepsError
from metanav.pipeline.transitions.segment import segment
from metanav.pipeline.transitions.steps import SegmentOptions
from metanav.pipeline.transitions.topology import StateMap

MS = 1_000_000
# Ten states on a line, 0.7 m apart: centres at x = 0, 0.7, ..., 6.3; boundaries at 0.35 + 0.7 k.
LINE = StateMap(
    np.column_stack([0.7 * np.arange(10), np.zeros(10)]), "map", np.zeros(10, np.int64), {}
)
OPTIONS = SegmentOptions(smooth=0.0, settle=0.0)


def _drive(flicker: bool = False) -> Poses:
    """+x at 1.5 m/s from x = 0.1 to 6.6 m, a pose every 50 ms (7.5 cm): 0.47 s per state."""
    x = 0.1 + 0.075 * np.arange(88)
    if flicker:  # the localisation jumps across the boundary at 3.15 for one pose
        x[38] = 3.2  # (pose 38 is at 2.95: into state 5 for 50 ms, before the robot gets there)
    n = len(x)
    return Poses(
        t=np.arange(n, dtype=np.int64) * 50 * MS,
        x=x,
        y=np.zeros(n),
        bag=np.zeros(n, dtype=np.int32),
        bags=("a.bag",),
        frame="map",
    )


def test_every_state_driven_through_is_kept() -> None:
    steps, summary = segment(_drive(), LINE, None, OPTIONS)
    # 10 stays; the first and the last are left out: 8 actions, from state 1 to state 9
    assert steps["state"].tolist() == list(range(1, 9))
    assert steps["next_state"].tolist() == list(range(2, 10))
    assert set(steps["action"].tolist()) == {0}
    assert summary.cut_at_state_changes == ["a.bag"]
    # state k is entered at x > 0.35 + 0.7 (k - 1): pose ceil((0.25 + 0.7 (k - 1)) / 0.075)
    entries = [int(np.ceil((0.25 + 0.7 * (k - 1)) / 0.075 - 1e-9)) for k in range(1, 10)]
    assert (steps["t_start"] // (50 * MS)).tolist() == entries[:-1]


def test_dwell_alone_discards_the_states_crossed_faster() -> None:
    # the old rule (dwell_distance=0): a stay of 9 poses (0.45 s) is jitter, one of 10 (0.5 s)
    # is not; the stays are 9, 10, 9, 9, 9, 10, 9, 10 poses long (states 1 to 8), so states 2
    # and 6 are held, then 8: one action, from state 6 over state 7 to state 8
    options = replace(OPTIONS, dwell_distance=0.0, infer_by="state-changes")
    steps, _ = segment(_drive(), LINE, None, options)
    assert steps[["state", "next_state"]].to_numpy().tolist() == [[6, 8]]
    # a shorter dwell keeps them again, but for the first stay (state 0, 0.2 s), now jitter
    steps, _ = segment(_drive(), LINE, None, replace(options, dwell=0.4))
    assert steps["state"].tolist() == list(range(2, 9))


def test_jitter_travels_too_little_to_be_a_state() -> None:
    steps, _ = segment(_drive(flicker=True), LINE, None, OPTIONS)
    assert steps["state"].tolist() == list(range(1, 9))
    assert steps["next_state"].tolist() == list(range(2, 10))


def test_dwell_distance_is_validated() -> None:
    with pytest.raises(StepsError, match=r"dwell_distance=-1\.0 must be a number >= 0"):
        SegmentOptions(dwell_distance=-1.0)
