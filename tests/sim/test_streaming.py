"""Bounded memory whatever the number of runs (issue 13): local workers hand their runs over as
files, and the summary reads an agent's runs a chunk at a time, with the same figures as when it
holds them all."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from metanav.core.provenance import Provenance
from metanav.core.traces import read_traces, read_traces_table, write_traces
from metanav.sim.curves import curve_chunks, load_curves
from metanav.sim.replicate import replicate
from metanav.sim.summary import summarize, summary_from_traces

replicate_module = importlib.import_module("metanav.sim.replicate")
summary_module = importlib.import_module("metanav.sim.summary")

RUNS = 7
AGENTS = ("MF", "MB", "MC-EC", "MC-Rnd")


@pytest.fixture(scope="module")
def arena(small_arena: Callable[[int], tuple[Path, Path]]) -> tuple[Path, Path]:
    table, task = small_arena(23)
    task.write_text(task.read_text() + "[[change]]\nat = 120\nmove_reward = 2\n")
    return table, task


@pytest.fixture(scope="module")
def replicated(arena: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """7 runs of four agents under cost "wall" (costs measured: the sums the chunks add up)."""
    out = tmp_path_factory.mktemp("replicated")
    table, task = arena
    replicate(
        table, task, out, agents=",".join(AGENTS), runs=RUNS, seed=4, cost="wall", workers=1,
        progress=False,
    )  # fmt: skip
    return out


def test_local_workers_hand_over_files_that_are_gone_after(
    arena: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    taken: list[Any] = []
    original = replicate_module._take_up

    def spy(payload: Any, run: int, root: int) -> pa.Table:
        taken.append(payload)
        if isinstance(payload, replicate_module._RunFile):
            assert Path(payload.path).is_file()  # there until its rows are written
        return original(payload, run, root)

    monkeypatch.setattr(replicate_module, "_take_up", spy)
    table, task = arena
    for workers, out in ((2, tmp_path / "two"), (1, tmp_path / "one")):
        replicate(
            table, task, out, agents="MF,MB", runs=3, steps=150, seed=9, cost="ops",
            workers=workers, progress=False, planner="compiled",  # short: it would run here
        )  # fmt: skip
    files, here = taken[:6], taken[6:]  # the two-worker run's, the one-worker run's
    assert [type(p).__name__ for p in files] == ["_RunFile"] * 6
    assert [type(p).__name__ for p in here] == ["dict"] * 6  # workers=1 converts in place
    assert all(p.rows == 150 for p in files)
    assert not any(Path(p.path).exists() for p in files)
    assert not Path(files[0].path).parent.exists()  # the scratch folder went too
    assert sorted(p.name for p in tmp_path.joinpath("two").iterdir()) == ["traces.parquet"]
    two, one = (read_traces(tmp_path / n / "traces.parquet") for n in ("two", "one"))
    pd.testing.assert_frame_equal(two, one)
    assert list(two["run"].iloc[::150]) == [0, 1, 2, 0, 1, 2]  # MF's runs, MB's runs, in order


def test_chunks_are_the_runs_in_order(replicated: Path) -> None:
    traces = replicated / "traces.parquet"
    chunks = curve_chunks(traces, "MC-EC", runs_per_chunk=3)
    assert chunks is not None
    assert (chunks.n_runs, chunks.n_steps) == (RUNS, 300)
    parts = list(chunks)
    assert [list(c.runs) for c in parts] == [[0, 1, 2], [3, 4, 5], [6]]
    whole = load_curves(traces, ["MC-EC"])["MC-EC"]
    np.testing.assert_array_equal(np.vstack([c.reward for c in parts]), whole.reward)
    np.testing.assert_array_equal(np.vstack([c.cost_ns for c in parts]), whole.cost_ns)


def test_a_single_traces_file_is_not_chunked(replicated: Path, tmp_path: Path) -> None:
    table = read_traces_table(replicated / "traces.parquet", agents=["MB"])
    single = write_traces(table, tmp_path / "trials.parquet", Provenance("traces", 1))
    assert curve_chunks(single, "MB") is None


@pytest.mark.parametrize("runs_per_chunk", [1, 3, 10])
def test_the_summary_in_chunks_is_the_summary_of_all_runs(
    replicated: Path, runs_per_chunk: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    traces = replicated / "traces.parquet"
    whole = summarize(load_curves(traces), [120], window=20, hold=10)
    monkeypatch.setattr(summary_module, "RUNS_PER_CHUNK", runs_per_chunk)
    out = tmp_path / "out"
    out.mkdir()
    (out / "traces.parquet").symlink_to(traces)
    chunked = summary_from_traces(out, window=20, hold=10)
    assert chunked["agents"]["MC-EC"]["runs"] == RUNS
    assert chunked["agents"]["MB"]["per_inference"]["MB_s"] > 0  # measured, summed over chunks
    assert chunked["phases"]["by_agent"]["MC-EC"][1]["start"] == 120
    for key in ("steps", "changes", "agents", "rank_tests", "phases"):
        assert chunked[key] == whole[key], key


def test_winner_mb_from_strings_and_from_a_dictionary() -> None:
    from metanav.sim.curves import winner_mb

    names = pa.array(["MB", "MF", None, "MB", "DQN"])
    expected = [1.0, 0.0, np.nan, 1.0, 0.0]
    for column in (names, names.dictionary_encode(), pa.chunked_array([names[:2], names[2:]])):
        flat, others = winner_mb(column)
        np.testing.assert_array_equal(flat, expected)
        assert others == ["DQN", "MF"]
    # a dictionary entry no step uses is not an expert that won
    unused = pa.DictionaryArray.from_arrays(pa.array([0, 0]), pa.array(["MB", "MF"]))
    assert winner_mb(unused)[1] == []
