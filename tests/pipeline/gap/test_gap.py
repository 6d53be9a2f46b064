"""The reality-gap report on constructed trials, replications and tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from metanav.cli import main
from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance, describe_inputs
from metanav.core.schemas import TRACES
from metanav.core.table import TransitionTable
from metanav.pipeline.errors import GapError
from metanav.pipeline.gap.compare import GapOptions, compute_gap, load_inputs
from metanav.pipeline.gap.stats import DynamicsOptions
from metanav.sim.curves import load_curves
from metanav.sim.summary import summarize, summary_markdown

N_STATES, N_ACTIONS, GOAL = 5, 2, 4
# A corridor 0-1-2-3-4: action 0 moves right (mostly), action 1 left (mostly).
PROBS = np.zeros((N_STATES, N_ACTIONS, N_STATES))
for s in range(N_STATES):
    PROBS[s, 0, min(s + 1, N_STATES - 1)] += 0.8
    PROBS[s, 0, s] += 0.2
    PROBS[s, 1, max(s - 1, 0)] += 0.8
    PROBS[s, 1, s] += 0.2


def _explore(seed: int = 0, per_pair: int = 200) -> TransitionTable:
    rng = np.random.default_rng(seed)
    counts = np.stack(
        [
            [rng.multinomial(per_pair, PROBS[s, a]) for a in range(N_ACTIONS)]
            for s in range(N_STATES)
        ]
    )
    return TransitionTable(counts=counts)


def _runs(
    n_runs: int,
    steps: int,
    seed: int,
    probs: np.ndarray,
    *,
    agent: str = "MC-EC",
) -> pd.DataFrame:
    """Runs of a fixed stochastic policy; MB wins early, MF later; a reset after each reward."""
    rng = np.random.default_rng(seed)
    rows = []
    for run in range(n_runs):
        state = 0
        for step in range(steps):
            action = 0 if rng.random() < 0.7 else 1
            if state == GOAL:
                nxt, reward = 0, 0.0  # the reset
            else:
                nxt = int(rng.choice(N_STATES, p=probs[state, action]))
                reward = 1.0 if nxt == GOAL else 0.0
            mb = rng.random() < (0.8 if step < steps // 2 else 0.1)
            rows.append(
                (run, agent, seed, step, state, action, nxt, reward, "MB" if mb else "MF",
                 2_000_000 if mb else 10_000)
            )  # fmt: skip
            state = nxt
    columns = ["run", "agent", "seed", "step", "state", "action", "next_state", "reward"]
    frame = pd.DataFrame(rows, columns=[*columns, "winner", "cost_ns"])
    for name in TRACES.arrow.names:  # what this "robot" did not record
        if name not in frame:
            frame[name] = None
    return frame


def _write_traces(frame: pd.DataFrame, path: Path, parameters: dict[str, object]) -> Path:
    table = pa.Table.from_pandas(
        frame[TRACES.arrow.names], schema=TRACES.arrow, preserve_index=False
    )
    write_parquet_atomic(
        table, path, Provenance(TRACES.name, TRACES.version, parameters=parameters)
    )
    return path


def _hive_traces(frame: pd.DataFrame, directory: Path, parameters: dict[str, object]) -> Path:
    """A replication's layout: traces.parquet/agent=NAME/part-0.parquet, agent in the path."""
    schema = pa.schema([f for f in TRACES.arrow if f.name != "agent"])
    for agent, rows in frame.groupby("agent"):
        table = pa.Table.from_pandas(rows[schema.names], schema=schema, preserve_index=False)
        write_parquet_atomic(
            table,
            directory / "traces.parquet" / f"agent={agent}" / "part-0.parquet",
            Provenance(TRACES.name, TRACES.version, parameters=parameters),
        )
    return directory


