"""The transition table from steps, and the whole stage from ingest's Parquet files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import EVENTS, POSES, TRANSITIONS
from metanav.core.table import TransitionTable
from metanav.pipeline.errors import StepsError
from metanav.pipeline.transitions.estimate import MapOptions, build_tables, compare_labels, estimate
from metanav.pipeline.transitions.steps import SegmentOptions

MS = 1_000_000


def test_estimate_hand_computed() -> None:
    steps = pd.DataFrame(
        {
            "state": [0, 0, 0, 1, 1, 2],
            "action": [3, 3, 3, 0, 0, 7],
            "next_state": [1, 1, 2, 1, 0, 2],
        }
    )
    table = estimate(steps, n_states=3)
    assert isinstance(table, TransitionTable)
    assert table.counts[0, 3].tolist() == [0, 2, 1]
    np.testing.assert_allclose(table.probabilities()[0, 3], [0, 2 / 3, 1 / 3])
    np.testing.assert_allclose(table.probabilities()[1, 0], [0.5, 0.5, 0])
    assert table.counts.sum() == 6
    assert len(table.untried_pairs()) == 3 * 8 - 3
    assert (2, 7) not in table.untried_pairs() and (2, 6) in table.untried_pairs()


def test_labels_compared_hand_computed() -> None:
    steps = pd.DataFrame(
        {
            # the robot's labels 0, 1, 2 against map states 5, 6, 7; one decision unlabelled
            "robot_next_state": pd.array([0, 0, 1, 1, 2, 2, None], dtype="Int32"),
            "next_state": [5, 5, 6, 6, 6, 7, 7],
        }
    )
    found = compare_labels(steps)
    assert found is not None
    assert (found.decisions, found.robot_states, found.same) == (6, 3, 0.0)
    # best one-to-one pairing: 0-5 (2 decisions), 1-6 (2), 2-7 (1); 2-6 is taken by 1
    assert found.matched == pytest.approx(5 / 6)
    steps["robot_next_state"] = pd.array([5, 5, 6, 7, 6, 7, 7], dtype="Int32")
    again = compare_labels(steps)
    assert again is not None and (again.same, again.matched) == (6 / 7, 6 / 7)
    steps["robot_next_state"] = pd.array([None] * 7, dtype="Int32")
    assert compare_labels(steps) is None


def test_no_completed_action_is_an_error() -> None:
    empty = pd.DataFrame({"state": [], "action": [], "next_state": []})
    with pytest.raises(StepsError, match=r"no completed action in the recording: .*check the"):
        estimate(empty, n_states=4)


def write_poses(path: Path, t_ms: list[int], x: list[float], frame: str = "map") -> Path:
    n = len(t_ms)
    table = pa.table(
        {
            "t": np.array(t_ms, dtype=np.int64) * MS,
            "x": np.array(x, dtype=np.float64),
            "y": np.zeros(n),
            "yaw": np.zeros(n),
            "frame": [frame] * n,
            "bag": ["a.bag"] * n,
            "topic": ["/odom"] * n,
        },
        schema=POSES.arrow,
    )
    write_parquet_atomic(table, path, Provenance(POSES.name, POSES.version))
    return path


def write_events(path: Path, rows: list[tuple[int, str, float]]) -> Path:
    table = pa.table(
        {
            "t": np.array([r[0] for r in rows], dtype=np.int64) * MS,
            "kind": [r[1] for r in rows],
            "value": np.array([r[2] for r in rows], dtype=np.float64),
            "bag": ["a.bag"] * len(rows),
            "topic": ["/decision"] * len(rows),
        },
        schema=EVENTS.arrow,
    )
    write_parquet_atomic(table, path, Provenance(EVENTS.name, EVENTS.version))
    return path


# back and forth along x: centres at 0 and 1 with spacing 0.9 (the boundary at x = 0.5)
T = list(range(0, 2000, 100))
X = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0, 0.8, 0.6, 0.4, 0.3, 0.3, 0.3, 0.45, 0.7, 0.9, 0.9]
T = T[: len(X)]
ACTIONS = [(50, "action", 0), (750, "action", 4), (1350, "action", 0)]


def test_build_tables_writes_three_plain_parquet_tables(tmp_path: Path) -> None:
    poses = write_poses(tmp_path / "poses.parquet", T, X)
    events = write_events(tmp_path / "events.parquet", ACTIONS)
    out = tmp_path / "out"
    options = SegmentOptions(smooth=0.0, settle=0.0)
    result = build_tables(poses, events, out, MapOptions(spacing=0.9), options)
    assert sorted(p.name for p in out.iterdir()) == [
        "states.parquet",
        "steps.parquet",
        "transitions.parquet",
    ]
    states = pq.read_table(out / "states.parquet").to_pandas()
    assert states[["state", "x", "y"]].to_numpy().tolist() == [[0, 0.0, 0.0], [1, 1.0, 0.0]]
    assert states["samples"].tolist() == [8, 10]
    steps = pq.read_table(out / "steps.parquet").to_pandas()
    assert steps[["state", "action", "next_state"]].to_numpy().tolist() == [
        [0, 0, 1],
        [1, 4, 0],
        [0, 0, 1],
    ]
    table = pq.read_table(out / "transitions.parquet").to_pandas()
    assert table[["state", "action", "next_state", "count"]].to_numpy().tolist() == [
        [0, 0, 1, 2],
        [1, 4, 0, 1],
    ]
    assert table["probability"].tolist() == [1.0, 1.0]
    meta = read_provenance(out / "transitions.parquet", TRANSITIONS.name, TRANSITIONS.version)
    # the inputs, then the files beside it that it was made with, by their bare names
    assert [i.path for i in meta.inputs] == [
        str(poses),
        str(events),
        "states.parquet",
        "steps.parquet",
    ]
    assert len(meta.inputs[0].sha256) == 64
    assert meta.summary["untried_pairs"] == [list(p) for p in result.table.untried_pairs()]
    assert meta.parameters["spacing"] == 0.9 and meta.parameters["frame"] == "map"
    assert len(meta.summary["untried_pairs"]) == (2 * 8 - 2)
    lines = "\n".join(result.summary_lines())
    assert "3 actions completed: all recorded" in lines
    assert "pairs never tried: 14: (0,1), (0,2)" in lines


def test_build_tables_infers_without_an_action_topic(tmp_path: Path) -> None:
    # the same moves with 2 s pauses between them, and no orientation in the source
    x = [0.0] * 20 + [0.2, 0.4, 0.6, 0.8, 1.0] + [1.0] * 20 + [0.8, 0.6, 0.4, 0.3] + [0.3] * 20
    poses = write_poses(tmp_path / "poses.parquet", [100 * i for i in range(len(x))], x)
    result = build_tables(poses, None, tmp_path / "out", MapOptions(spacing=0.9))
    assert result.segments.inferred == result.segments.steps == 2
    assert "2 INFERRED from the motion" in "\n".join(result.summary_lines())
    steps = pq.read_table(tmp_path / "out" / "steps.parquet").to_pandas()
    assert set(steps["action_source"]) == {"inferred"}
    assert steps[["state", "action", "next_state"]].to_numpy().tolist() == [[0, 0, 1], [1, 4, 0]]


def test_a_failed_run_writes_nothing(tmp_path: Path) -> None:
    # the robot never leaves its state and no action is recorded: no completed action
    poses = write_poses(tmp_path / "poses.parquet", [0, 100, 200], [0.0, 0.01, 0.02])
    out = tmp_path / "out"
    with pytest.raises(StepsError, match=r"no completed action"):
        build_tables(poses, None, out, MapOptions())
    assert not out.exists() or not any(out.iterdir())
