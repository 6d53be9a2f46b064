"""Sweeps: the grid, the front and the ratios by hand; resuming after a kill; Dask alike."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.agents.params import preset
from metanav.cli import main
from metanav.core.errors import OutputError
from metanav.core.outfolder import folder_lock
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.sim.errors import SimOptionError, TaskError
from metanav.sim.intervals import ratio_interval
from metanav.sim.sweep import (
    Axis,
    apply_point,
    grid,
    pareto_front,
    parse_axis,
    pick,
    sweep,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def arena(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("arena")
    rng = np.random.default_rng(11)
    counts = rng.integers(0, 4, size=(6, 8, 6))
    counts[np.arange(6), :, np.arange(6)] += 1
    TransitionTable(counts).write(root / "table", Provenance("transitions", 1))
    task = root / "task.toml"
    task.write_text(
        "steps = 300\ninitial_states = [0, 1]\n[reward]\nstate = 5\nvalue = 1.0\n"
        "[[change]]\nat = 100\nmove_reward = 3\n"
    )
    return root / "table", task


def test_axes_are_parsed_checked_and_crossed() -> None:
    rules = preset("paper")
    axis = parse_axis("gate.on_bits=1,1.5,2", rules)
    assert axis == Axis("gate.on_bits", (1.0, 1.5, 2.0), None)
    assert isinstance(axis.values[0], float)  # 1 on a float field is 1.0, the default's key
    assert parse_axis("MC-EC:mc.selection=softmax,argmax", rules).agent == "MC-EC"
    points = grid([Axis("mc.eta", (1.0, 7.0)), Axis("mc.alpha", (0.3, 0.6))])
    assert points == [
        {"mc.eta": 1.0, "mc.alpha": 0.3},
        {"mc.eta": 1.0, "mc.alpha": 0.6},
        {"mc.eta": 7.0, "mc.alpha": 0.3},
        {"mc.eta": 7.0, "mc.alpha": 0.6},
    ]
    with pytest.raises(SimOptionError, match=r"params='gate.on=1': gate has no field 'on'"):
        parse_axis("gate.on=1", rules)
    with pytest.raises(SimOptionError, match=r"params='eta=1' must read RECORD.FIELD=V1,V2"):
        parse_axis("eta=1", rules)


def test_a_point_replaces_fields_and_names_the_preset() -> None:
    rules = apply_point(preset("paper"), {"gate.on_bits": 2.0, "mc.eta": 3.0})
    assert (rules.gate.on_bits, rules.gate.off_bits, rules.mc.eta) == (2.0, 0.5, 3.0)
    assert rules.name == "paper+gate.on_bits=2.0,mc.eta=3.0"
    with pytest.raises(SimOptionError, match=r"params='gate.off_bits=2.0': off_bits=2.0 must lie"):
        apply_point(preset("paper"), {"gate.off_bits": 2.0})


def test_pareto_front_and_ratio_intervals_by_hand() -> None:
    # (reward, cost): b beats a (more reward, less cost); c and b trade off; d ties b exactly
    front = pareto_front([0.8, 0.9, 0.95, 0.9], [0.7, 0.6, 0.8, 0.6])
    assert front == [False, True, True, True]
    ratio, low, high = ratio_interval([2.0, 4.0], [4.0, 4.0])
    assert ratio == 0.75
    # the resampled means of [2, 4] are 2, 3 or 4 (a quarter, a half, a quarter), of [4, 4]
    # always 4: BCa's jackknife has no spread in the reference, so the percentile interval of
    # {0.5, 0.75, 1.0} at 95 % is [0.5, 1.0]
    assert (low, high) == (0.5, 1.0)
    # one run, or a reference mean of 0: no interval
    assert np.isnan(ratio_interval([2.0], [4.0, 4.0]).low)
    assert np.isnan(ratio_interval([2.0, 3.0], [0.0, 0.0]).estimate)


def _options(arena: tuple[Path, Path]) -> dict[str, object]:
    return {
        "agents": "MC-Gate,MC-EC",
        "params": ["MC-Gate:gate.on_bits=1.5,2.5", "MC-EC:mc.eta=1,7"],
        "runs": 3,
        "steps": 200,
        "seed": 2,
        "cost": "ops",
        "progress": False,
    }


def test_sweep_writes_points_front_and_figure(arena: tuple[Path, Path], tmp_path: Path) -> None:
    table, task = arena
    result = sweep(table, task, tmp_path / "s", workers=1, **_options(arena))  # type: ignore[arg-type]
    # MB, MC-Gate at 1.5 and 2.5 and its default 1.0, MC-EC at eta 1 and 7 (7 is its default)
    assert (result.points, result.ran) == (6, 6)
    rows = pq.read_table(result.table).to_pylist()
    by = {(r["agent"], r["parameters"]): r for r in rows}
    assert set(by) == {
        ("MB", "{}"),
        ("MC-Gate", '{"gate.on_bits": 1.5}'),
        ("MC-Gate", '{"gate.on_bits": 2.5}'),
        ("MC-Gate", '{"gate.on_bits": 1.0}'),
        ("MC-EC", '{"mc.eta": 1.0}'),
        ("MC-EC", '{"mc.eta": 7.0}'),
    }
    mb = by[("MB", "{}")]
    assert (mb["reward_ratio"], mb["cost_ratio"], mb["on_front"]) == (1.0, 1.0, False)
    for r in rows:
        assert len(r["rewards"]) == len(r["costs"]) == 3
        assert r["reward_ratio"] == pytest.approx(np.mean(r["rewards"]) / np.mean(mb["rewards"]))
        assert r["cost_ratio"] == pytest.approx(np.mean(r["costs"]) / np.mean(mb["costs"]))
        assert r["reward_ratio_low"] <= r["reward_ratio"] <= r["reward_ratio_high"]
    assert by[("MC-EC", '{"mc.eta": 7.0}')]["is_default"]
    assert by[("MC-Gate", '{"gate.on_bits": 1.0}')]["is_default"]
    front = pq.read_table(result.front).to_pylist()
    assert front and all(r["on_front"] for r in front)
    assert result.figure.stat().st_size > 10_000
    assert not list((tmp_path / "s" / "points").glob("*/traces.parquet"))
    provenance = json.loads(pq.read_schema(result.table).metadata[b"metanav"])
    assert provenance["parameters"]["runs"] == 3 and provenance["summary"]["ran"] == 6
    # asked again: nothing to run, the same table
    first = pq.read_table(result.table)
    again = sweep(table, task, tmp_path / "s", workers=1, **_options(arena))  # type: ignore[arg-type]
    assert again.ran == 0
    assert pq.read_table(again.table).equals(first)


def test_a_killed_sweep_resumes_without_rerunning_finished_points(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = arena
    out = tmp_path / "killed"
    args = ["sweep", str(table), "--task", str(task), "-o", str(out), "--agents", "MC-Gate",
            "--param", "gate.on_bits=1.5,2,2.5,2.9", "--runs", "2", "--steps", "120",
            "--seed", "2", "--workers", "1"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-c", "from metanav.cli import main; import sys; "
               "sys.exit(main(sys.argv[1:]))", *args]  # fmt: skip
    child = subprocess.Popen(command, env=env, cwd=ROOT, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("points/*/point.json"))) < 2:
        time.sleep(0.05)
    child.send_signal(signal.SIGKILL)
    child.wait()
    done = {p: p.stat().st_mtime_ns for p in out.glob("points/*/point.json")}
    assert 2 <= len(done) < 6, "the sweep finished before it could be killed"
    assert not (out / "sweep.parquet").exists()
    assert main(args) == 0
    assert f"({6 - len(done)} run now, {len(done)} already done)" in capsys.readouterr().err
    for path, stamp in done.items():
        assert path.stat().st_mtime_ns == stamp  # not run again
    whole = tmp_path / "whole"
    assert main([*args[:5], str(whole), *args[6:]]) == 0
    resumed, fresh = pq.read_table(out / "sweep.parquet"), pq.read_table(whole / "sweep.parquet")
    assert resumed.equals(fresh)  # ops: the interruption changed nothing


@pytest.mark.slow  # ~1 min on this machine: a cluster, and a client per point
def test_the_same_sweep_on_a_dask_cluster(arena: tuple[Path, Path], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    table, task = arena
    # MB and MC-Gate's default: two points, each a replication on the cluster
    options = {**_options(arena), "agents": "MC-Gate", "params": [], "runs": 2, "steps": 120}
    local = sweep(table, task, tmp_path / "local", workers=1, **options)  # type: ignore[arg-type]
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = sweep(
            table,
            task,
            tmp_path / "dask",
            scheduler=cluster.scheduler_address,
            **options,  # type: ignore[arg-type]
        )
    assert pq.read_table(local.table).equals(pq.read_table(remote.table))


def test_the_pick_rule() -> None:
    def row(agent: str, reward: float, cost: float) -> dict[str, object]:
        return {"agent": agent, "is_reference": False, "reward_ratio": reward, "cost_ratio": cost}

    rows = [row("A", 0.96, 0.5), row("A", 0.99, 0.4), row("A", 0.9, 0.1), row("B", 0.8, 0.3),
            row("B", 0.85, 0.6), row("B", 0.85, 0.5)]  # fmt: skip
    assert pick(rows, "A") == row("A", 0.99, 0.4)  # the cheapest of those at 0.95 or more
    assert pick(rows, "B") == row("B", 0.85, 0.5)  # none there: the most reward, then cheaper
    assert pick(rows, "A", reward_floor=0.9) == row("A", 0.9, 0.1)
    with pytest.raises(SimOptionError, match=r"agent='C' has no point in this sweep"):
        pick(rows, "C")


def test_nsga2_search_keeps_its_study_and_resumes(arena: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    table, task = arena
    options = {**_options(arena), "agents": "MC-Gate", "runs": 2, "steps": 120,
               "params": ["gate.on_bits=1.5,2,2.5,2.9", "gate.off_bits=0.25,0.5"]}  # fmt: skip
    out = tmp_path / "search"
    first = sweep(table, task, out, workers=1, search="nsga2", trials=3, **options)  # type: ignore[arg-type]
    assert (out / "study.db").is_file()
    rows = pq.read_table(first.table).to_pylist()
    # MB, the default, and the trials' distinct points (a trial may revisit a point)
    assert 3 <= len(rows) <= 5
    assert first.ran == len(rows)
    said: list[str] = []
    more = sweep(table, task, out, workers=1, search="nsga2", trials=5, on_warning=said.append,
                 **options)  # type: ignore[arg-type]  # fmt: skip
    assert more.ran <= 2  # the three finished trials are not run again
    # said plainly: the rest are new draws, not those an uninterrupted search would have made
    assert said == [
        "resuming MC-Gate's NSGA-II search: its 3 finished trials are kept and the 2 still to "
        "run are drawn anew (the sampler seeded past the kept trials), so its points can differ "
        "from those of an uninterrupted search with the same seed"
    ]
    # seeded past the kept trials: not the first trials' points drawn again in their order
    import optuna

    storage = f"sqlite:///{out / 'study.db'}"
    (name,) = optuna.get_all_study_names(storage)
    params = [t.params for t in optuna.load_study(study_name=name, storage=storage).trials]
    assert params[3:5] != params[0:2]
    assert more.points >= len(rows)
    with pytest.raises(SimOptionError, match=r"search='nsga2' needs params to search"):
        sweep(table, task, out, search="nsga2", **{**options, "params": []})  # type: ignore[arg-type]


def test_a_swapped_table_is_an_input_and_a_busy_folder_is_refused(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    """A point's key holds the digests of the tables the task swaps in: a changed swap table
    runs the points again (it gave stale results before). A second sweep into a folder that
    another holds fails at once, naming the holder."""
    table, _ = arena
    swap = tmp_path / "swap"
    counts = TransitionTable.read(table).counts.copy()
    TransitionTable(counts).write(swap, Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text(
        "steps = 200\ninitial_states = [0, 1]\n[reward]\nstate = 5\nvalue = 1.0\n"
        '[[change]]\nat = 100\ntable = "swap"\n'
    )
    options = {"agents": "MC-EC", "runs": 2, "seed": 0, "cost": "ops", "progress": False}
    first = sweep(table, task, tmp_path / "s", workers=1, **options)  # type: ignore[arg-type]
    assert first.ran == 2  # MB and MC-EC's default
    counts[0, :, :] = 0
    counts[0, :, 2] = 5  # every action from state 0 now leads to 2
    TransitionTable(counts).write(swap, Provenance("transitions", 1))
    again = sweep(table, task, tmp_path / "s", workers=1, **options)  # type: ignore[arg-type]
    assert again.ran == 2
    with (
        folder_lock(tmp_path / "s"),
        pytest.raises(OutputError, match=r"in use by another run \(pid \d+\)"),
    ):
        sweep(table, task, tmp_path / "s", workers=1, **options)  # type: ignore[arg-type]


def test_a_missing_table_is_refused_before_anything_runs(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    _, task = arena
    with pytest.raises(TaskError, match="no table at"):
        sweep(tmp_path / "nowhere", task, tmp_path / "s", agents="MC-EC", runs=1, progress=False)
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("MC-EC:mc.tau=0", "mc.tau must be positive, not 0.0"),
        ("mb.window=0", "mb.window must be positive, not 0"),
        ("mb.window=2.5", "mb.window takes an integer, not 2.5"),
        ("mf.alpha=abc", "mf.alpha takes a number, not 'abc'"),
        ("run.phantom_transition=maybe", "takes true or false, not 'maybe'"),
        ("gate.on_bits=1e400", "gate.on_bits=inf is not a finite number"),
        ("mc.eta=true", "mc.eta takes a number, not True"),
    ],
)
def test_a_value_of_the_wrong_kind_is_refused(text: str, says: str) -> None:
    """Each of these ended in an internal error (a division by zero, a TypeError) or ran."""
    with pytest.raises(SimOptionError, match=re.escape(says)):
        parse_axis(text, preset("paper"))
    assert parse_axis("run.start_state=3", preset("paper")).values == (3,)  # None: an integer