@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, Path]:
    table = _explore()
    table_dir = tmp_path / "explore"
    table_path = table.write(table_dir, Provenance("transitions", 1))
    blocked = PROBS.copy()
    blocked[2, 0] = 0.0
    blocked[2, 0, 2] = 1.0  # the passage 2 -> 3 is blocked on the robot: it bumps and stays
    real = _runs(6, 400, seed=1, probs=blocked)
    sim = pd.concat([_runs(40, 400, seed=2, probs=PROBS), _runs(5, 400, 3, PROBS, agent="MB")])
    trials = _write_traces(real, tmp_path / "trials" / "trials.parquet",
                           {"map": {"n_states": N_STATES}})  # fmt: skip
    sim_dir = tmp_path / "sim"
    sim_params = {"change_steps": [200], "agents": ["MC-EC", "MB"]}
    provenance_inputs = describe_inputs([table_path])
    _hive_traces(sim, sim_dir, sim_params)
    assert provenance_inputs[0].path.endswith("transitions.parquet")
    return {"trials": trials, "sim": sim_dir, "table": table_dir}


def _fast() -> GapOptions:
    return GapOptions(
        dynamics=DynamicsOptions(resamples=499, seed=3),
        resamples=2000,
        band_resamples=300,
        selection_resamples=100,
        visitation_resamples=499,
    )


def test_gap_finds_the_blocked_passage_and_the_lost_reward(inputs: dict[str, Path]) -> None:
    loaded = load_inputs(inputs["trials"], inputs["sim"], inputs["table"], _fast())
    assert loaded.agent == "MC-EC"
    assert loaded.change == 200  # read from the replications' task
    result = compute_gap(loaded, _fast())
    m = result.metrics
    assert (m["real_runs"], m["sim_runs"], m["steps_compared"]) == (6, 40, 400)
    flagged = {(f["state"], f["action"]) for f in m["dynamics"]["flagged"]}
    assert (2, 0) in flagged
    assert len(flagged) <= 2  # the rest of the corridor is the same world
    top = result.dynamics.pairs.iloc[0]
    assert (top["state"], top["action"]) == (2, 0)
    assert top["tv"] == pytest.approx(0.8, abs=0.1)  # 0.8 of the mass moved from 3 to 2
    # no exploration steps.parquet beside this table: the entry sides are unknown, and said so
    assert m["entry"] == {
        "recorded": False,
        "note": "no exploration steps.parquet beside the table: the entry sides are unknown",
    }
    # 200 exploration tries already pin the row far below half that divergence
    assert next(f for f in m["dynamics"]["flagged"] if f["state"] == 2)["explore_more"] == 0
    # the resets after each reward are not dynamics
    assert m["dynamics"]["steps_left_out"]["reset_after_reward"] == int(
        (loaded.trials["state"] == GOAL).sum()
    )
    end = m["performance"]["reward"]["points"]["end"]
    assert end["step"] == 400
    assert end["difference"]["high"] < 0  # the block costs reward
    assert end["mann_whitney_p"] < 0.01
    assert m["performance"]["reward"]["fraction_inside_band_of_mean"] < 0.5
    assert m["visitation"]["permutation_p"] < 0.05
    assert set(m["not_recorded"]) == {"p_mb", "h_mf", "h_mb", "cost_ops", "mc_ns"}
    # MB wins the first half, MF the second, in both: no delay beyond the smoothing
    for segment in m["selection"]["segments"]:
        assert segment["takeover_delay"] is None or abs(segment["takeover_delay"]) <= 50
    assert m["selection"]["segments"][0]["real"]["mb_leads"] == 0


