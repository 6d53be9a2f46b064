"""The core's readers and writers of the map and the events, and the (runs, steps) grid of
traces: round trips on hand-made files, and each refusal's message."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from metanav.core.atomic import write_parquet_atomic
from metanav.core.errors import EventsError, StatesError
from metanav.core.events import events_stream, read_events
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import EVENTS, STATES
from metanav.core.states import read_states, write_states
from metanav.sim.curves import RunGrid


def test_states_round_trip_in_state_order(tmp_path: Path) -> None:
    centres = np.array([[0.5, 1.0], [2.0, 1.5], [3.5, 0.25]])
    provenance = Provenance("anything", 9, summary={"frame": "map"})
    path = write_states(tmp_path / "states.parquet", centres, np.array([4, 0, 7]), provenance)
    assert (provenance.schema, provenance.schema_version) == (STATES.name, STATES.version)
    back = read_states(tmp_path)  # the folder: its states.parquet
    np.testing.assert_array_equal(back.centres, centres)
    np.testing.assert_array_equal(back.samples, [4, 0, 7])
    assert back.path == path and back.n_states == 3 and back.provenance.summary["frame"] == "map"
    # rows in another order are read back by state
    shuffled = pa.table(
        {"state": [2, 0, 1], "x": [3.5, 0.5, 2.0], "y": [0.25, 1.0, 1.5], "samples": [7, 4, 0]},
        schema=STATES.arrow,
    )
    write_parquet_atomic(shuffled, tmp_path / "shuffled.parquet", Provenance(STATES.name, 1))
    np.testing.assert_array_equal(read_states(tmp_path / "shuffled.parquet").centres, centres)


def _states_file(path: Path, columns: dict[str, list[float]]) -> Path:
    write_parquet_atomic(pa.table(columns), path, Provenance(STATES.name, STATES.version))
    return path


def test_read_states_refusals(tmp_path: Path) -> None:
    with pytest.raises(StatesError, match=r"no map at '.*none\.parquet'; give the states\.parq"):
        read_states(tmp_path / "none.parquet")
    bare = _states_file(tmp_path / "bare.parquet", {"state": [0], "x": [0.0], "y": [0.0]})
    with pytest.raises(StatesError, match=r"lacks the states columns samples; give the states"):
        read_states(bare)
    twice = _states_file(
        tmp_path / "twice.parquet",
        {"state": [0, 2, 2], "x": [0.0] * 3, "y": [0.0] * 3, "samples": [1] * 3},
    )
    with pytest.raises(StatesError, match=r"must number its states 0\.\.2, once each"):
        read_states(twice)


def test_events_stream_then_read_events(tmp_path: Path) -> None:
    path = tmp_path / "events.parquet"
    provenance = Provenance("unset", 0)
    rows = pa.table(
        {
            "t": [5, 9],
            "kind": ["action", "bump"],
            "value": [3.0, 1.0],
            "bag": ["a.bag"] * 2,
            "topic": ["/decision/action", "/bumper"],
        }
    )
    with events_stream(path, provenance) as stream:
        stream.write(rows)
    assert read_provenance(path, EVENTS.name, EVENTS.version).schema == "events"
    events = read_events(path)
    assert events.t.tolist() == [5, 9] and events.kind.tolist() == ["action", "bump"]
    assert events.select("action", "a.bag")[1].tolist() == [3.0]


def test_read_events_names_the_missing_columns(tmp_path: Path) -> None:
    path = tmp_path / "events.parquet"
    write_parquet_atomic(pa.table({"t": [1], "value": [0.0]}), path, Provenance(EVENTS.name, 1))
    with pytest.raises(EventsError, match=r"lacks the events columns kind, bag; re-run ingest"):
        read_events(path)


def test_run_grid_places_rows_by_run_and_step() -> None:
    grid = RunGrid.of(np.array([7, 3, 7, 3]), np.array([1, 0, 0, 2]), 3)
    np.testing.assert_array_equal(grid.runs, [3, 7])
    arranged = grid.arrange(np.array([10.0, 20.0, 30.0, 40.0]))
    np.testing.assert_array_equal(arranged, [[20.0, np.nan, 40.0], [30.0, 10.0, np.nan]])
