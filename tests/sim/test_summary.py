"""Summary statistics on a constructed traces frame, checked against hand-computed values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from metanav.sim.curves import curves_from_frame
from metanav.sim.errors import SimError
from metanav.sim.summary import summarize, summary_markdown, write_summary

T_975_2 = 4.302652729911275  # Student's t, 97.5 % quantile, 2 degrees of freedom (tables)

# MC-EC: three runs of ten steps, the change at step 4.
MC_REWARD = [
    [0, 0, 0, 0, 0, 0, 1, 1, 0, 0],  # at change 0, end 2; first rewards: none, 6
    [0, 1, 0, 0, 0, 1, 0, 1, 0, 0],  # at change 1, end 3; first rewards: 1, 5
    [0, 0, 1, 1, 1, 0, 0, 0, 0, 1],  # at change 2, end 4; first rewards: 2, 4
]
# MB share across runs per step: 0, 1/3, 2/3, 1/3 | 0, 0, 1, 1, 0, 0.
MC_WINNER_MB = [
    [0, 1, 1, 0, 0, 0, 1, 1, 0, 0],
    [0, 0, 1, 0, 0, 0, 1, 1, 0, 0],
    [0, 0, 0, 1, 0, 0, 1, 1, 0, 0],
]
MB_REWARD = [  # at change 1, 2, 3; end 3, 4, 5
    [1, 0, 0, 0, 1, 1, 0, 0, 0, 0],
    [1, 1, 0, 0, 1, 1, 0, 0, 0, 0],
    [1, 1, 1, 0, 1, 1, 0, 0, 0, 0],
]


def _frame() -> pd.DataFrame:
    parts = []
    for agent, rewards, winners in (
        ("MB", MB_REWARD, [[1] * 10] * 3),
        ("MC-EC", MC_REWARD, MC_WINNER_MB),
        ("MF", [[0] * 9 + [1]] * 3, [[0] * 10] * 3),
    ):
        for run in range(3):
            mb = np.array(winners[run], dtype=bool)
            parts.append(
                pd.DataFrame(
                    {
                        "run": run,
                        "agent": agent,
                        "seed": 7,
                        "step": np.arange(10),
                        "reward": np.array(rewards[run], dtype=float),
                        "winner": np.where(mb, "MB", "MF"),
                        "p_mb": np.nan,
                        "cost_ns": np.where(mb, 1_000_000, 1_000),
                        "cost_ops": np.where(mb, 5, 1),
                        "mc_ns": 500 if agent == "MC-EC" else pd.NA,
                        # learning timed apart (the DQN's training): MF only, 2 us a step
                        "learn_ns": 2_000 if agent == "MF" else pd.NA,
                    }
                )
            )
    return pd.concat(parts, ignore_index=True).sample(frac=1.0, random_state=0)  # any order


@pytest.fixture(scope="module")
def summary() -> dict:
    # Two changes at step 4 (a move and a table swap, as in the paper's task): one boundary.
    return summarize(curves_from_frame(_frame()), [4, 4], window=1, hold=1)


def test_reward_at_change_and_end(summary: dict) -> None:
    mb = summary["agents"]["MB"]["reward"]
    assert mb["at_change"][0]["mean"] == pytest.approx(2.0)
    end = mb["end"]
    assert (end["mean"], end["sd"], end["n"]) == (pytest.approx(4.0), pytest.approx(1.0), 3)
    half = T_975_2 / np.sqrt(3)
    assert end["ci95"] == pytest.approx([4.0 - half, 4.0 + half])
    mc = summary["agents"]["MC-EC"]["reward"]
    assert mc["at_change"][0]["mean"] == pytest.approx(1.0)
    assert mc["end"]["mean"] == pytest.approx(3.0)
    assert summary["agents"]["MF"]["reward"]["end"]["sd"] == 0.0


def test_costs_and_ratios_to_mb(summary: dict) -> None:
    mb, mc, mf = (summary["agents"][a] for a in ("MB", "MC-EC", "MF"))
    assert mb["cost_s"]["end"]["mean"] == pytest.approx(0.01)  # 10 x 1 ms
    assert mb["cost_ops"]["end"]["mean"] == pytest.approx(50)
    # MC-EC: MB won 4, 3, 3 of the ten steps: (4.006 + 3.007 + 3.007) ms / 3.
    assert mc["cost_s"]["end"]["mean"] == pytest.approx(10.02e-3 / 3)
    assert mc["cost_ops"]["end"]["mean"] == pytest.approx((26 + 22 + 22) / 3)
    assert mc["mc_s"]["end"]["mean"] == pytest.approx(5e-6)
    assert mf["mc_s"]["end"] is None  # no arbitration: no overhead column
    assert mf["learn_s"]["end"]["mean"] == pytest.approx(20e-6)  # 10 x 2 us
    assert mb["learn_s"]["end"] is None  # not measured: no learning column
    assert mc["ratio_to_MB"]["reward"] == pytest.approx(0.75)
    assert mc["ratio_to_MB"]["cost_s"] == pytest.approx(0.334)
    assert mc["ratio_to_MB"]["cost_ops"] == pytest.approx(70 / 150)
    assert mf["ratio_to_MB"]["reward"] == pytest.approx(0.25)
    assert mb["ratio_to_MB"] == {"reward": 1.0, "cost_s": 1.0, "cost_ops": 1.0}
    per = mc["per_inference"]
    assert per == {"MB_s": pytest.approx(1e-3), "MF_s": pytest.approx(1e-6), "MC_s": 5e-7}


def test_rank_test_of_mc_ec_against_mb(summary: dict) -> None:
    test = next(t for t in summary["rank_tests"] if (t["a"], t["b"]) == ("MC-EC", "MB"))
    # U of MC-EC [2, 3, 4] against MB [3, 4, 5]: 0 + 0.5 + 1.5 (ties count a half).
    assert test["U"] == 2.0
    assert test["median_a"] == 3.0 and test["median_b"] == 4.0
    assert test["p"] > 0.3
    assert ("MF", "MB") in {(t["a"], t["b"]) for t in summary["rank_tests"]}


def test_phase_timing(summary: dict) -> None:
    before, after = summary["phases"]["by_agent"]["MC-EC"]
    assert "MB" not in summary["phases"]["by_agent"]  # single experts have no phases
    assert before["first_reward"] == {
        "median": 1.5,
        "mean": 1.5,
        "runs_without": 1,
        "since_start_median": 1.5,
    }
    assert (before["mb_leads"], before["mf_takes_over"]) == (2, 3)
    assert after["first_reward"]["median"] == 5.0 and after["first_reward"]["runs_without"] == 0
    assert (after["mb_leads"], after["mf_takes_over"]) == (6, 8)
    assert after["mb_leads_since_start"] == 2
    # MB share: before the first reward (steps 4) 0; while leading (6, 7) 1; after (8, 9) 0.
    assert after["mb_share"] == {
        "before_first_reward": 0.0,
        "mb_leading": 1.0,
        "after_mf_takes_over": 0.0,
    }


def test_smoothing_stays_inside_a_segment() -> None:
    smoothed = summarize(curves_from_frame(_frame()), [4], window=3, hold=1)
    after = smoothed["phases"]["by_agent"]["MC-EC"][1]
    # Shares 0, 0, 1, 1, 0, 0 averaged over 3: 0, 1/3, 2/3, 2/3, 1/3, 0 (edges repeat).
    assert (after["mb_leads"], after["mf_takes_over"]) == (6, 8)


def test_markdown_quotes_the_papers_inconsistent_figures(summary: dict, tmp_path: Path) -> None:
    text = summary_markdown(summary)
    assert "| MC-EC | 3 |" in text
    assert "| learning (s) |" in text
    assert "1750 s over 6400 actions is 0.273 s per inference, not ~0.01 s" in text
    write_summary(summary, tmp_path)
    assert (tmp_path / "summary.md").read_text() == text
    assert '"ratio_to_MB"' in (tmp_path / "summary.json").read_text()


def test_incomplete_runs_are_refused() -> None:
    frame = _frame()
    frame = frame.drop(frame[(frame["agent"] == "MB") & (frame["run"] == 1)].index[:1])
    with pytest.raises(SimError, match=r"agent 'MB': runs of different lengths"):
        curves_from_frame(frame)


def test_a_phase_must_last_hold_steps() -> None:
    curves = curves_from_frame(_frame())
    before, after = summarize(curves, [4], window=1, hold=2)["phases"]["by_agent"]["MC-EC"]
    # Before the change the MB share is above 0.5 at step 2 only: no MB phase of 2 steps.
    assert before["mb_leads"] is None and before["mf_takes_over"] is None
    # After: above at 6 and 7 (2 steps), then below at 8 and 9 (to the end).
    assert (after["mb_leads"], after["mf_takes_over"]) == (6, 8)
    after = summarize(curves, [4], window=1, hold=3)["phases"]["by_agent"]["MC-EC"][1]
    assert after["mb_leads"] is None