def test_the_gap_times_the_phases_as_the_replication_summary(tmp_path: Path) -> None:
    # One rule (metanav.sim.phases) in both reports. MB wins a brief 30-step excursion while MF
    # explores, then from step 120 to the change; after it MF, then MB from 330.
    frame = _runs(40, 400, seed=2, probs=PROBS)
    step = frame["step"]
    mb = step.between(20, 49) | step.between(120, 199) | (step >= 330)
    frame["winner"] = np.where(mb, "MB", "MF")
    table_dir = tmp_path / "explore"
    _explore().write(table_dir, Provenance("transitions", 1))
    trials = _write_traces(frame, tmp_path / "trials.parquet", {})
    sim_dir = _hive_traces(frame, tmp_path / "sim", {"change_steps": [200], "agents": ["MC-EC"]})
    gap = compute_gap(load_inputs(trials, sim_dir, table_dir, _fast()), _fast()).metrics
    summary = summarize(load_curves(sim_dir / "traces.parquet"), [200])
    phases = summary["phases"]["by_agent"]["MC-EC"]
    segments = gap["selection"]["segments"]
    assert [(p["mb_leads"], p["mf_takes_over"]) for p in phases] == [
        (s["sim"]["mb_leads"], s["sim"]["mf_takes_over"]) for s in segments
    ]
    assert [s["real"] for s in segments] == [s["sim"] for s in segments]
    # the excursion is not MB's lead: MB leads from about 120, and after the change from 330
    assert [round(p["mb_leads"], -1) for p in phases] == [120, 330]
    assert gap["selection"]["rule"] in summary_markdown(summary)


