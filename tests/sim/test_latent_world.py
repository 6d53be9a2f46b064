"""The simulator on a model with a hidden state: a hand-built world whose path is known, the
compiled engine against the reference loop, blocks over hidden states, and the model file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metanav.core.errors import ModelError, SchemaError
from metanav.core.model import MODEL_FILE, LatentModel, read_model
from metanav.core.provenance import InputFile, Provenance
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.pipeline.transitions.models import Chains, fit, latent_counts
from metanav.sim.engine import ENGINE_ENV
from metanav.sim.errors import SimError
from metanav.sim.loop import run_agent
from metanav.sim.task import Change, Task
from metanav.sim.world import World


def _corridor() -> tuple[TransitionTable, LatentModel]:
    """States 0 - 1 - 2 in a row, one action that carries on in the direction of travel.

    The map's table (first order) cannot tell which way the robot goes from 1: half and half.
    The model's hidden state (entry side, state) can: entered 1 from 0 it goes on to 2, entered
    from 2 it goes on to 0. Hidden states: 0, 1, 2 (no context), 3 = (0, 1), 4 = (1, 2),
    5 = (2, 1), 6 = (1, 0).
    """
    table_counts = np.zeros((3, 1, 3), dtype=np.int64)
    table_counts[0, 0, 1] = table_counts[2, 0, 1] = 2
    table_counts[1, 0, 0] = table_counts[1, 0, 2] = 1
    hidden = np.zeros((7, 1, 7), dtype=np.int64)
    hidden[0, 0, 3] = 1  # 0 -> 1, entered from 0
    hidden[1, 0, 4] = hidden[1, 0, 6] = 1  # no history: either way
    hidden[2, 0, 5] = 1
    hidden[3, 0, 4] = 1  # (0, 1) -> 2
    hidden[4, 0, 5] = 1  # (1, 2) -> 1 (bounces back)
    hidden[5, 0, 6] = 1  # (2, 1) -> 0
    hidden[6, 0, 3] = 1  # (1, 0) -> 1
    observe = np.array([0, 1, 2, 1, 2, 1, 0])
    context = np.array([-1, -1, -1, 0, 1, 2, 1])
    model = LatentModel("entry", TransitionTable(hidden), observe, context, 3)
    return TransitionTable(table_counts), model


def _task(steps: int = 12, **extra: object) -> Task:
    return Task(steps=steps, initial_states=(0,), reward_state=2, reward_value=1.0, **extra)  # type: ignore[arg-type]


def test_the_world_steps_on_the_hidden_state_and_shows_the_map_state() -> None:
    table, model = _corridor()
    world = World(table, _task(), np.random.default_rng(0), model=model)
    assert world.state == 0
    path = [world.step(0) for _ in range(8)]
    # 0 -> 1 -> 2 (paid) -> reset to 0 -> 1 -> 2 (paid) -> 0 -> 1: never back from 1 to 0
    assert [s.next_state for s in path] == [1, 2, 0, 1, 2, 0, 1, 2]
    assert [s.reward for s in path] == [0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]
    assert [s.reset for s in path] == [False, False, True, False, False, True, False, False]


def test_a_block_removes_the_hidden_transitions_between_the_two_states() -> None:
    table, model = _corridor()
    task = _task(changes=(Change(at=0, block=(1, 2)),))
    world = World(table, task, np.random.default_rng(0), model=model)
    # 0 -> 1 (entered from 0); 1 -> 2 is gone: the pair is untried now, the robot stays
    assert [world.step(0).next_state for _ in range(3)] == [1, 1, 1]


def test_a_model_of_another_map_or_a_table_swap_is_refused(tmp_path: Path) -> None:
    table, model = _corridor()
    other = TransitionTable(np.ones((4, 1, 4), dtype=np.int64))
    with pytest.raises(SimError, match=r"the entry model has 3 states .* the table 4"):
        World(other, _task(), np.random.default_rng(0), model=model)
    table.write(tmp_path, Provenance("transitions", 1))
    swap = _task(changes=(Change(at=5, table=tmp_path / TABLE_FILE),))
    with pytest.raises(SimError, match=r"swaps in a whole table, which the entry model cannot run"):
        World(table, swap, np.random.default_rng(0), model=model)
    with pytest.raises(SimError, match="not Markov in the map's states"):
        World(table, _task(), np.random.default_rng(0), model=model).probabilities()


def _random_model(seed: int) -> tuple[TransitionTable, LatentModel]:
    rng = np.random.default_rng(seed)
    n_states, n_actions, n = 8, 4, 3000
    states = [0]
    for _ in range(n):
        states.append(int((states[-1] + rng.integers(-1, 3)) % n_states))
    s = np.asarray(states[:-1])
    fresh = np.zeros(n, dtype=np.bool_)
    fresh[0] = True
    chains = Chains(s, rng.integers(0, n_actions, n), np.asarray(states[1:]), fresh,
                    np.zeros(n, dtype=np.int64))  # fmt: skip
    fitted = fit(chains, "prev-state", n_states, n_actions, kappa=2, beta=1)
    counts, observe, context = latent_counts(fitted)
    model = LatentModel("prev-state", TransitionTable(counts), observe, context, n_states, 2, 1)
    return TransitionTable(fitted.n1), model


@pytest.mark.parametrize("agent", ["MC-EC", "MB", "MF", "MC-Rnd"])
def test_the_engine_runs_a_model_as_the_reference_loop_does(
    agent: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    table, model = _random_model(3)
    task = Task(steps=400, initial_states=(0, 4), reward_state=6, reward_value=1.0,
                changes=(Change(at=200, block=(2, 3)),))  # fmt: skip
    runs = {}
    for engine in ("compiled", "python"):
        monkeypatch.setenv(ENGINE_ENV, engine)
        runs[engine] = run_agent(
            table, task, agent, cost="ops", seed=np.random.SeedSequence(11), model=model
        )
    for column in ("state", "action", "next_state", "reward", "winner", "cost_ops", "p_mb"):
        np.testing.assert_array_equal(runs["compiled"][column], runs["python"][column])
    # the model changes the run: the table alone gives another trace
    plain = run_agent(table, task, agent, cost="ops", seed=np.random.SeedSequence(11))
    assert not np.array_equal(plain["next_state"], runs["compiled"]["next_state"])


def test_a_first_order_model_is_the_table_step_for_step() -> None:
    table, _ = _random_model(4)
    n = table.n_states
    identity = LatentModel("first", table, np.arange(n), np.full(n, -1), n)
    task = Task(steps=300, initial_states=(0,), reward_state=5, reward_value=1.0)
    seed = np.random.SeedSequence(2)
    a = run_agent(table, task, "MC-EC", cost="ops", seed=seed)
    b = run_agent(table, task, "MC-EC", cost="ops", seed=seed, model=identity)
    for column in ("state", "action", "next_state", "reward", "cost_ops"):
        np.testing.assert_array_equal(a[column], b[column])


def _written(tmp_path: Path) -> tuple[TransitionTable, LatentModel, Path]:
    table, model = _corridor()
    table.write(tmp_path, Provenance("transitions", 1))
    provenance = Provenance("model", 1, inputs=[InputFile.of(tmp_path / TABLE_FILE)])
    return table, model, model.write(tmp_path, provenance)


def test_the_model_file_reads_back_whole(tmp_path: Path) -> None:
    _, model, path = _written(tmp_path)
    back = read_model(path)
    np.testing.assert_array_equal(back.hidden.counts, model.hidden.counts)
    np.testing.assert_array_equal(back.observe, model.observe)
    np.testing.assert_array_equal(back.context, model.context)
    assert (back.kind, back.n_states, back.n_hidden) == ("entry", 3, 7)


def test_a_model_of_another_table_is_refused(tmp_path: Path) -> None:
    table, _, path = _written(tmp_path)
    TransitionTable(table.counts * 2).write(tmp_path, Provenance("transitions", 1))
    with pytest.raises(ModelError, match=r"was made with another table than"):
        read_model(path)


def test_a_newer_model_version_and_a_missing_model_are_refused(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    _, _, path = _written(tmp_path)
    rows = pq.read_table(path)
    meta = dict(rows.schema.metadata)
    meta[b"metanav"] = meta[b"metanav"].replace(b'"schema_version": 1', b'"schema_version": 9')
    pq.write_table(rows.replace_schema_metadata(meta), path)
    with pytest.raises(SchemaError, match="version 9"):
        read_model(path)
    with pytest.raises(ModelError, match=r"no model at .*metanav transitions --model auto"):
        read_model(tmp_path / "elsewhere" / MODEL_FILE)


def test_the_engine_runs_the_fine_model_as_the_reference_loop_does(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dataclasses import replace

    table, _ = _random_model(5)
    rng = np.random.default_rng(5)
    n = 3000
    states = rng.integers(0, 8, n + 1)
    chains = Chains(states[:-1], rng.integers(0, 4, n), states[1:], np.zeros(n, dtype=np.bool_),
                    np.zeros(n, dtype=np.int64), rng.integers(0, 3, n))  # fmt: skip
    fitted = replace(fit(chains, "fine", 8, 4, kappa=2, beta=1), centre_cell=np.zeros(8, np.int64))
    counts, observe, context = latent_counts(fitted)
    model = LatentModel("fine", TransitionTable(counts), observe, context, 8, 2, 1)
    table = TransitionTable(fitted.n1)
    task = Task(steps=300, initial_states=(0,), reward_state=6, reward_value=1.0)
    runs = {}
    for engine in ("compiled", "python"):
        monkeypatch.setenv(ENGINE_ENV, engine)
        runs[engine] = run_agent(
            table, task, "MC-EC", cost="ops", seed=np.random.SeedSequence(4), model=model
        )
    for column in ("state", "action", "next_state", "reward", "cost_ops"):
        np.testing.assert_array_equal(runs["compiled"][column], runs["python"][column])
