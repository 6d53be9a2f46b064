"""The engine's numba cache is keyed on every source compiled into the kernel (issue 22)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from metanav.sim.engine_cache import ENGINE_SOURCES, PREFIX, source_digest

ROOT = Path(__file__).resolve().parents[2]


def test_an_edit_to_any_engine_source_changes_the_key(tmp_path: Path) -> None:
    copies = []
    for name in ENGINE_SOURCES:
        copy = tmp_path / name
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, copy)
        copies.append(copy)
    assert source_digest(copies) == source_digest()  # the same bytes, the same key
    for copy in copies:
        text = copy.read_bytes()
        copy.write_bytes(text + b"\n# an edit\n")
        assert source_digest(copies) != source_digest()
        copy.write_bytes(text)
    assert "agents/mb.py" in ENGINE_SOURCES and "agents/arbiters.py" in ENGINE_SOURCES


def test_the_kernel_is_cached_in_the_folder_of_its_sources_key() -> None:
    from metanav.core.table import TransitionTable
    from metanav.sim.loop import run_agent
    from metanav.sim.task import Task

    table = TransitionTable(np.ones((4, 2, 4), dtype=np.int64))
    task = Task(steps=20, initial_states=(0,), reward_state=3)
    run_agent(table, task, "MC-EC", cost="ops", seed=np.random.SeedSequence(0))
    from numba import config

    base = Path(config.CACHE_DIR) if config.CACHE_DIR else ROOT / "sim" / "__pycache__"
    folder = base / f"{PREFIX}{source_digest()[:16]}"
    cached = [p.name for p in folder.rglob("kernel.run_kernel-*.nbi")]
    assert cached, f"no cached kernel under {folder}"
    from metanav.sim.engine_cache import engine_cached, keyed_folder

    assert engine_cached() and keyed_folder(str(config.CACHE_DIR or "")) == folder
    assert not config.CACHE_DIR or Path(config.CACHE_DIR) == base  # the setting was restored


_RUN = """
import numpy as np
from metanav.core.table import TransitionTable
from metanav.sim.loop import run_agent
from metanav.sim.task import Task
counts = np.zeros((5, 2, 5), dtype=np.int64)
for s in range(5):
    counts[s, 0, min(s + 1, 4)] = 3; counts[s, 0, s] = 1; counts[s, 1, max(s - 1, 0)] = 4
run = run_agent(TransitionTable(counts), Task(steps=200, initial_states=(0,), reward_state=4),
                "MB", cost="ops", seed=np.random.SeedSequence(3))
print(",".join(map(str, run["action"].tolist())))
"""


@pytest.mark.slow
def test_an_edit_to_mb_changes_the_next_runs_trace(tmp_path: Path) -> None:
    """Compiles the engine twice (about 40 s): the slow marker keeps it out of the unit run."""
    for folder in ("agents", "sim", "metanav"):
        shutil.copytree(ROOT / folder, tmp_path / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)

    def actions() -> str:
        done = subprocess.run([sys.executable, "-c", _RUN], env=env, cwd=tmp_path, check=True,
                              capture_output=True, text=True)  # fmt: skip
        return done.stdout.strip()

    before = actions()
    assert actions() == before  # warm: the cache gives the same run
    mb = tmp_path / "agents" / "mb.py"
    text = mb.read_text()
    # MB's compiled sweeps back up with half the discount: its plans, and so its choices, move
    edited = text.replace("w[s] = state_reward[s] + gamma * best", "w[s] = 0.5 * gamma * best")
    assert edited != text
    mb.write_text(edited)
    assert actions() != before


def test_a_replication_says_when_it_will_compile_the_engine_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import metanav.sim.engine_cache
    from metanav.core.provenance import Provenance
    from metanav.core.table import TransitionTable
    from metanav.sim.replicate import replicate

    table = TransitionTable(np.ones((3, 2, 3), dtype=np.int64))
    table.write(tmp_path / "t", Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text("steps = 20\ninitial_states = [0]\n\n[reward]\nstate = 2\nvalue = 1.0\n")
    said: list[str] = []
    monkeypatch.setattr(metanav.sim.engine_cache, "engine_cached", lambda: False)
    replicate(tmp_path / "t", task, tmp_path / "rep", agents="MC-EC", runs=1, cost="ops",
              workers=1, planner="compiled", on_warning=said.append)  # fmt: skip
    assert any("compiled first (about 20 s, once" in s for s in said)
    said.clear()
    monkeypatch.setattr(metanav.sim.engine_cache, "engine_cached", lambda: True)
    replicate(tmp_path / "t", task, tmp_path / "rep2", agents="MC-EC", runs=1, cost="ops",
              workers=1, planner="compiled", on_warning=said.append)  # fmt: skip
    assert not any("compiled first" in s for s in said)
