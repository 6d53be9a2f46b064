"""JSON world files: import, export, round trips, reset rows, bad files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.core.table import TransitionTable
from metanav.sim.errors import WorldFileError
from metanav.sim.worldfile import detect_reset_rows, export_world, import_world

# A small world of the public format: state 2 is the goal, its row the reset to 0 and 1.
SMALL: dict[str, Any] = {
    "timecount": 12,
    "actioncount": 7,
    "note": "hand-made",
    "transitionActions": [
        {
            "state": 1,
            "transitions": [
                {"action": 0, "state": 2, "prob": 3},
                {"action": 0, "state": 1, "prob": 1},
                {"action": 5, "state": 0, "prob": 2},
            ],
        },
        {
            "state": 2,
            "transitions": [{"action": a, "state": s, "prob": 1} for s in (0, 1) for a in range(8)],
        },
        {
            "state": 0,
            "transitions": [
                {"action": 0, "state": 1, "prob": 4},
                {"action": 0, "state": 1, "prob": 2},  # listed twice: adds up
                {"action": 7, "state": 0, "prob": 1},
            ],
        },
    ],
}


def _triples(raw: dict[str, Any]) -> dict[tuple[int, int, int], int]:
    out: dict[tuple[int, int, int], int] = {}
    for entry in raw["transitionActions"]:
        for t in entry["transitions"]:
            key = (entry["state"], t["action"], t["state"])
            out[key] = out.get(key, 0) + t["prob"]
    return out


@pytest.fixture
def small(tmp_path: Path) -> Path:
    path = tmp_path / "small.json"
    path.write_text(json.dumps(SMALL))
    return path


def test_small_world_counts(small: Path) -> None:
    table = import_world(small)
    assert table.counts.shape == (3, 8, 3)
    assert table.counts[1, 0, 2] == 3
    assert table.counts[1, 0, 1] == 1
    assert table.counts[0, 0, 1] == 6
    assert table.counts.sum() == 3 + 1 + 2 + 16 + 6 + 1
    assert table.reset_rows == (2,)
    fields = [["timecount", 12], ["actioncount", 7], ["note", "hand-made"]]
    assert table.extra["world_fields"] == fields
    assert table.extra["world_duplicates_merged"] == [[0, 0, 1]]
    np.testing.assert_allclose(table.probabilities()[1, 0], [0, 0.25, 0.75])
    assert (1, 1) in table.untried_pairs()


def test_small_world_round_trip_through_parquet(small: Path, tmp_path: Path) -> None:
    assert main(["world", "import", str(small), "-o", str(tmp_path / "t")]) == 0
    assert main(["world", "export", str(tmp_path / "t"), "-o", str(tmp_path / "w.json")]) == 0
    back = json.loads((tmp_path / "w.json").read_text())
    assert _triples(back) == _triples(SMALL)
    assert [e["state"] for e in back["transitionActions"]] == [1, 2, 0]  # the file's own order
    assert list(back) == ["timecount", "actioncount", "note", "transitionActions"]
    assert back["timecount"] == 12 and back["actioncount"] == 7 and back["note"] == "hand-made"
    again = import_world(tmp_path / "w.json")
    np.testing.assert_array_equal(again.counts, import_world(small).counts)
    assert again.reset_rows == (2,)


def test_reset_rows_named_or_off(small: Path) -> None:
    assert import_world(small, reset_rows=[1]).reset_rows == (1,)
    assert import_world(small, detect_resets=False).reset_rows == ()
    with pytest.raises(WorldFileError, match=r"reset row 9 is not a state"):
        import_world(small, reset_rows=[9])


def test_detect_reset_rows_rules() -> None:
    counts = np.zeros((4, 8, 4), dtype=np.int64)
    counts[0, :, 1] = 1
    counts[0, :, 2] = 1  # a reset to {1, 2}
    counts[1, :, 3] = 1
    counts[1, 0, 3] = 2  # a count of 2: dynamics, not a reset
    counts[2, :, 2] = 1  # every action stays: not a reset (the state itself)
    counts[3, :7, 0] = 1  # action 7 untried: not a reset
    assert detect_reset_rows(counts) == (0,)


def test_export_of_a_plain_table_is_numeric_and_fieldless(tmp_path: Path) -> None:
    counts = np.zeros((2, 8, 2), dtype=np.int64)
    counts[1, 3, 0] = 5
    path = export_world(TransitionTable(counts), tmp_path / "plain.json")
    raw = json.loads(path.read_text())
    assert set(raw) == {"transitionActions"}
    assert raw["transitionActions"] == [
        {"state": 0, "transitions": []},
        {"state": 1, "transitions": [{"action": 3, "state": 0, "prob": 5}]},
    ]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", r"bad\.json' is not valid JSON \(line 1"),
        ("[]", r"must hold a JSON object"),
        ('{"states": []}', r"has no key 'transitionActions'"),
        (
            '{"transitionActions": [{"transitions": []}]}',
            r"transitionActions\[0\] has no key 'state'",
        ),
        (
            '{"transitionActions": [{"state": 0, "transitions": [{"action": 0, "state": 1}]}]}',
            r"transitionActions\[0\]\.transitions\[0\] has no key 'prob'",
        ),
        (
            '{"transitionActions": [{"state": 0, "transitions": '
            '[{"action": 0, "state": 1, "prob": 0.5}]}]}',
            r"\.prob is 0\.5; it must be a count",
        ),
        (
            '{"transitionActions": [{"state": 0, "transitions": '
            '[{"action": 9, "state": 1, "prob": 1}]}]}',
            r"\.action is 9; actions lie in 0\.\.7",
        ),
        ('{"transitionActions": []}', r"has no transitions"),
    ],
)
def test_bad_world_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(WorldFileError, match=message):
        import_world(path)


def test_bad_world_file_cli_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.json"
    path.write_text("{}")
    assert main(["world", "import", str(path), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "bad.json" in err
    assert not (tmp_path / "out" / "transitions.parquet").exists()


@pytest.mark.shared
@pytest.mark.parametrize(
    ("name", "reset", "total"),
    [("realisticNavWorld.json", 18, 5357), ("realisticNavWorld_newGoal.json", 34, 5365)],
)
def test_paper_arena_round_trips_exactly(
    shared_data: Path, tmp_path: Path, name: str, reset: int, total: int
) -> None:
    source = shared_data / name
    original = json.loads(source.read_text())
    assert main(["world", "import", str(source), "-o", str(tmp_path / "t")]) == 0
    table = TransitionTable.read(tmp_path / "t")
    assert (table.n_states, table.n_actions) == (38, 8)
    assert int(table.counts.sum()) == total
    assert table.reset_rows == (reset,)
    assert table.untried_pairs() == []
    # plain Parquet: pyarrow alone reads it, probabilities of each (s, a) sum to 1
    frame = pq.read_table(tmp_path / "t" / "transitions.parquet").to_pandas()
    assert frame["count"].sum() == total
    np.testing.assert_allclose(frame.groupby(["state", "action"])["probability"].sum(), 1.0)
    out = tmp_path / "back.json"
    assert main(["world", "export", str(tmp_path / "t"), "-o", str(out)]) == 0
    back = json.loads(out.read_text())
    assert _triples(back) == _triples(original)
    assert (back["timecount"], back["actioncount"]) == (607659, 895)
    assert [e["state"] for e in back["transitionActions"]] == [
        e["state"] for e in original["transitionActions"]
    ]


def _one_state_world(state: int, count: int = 1) -> dict[str, Any]:
    return {"transitionActions": [
        {"state": state, "transitions": [{"action": 0, "state": state, "prob": count}]}
    ]}  # fmt: skip


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (json.dumps(_one_state_world(10**30)), r"state is an integer of 31 digits; it must be an "
                                               r"integer from 0 to 2\*\*62"),
        (json.dumps(_one_state_world(0, -4)), r"prob is -4; it must be a count from 0 to 2\*\*62"),
        ("[" * 100_000 + "]" * 100_000, r"nests its JSON too deep to be a world file"),
        # ids to 60000: a dense table of 60001 x 8 x 60001 counts, 214.6 GiB
        (json.dumps(_one_state_world(60_000)), r"60001 states x 8 actions make a dense table of "
                                               r"214\.6 GiB"),
    ],
)  # fmt: skip
def test_sizes_and_depths_a_world_file_cannot_have_are_named(
    tmp_path: Path, text: str, says: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import metanav.core.table

    monkeypatch.setattr(metanav.core.table, "machine_memory", lambda: 24 * 2**30)
    path = tmp_path / "w.json"
    path.write_text(text)
    with pytest.raises(WorldFileError, match=says):
        import_world(path)
