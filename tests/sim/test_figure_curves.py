"""The figures from chunks of runs: the same plotted data as from all runs at once, and no
library warning on a run too short to have been rewarded."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from metanav.sim.curves import AgentCurves, load_curves
from metanav.sim.figure_curves import FigureCurves, StateVisits, figure_curves
from metanav.sim.replicate import replicate

figures_module = importlib.import_module("metanav.sim.figures")


def _synthetic(runs: int = 7, steps: int = 30) -> AgentCurves:
    rng = np.random.default_rng(11)
    winner = (rng.random((runs, steps)) < 0.4).astype(float)
    winner[rng.random((runs, steps)) < 0.1] = np.nan  # steps without a winner
    cost_ns = np.where(winner == 1, 3e6, 2e3) + rng.integers(0, 999, (runs, steps))
    cost_ns[:, :3] = np.nan  # not measured
    return AgentCurves(
        agent="MC-EC",
        runs=np.arange(10, 10 + runs),
        reward=(rng.random((runs, steps)) < 0.2).astype(float),
        winner_mb=winner,
        p_mb=np.where(np.isnan(winner), np.nan, rng.random((runs, steps))),
        cost_ns=cost_ns,
        cost_ops=np.where(winner == 1, 40.0, 1.0),
        mc_ns=rng.integers(100, 900, (runs, steps)).astype(float),
        learn_ns=np.full((runs, steps), np.nan),
    )


def _chunks(c: AgentCurves, size: int) -> list[AgentCurves]:
    def part(a: Any, lo: int) -> Any:
        return a[lo : lo + size]

    columns = ("runs", "reward", "winner_mb", "p_mb", "cost_ns", "cost_ops", "mc_ns", "learn_ns")
    return [
        AgentCurves(c.agent, *(part(getattr(c, name), lo) for name in columns))
        for lo in range(0, c.n_runs, size)
    ]


@pytest.mark.parametrize("size", [1, 3, 7])
def test_streamed_figure_curves_are_the_whole_array_statistics(size: int) -> None:
    whole = _synthetic()
    f = figure_curves(_chunks(whole, size))
    assert (f.agent, f.n_runs, f.n_steps) == ("MC-EC", 7, 30)
    cumulative = np.cumsum(np.nan_to_num(whole.reward), axis=1)
    np.testing.assert_array_equal(f.reward.mean(), cumulative.mean(axis=0))
    np.testing.assert_allclose(f.reward.sd(1), cumulative.std(axis=0, ddof=1), rtol=1e-12)
    cost = np.cumsum(np.nan_to_num(whole.cost_ns / 1e9), axis=1).mean(axis=0)
    np.testing.assert_array_equal(f.cost_s.mean(), cost)
    overhead = np.cumsum(np.nan_to_num(whole.mc_ns / 1e9), axis=1).mean(axis=0)
    np.testing.assert_array_equal(f.mc_s.mean(), overhead)
    backups = np.cumsum(whole.cost_ops, axis=1).mean(axis=0)
    np.testing.assert_array_equal(f.cost_ops.mean(), backups)
    share, what = f.selection()
    np.testing.assert_array_equal(share, np.nan_to_num(whole.p_mb, nan=0.5).mean(axis=0))
    assert what == "criterion's probability"
    assert (f.cost_measured, f.mc_measured, f.p_mb_recorded) == (True, True, True)
    assert list(f.first_runs.runs) == [10, 11]
    np.testing.assert_array_equal(f.first_runs.reward, whole.reward[:2])
    np.testing.assert_array_equal(f.first_runs_selection(), np.nan_to_num(whole.p_mb[:2], nan=0.5))


def test_without_the_criterion_probability_the_selection_is_the_winner() -> None:
    c = _synthetic()
    c = AgentCurves(**{**c.__dict__, "p_mb": np.full(c.reward.shape, np.nan)})
    f = FigureCurves.of(c)
    share, what = f.selection()
    assert what == "share of steps won"
    np.testing.assert_array_equal(share, np.nan_to_num(c.winner_mb, nan=0.5).mean(axis=0))
    assert not f.p_mb_recorded


def test_state_visits_are_the_frame_grouped_by_segment_and_state() -> None:
    rng = np.random.default_rng(5)
    frame = pd.DataFrame(
        {
            "step": np.tile(np.arange(40), 3),
            "state": rng.integers(0, 6, 120),
            "mb": (rng.random(120) < 0.5).astype(float),
        }
    )
    visits = StateVisits([0, 25, 40], 6)
    for lo in range(0, 120, 50):  # three chunks of rows
        part = frame.iloc[lo : lo + 50]
        visits.add(part["step"].to_numpy(), part["state"].to_numpy(), part["mb"].to_numpy())
    ids = np.array([5, 0, 3, 7])  # any order; state 7 is not in the traces
    for k, (lo, hi) in enumerate([(0, 25), (25, 40)]):
        part = frame[(frame["step"] >= lo) & (frame["step"] < hi)]
        grouped = part.groupby("state")["mb"].agg(["mean", "size"]).reindex(ids)
        decisions, share = visits.share(k, ids)
        np.testing.assert_array_equal(decisions, grouped["size"].fillna(0).to_numpy())
        np.testing.assert_array_equal(share, grouped["mean"].to_numpy())
    assert visits.decisions.sum() == 120


def _plotted(fig: Figure) -> dict[str, np.ndarray]:
    """What each figure handed matplotlib: every line's and every collection's data."""
    data: dict[str, np.ndarray] = {}
    for i, ax in enumerate(fig.axes):
        for j, line in enumerate(ax.lines):
            data[f"{i}/line{j}/{line.get_label()}"] = np.asarray(line.get_xydata())
        for j, coll in enumerate(ax.collections):
            for k, path in enumerate(coll.get_paths()):
                data[f"{i}/coll{j}/{k}"] = np.asarray(path.vertices)
            data[f"{i}/coll{j}/offsets"] = np.asarray(coll.get_offsets())
            if coll.get_array() is not None:
                data[f"{i}/coll{j}/array"] = np.asarray(coll.get_array())
    return data


def _draw(monkeypatch: pytest.MonkeyPatch, draw: Callable[[], object]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    original = figures_module._save

    def spy(fig: Figure, path: Path) -> Path:
        seen[Path(path).name] = _plotted(fig)
        return original(fig, path)  # type: ignore[no-any-return]

    with monkeypatch.context() as patch:
        patch.setattr(figures_module, "_save", spy)
        draw()
    return seen


@pytest.fixture(scope="module")
def replicated(
    small_arena: Callable[[int], tuple[Path, Path]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    table, task = small_arena(29)
    task.write_text(task.read_text() + "[[change]]\nat = 150\nmove_reward = 2\n")
    out = tmp_path_factory.mktemp("replicated")
    replicate(
        table, task, out, agents="MB,MC-EC", runs=5, seed=2, cost="ops", workers=1,
        progress=False,
    )  # fmt: skip
    return out


def test_figures_in_chunks_plot_what_all_runs_at_once_do(
    replicated: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(figures_module, "RUNS_PER_CHUNK", 2)
    chunked = _draw(monkeypatch, lambda: figures_module.figures_from_traces(replicated, window=9))
    assert sorted(chunked) == sorted(
        ["figure3.png", "reward.png", "cost.png", "selection.png", "single_runs.png", "map.png"]
    )
    # the former way: every run of every agent in memory, the map's decisions as a frame
    curves = load_curves(replicated / "traces.parquet")
    frame = pd.read_parquet(replicated / "traces.parquet", filters=[("agent", "==", "MC-EC")])
    visits = pd.DataFrame(
        {"step": frame["step"], "state": frame["state"], "mb": (frame["winner"] == "MB") * 1.0}
    )
    states = pd.DataFrame({"state": np.arange(6), "x": np.arange(6.0), "y": np.zeros(6)})
    whole = _draw(
        monkeypatch,
        lambda: figures_module.draw_figures(
            curves, tmp_path, changes=[150], states=states, visits=visits, window=9
        ),
    )
    for name in ("reward.png", "cost.png", "selection.png", "single_runs.png"):
        assert chunked[name].keys() == whole[name].keys(), name
        for key, value in whole[name].items():
            np.testing.assert_allclose(chunked[name][key], value, rtol=1e-12, err_msg=key)
    # the map's colours and sizes (its positions differ: inferred there, given here)
    assert len(chunked["map.png"]) == len(whole["map.png"])
    arrays = sorted(k for k in whole["map.png"] if k.endswith("/array"))
    assert arrays
    for key in arrays:
        np.testing.assert_array_equal(chunked["map.png"][key], whole["map.png"][key])


def test_every_figure_fits_its_canvas(replicated: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # saved without a tight bounding box: the constrained layout must keep every artist inside
    outside: dict[str, tuple[float, ...]] = {}
    original = figures_module._save

    def spy(fig: Figure, path: Path) -> Path:
        written: Path = original(fig, path)
        box = fig.get_tightbbox()  # inches, after the draw that laid the figure out
        width, height = fig.get_size_inches()
        if box.x0 < 0 or box.y0 < 0 or box.x1 > width or box.y1 > height:
            outside[Path(path).name] = tuple(box.bounds)
        return written

    monkeypatch.setattr(figures_module, "_save", spy)
    written = figures_module.figures_from_traces(replicated, window=9)
    assert len(written) == 6
    assert outside == {}


def test_a_run_without_reward_draws_without_a_library_warning(
    small_arena: Callable[[int], tuple[Path, Path]], tmp_path: Path
) -> None:
    table, task = small_arena(31)
    # a reward of 0: never rewarded, as a short run on the real arena is
    task.write_text("steps = 10\ninitial_states = [0]\n[reward]\nstate = 5\nvalue = 0.0\n")
    replicate(
        table, task, tmp_path, agents="MC-EC", runs=1, seed=0, cost="ops", workers=1,
        progress=False,
    )  # fmt: skip
    curves = load_curves(tmp_path / "traces.parquet")
    assert not curves["MC-EC"].reward.any()  # never rewarded: the case that collapsed the layout
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        written = figures_module.figures_from_traces(tmp_path, window=5)
    assert [str(w.message) for w in caught] == []
    assert "figure3.png" in [p.name for p in written]


def test_a_single_run_has_its_x_axis_on_the_panel_drawn() -> None:
    one = _synthetic(runs=1)
    fig, axes = plt.subplots(2, 1, sharex=True)
    axes[0].tick_params(labelbottom=False)  # as panel D sits in figure 3
    figures_module.plot_single_runs(list(axes), one, [], window=3)
    assert not axes[1].axison
    assert axes[0].get_xlabel() == "action"
    assert axes[0].xaxis.get_tick_params()["labelbottom"]
    plt.close(fig)
    plt.close("all")
