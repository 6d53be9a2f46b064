"""The compiled engine's MC-Rel, MC-VOI and MC-Gate (metanav.agents.arbiters) against the reference
loop.

test_engine.py compares every tabular agent (these three included) over 20 seeds with the
presets' parameters; here: the same with every parameter of the criteria's records moved off
its default, the ``wall`` cost model under a fake clock, which wrappings the engine refuses, and
the C library functions the kernel shares with CPython.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numba import njit

from metanav.agents.arbiters import Reliability, ValueOfInformation, Watched, information_value
from metanav.agents.base import AgentSetup
from metanav.agents.mb import ModelBased
from metanav.agents.mf import ModelFree
from metanav.agents.params import PRESETS, GateParams, Preset, ReliabilityParams, VOIParams, preset
from metanav.agents.registry import build_agent
from metanav.core.table import TransitionTable
from metanav.sim import kernel
from metanav.sim.engine import ENGINE_ENV, parameters
from metanav.sim.loop import COLUMNS, run_agent
from metanav.sim.task import Change, Task, load_task, read_any_table

CRITERIA = ("MC-Rel", "MC-VOI", "MC-Gate")

#: Every field of the three records, off its default (and a point where each one matters).
MOVED = {
    "reliability": ReliabilityParams(
        rpe_rate=0.35,
        spe_rate=0.1,
        rpe_max=0.8,
        mf_to_mb_a=0.7,
        mf_to_mb_b=3.0,
        mb_to_mf_a=0.9,
        mb_to_mf_b=6.5,
        p_mb_start=0.8,
    ),
    "voi": VOIParams(prior_sd=0.9, variance_rate=0.3, reward_rate=0.1, price=0.4),
    "gate": GateParams(on_bits=0.8, off_bits=0.3),
}

#: The kernel's float index of each field (the engine's mapping, written down once more).
INDEX = {
    ("reliability", "rpe_rate"): kernel.F_REL_RPE_RATE,
    ("reliability", "spe_rate"): kernel.F_REL_SPE_RATE,
    ("reliability", "rpe_max"): kernel.F_REL_RPE_MAX,
    ("reliability", "mf_to_mb_a"): kernel.F_REL_TO_MB_A,
    ("reliability", "mf_to_mb_b"): kernel.F_REL_TO_MB_B,
    ("reliability", "mb_to_mf_a"): kernel.F_REL_TO_MF_A,
    ("reliability", "mb_to_mf_b"): kernel.F_REL_TO_MF_B,
    ("reliability", "p_mb_start"): kernel.F_REL_P_START,
    ("voi", "variance_rate"): kernel.F_VOI_VARIANCE_RATE,
    ("voi", "reward_rate"): kernel.F_VOI_REWARD_RATE,
    ("voi", "price"): kernel.F_VOI_PRICE,
    ("gate", "on_bits"): kernel.F_GATE_ON,
    ("gate", "off_bits"): kernel.F_GATE_OFF,
}
RECORD = {"MC-Rel": "reliability", "MC-VOI": "voi", "MC-Gate": "gate"}


@pytest.fixture(scope="module")
def world(random_tables: Callable[..., TransitionTable]) -> tuple[TransitionTable, Task]:
    """A short task in which the reward moves and a pair is blocked (MF's RPEs and MB's SPEs
    rise again after the change)."""
    task = Task(
        steps=200,
        initial_states=(0, 1),
        reward_state=5,
        changes=(Change(90, move_reward=9), Change(90, block=(3, 4))),
    )
    return random_tables(3), task


def _moved(preset_name: str) -> Preset:
    return preset(preset_name, **MOVED)  # type: ignore[arg-type]


def _both(
    table: TransitionTable,
    task: Task,
    agent: str,
    *,
    rules: Preset,
    seed: int,
    monkeypatch: pytest.MonkeyPatch,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    out = []
    for engine in ("python", "compiled"):
        monkeypatch.setenv(ENGINE_ENV, engine)
        seq = np.random.SeedSequence(seed)
        out.append(run_agent(table, task, agent, preset=rules, cost="ops", seed=seq))
    return out[0], out[1]


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    assert list(a) == list(b) == list(COLUMNS), what
    for name in COLUMNS:
        assert a[name].dtype == b[name].dtype, (what, name)
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), (what, name)


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", CRITERIA)
def test_the_engine_compiles_the_criteria_from_the_literature(agent: str, preset_name: str) -> None:
    rules = PRESETS[preset_name]
    setup = build_agent(agent, 12, 4, rules)
    task = Task(steps=10, initial_states=(0,), reward_state=1)
    compiled = parameters(setup, rules, task, 4)
    assert compiled is not None
    ip = compiled[1]
    code = {"MC-Rel": kernel.RELIABILITY, "MC-VOI": kernel.VOI, "MC-Gate": kernel.GATE}[agent]
    assert ip[kernel.I_CRITERION] == code


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", CRITERIA)
def test_moved_parameters_reach_the_kernel_and_give_the_reference_traces(
    world: tuple[TransitionTable, Task],
    agent: str,
    preset_name: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every field of the criterion's record off its default, through a Preset: each lands at
    its index of the float vector, the traces are the reference's over 6 seeds, and they are
    not the default parameters' traces (the moved values are used, not only carried)."""
    table, task = world
    rules = _moved(preset_name)
    record = RECORD[agent]
    fp, _ = parameters(build_agent(agent, 12, 4, rules), rules, task, 4)  # type: ignore[misc]
    moved = MOVED[record]
    for f in fields(moved):
        if (record, f.name) in INDEX:
            assert fp[INDEX[record, f.name]] == getattr(moved, f.name), f.name
    if record == "voi":
        assert fp[kernel.F_VOI_PRIOR_VAR] == 0.9**2
    if record == "reliability":
        assert fp[kernel.F_REL_TAU] == rules.mc.tau
    if record == "gate":
        assert fp[kernel.F_GATE_FLOOR] == rules.mc.entropy_floor
    mb_wins = mf_wins = 0
    changed = False
    for seed in range(6):
        reference, compiled = _both(
            table, task, agent, rules=rules, seed=seed, monkeypatch=monkeypatch
        )
        _assert_same(reference, compiled, f"{agent} {preset_name} seed {seed}")
        mb_wins += int((compiled["winner"] == "MB").sum())
        mf_wins += int((compiled["winner"] == "MF").sum())
        default = run_agent(
            table, task, agent, preset=preset_name, cost="ops", seed=np.random.SeedSequence(seed)
        )
        changed |= not np.array_equal(default["p_mb"], compiled["p_mb"])
    assert mb_wins > 0 and mf_wins > 0  # the criterion arbitrates: both branches are compared
    assert changed


