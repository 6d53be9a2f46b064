"""Shared fixtures. ``shared_data`` points at ../shared/data, or skips with the reason;
``small_arena`` writes a small random table and task."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """../shared/data, the real recordings and the paper's arena (never copied into the repo)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} is absent: the shared real data is not on this machine")
    return SHARED_DATA


@pytest.fixture(scope="session")
def small_arena(tmp_path_factory: pytest.TempPathFactory) -> Callable[[int], tuple[Path, Path]]:
    """A 6-state table drawn from ``seed`` (every action can stay in place) and a 300-step task
    rewarded in state 5: (table folder, task file)."""

    def make(seed: int) -> tuple[Path, Path]:
        root = tmp_path_factory.mktemp("arena")
        rng = np.random.default_rng(seed)
        counts = rng.integers(0, 4, size=(6, 8, 6))
        counts[np.arange(6), :, np.arange(6)] += 1
        TransitionTable(counts).write(root / "table", Provenance("transitions", 1))
        task = root / "task.toml"
        task.write_text("steps = 300\ninitial_states = [0, 1]\n[reward]\nstate = 5\n")
        return root / "table", task

    return make
