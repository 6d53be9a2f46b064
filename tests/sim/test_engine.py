"""The compiled engine against the reference loop: identical traces, and which runs it takes."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numba import njit

from metanav.agents.base import AgentSetup
from metanav.agents.criteria import EntropyAndCost, SingleExpert
from metanav.agents.mb import ModelBased
from metanav.agents.mf import ModelFree
from metanav.agents.params import PRESETS, MCParams, preset
from metanav.agents.registry import AGENTS, build_agent
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.sim import kernel
from metanav.sim.engine import ENGINE_ENV, compiled_run, parameters
from metanav.sim.errors import SimError
from metanav.sim.loop import COLUMNS, NOT_MEASURED, run_agent
from metanav.sim.native import log_loop, ufunc_log
from metanav.sim.task import Change, Task, load_task, read_any_table

#: The paper's five tabular agents: what the compiled engine runs.
TABULAR = tuple(a for a in AGENTS if not a.startswith("DQN"))


@pytest.fixture(scope="module")
def world(
    tmp_path_factory: pytest.TempPathFactory, random_tables: Callable[..., TransitionTable]
) -> tuple[TransitionTable, Task]:
    """A table and a task with every kind of change: the reward moves, a block, a table swap."""
    swap = tmp_path_factory.mktemp("swap")
    random_tables(7).write(swap, Provenance("transitions", 1))
    task = Task(
        steps=250,
        initial_states=(0, 1),
        reward_state=5,
        changes=(
            Change(100, move_reward=9),
            Change(100, block=(3, 4)),
            Change(180, table=swap),
        ),
    )
    return random_tables(3), task


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    assert list(a) == list(b) == list(COLUMNS), what
    for name in COLUMNS:
        assert a[name].dtype == b[name].dtype, (what, name)
        nan_ok = a[name].dtype.kind == "f"
        assert np.array_equal(a[name], b[name], equal_nan=nan_ok), (what, name)


def _both(
    table: TransitionTable,
    task: Task,
    agent: str,
    *,
    preset_name: str,
    seed: int,
    monkeypatch: pytest.MonkeyPatch,
    steps: int | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    run = {
        "preset": preset_name,
        "cost": "ops",
        "seed": np.random.SeedSequence(seed),
        "steps": steps,
    }
    monkeypatch.setenv(ENGINE_ENV, "python")
    reference = run_agent(table, task, agent, **run)  # type: ignore[arg-type]
    monkeypatch.setenv(ENGINE_ENV, "compiled")
    run["seed"] = np.random.SeedSequence(seed)
    compiled = run_agent(table, task, agent, **run)  # type: ignore[arg-type]
    return reference, compiled


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", TABULAR)
def test_compiled_traces_equal_the_reference_over_20_seeds(
    world: tuple[TransitionTable, Task],
    agent: str,
    preset_name: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    table, task = world
    rewards = 0.0
    for seed in range(20):
        reference, compiled = _both(
            table, task, agent, preset_name=preset_name, seed=seed, monkeypatch=monkeypatch
        )
        _assert_same(reference, compiled, f"{agent} {preset_name} seed {seed}")
        rewards += float(compiled["reward"].sum())
    assert rewards > 0  # the runs reach the goal: the rewarded paths are compared too


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", TABULAR)
def test_interpreted_planner_gives_the_compiled_traces(
    world: tuple[TransitionTable, Task], agent: str, preset_name: str
) -> None:
    """A short run's Python loop with MB's sweeps as plain Python: the same doubles."""
    table, task = world
    for seed in range(5):
        runs = [
            run_agent(
                table,
                task,
                agent,
                preset=preset_name,
                cost="ops",
                seed=np.random.SeedSequence(seed),
                planner=planner,
            )
            for planner in ("interpreted", "compiled")
        ]
        _assert_same(*runs, f"{agent} {preset_name} seed {seed}")


def test_interpreted_sweeps_equal_the_compiled_ones() -> None:
    """Value iteration on random rows, both sweep orders: the same Q and backups."""
    from metanav.agents.mb import _sweeps, compiled_sweeps

    rng = np.random.default_rng(11)
    for trial in range(40):
        n_states, n_actions, width = 9, 4, 3
        succ = rng.integers(0, n_states, (n_states * n_actions, width))
        prob = rng.dirichlet(np.ones(width), n_states * n_actions)
        used = rng.integers(1, width + 1, n_states * n_actions)
        for p, u in enumerate(used):
            prob[p, u:] = 0.0
        pairs = np.sort(rng.choice(n_states * n_actions, 20, replace=False)).astype(np.int64)
        args = (
            succ.astype(np.int64),
            prob,
            used.astype(np.int64),
            rng.random(n_states),
            rng.random(n_states * n_actions) * (trial % 2),
            pairs,
            pairs // n_actions,
            0.9,
            1e-6,
            0 if trial % 3 else 50,
            trial % 4 < 2,
        )
        q_plain, q_fast = (np.ones((n_states, n_actions)) for _ in range(2))

        def scratch(n: int = n_states) -> tuple[np.ndarray, np.ndarray]:
            return np.empty(n), np.zeros(n + 1, dtype=np.int64)

        assert (
            _sweeps(q_plain, *args, *scratch()) == compiled_sweeps()(q_fast, *args, *scratch()) > 20
        )
        assert np.array_equal(q_plain, q_fast)


def test_compiled_traces_equal_the_reference_on_the_real_arena(
    shared_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper's arena and task (its table swap at the change), 400 actions past it."""
    table = read_any_table(shared_data / "realisticNavWorld.json")
    root = Path(__file__).resolve().parents[2]
    task = load_task(root / "data" / "tasks" / "paper_real_arena.toml")
    for preset_name in PRESETS:
        for agent in ("MB", "MC-EC", "MC-Rnd"):
            reference, compiled = _both(
                table,
                task,
                agent,
                preset_name=preset_name,
                seed=0,
                monkeypatch=monkeypatch,
                steps=2000,
            )
            _assert_same(reference, compiled, f"{agent} {preset_name}")


