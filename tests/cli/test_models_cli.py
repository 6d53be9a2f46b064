"""`metanav transitions --model`, `metanav score` and `metanav replicate --model` on a 2-hour
stand-in exploration: what is written, what is run, and what is refused."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import NamedTuple

import pytest

from metanav.cli import main
from metanav.core.model import MODEL_FILE, read_model
from metanav.core.provenance import InputFile, read_provenance
from metanav.core.traces import read_traces_provenance
from metanav.standin.explore import ExploreConfig, synth_explore


class Explored(NamedTuple):
    bag: Path
    centres: Path
    task: Path


@pytest.fixture(scope="module")
def explored(tmp_path_factory: pytest.TempPathFactory) -> Explored:
    root = tmp_path_factory.mktemp("models")
    made = synth_explore(
        root / "explore.bag", ExploreConfig(hours=2.0, seed=3), show_progress=False
    )
    task = root / "task.toml"
    task.write_text("steps = 300\ninitial_states = [0]\n\n[reward]\nstate = 5\nvalue = 1.0\n")
    return Explored(made.bag, made.truth / "centres.parquet", task)


def _transitions(x: Explored, out: Path, *extra: str) -> int:
    return main(["transitions", str(x.bag), "--map", str(x.centres), "-o", str(out), *extra])


def test_auto_scores_every_candidate_and_keeps_one(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _transitions(explored, out, "--model", "auto") == 0
    printed = capsys.readouterr().err
    assert "held-out log-likelihood of the next state (k-fold over time: 5 folds" in printed
    scores = json.loads((out / "scores.json").read_text())
    names = [c["model"] for c in scores["candidates"]]
    assert names == ["first", "smoothed", "prev-action", "entry", "prev-state", "fine"]
    best = max(scores["candidates"], key=lambda c: c["nats_per_step"])
    kept = next(c for c in scores["candidates"] if c["model"] == scores["kept"])
    assert kept["nats_per_step"] >= best["ci95"][0]  # within the best's interval
    simpler = [c for c in scores["candidates"] if c["hidden_states"] < kept["hidden_states"]]
    assert all(c["nats_per_step"] < best["ci95"][0] for c in simpler)  # and the simplest so
    assert "<- chosen" in printed and f"model: {scores['kept']}" in printed
    if scores["kept"] == "first":
        assert read_model(out).kind == "first"
    else:
        model = read_model(out)
        assert model.kind == scores["kept"]
        provenance = read_provenance(out / MODEL_FILE, "model", 1)
        table_sha = InputFile.of(out / "transitions.parquet").sha256
        assert table_sha in [i.sha256 for i in provenance.inputs]
        assert provenance.summary["scores"]["chosen"] == scores["chosen"]


def test_a_named_model_runs_in_replicate_and_first_removes_it(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _transitions(explored, out, "--model", "entry") == 0
    assert read_model(out).kind == "entry"
    rep = tmp_path / "rep"
    argv = ["replicate", str(out), "--task", str(explored.task), "--agents", "MC-EC",
            "--runs", "2", "--cost", "ops", "--no-figures", "-o", str(rep)]  # fmt: skip
    assert main(argv) == 0
    assert "world: the entry model" in capsys.readouterr().err
    parameters = read_traces_provenance(rep / "traces.parquet").parameters
    assert parameters["model"] == "entry" and parameters["model_file"].endswith(MODEL_FILE)
    assert main([*argv, "--model", "first"]) == 0
    assert read_traces_provenance(rep / "traces.parquet").parameters["model"] == "first"
    assert _transitions(explored, out) == 0  # --model first, the default: the table itself
    assert read_model(out).kind == "first"
    assert json.loads((out / "scores.json").read_text())["scored"] is False
    assert main(argv) == 0
    assert read_traces_provenance(rep / "traces.parquet").parameters["model"] == "first"


def test_score_prints_and_writes_json(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _transitions(explored, out) == 0
    capsys.readouterr()
    assert (
        main(["score", str(out), "--folds", "4", "--blocks", "20", "-o", str(tmp_path / "s.json")])
        == 0
    )
    printed = capsys.readouterr().err
    assert "4 folds of contiguous stretches, 20 blocks" in printed
    assert "best: " in printed and "kept by the rule: " in printed
    payload = json.loads((tmp_path / "s.json").read_text())
    assert payload["options"] == {"folds": 4, "blocks": 20, "seed": 0}
    assert len(payload["candidates"]) == 6


def test_bad_model_input_is_one_line_and_nothing_is_overwritten(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _transitions(explored, out, "--model", "entry") == 0
    before = (out / MODEL_FILE).read_bytes()
    capsys.readouterr()
    assert _transitions(explored, tmp_path / "u", "--model", "fourth-order") == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --model 'fourth-order' must be one of auto, first")
    assert err.count("\n") == 1 and not (tmp_path / "u").exists()
    assert main(["score", str(out), "--folds", "1"]) == 1
    assert "error: --folds 1 must be an integer >= 2" in capsys.readouterr().err
    assert main(["score", str(out), "--blocks", "4000"]) == 1
    assert "too few for 4000 blocks" in capsys.readouterr().err
    assert (out / MODEL_FILE).read_bytes() == before
    # the table rewritten by another run: its model no longer belongs to it
    other = tmp_path / "other"
    assert _transitions(explored, other) == 0
    (out / "transitions.parquet").write_bytes((other / "transitions.parquet").read_bytes())
    rep = tmp_path / "rep"
    argv = ["replicate", str(out), "--task", str(explored.task), "--agents", "MC-EC",
            "--runs", "1", "--cost", "ops", "--no-figures", "-o", str(rep)]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err
    # the table no longer belongs with the map and steps beside it, nor with its model
    assert "the folder mixes two runs" in err and err.count("\n") == 1
    assert not rep.exists()


def test_the_gap_report_scores_the_models_and_folds_the_trials_honestly(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table = tmp_path / "t"
    assert _transitions(explored, table, "--model", "entry") == 0
    bags = tmp_path / "bags"
    argv = ["synth", "trials", "--map", str(table / "states.parquet"), "--agent", "MC-EC",
            "--trials", "4", "--steps", "150", "--seed", "1", "--cost", "ops",
            "-o", str(bags)]  # fmt: skip
    assert main(argv) == 0
    trials = tmp_path / "trials"
    goal = tomllib.loads((bags / "task.toml").read_text())["reward"]["state"]  # short trials
    assert main(["trials", *map(str, sorted(bags.glob("trial_*.bag"))), "--map",
                 str(table / "states.parquet"), "--agent", "MC-EC", "--reward-state", str(goal),
                 "-o", str(trials)]) == 0  # fmt: skip
    rep = tmp_path / "rep"
    assert main(["replicate", str(table), "--task", str(bags / "task.toml"), "--agents", "MC-EC",
                 "--runs", "6", "--cost", "ops", "--no-figures", "-o", str(rep)]) == 0  # fmt: skip
    report = tmp_path / "report"
    capsys.readouterr()
    assert main(["gap", "--trials", str(trials), "--sim", str(rep), "--table", str(table),
                 "-o", str(report), "--resamples", "199", "--folds", "2",
                 "--fold-runs", "4"]) == 0  # fmt: skip
    printed = capsys.readouterr().err
    assert "(entry model)" in printed and "held out (2-fold over the trials" in printed
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["prediction"]["sim_model"] == "entry"
    assert metrics["prediction"]["evaluation"].startswith("held-out recordings: 4 of them")
    heldout = metrics["heldout"]
    assert [m["model"] for m in heldout["models"]] == ["entry", "first"]
    for m in heldout["models"]:
        held = sorted(r for f in m["folds"] for r in f["held_out_trials"])
        assert held == [0, 1, 2, 3]  # every trial held out once
        assert "curves" not in m
    # the cost is compared in counted backups: both sides counted them
    assert metrics["performance"]["cost"]["quantity"].endswith("(Bellman backups)")
    assert metrics["performance"]["cost_wall"]["recorded"] is False
    text = (report / "report.md").read_text()
    assert "## How well the simulator predicts the trials" in text
    assert "## Trials folded into the simulator, judged on held-out trials" in text
    assert (report / "models.png").exists() and (report / "models_reward.png").exists()


def test_a_refused_model_leaves_the_folder_as_it_was_and_gap_options_are_checked(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _transitions(explored, out, "--model", "entry") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    # refused after the table was made (too few steps for the blocks): nothing is swapped in
    assert _transitions(explored, out, "--model", "auto", "--blocks", "100000") == 1
    assert "too few for 100000 blocks" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # a folder is not a JSON file to write the scores to
    assert main(["score", str(out), "-o", str(tmp_path)]) == 1
    assert "is not a regular file" in capsys.readouterr().err
    from metanav.pipeline.errors import GapOptionError
    from metanav.pipeline.gap.inputs import GapOptions

    for bad, match in (({"folds": -2}, "folds=-2 must be 0"), ({"folds": 1}, "holds out nothing"),
                       ({"fold_runs": 0}, "fold_runs=0 must be an integer >= 2")):  # fmt: skip
        with pytest.raises(GapOptionError, match=match):
            GapOptions(**bad)  # type: ignore[arg-type]


def test_trials_folded_into_the_table_are_scored_with_it_and_flagged_by_gap(
    explored: Explored, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = tmp_path / "first"
    assert _transitions(explored, first) == 0
    bags = tmp_path / "bags"
    assert main(["synth", "trials", "--map", str(first / "states.parquet"), "--agent", "MC-EC",
                 "--trials", "2", "--steps", "120", "--seed", "1", "--cost", "ops",
                 "-o", str(bags)]) == 0  # fmt: skip
    goal = tomllib.loads((bags / "task.toml").read_text())["reward"]["state"]
    trials = tmp_path / "trials"
    assert main(["trials", *map(str, sorted(bags.glob("trial_*.bag"))), "--map",
                 str(first / "states.parquet"), "--agent", "MC-EC", "--reward-state", str(goal),
                 "-o", str(trials)]) == 0  # fmt: skip
    folded = tmp_path / "folded"
    assert _transitions(explored, folded, "--fold-trials", str(trials), "--model", "entry") == 0
    assert read_model(folded).kind == "entry"  # fitted on the exploration and the trials
    capsys.readouterr()
    assert main(["score", str(folded), "--blocks", "20", "--folds", "4"]) == 0
    assert "trained with the trials folded into the table too" in capsys.readouterr().err
    rep = tmp_path / "rep"
    assert main(["replicate", str(folded), "--task", str(bags / "task.toml"), "--agents", "MC-EC",
                 "--runs", "3", "--cost", "ops", "--no-figures", "-o", str(rep)]) == 0  # fmt: skip
    report = tmp_path / "report"
    assert main(["gap", "--trials", str(trials), "--sim", str(rep), "--table", str(folded),
                 "-o", str(report), "--resamples", "99", "--folds", "0"]) == 0  # fmt: skip
    assert json.loads((report / "metrics.json").read_text())["trials_folded_into_table"] is True
    assert "these trials are folded into the table" in (report / "report.md").read_text()