@pytest.mark.parametrize("preset_name", ["paper", "public-code"])
@pytest.mark.parametrize("agent", CRITERIA)
def test_wall_cost_decisions_equal_the_reference_under_a_fake_clock(
    world: tuple[TransitionTable, Task],
    agent: str,
    preset_name: str,
    wall_runs: Callable[..., tuple[Any, Any]],
) -> None:
    """MC-VOI weighs the filtered times: with the same (fake) readings, the same decisions."""
    table, task = world
    for seed in range(3):
        tick = 700 + 100 * seed
        reference, compiled = wall_runs(table, task, agent, preset_name, seed=seed, tick=tick)
        _assert_same(reference, compiled, f"{agent} {preset_name} seed {seed}")


def test_the_engine_refuses_what_it_does_not_model() -> None:
    """Watched around another MB, or reporting to another criterion; MC-VOI over another MF;
    MC-Rel without Watched (it would observe nothing): the Python loop runs them."""
    rules = PRESETS["paper"]
    task = Task(steps=10, initial_states=(0,), reward_state=1)
    mf, mb, other_mb = ModelFree(12, 4), ModelBased(12, 4), ModelBased(12, 4)
    rel = Reliability(rules.reliability, tau=rules.mc.tau)
    assert parameters(AgentSetup((Watched(mf, mb, rel), mb), rel), rules, task, 4) is not None
    assert parameters(AgentSetup((Watched(mf, other_mb, rel), mb), rel), rules, task, 4) is None
    another = Reliability(rules.reliability, tau=rules.mc.tau)
    assert parameters(AgentSetup((Watched(mf, mb, another), mb), rel), rules, task, 4) is None
    assert parameters(AgentSetup((mf, mb), rel), rules, task, 4) is None
    voi = ValueOfInformation(ModelFree(12, 4), 12, rules.voi)
    assert parameters(AgentSetup((Watched(mf, mb, voi), mb), voi), rules, task, 4) is None