def test_the_engine_takes_ops_runs_of_the_paper_agents_and_nothing_else(
    world: tuple[TransitionTable, Task],
) -> None:
    table, task = world
    rules = PRESETS["paper"]

    def streams() -> dict[str, np.random.Generator]:
        return {
            f"{n}_rng": np.random.default_rng(i) for i, n in enumerate(("world", "decide", "mc"))
        }

    setup = build_agent("MC-EC", table.n_states, table.n_actions, rules)
    ran = compiled_run(table, task, setup, rules, cost="ops", n_steps=50, **streams())
    assert ran is not None and (ran["cost_ns"] == NOT_MEASURED).all()
    dqn_like = AgentSetup((ModelFree(12, 4),), SingleExpert(0, "MF"))
    assert compiled_run(table, task, dqn_like, rules, cost="ops", n_steps=50, **streams()) is None
    # a custom expert pair, an unscaled criterion under a scaled preset: the Python loop
    mf, mb = ModelFree(12, 4), ModelBased(12, 4)
    assert parameters(AgentSetup((mb, mf), setup.criterion), rules, task, 4) is None
    unscaled = EntropyAndCost(0, 4, scaled=False)
    assert parameters(AgentSetup((mf, mb), unscaled), rules, task, 4) is None
    # ... but the same criterion with a preset that says unscaled is compiled
    eq7 = preset("paper", mc=MCParams(scaled=False))
    assert parameters(AgentSetup((mf, mb), unscaled), eq7, task, 4) is not None


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", ["MC-EC", "MC-Rnd", "MB"])
def test_wall_cost_decisions_equal_the_reference_under_a_fake_clock(
    world: tuple[TransitionTable, Task],
    agent: str,
    preset_name: str,
    wall_runs: Callable[..., tuple[Any, Any]],
) -> None:
    """Under cost "wall" the MC filters clock readings: with the same (fake) readings, the same
    decisions, and the same measured columns (the clock is read where the loop reads it)."""
    table, task = world
    for seed in range(5):
        tick = 700 + 100 * seed  # the public code's 1 us resolution truncates some readings
        reference, compiled = wall_runs(table, task, agent, preset_name, seed=seed, tick=tick)
        _assert_same(reference, compiled, f"{agent} {preset_name} seed {seed}")
        assert (compiled["cost_ns"] >= tick).all()


def test_wall_cost_runs_are_timed_in_the_engine(world: tuple[TransitionTable, Task]) -> None:
    table, task = world
    out = run_agent(table, task, "MB", cost="wall", seed=np.random.SeedSequence(0), steps=50)
    assert (out["cost_ns"] > 0).all()  # the monotonic clock around each compiled inference
    assert (out["mc_ns"] >= 0).all() and (out["learn_ns"] >= 0).all()
    assert (out["cost_ops"][1:] > 0).all()  # nothing to back up before the first step


def test_engine_off_by_environment(
    world: tuple[TransitionTable, Task], monkeypatch: pytest.MonkeyPatch
) -> None:
    table, task = world
    rules = PRESETS["paper"]
    setup = build_agent("MB", table.n_states, table.n_actions, rules)
    monkeypatch.setenv(ENGINE_ENV, "python")
    rng = np.random.default_rng(0)
    run = compiled_run(
        table, task, setup, rules, cost="ops", n_steps=5, world_rng=rng, decide_rng=rng, mc_rng=rng
    )
    assert run is None


def test_numpy_log_loop_is_numpys_log() -> None:
    @njit
    def logs(loop: np.ndarray, x: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
        out = np.empty_like(x)
        ufunc_log(loop, x, out)
        return out

    x = np.random.default_rng(0).random(20_000) ** 5
    for n in (1, 3, 16, 20_000):
        assert np.array_equal(logs(log_loop(), x[:n].copy()), np.log(x[:n]))


def test_a_numpy_without_the_log_loop_is_named_in_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    from metanav.sim import native

    class NoLoop:  # np.log as a numpy without NEP 43's private calls would have it
        pass

    monkeypatch.setattr(native, "_KEEP", [])
    monkeypatch.setattr(native.np, "log", NoLoop())
    with pytest.raises(SimError, match=r"numpy .* does not give its log loop to compiled code"):
        native.log_loop()


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 15, 16, 17, 100, 128, 129, 300])
def test_pairwise_sum_is_numpys(n: int) -> None:
    a = np.random.default_rng(n).random(n) * 10.0 ** np.random.default_rng(n + 1).integers(-8, 8, n)
    assert kernel._pairwise(a, 0, n) == a.sum()


def test_python_sum_of_floats() -> None:
    w = np.array([1e16, 1.0, -1e16, 3.0])
    # left to right (CPython <= 3.11): 1e16 + 1 is lost
    assert kernel._py_sum(w, 4, False) == 3.0
    # Neumaier-compensated (CPython >= 3.12): the 1 is kept
    assert kernel._py_sum(w, 4, True) == 4.0
    assert kernel._py_sum(w, 4, sys.version_info >= (3, 12)) == sum(w.tolist())
