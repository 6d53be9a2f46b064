"""Replications: determinism across workers and on Dask, the seed scheme, the partitioned,
atomic traces with their provenance, and the CLI (its one-line errors included)."""

from __future__ import annotations

import importlib
import inspect
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.core.errors import OptionError
from metanav.core.provenance import InputFile, Provenance
from metanav.core.schemas import TRACES
from metanav.core.table import TransitionTable
from metanav.core.traces import read_traces, read_traces_provenance
from metanav.sim.errors import SimError, SimOptionError
from metanav.sim.replicate import replicate, run_seed

# `sim` re-exports the function `replicate`, which hides the submodule of the same name.
replicate_module = importlib.import_module("metanav.sim.replicate")

STEPS = 150


@pytest.fixture(scope="module")
def arena(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A six-state table (every pair tried, random counts) and a task moving the reward."""
    root = tmp_path_factory.mktemp("arena")
    rng = np.random.default_rng(11)
    counts = rng.integers(0, 4, size=(6, 8, 6))
    counts[np.arange(6), :, np.arange(6)] += 1  # every pair has an outcome
    TransitionTable(counts).write(root / "table", Provenance("transitions", 1))
    task = root / "task.toml"
    task.write_text(
        "steps = 400\ninitial_states = [0, 1]\n[reward]\nstate = 5\nvalue = 1.0\n"
        "[[change]]\nat = 80\nmove_reward = 3\n"
    )
    return root / "table", task


def _run(arena: tuple[Path, Path], out: Path, **options: object) -> pd.DataFrame:
    table, task = arena
    settings: dict[str, object] = {
        "agents": "MF,MB,MC-EC",
        "runs": 2,
        "steps": STEPS,
        "seed": 5,
        "cost": "ops",
        "workers": 1,
        "progress": False,
    }
    settings.update(options)
    replicate(table, task, out, **settings)  # type: ignore[arg-type]
    frame = read_traces(out / "traces.parquet")
    return frame.sort_values(["agent", "run", "step"], ignore_index=True)


def test_same_seed_same_traces_whatever_the_workers(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    # short enough to run here with MB's sweeps interpreted; the other in two workers, compiled
    one = _run(arena, tmp_path / "one", workers=1)
    two = _run(arena, tmp_path / "two", workers=2, planner="compiled")
    assert len(one) == 3 * 2 * STEPS
    pd.testing.assert_frame_equal(one, two)
    assert one["cost_ns"].isna().all()  # not measured under the ops model
    assert (one.loc[one["agent"] == "MF", "cost_ops"] == 1).all()  # a read of Q
    assert one.loc[one["agent"] == "MB", "cost_ops"].sum() > 2 * STEPS  # value iteration
    other = _run(arena, tmp_path / "other", seed=6)
    assert not one["action"].equals(other["action"])


def test_same_traces_on_a_dask_cluster(arena: tuple[Path, Path], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    local = _run(arena, tmp_path / "local")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        on_dask = _run(arena, tmp_path / "dask", scheduler=cluster.scheduler_address)
    pd.testing.assert_frame_equal(local, on_dask)
    parameters = read_traces_provenance(tmp_path / "dask" / "traces.parquet").parameters
    assert parameters["scheduler"] == cluster.scheduler_address


def test_a_runs_trace_does_not_depend_on_the_other_runs(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    alone = _run(arena, tmp_path / "alone", agents="MC-EC", runs=1)
    more = _run(arena, tmp_path / "more", agents="MB,MC-EC,MF", runs=3)
    same = more[(more["agent"] == "MC-EC") & (more["run"] == 0)].reset_index(drop=True)
    pd.testing.assert_frame_equal(alone, same)
    assert run_seed(5, 2, "MC-EC").spawn_key == (2, 2)
    assert run_seed(5, 2, "MC-EC").generate_state(2).tolist() == (
        np.random.SeedSequence(5, spawn_key=(2, 2)).generate_state(2).tolist()
    )


def test_traces_are_partitioned_by_agent_and_row_grouped_by_run(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    _run(arena, tmp_path, runs=3)
    traces = tmp_path / "traces.parquet"
    dataset = ds.dataset(traces, format="parquet", partitioning="hive")
    fragments = list(dataset.get_fragments(filter=ds.field("agent") == "MB"))
    assert [Path(f.path).parent.name for f in fragments] == ["agent=MB"]
    assert pq.ParquetFile(fragments[0].path).num_row_groups == 3  # one per run, in order
    mb = read_traces(traces, agents=["MB"], runs=[1])
    assert set(mb["agent"]) == {"MB"} and set(mb["run"]) == {1} and len(mb) == STEPS
    assert list(mb.columns) == TRACES.arrow.names
    assert (mb["seed"] == 5).all() and (mb["winner"] == "MB").all()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_provenance_names_inputs_parameters_and_seed_scheme(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    table, task = arena
    _run(arena, tmp_path)
    provenance = read_traces_provenance(tmp_path / "traces.parquet")
    assert provenance.schema == "traces"
    sha = {Path(i.path).name: i.sha256 for i in provenance.inputs}
    assert sha["task.toml"] == InputFile.of(task).sha256
    assert sha["transitions.parquet"] == InputFile.of(table / "transitions.parquet").sha256
    p = provenance.parameters
    assert (p["seed"], p["runs"], p["steps"], p["preset"], p["cost"]) == (
        5,
        2,
        STEPS,
        "paper",
        "ops",
    )
    assert p["change_steps"] == [80] and p["agent_index"] == {"MF": 0, "MB": 1, "MC-EC": 2}
    assert "spawn_key=(run, agent_names().index(agent))" in p["seed_scheme"]
    assert provenance.summary["rows"] == 3 * 2 * STEPS
    assert provenance.summary["cpu_seconds_runs"] > 0
    # 900 actions of at most 200 each, under "ops": interpreted, in this process
    assert (p["planner"], p["workers"]) == ("interpreted", 1)


def test_a_short_replication_imports_no_numba(arena: tuple[Path, Path], tmp_path: Path) -> None:
    table, task = arena
    code = (
        "import sys; from pathlib import Path; from metanav.sim.replicate import replicate\n"
        f"replicate(Path({str(table)!r}), Path({str(task)!r}), Path({str(tmp_path)!r}),"
        " agents='MF,MB,MC-EC', runs=1, steps=100, cost='ops', progress=False)\n"
        "print('numba' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
    assert read_traces_provenance(tmp_path / "traces.parquet").parameters["planner"] == (
        "interpreted"
    )


@pytest.mark.parametrize(
    ("cost", "runs", "steps", "expected"),
    [
        ("ops", 1, 200, "interpreted"),
        ("ops", 1, 201, "compiled"),  # too long a run: MB's backups grow with what it knows
        ("ops", 5, 200, "interpreted"),  # 1000 actions in all
        ("ops", 6, 200, "compiled"),
        ("wall", 1, 10, "compiled"),  # the costs measured are the compiled inference's
    ],
)
def test_choose_planner(cost: str, runs: int, steps: int, expected: str) -> None:
    assert replicate_module.choose_planner(cost, runs, 1, steps) == expected


def test_a_failed_replication_leaves_the_old_traces(
    arena: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = _run(arena, tmp_path)
    calls = []
    real = replicate_module.run_agent

    def failing(*args: object, **kwargs: object) -> dict[str, np.ndarray]:
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("worker died")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(replicate_module, "run_agent", failing)
    with pytest.raises(RuntimeError, match="worker died"):
        _run(arena, tmp_path, seed=9)
    pd.testing.assert_frame_equal(
        before,
        read_traces(tmp_path / "traces.parquet").sort_values(
            ["agent", "run", "step"], ignore_index=True
        ),
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traces.parquet"]


def test_cli_replicate_then_figures(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = arena
    out = tmp_path / "out"
    code = main(
        [
            "replicate",
            str(table),
            "--task",
            str(task),
            "-o",
            str(out),
            "--runs",
            "2",
            "--steps",
            str(STEPS),
            "--cost",
            "ops",
            "--workers",
            "1",
            "--seed",
            "3",
        ]
    )
    assert code == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert f"{4 * 2 * STEPS} steps of 8 runs (2 x 4 agents) in" in err
    assert "s CPU in the runs)" in err
    assert "MC-Rnd" in (out / "summary.md").read_text()
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    # No cost.png in seconds under the ops model; the map from the inferred layout.
    assert figures == [
        "cost.png",
        "figure3.png",
        "map.png",
        "reward.png",
        "selection.png",
        "single_runs.png",
    ]
    (out / "figures" / "reward.png").unlink()
    assert main(["figures", str(out), "--summary"]) == 0
    assert (out / "figures" / "reward.png").exists()


@pytest.mark.parametrize(
    "case",
    [
        ("--agents", "MF,XX", r"^error: --agents 'MF,XX': unknown agent 'XX'; choose from MF, MB"),
        ("--preset", "papr", r"^error: --preset 'papr' must be one of paper, public-code$"),
        ("--cost", "cpu", r"^error: --cost 'cpu' must be one of wall, ops \(the inference cost"),
        ("--runs", "0", r"^error: --runs 0 must be at least 1$"),
        ("--steps", "0", r"^error: --steps 0 must be an integer >= 1 \(the actions of a run\)$"),
    ],
)
def test_cli_one_line_errors(
    arena: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    case: tuple[str, str, str],
) -> None:
    option, value, message = case
    table, task = arena
    code = main(["replicate", str(table), "--task", str(task), "-o", str(tmp_path), option, value])
    err = capsys.readouterr().err
    assert code == 1
    assert err.count("\n") == 1
    assert re.match(message, err)
    assert not list(tmp_path.iterdir())


def test_cli_missing_table(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, task = arena
    code = main(["replicate", str(tmp_path / "nope"), "--task", str(task), "-o", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1
    assert err.startswith(f"error: no table at {str(tmp_path / 'nope')!r}")


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"runs": 0}, r"^runs=0 must be at least 1$"),
        ({"seed": -1}, r"^seed=-1 must be a non-negative integer below 2\*\*63$"),
        ({"workers": 0}, r"^workers=0 must be at least 1$"),
        ({"agents": "MF,MF"}, r"^agents='MF,MF' lists an agent twice; name each agent once$"),
        ({"agents": ""}, r"^agents='' names no agent; choose from MF, MB"),
        ({"steps": 0}, r"^steps=0 must be an integer >= 1"),
    ],
)
def test_bad_arguments_name_the_argument(
    arena: tuple[Path, Path], tmp_path: Path, options: dict[str, object], message: str
) -> None:
    with pytest.raises(SimError, match=message) as err:
        _run(arena, tmp_path, **options)
    assert isinstance(err.value, OptionError) and err.value.argument == next(iter(options))


def test_scheduler_without_dask_says_how_to_install(
    arena: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if absent
    with pytest.raises(
        SimError,
        match=r"^scheduler='tcp://127.0.0.1:1' needs dask.distributed, "
        r".*install it with `pip install 'metanav\[dask\]'`$",
    ):
        _run(arena, tmp_path, scheduler="tcp://127.0.0.1:1")


def test_cli_figures_without_traces(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["figures", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err == (
        f"error: no traces at {str(tmp_path / 'traces.parquet')!r}; run `metanav replicate` "
        "into that folder first\n"
    )


def test_cli_default_agents_are_the_papers_four() -> None:
    from metanav.agents.registry import PAPER_AGENTS
    from metanav.cli import replicate as cli_replicate

    default = inspect.signature(cli_replicate.replicate_command).parameters["agents"].default
    assert default == ",".join(PAPER_AGENTS) == "MF,MB,MC-EC,MC-Rnd"
    # The names come from the registry, which imports neither numba nor torch to give them.
    code = "import sys, metanav.cli; print(sorted({'numba', 'torch'} & set(sys.modules)))"
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_cli_default_window_shortens_to_a_short_run(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = arena
    argv = ["replicate", str(table), "--task", str(task), "--steps", "10", "--runs", "1"]
    argv += ["--agents", "MF,MB", "--cost", "ops", "--no-figures", "-o", str(tmp_path / "out")]
    # the task's change at 80 lies past a 10-step run: cut short, said in one line
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.startswith("warning: --steps 10 cuts the task ")
    assert err.splitlines()[0].endswith("its change move_reward at step 80 is left out")
    short = tmp_path / "short.toml"
    short.write_text("steps = 10\ninitial_states = [0, 1]\n[reward]\nstate = 5\nvalue = 1.0\n")
    argv[3] = str(short)
    assert main(argv) == 0, capsys.readouterr().err
    capsys.readouterr()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["phases"]["window"] == 10  # the default 50, shortened to the run
    # asked for, a window longer than the run is refused before any run
    assert main([*argv, "-o", str(tmp_path / "other"), "--window", "11"]) == 1
    assert capsys.readouterr().err == (
        "error: --window 11 is longer than a run (10 steps); choose at most 10\n"
    )


def test_a_short_replication_runs_here_unless_workers_are_given(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    # 3 agents x 2 runs x 150 steps (900 actions): the cores' workers would cost more
    _run(arena, tmp_path / "auto", workers=None, cost="wall")
    auto = read_traces_provenance(tmp_path / "auto" / "traces.parquet").parameters
    assert (auto["workers"], auto["planner"]) == (1, "compiled")  # wall: always compiled
    _run(arena, tmp_path / "asked", workers=2, cost="wall")
    asked = read_traces_provenance(tmp_path / "asked" / "traces.parquet").parameters
    assert asked["workers"] == 2


def test_a_worker_whose_parent_is_already_gone_ends_at_once() -> None:
    """Issue 26, item 3: the parent's pid is given at spawn; a worker started by a parent that
    died meanwhile (re-parented to another process) ends instead of living on."""
    import sys

    def worker(parent: str) -> subprocess.CompletedProcess[str]:
        code = (
            "import os\nfrom metanav.sim.replicate import _die_with_parent\n"
            f"_die_with_parent({parent})\n"
        )
        return subprocess.run([sys.executable, "-c", code + "print('alive')\n"], check=False,
                              capture_output=True, text=True, timeout=60,
                              cwd=Path(__file__).resolve().parents[2])  # fmt: skip

    gone = worker("os.getppid() + 99999")
    assert gone.returncode == 1 and "alive" not in gone.stdout
    here = worker("os.getppid()")
    assert here.returncode == 0 and "alive" in here.stdout


def test_a_request_too_large_for_the_machine_is_refused_before_any_run(tmp_path: Path) -> None:
    from metanav.sim.budget import TRACE_BYTES_PER_ROW, check_request

    # 10^20 runs of 6400 steps: about 1.2e25 bytes of traces, on no disk
    with pytest.raises(SimOptionError, match=r"^runs=10{20}: .* of traces, and '.*' has .* free"):
        check_request(10**20, 1, 6400, 1, tmp_path / "out")
    # 10^11 steps: 10^11 x 8 bytes x each column, per run: in no machine's half memory
    with pytest.raises(SimOptionError, match=r"^steps=100000000000: a run of that length holds"):
        check_request(1, 1, 10**11, 1, tmp_path / "out")
    check_request(100, 4, 6400, 2, tmp_path / "out")  # make replicate's: fits
    assert TRACE_BYTES_PER_ROW * 100 * 4 * 6400 < 100e6


def test_a_table_that_claims_states_its_transitions_never_reach_is_warned_of(
    tmp_path: Path,
) -> None:
    from metanav.core.provenance import Provenance
    from metanav.core.table import TransitionTable

    counts = np.zeros((300, 2, 300), dtype=np.int64)
    counts[0, :, 1] = counts[1, :, 2] = counts[2, :, 0] = 1  # 3 states used of 300 claimed
    TransitionTable(counts).write(tmp_path / "t", Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text("steps = 20\ninitial_states = [0]\n\n[reward]\nstate = 2\nvalue = 1.0\n")
    said: list[str] = []
    replicate(tmp_path / "t", task, tmp_path / "rep", agents="MF", runs=1, cost="ops",
              workers=1, on_warning=said.append)  # fmt: skip
    assert said[0] == (
        "the table claims 300 states but only 3 appear in its transitions; the runs hold and "
        "sweep all of them (check the table's n_states)"
    )
