"""Defects of the sweep found by an outside try: a Literal --param outside its choices, a value
outside a criterion's domain, a replication's folder, the folders a failed sweep left, the
NSGA-II progress total and its killed trials, the key of the task's own steps, and what the
provenance records."""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

import metanav.sim.sweep
from metanav.agents.params import preset
from metanav.cli import main
from metanav.core.provenance import METADATA_KEY
from metanav.sim.errors import SimOptionError
from metanav.sim.replicate import replicate
from metanav.sim.sweep import apply_point, parse_axis, sweep

Arena = Callable[[int], tuple[Path, Path]]


def _quick(**more: Any) -> dict[str, Any]:
    return {"runs": 1, "seed": 0, "cost": "ops", "workers": 1, "progress": False, **more}


def test_a_literal_param_outside_its_choices_is_refused() -> None:
    says = "params='mc.selection=bogus': mc.selection must be one of 'softmax', 'argmax', not"
    with pytest.raises(SimOptionError, match=f"^{says} 'bogus'$"):
        parse_axis("mc.selection=bogus", preset("paper"))
    assert parse_axis("mc.selection=argmax,softmax", preset("paper")).values == (
        "argmax",
        "softmax",
    )


def test_the_cli_refuses_it_in_one_line_before_anything(
    small_arena: Arena, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = small_arena(0)
    out = tmp_path / "s"
    code = main(["sweep", str(table), "--task", str(task), "-o", str(out), "--agents", "MC-EC",
                 "--param", "mc.selection=bogus", "--runs", "1"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert len(err) == 1
    assert err[0].startswith("error: --param 'mc.selection=bogus': mc.selection must be one of")
    assert "'softmax', 'argmax'" in err[0]
    assert not out.exists()


@pytest.mark.parametrize(
    ("param", "says"),
    [
        (
            "reliability.rpe_max=0",
            "params='reliability.rpe_max=0.0': rpe_max=0.0 must be a positive finite number",
        ),
        ("reliability.mf_to_mb_b=5,800", "mf_to_mb_b=800.0 must be between -709.78 and 709.78"),
        ("MC-EC:mc.eta=-2", "params='mc.eta=-2.0': eta=-2.0 must be a finite number >= 0"),
        ("voi.prior_sd=1e200", "prior_sd=1e+200 must be a standard deviation in [0, 1.34e+154]"),
    ],
)
def test_a_value_outside_a_criterions_domain_is_refused_before_any_run(
    small_arena: Arena, tmp_path: Path, param: str, says: str
) -> None:
    table, task = small_arena(0)
    with pytest.raises(SimOptionError, match=re.escape(says)):
        sweep(table, task, tmp_path / "s", agents="MC-EC,MC-Rel", params=[param], **_quick())
    assert not (tmp_path / "s").exists()  # MB only, the reference, did not run either


def test_a_point_checks_a_records_fields_together() -> None:
    """off_bits <= on_bits ties two fields: each was replaced alone, in the point's order, so
    off_bits=1.5 was refused against the default on_bits=1 though the point set on_bits=2."""
    rules = apply_point(preset("paper"), {"gate.off_bits": 1.5, "gate.on_bits": 2.0})
    assert (rules.gate.on_bits, rules.gate.off_bits) == (2.0, 1.5)


def test_a_grid_with_a_refused_combination_runs_nothing(small_arena: Arena, tmp_path: Path) -> None:
    table, task = small_arena(0)
    with pytest.raises(SimOptionError, match=r"params='gate.on_bits=1.0, gate.off_bits=1.5': off"):
        sweep(table, task, tmp_path / "s", agents="MC-Gate",
              params=["gate.on_bits=2,1", "gate.off_bits=1.5"], **_quick())  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_a_replications_folder_is_refused(
    small_arena: Arena, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = small_arena(0)
    out = tmp_path / "rep"
    replicate(table, task, out, agents="MF", window=5, hold=2, **_quick())
    before = sorted(p.name for p in out.iterdir())
    code = main(["sweep", str(table), "--task", str(task), "-o", str(out), "--agents", "MC-EC",
                 "--runs", "1"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert err == [
        f"error: --out {str(out)!r} holds a replication's 'traces.parquet'; give a sweep its own "
        "folder"
    ]
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_failed_sweep_leaves_only_its_finished_points(
    small_arena: Arena, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    table, task = small_arena(0)
    calls: list[str] = []

    def failing_after(n: int) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            calls.append(kwargs["agents"])
            if len(calls) > n:
                (Path(args[2]) / "traces.parquet").mkdir(parents=True)  # a partial point
                raise RuntimeError("a run failed")
            return replicate(*args, **kwargs)

        return run

    monkeypatch.setattr(metanav.sim.sweep, "replicate", failing_after(0))
    out = tmp_path / "new" / "s"
    with pytest.raises(RuntimeError, match="a run failed"):
        sweep(table, task, out, agents="MC-EC", **_quick())
    assert not out.exists()  # the first point failed: nothing of this sweep remains
    calls.clear()
    monkeypatch.setattr(metanav.sim.sweep, "replicate", failing_after(1))
    with pytest.raises(RuntimeError, match="a run failed"):
        sweep(table, task, out, agents="MC-EC", **_quick())
    # MB only finished (kept for the resume); MC-EC's unfinished folder is gone
    assert calls == ["MB", "MC-EC"]
    assert [p.name for p in out.iterdir()] == ["points"]
    (point,) = (out / "points").iterdir()
    assert [p.name for p in point.iterdir()] == ["point.json"]
    assert json.loads((point / "point.json").read_text())["agent"] == "MB"


def test_the_tasks_own_steps_are_no_steps_and_the_provenance_says_what_ran(
    small_arena: Arena, tmp_path: Path
) -> None:
    table, task = small_arena(0)  # a 300-step task
    out = tmp_path / "s"
    first = sweep(table, task, out, agents="MC-Gate", params=["gate.on_bits=1.5"],
                  defaults=False, **_quick())  # fmt: skip
    assert (first.points, first.ran) == (2, 2)
    again = sweep(table, task, out, agents="MC-Gate", params=["gate.on_bits=1.5"],
                  defaults=False, steps=300, **_quick())  # fmt: skip
    assert (again.points, again.ran) == (2, 0)  # the same runs: the same keys
    shorter = sweep(table, task, out, agents="MC-Gate", params=["gate.on_bits=1.5"],
                    defaults=False, steps=200, **_quick())  # fmt: skip
    assert shorter.ran == 2
    meta = json.loads(pq.read_schema(out / "sweep.parquet").metadata[METADATA_KEY])
    parameters = meta["parameters"]
    assert (parameters["defaults"], parameters["run_steps"], parameters["steps"]) == (
        False,
        200,
        200,
    )
    sweep(table, task, out, agents="MC-Gate", params=["gate.on_bits=1.5"], **_quick())
    meta = json.loads(pq.read_schema(out / "sweep.parquet").metadata[METADATA_KEY])
    assert meta["parameters"]["defaults"] is True
    assert (meta["parameters"]["run_steps"], meta["parameters"]["steps"]) == (300, None)


class _Bar:
    """Records what a sweep's progress bar is told."""

    def __init__(self) -> None:
        self.total: float = 0
        self.done: float = 0

    def add_task(self, description: str, *, total: float) -> int:
        self.total = total
        return 0

    def advance(self, task: int, advance: float = 1) -> None:
        self.done += advance


def test_the_nsga2_bar_ends_at_its_total_and_a_killed_trial_is_failed_on_resume(
    small_arena: Arena, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    optuna = pytest.importorskip("optuna")
    table, task = small_arena(1)
    bars: list[_Bar] = []

    @contextlib.contextmanager
    def recording(enabled: bool | None = None) -> Iterator[_Bar]:
        bars.append(_Bar())
        yield bars[-1]

    monkeypatch.setattr(metanav.sim.sweep, "progress_bar", recording)
    options = _quick(runs=2, steps=120, search="nsga2", agents="MC-Gate",
                     params=["gate.on_bits=1.5,2,2.5,2.9", "gate.off_bits=0.25,0.5"])  # fmt: skip
    out = tmp_path / "search"
    sweep(table, task, out, trials=3, **options)
    # MB and the default, then 3 trials, of 2 runs each (the reference was counted twice)
    assert (bars[-1].done, bars[-1].total) == (10, 10)
    storage = f"sqlite:///{out / 'study.db'}"
    (name,) = optuna.get_all_study_names(storage)
    study = optuna.load_study(study_name=name, storage=storage)
    killed = study.ask()  # what a session killed in its trial leaves: a trial RUNNING for good
    assert study.trials[killed.number].state == optuna.trial.TrialState.RUNNING
    with pytest.warns(UserWarning, match=r"^resuming MC-Gate's NSGA-II search: its 3 finished"):
        sweep(table, task, out, trials=5, **options)
    assert (bars[-1].done, bars[-1].total) == (8, 8)  # the two points, then the 2 new trials
    states = [t.state for t in optuna.load_study(study_name=name, storage=storage).trials]
    assert states[killed.number] == optuna.trial.TrialState.FAIL
    assert states.count(optuna.trial.TrialState.COMPLETE) == 5
    assert optuna.trial.TrialState.RUNNING not in states


@pytest.mark.parametrize(
    ("agent", "param", "reads"),
    [
        ("MC-Gate", "voi.price=1,2", False),  # another criterion's record
        ("MC-EC", "gate.on_bits=1,2", False),
        ("MC-Rnd", "mc.eta=1,3", False),  # eta weighs the cost in MC-EC's criterion only
        ("MF", "mc.eta=1,3", False),
        ("MC-EC", "mc.eta=1,3", True),
        ("MC-Rnd", "mc.alpha=0.5,0.6", True),  # the meta-controller's filter: every MC reads it
        ("MC-Gate", "gate.on_bits=1,2", True),
        ("MC-Rel", "reliability.rpe_max=1,2", True),
        ("MC-EC", "mb.gamma=0.9,0.95", True),  # MB, its expert (MB itself is the reference)
    ],
)
def test_a_param_the_agent_does_not_read_is_refused(
    small_arena: Arena, tmp_path: Path, agent: str, param: str, reads: bool
) -> None:
    table, task = small_arena(0)
    out = tmp_path / "s"
    if reads:
        sweep(table, task, out, agents=agent, params=[param], steps=20, defaults=False, **_quick())
        assert (out / "sweep.parquet").exists()
        return
    path = param.partition("=")[0]
    says = (
        f"params={param!r}: {agent} does not read {path} (its runs would be the same at every "
        f"value); sweep it for the agents that do, as 'AGENT:{path}=...'"
    )
    with pytest.raises(SimOptionError, match=f"^{re.escape(says)}$"):
        sweep(table, task, out, agents=agent, params=[param], steps=20, defaults=False, **_quick())
    assert not out.exists()


def test_an_axis_for_the_reference_is_refused_not_dropped(
    small_arena: Arena, tmp_path: Path
) -> None:
    table, task = small_arena(0)
    says = (
        "params='mb.gamma=0.5,0.95': MB is the reference every point is measured against, run "
        "once at the preset's values, so no axis is swept for it; name the agents to sweep, as "
        "'AGENT:mb.gamma=...'"
    )
    for agents in ("MB", "MC-EC,MB"):
        with pytest.raises(SimOptionError, match=f"^{re.escape(says)}$"):
            sweep(table, task, tmp_path / "s", agents=agents, params=["mb.gamma=0.5,0.95"],
                  steps=20, defaults=False, **_quick())  # fmt: skip
    # named for the agent that is swept, MB's record is a parameter like another
    sweep(table, task, tmp_path / "s", agents="MC-EC,MB", params=["MC-EC:mb.gamma=0.5,0.95"],
          steps=20, defaults=False, **_quick())  # fmt: skip
    assert (tmp_path / "s" / "sweep.parquet").exists()


def test_the_study_stays_in_an_oddly_named_output_folder(tmp_path: Path) -> None:
    """Issue 26, item 4: '?', '%2F' or a query in the path are the path's, not the URL's."""
    pytest.importorskip("optuna")
    import optuna
    from sqlalchemy.engine import make_url

    from metanav.sim.sweep_search import storage_url

    for name in ("q?x=1", "a%2Fb", "m?mode=memory&cache=shared", "h#t"):
        folder = tmp_path / name
        folder.mkdir()
        url = storage_url(folder / "study.db")
        assert make_url(url).database == str((folder / "study.db").resolve())
        optuna.create_study(study_name="s", storage=url)
        assert (folder / "study.db").is_file()


def test_the_results_of_a_sweep_change_all_together_or_not_at_all(
    small_arena: Arena, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    table, task = small_arena(0)
    out = tmp_path / "s"
    sweep(table, task, out, agents="MC-EC", params=["MC-EC:mc.eta=1,7"], **_quick())
    results = ("sweep.parquet", "front.parquet", "pareto.png")
    before = {name: (out / name).read_bytes() for name in results}
    points = sorted(p.name for p in (out / "points").iterdir())

    # a new sweep into it fails at its last file: the three results stay the old ones
    def broken(*args: Any, **kwargs: Any) -> Any:
        raise OSError(27, "File too large")

    monkeypatch.setattr(metanav.sim.sweep, "pareto_figure", broken)
    with pytest.raises(OSError, match="File too large"):
        sweep(table, task, out, agents="MC-EC", params=["MC-EC:mc.eta=1,3,7"], **_quick())
    assert {name: (out / name).read_bytes() for name in results} == before
    assert list(tmp_path.glob(".s.*.staging")) == []
    # its finished points are kept for the next run, beside the earlier ones
    grown = sorted(p.name for p in (out / "points").iterdir())
    assert set(points) < set(grown)
    monkeypatch.undo()
    sweep(table, task, out, agents="MC-EC", params=["MC-EC:mc.eta=1,3,7"], **_quick())
    assert {name: (out / name).read_bytes() for name in results} != before
    assert sorted(p.name for p in (out / "points").iterdir()) == grown


def test_a_cluster_fault_in_a_sweep_says_its_finished_points_are_kept(
    small_arena: Arena, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from metanav.sim.errors import SimError

    table, task = small_arena(0)
    calls: list[str] = []

    def lost_after_one(*args: Any, **kwargs: Any) -> Any:
        calls.append(kwargs["agents"])
        if len(calls) > 1:
            msg = ("the connection to the Dask scheduler 'tcp://x:8786' was lost; check that the "
                   "scheduler is running and run again (nothing was written)")  # fmt: skip
            raise SimError(msg)
        return replicate(*args, **kwargs)

    monkeypatch.setattr(metanav.sim.sweep, "replicate", lost_after_one)
    out = tmp_path / "s"
    with pytest.raises(SimError) as raised:
        sweep(table, task, out, agents="MC-EC", **_quick())
    assert str(raised.value) == (
        "the connection to the Dask scheduler 'tcp://x:8786' was lost; check that the scheduler "
        f"is running and run again (1 finished point is kept in {str(out / 'points')!r}: run it "
        "again to resume)"
    )