@njit(cache=False)
def _libm(x: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty((3, x.shape[0]))
    for i in range(x.shape[0]):
        out[0, i] = math.erfc(x[i])
        out[1, i] = math.exp(x[i])
        out[2, i] = math.log(abs(x[i]) + 1e-300)
    return out


def test_compiled_erfc_exp_log_are_cpythons() -> None:
    """The kernel's math.erfc / exp / log are the C library's; CPython's must be the same
    functions (a CPython built with its own erfc would make MC-VOI differ: this test says so)."""
    libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
    libm.erfc.restype, libm.erfc.argtypes = ctypes.c_double, [ctypes.c_double]
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0.0, 3.0, 20_000), rng.uniform(-30.0, 30.0, 10_000)])
    compiled = _libm(x)
    values = x.tolist()
    assert compiled[0].tolist() == [math.erfc(v) for v in values]
    assert compiled[0, :2000].tolist() == [libm.erfc(v) for v in values[:2000]]
    assert compiled[1].tolist() == [math.exp(v) for v in values]
    assert compiled[2].tolist() == [math.log(abs(v) + 1e-300) for v in values]


@pytest.mark.parametrize(
    ("mu", "var"),
    [
        ([1.0, 0.5, 0.25, 0.0], [0.25, 0.25, 0.25, 0.25]),
        ([0.3, 0.7, 0.7, 0.1], [0.04, 0.5, 0.01, 0.2]),  # a tie for the best
        ([0.2, 0.2, 0.2, 0.2], [0.1, 0.0, 0.3, 0.0]),  # all tied, some sd = 0
        ([0.9, 0.1, 0.4, 0.4], [0.0, 0.0, 0.0, 0.0]),  # nothing to learn: 0
        ([0.5], [0.3]),  # one action: its gap is to itself
        ([5.0, -3.0, 0.0, 1.0], [1e-6, 1e-4, 2.0, 1e-9]),  # tails far out
    ],
)
def test_compiled_information_gain_is_the_references(mu: list[float], var: list[float]) -> None:
    m, v = np.array(mu), np.array(var)
    expected = float(information_value(m, np.sqrt(v)).max())
    assert kernel._information_gain(m, v) == expected


def test_compiled_criteria_equal_the_reference_on_the_real_arena(
    shared_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper's arena and task (its table swap at the change), 400 actions past it."""
    table = read_any_table(shared_data / "realisticNavWorld.json")
    task = load_task(
        Path(__file__).resolve().parents[2] / "data" / "tasks" / "paper_real_arena.toml"
    )
    for preset_name in PRESETS:
        for agent in CRITERIA:
            out = []
            for engine in ("python", "compiled"):
                monkeypatch.setenv(ENGINE_ENV, engine)
                seq = np.random.SeedSequence(1)
                out.append(
                    run_agent(
                        table, task, agent, preset=preset_name, cost="ops", seed=seq, steps=2000
                    )
                )
            _assert_same(out[0], out[1], f"{agent} {preset_name}")
