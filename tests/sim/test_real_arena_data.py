"""The paper's arena shipped in data/real-arena: what `metanav world import` makes of the public
implementation's world files, and a task that runs on it with nothing beside the clone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metanav.core.provenance import InputFile, read_provenance
from metanav.core.schemas import TRANSITIONS
from metanav.core.table import TransitionTable
from metanav.sim.task import load_task
from metanav.sim.worldfile import import_world

REPO = Path(__file__).resolve().parents[2]
ARENA = REPO / "data" / "real-arena"
SOURCES = {
    "realistic": ("realisticNavWorld.json", 5357, 18),
    "newgoal": ("realisticNavWorld_newGoal.json", 5365, 34),
}


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_tables_carry_their_source_and_counts(name: str) -> None:
    source, transitions, reset_row = SOURCES[name]
    path = ARENA / name / "transitions.parquet"
    table = TransitionTable.read(path)
    assert table.counts.shape == (38, 8, 38)
    assert int(table.counts.sum()) == transitions
    provenance = read_provenance(path, TRANSITIONS.name, TRANSITIONS.version)
    (made_from,) = provenance.inputs
    assert Path(made_from.path).name == source
    assert len(made_from.sha256) == 64
    assert provenance.summary["reset_rows"] == [reset_row]


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_tables_are_the_import_of_the_world_files(name: str, shared_data: Path) -> None:
    source = shared_data / SOURCES[name][0]
    shipped = TransitionTable.read(ARENA / name / "transitions.parquet")
    provenance = read_provenance(ARENA / name / "transitions.parquet", TRANSITIONS.name, 1)
    assert InputFile.of(source).sha256 == provenance.inputs[0].sha256
    np.testing.assert_array_equal(import_world(source).counts, shipped.counts)


def test_the_paper_task_needs_nothing_beside_the_clone() -> None:
    task = load_task(REPO / "data" / "tasks" / "paper_real_arena.toml")
    (swap,) = [c for c in task.changes if c.table is not None]
    assert Path(swap.table).resolve() == (ARENA / "newgoal").resolve()
    assert REPO in Path(swap.table).resolve().parents
