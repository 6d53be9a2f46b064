"""Figures: the plotted curves are the statistics they claim to be, and every file is written."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from metanav.core.table import TransitionTable
from metanav.sim.curves import AgentCurves
from metanav.sim.figures import (
    draw_figures,
    layout_from_directions,
    plot_cost,
    plot_reward,
    plot_selection,
)
from metanav.sim.summary import summarize


def _curves(agent: str, reward: list[list[float]], mb: list[list[float]]) -> AgentCurves:
    r = np.array(reward, dtype=float)
    w = np.array(mb, dtype=float)
    return AgentCurves(
        agent=agent,
        runs=np.arange(len(r)),
        reward=r,
        winner_mb=w,
        p_mb=np.where(w == 1, 0.9, 0.1) if agent.startswith("MC") else np.full(r.shape, np.nan),
        cost_ns=np.where(w == 1, 2e9, 1e6),
        cost_ops=np.where(w == 1, 10.0, 1.0),
        mc_ns=np.full(r.shape, 1e3) if agent.startswith("MC") else np.full(r.shape, np.nan),
        learn_ns=np.full(r.shape, np.nan),
    )


CURVES = {
    "MB": _curves("MB", [[0, 1, 0, 1], [1, 1, 0, 1]], [[1] * 4] * 2),
    "MC-EC": _curves("MC-EC", [[0, 0, 1, 0], [0, 1, 1, 1]], [[0, 1, 1, 0], [0, 0, 1, 0]]),
}


def test_reward_panel_plots_mean_and_sd_of_cumulative_reward() -> None:
    fig, ax = plt.subplots()
    plot_reward(ax, CURVES, [2])
    mb = ax.lines[0]
    # Cumulative rewards: run 0: 0 1 1 2, run 1: 1 2 2 3 -> mean 0.5 1.5 1.5 2.5.
    assert list(mb.get_xdata()) == [1, 2, 3, 4]
    assert list(mb.get_ydata()) == [0.5, 1.5, 1.5, 2.5]
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    sd = np.std([0, 1], ddof=1)
    assert band.min() == pytest.approx(0.5 - sd)
    assert "n = 2 runs per agent" in ax.get_title()
    assert [line.get_xdata()[0] for line in ax.lines if line.get_linestyle() == "--"] == [2]
    plt.close(fig)


def test_cost_panel_is_in_seconds_with_the_overhead_apart() -> None:
    fig, ax = plt.subplots()
    plot_cost(ax, CURVES, [])
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["MB only", "MC-EC (entropy + cost)", "MC-EC: arbitration overhead"]
    assert ax.lines[0].get_ydata()[-1] == pytest.approx(8.0)  # 4 MB inferences of 2 s
    # MC-EC, run 0: 2 MB + 2 MF steps, run 1: 1 + 3 -> mean (4.002 + 2.003) / 2.
    assert ax.lines[1].get_ydata()[-1] == pytest.approx((4.002 + 2.003) / 2)
    assert ax.lines[2].get_ydata()[-1] == pytest.approx(4e-6)
    assert "s" in ax.get_ylabel()
    plt.close(fig)


def test_selection_panel_uses_the_criterion_probability() -> None:
    fig, ax = plt.subplots()
    plot_selection(ax, CURVES["MC-EC"], [], window=1)
    mb, mf = ax.lines[0], ax.lines[1]
    assert list(mb.get_ydata()) == pytest.approx([0.1, 0.5, 0.9, 0.1])
    assert list(mf.get_ydata()) == pytest.approx([0.9, 0.5, 0.1, 0.9])
    plt.close(fig)


def test_draw_figures_writes_every_png(tmp_path: Path) -> None:
    states = pd.DataFrame({"state": [0, 1, 2], "x": [0.0, 1.0, 2.0], "y": [0.0, 1.0, 0.5]})
    visits = pd.DataFrame({"step": [0, 1, 2, 3], "state": [0, 1, 1, 2], "mb": [0, 1, 1, 0.0]})
    summary = summarize(CURVES, [2], window=1)
    written = draw_figures(
        CURVES,
        tmp_path,
        changes=[2],
        summary=summary,
        states=states,
        visits=visits,
        marks={0: "start"},
        title="test",
    )
    names = sorted(p.name for p in written)
    assert names == sorted(
        [
            "figure3.png",
            "reward.png",
            "cost.png",
            "cost_backups.png",
            "selection.png",
            "single_runs.png",
            "map.png",
        ]
    )
    image = mpimg.imread(tmp_path / "figure3.png")
    assert image.shape[0] > 500 and image.shape[1] > 800
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_cost_panel_in_backups() -> None:
    fig, ax = plt.subplots()
    plot_cost(ax, CURVES, [], unit="backups")
    assert ax.lines[0].get_ydata()[-1] == pytest.approx(40.0)  # 4 MB inferences of 10 backups
    assert ax.lines[1].get_ydata()[-1] == pytest.approx((22 + 13) / 2)
    assert len(ax.lines) == 2  # no overhead line: the arbitration is not counted in backups
    assert "backups" in ax.get_ylabel()
    plt.close(fig)


def test_layout_from_directions_recovers_a_grid() -> None:
    # A 3 x 3 grid, state = 3 * row + column; action 0 = +x, 2 = +y, 4 = -x, 6 = -y.
    counts = np.zeros((9, 8, 9), dtype=np.int64)
    for state in range(9):
        row, col = divmod(state, 3)
        for action, (dx, dy) in {0: (1, 0), 2: (0, 1), 4: (-1, 0), 6: (0, -1)}.items():
            c, r = col + dx, row + dy
            target = 3 * r + c if 0 <= c < 3 and 0 <= r < 3 else state  # a wall: no move
            counts[state, action, target] = 2
    layout = layout_from_directions(TransitionTable(counts))
    assert layout["x"].to_numpy() == pytest.approx([0, 1, 2] * 3, abs=1e-9)
    assert layout["y"].to_numpy() == pytest.approx([0, 0, 0, 1, 1, 1, 2, 2, 2], abs=1e-9)
