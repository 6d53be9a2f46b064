"""The DQN's counted ops are multiply-accumulates, not backups, and an agent that does not
arbitrate has no MC overhead (the outside try found the DQN's summary saying both)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from metanav.cli import main
from metanav.sim.curves import curves_from_frame
from metanav.sim.summary import arbitrates, ops_unit, summarize, summary_markdown


def _frame() -> pd.DataFrame:
    parts = []
    for agent, winner, ops in (("MB", "MB", 5), ("MC-EC", "MF", 1), ("DQN", "DQN", 6384)):
        for run in range(2):
            parts.append(
                pd.DataFrame(
                    {
                        "run": run,
                        "agent": agent,
                        "seed": 7,
                        "step": np.arange(4),
                        "reward": [0.0, 1.0, 0.0, float(run)],
                        "winner": winner,
                        "p_mb": np.nan,
                        "cost_ns": 1_000,
                        "cost_ops": ops,
                        # the Python loop, which runs the DQN, times its pass-through MC too
                        "mc_ns": 500 if agent != "MB" else pd.NA,
                        "learn_ns": pd.NA,
                    }
                )
            )
    return pd.concat(parts, ignore_index=True)


def test_units_and_overheads_in_the_summary() -> None:
    summary = summarize(curves_from_frame(_frame()), [], window=1, hold=1)
    mb, mc, dqn = (summary["agents"][a] for a in ("MB", "MC-EC", "DQN"))
    assert (mb["ops_unit"], mc["ops_unit"], dqn["ops_unit"]) == (
        "backups",
        "backups",
        "multiply-accumulates",
    )
    assert (mb["arbitrates"], mc["arbitrates"], dqn["arbitrates"]) == (False, True, False)
    assert dqn["cost_ops"]["end"]["mean"] == 4 * 6384  # the counts themselves are unchanged
    assert dqn["ratio_to_MB"]["cost_ops"] == pytest.approx(6384 / 5)
    assert mc["mc_s"]["end"]["mean"] == pytest.approx(4 * 500e-9)
    assert mc["per_inference"]["MC_s"] == pytest.approx(500e-9)
    assert dqn["mc_s"]["end"] is None  # measured, but no arbitration: no overhead
    assert dqn["per_inference"]["MC_s"] is None
    text = summary_markdown(summary)
    assert "| counted ops | MC overhead (s) |" in text
    assert "| ops / MB |" in text and "backups / MB" not in text
    assert "for DQN, multiply-accumulates of the forward pass" in text
    (dqn_row,) = [line for line in text.splitlines() if line.startswith("| DQN |")]
    assert dqn_row.split(" | ")[6] == "–"  # the MC overhead column
    assert "; DQN: MB –, DQN 1.00e-06." in text  # no MC in its mean inference costs
    assert arbitrates("MC-Rnd") and not arbitrates("DQN-Adam")
    assert ops_unit("DQN-Adam") == "multiply-accumulates"


def test_replicate_prints_the_dqns_ops_as_multiply_accumulates(
    small_arena: Callable[[int], tuple[Path, Path]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    pytest.importorskip("torch")
    table, task = small_arena(0)
    out = tmp_path / "rep"
    code = main(["replicate", str(table), "--task", str(task), "-o", str(out), "--agents",
                 "MB,DQN", "--runs", "1", "--steps", "60", "--cost", "ops", "--workers", "1",
                 "--window", "5", "--hold", "2", "--no-figures"])  # fmt: skip
    assert code == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().err.splitlines()[1:3]}
    assert "   backups/MB 1.000" in lines["MB"]
    assert "   MACs/MB's backups " in lines["DQN"] and "backups/MB" not in lines["DQN"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["agents"]["DQN"]["mc_s"]["end"] is None
    assert summary["agents"]["DQN"]["ops_unit"] == "multiply-accumulates"