def test_gap_command_writes_the_report_and_the_same_numbers(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "report"
    args = ["gap", "--trials", str(inputs["trials"].parent), "--sim", str(inputs["sim"]),
            "--table", str(inputs["table"]), "-o", str(out), "--resamples", "199"]  # fmt: skip
    assert main(args) == 0
    assert "pairs flagged" in capsys.readouterr().err
    report = (out / "report.md").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    for figure in ("reward.png", "cost.png", "selection.png", "dynamics.png", "visitation.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
        assert f"({figure})" in report
    assert metrics["figures"] == sorted(
        ["reward.png", "cost.png", "selection.png", "dynamics.png", "visitation.png"]
    )
    assert "6 real runs against 40 simulated" in report
    assert f"{metrics['dynamics']['pairs_flagged']} of {metrics['dynamics']['pairs_tested']}" in (
        report
    )
    assert metrics["provenance"]["parameters"]["dynamics"]["resamples"] == 199
    assert metrics["provenance"]["inputs"][0]["path"].endswith("trials.parquet")
    # same inputs and seed: the same numbers
    assert main([*args[:-4], "-o", str(tmp_path / "again"), "--resamples", "199"]) == 0
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    metrics.pop("provenance")
    again.pop("provenance")
    assert again == metrics


def test_gap_says_what_the_robot_did_not_record(inputs: dict[str, Path], tmp_path: Path) -> None:
    real = pd.read_parquet(inputs["trials"])
    real["winner"] = None
    real["cost_ns"] = None
    trials = _write_traces(real, tmp_path / "bare.parquet", {})
    result = compute_gap(load_inputs(trials, inputs["sim"], inputs["table"], _fast()), _fast())
    assert result.metrics["selection"] == {
        "recorded": False,
        "note": "the robot did not record the winning expert",
    }
    assert result.metrics["performance"]["cost"]["recorded"] is False
    from metanav.pipeline.gap.report import report_markdown

    text = report_markdown(result)
    assert (
        "Not compared: the robot or the replications did not record counted backups (cost_ops)."
        in text
    )
    assert "not recorded in the trials (null): winner, p_mb" in text


def test_gap_refuses_trials_on_another_map(inputs: dict[str, Path], tmp_path: Path) -> None:
    real = pd.read_parquet(inputs["trials"])
    real.loc[3, "next_state"] = 7
    trials = _write_traces(real, tmp_path / "t.parquet", {})
    with pytest.raises(GapError, match=r"visit state 7.*another map"):
        load_inputs(trials, inputs["sim"], inputs["table"])
    other = _write_traces(pd.read_parquet(inputs["trials"]), tmp_path / "m.parquet",
                          {"map": {"n_states": 38}})  # fmt: skip
    assert main(["gap", "--trials", str(other), "--sim", str(inputs["sim"]), "--table",
                 str(inputs["table"]), "-o", str(tmp_path / "r")]) == 1  # fmt: skip


def test_gap_refuses_a_sim_without_the_agent(inputs: dict[str, Path], tmp_path: Path) -> None:
    real = pd.read_parquet(inputs["trials"])
    real["agent"] = "MC-Rnd"
    trials = _write_traces(real, tmp_path / "t.parquet", {})
    with pytest.raises(GapError, match=r"no agent 'MC-Rnd' \(they hold \['MB', 'MC-EC'\]\)"):
        load_inputs(trials, inputs["sim"], inputs["table"])


def test_gap_refuses_trials_with_no_state_in_common(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    counts = np.zeros((N_STATES, N_ACTIONS, N_STATES), dtype=np.int64)
    counts[4, 1, 3] = 10  # the exploration only ever tried (4, left)
    TransitionTable(counts=counts).write(tmp_path / "tiny", Provenance("transitions", 1))
    loaded = load_inputs(inputs["trials"], inputs["sim"], tmp_path / "tiny", _fast())
    real = loaded.trials[loaded.trials["state"] != 4]
    from dataclasses import replace

    with pytest.raises(GapError, match="share no states"):
        compute_gap(replace(loaded, trials=real), _fast())


def test_gap_refuses_missing_inputs(tmp_path: Path, inputs: dict[str, Path]) -> None:
    with pytest.raises(GapError, match=r"no trials traces at .*metanav trials"):
        load_inputs(tmp_path / "nothing.parquet", inputs["sim"], inputs["table"])


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--method", "exact"], "--method 'exact' must be one of homogeneity, goodness-of-fit"),
        (["--fdr", "2"], "--fdr 2.0 must lie strictly between 0 and 1"),
        (["--min-count", "0"], "--min-count 0 must be at least 1"),
    ],
)
def test_cli_bad_settings_name_the_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    # refused before any input is read: the paths need not exist
    args = ["gap", "--trials", "t", "--sim", "s", "--table", "x", "-o", str(tmp_path / "r")]
    assert main([*args, *flags]) == 1
    assert capsys.readouterr().err == f"error: {message}\n"
    assert not (tmp_path / "r").exists()


def test_gap_on_trials_without_actions_writes_all_but_the_dynamics(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The public implementation's logs record no action: every section but the dynamics runs.
    real = pd.read_parquet(inputs["trials"])
    real["action"] = None
    trials = _write_traces(real, tmp_path / "logs" / "trials.parquet", {})
    full = compute_gap(load_inputs(inputs["trials"], inputs["sim"], inputs["table"], _fast()),
                       _fast()).metrics  # fmt: skip
    partial = compute_gap(load_inputs(trials, inputs["sim"], inputs["table"], _fast()),
                          _fast()).metrics  # fmt: skip
    # the rest is the full report's, to the number: the action feeds nothing else
    for key in ("performance", "selection", "visitation"):
        assert partial[key] == full[key], key
    out = tmp_path / "report"
    args = ["gap", "--trials", str(trials), "--sim", str(inputs["sim"]),
            "--table", str(inputs["table"]), "-o", str(out), "--resamples", "199"]  # fmt: skip
    assert main(args) == 0
    assert "not compared: dynamics (the trials record no action" in capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["not_compared"] == [
        {
            "section": "dynamics",
            "reason": "the trials record no action (the action column is null), so no (state, "
            "action) pair can be set against the exploration table",
        }
    ]
    assert metrics["not_recorded"] == ["p_mb", "h_mf", "h_mb", "cost_ops", "mc_ns", "action"]
    assert metrics["dynamics"]["recorded"] is False
    assert metrics["dynamics"]["steps_used"] == 0
    assert (
        metrics["dynamics"]["steps_left_out"]["no_action_recorded"]
        == 2400 - (metrics["dynamics"]["steps_left_out"]["reset_after_reward"])
    )
    assert metrics["figures"] == ["cost.png", "reward.png", "selection.png", "visitation.png"]
    assert not (out / "dynamics.png").exists()
    report = (out / "report.md").read_text()
    headline = report.split("## Cumulative reward")[0]
    assert "**not compared: dynamics** — the trials record no action" in headline
    assert "pairs differ from the exploration" not in headline
    assert "## Dynamics\n\nNot compared: the trials record no action" in report
    assert "MF takes over (steps 0–200)" in headline


def test_gap_on_trials_without_an_action_column(inputs: dict[str, Path], tmp_path: Path) -> None:
    real = pd.read_parquet(inputs["trials"]).drop(columns=["action"])
    path = tmp_path / "no_action.parquet"
    write_parquet_atomic(
        pa.Table.from_pandas(real, preserve_index=False), path, Provenance(TRACES.name, 1)
    )
    result = compute_gap(load_inputs(path, inputs["sim"], inputs["table"], _fast()), _fast())
    assert result.dynamics is None
    assert [g["section"] for g in result.metrics["not_compared"]] == ["dynamics"]


def test_gap_says_why_no_pair_can_be_compared() -> None:
    from metanav.pipeline.gap.stats import compare_dynamics

    trial = np.zeros((N_STATES, N_ACTIONS, N_STATES), dtype=np.int64)
    explored = np.zeros_like(trial)
    explored[1, 0, 2] = explored[2, 0, 3] = 5
    trial[1, 1, 0] = trial[2, 1, 1] = 3  # the same states, only the other action
    with pytest.raises(GapError, match=r"though both visit the states \[1, 2\]: the actions"):
        compare_dynamics(trial, explored)
    trial[:] = 0
    trial[3, 1, 2] = 4
    with pytest.raises(GapError, match=r"visit states \[3\], the exploration tried actions only "
                       r"in \[1, 2\], so they share no states"):  # fmt: skip
        compare_dynamics(trial, explored)


def test_the_report_folder_is_swapped_in_whole_and_locked(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 26, item 1 for `metanav gap`: the folder is built beside its place and swapped in;
    a folder holding anything else is refused; a second writer is refused."""
    out = tmp_path / "report"
    args = ["gap", "--trials", str(inputs["trials"].parent), "--sim", str(inputs["sim"]),
            "--table", str(inputs["table"]), "-o", str(out), "--resamples", "99"]  # fmt: skip
    assert main(args) == 0
    first = {p.name: p.stat().st_ino for p in out.iterdir()}
    assert main([*args, "--seed", "3"]) == 0
    assert {p.name for p in out.iterdir()} == set(first)  # the same files, all new
    assert all(p.stat().st_ino != first[p.name] for p in out.iterdir())
    assert not list(tmp_path.glob(".report.*.staging"))  # no staging left
    (out / "notes.txt").write_text("mine\n")
    capsys.readouterr()
    assert main(args) == 1
    assert "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine\n"


def test_a_change_step_outside_the_run_is_refused(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(GapError, match=r"^change=-5 must be a step >= 1 \(the task's change\)"):
        GapOptions(change=-5)
    frame = pd.read_parquet(inputs["sim"] / "traces.parquet")
    steps = int(frame["step"].max()) + 1
    sim = _hive_traces(frame, tmp_path / "sim", {"change_steps": [200], "steps": steps,
                                                 "agents": ["MB", "MC-EC"]})  # fmt: skip
    with pytest.raises(GapError, match=rf"^change=99999 is not within the replications' {steps} "):
        load_inputs(inputs["trials"], sim, inputs["table"], GapOptions(change=99999))
    argv = ["gap", "--trials", str(inputs["trials"]), "--sim", str(sim), "--table",
            str(inputs["table"]), "--change", "-5", "-o", str(tmp_path / "r")]  # fmt: skip
    assert main(argv) == 1
    assert capsys.readouterr().err.startswith("error: --change -5 must be a step >= 1")
    assert not (tmp_path / "r").exists()
