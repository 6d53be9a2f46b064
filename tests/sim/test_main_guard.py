"""A script that calls replicate(workers=2) outside ``if __name__ == "__main__":`` is refused
with a clear error instead of hanging (metanav.sim.main_guard)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable

ROOT = Path(__file__).resolve().parents[2]


def _script(tmp_path: Path, guarded: bool) -> Path:
    # 48 states: the pickled table is larger than a pipe's buffer, which is what made the
    # parent block for good when a worker ended before reading it
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 4, size=(48, 8, 48))
    counts[np.arange(48), :, np.arange(48)] += 1
    TransitionTable(counts).write(tmp_path / "table", Provenance("transitions", 1))
    (tmp_path / "task.toml").write_text("steps = 40\ninitial_states = [0]\n[reward]\nstate = 5\n")
    call = (
        "replicate(HERE / 'table', HERE / 'task.toml', HERE / 'out', agents='MF', runs=2,"
        " workers=2, cost='ops', progress=False, window=5, hold=2, planner='compiled')\n"
        "print('replicated')"
    )  # planner: a replication this short would otherwise run in its own process
    if guarded:
        call = 'if __name__ == "__main__":\n' + textwrap.indent(call, "    ")
    script = tmp_path / "study.py"
    script.write_text(
        "from pathlib import Path\nfrom metanav.sim.replicate import replicate\n"
        f"HERE = Path({str(tmp_path)!r})\n{call}\n"
    )
    return script


def _run(script: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=240,  # a hang, before the fix; the run itself takes seconds
        env=env,
        cwd=script.parent,
        check=False,
    )


def test_an_unguarded_script_with_workers_is_refused_not_hung(tmp_path: Path) -> None:
    done = _run(_script(tmp_path, guarded=False))
    assert done.returncode == 1
    assert "replicated" not in done.stdout
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(
        "metanav.sim.errors.SimError: a local worker process ended before its runs"
    )
    assert 'under `if __name__ == "__main__":`' in last
    # the worker said why, naming the script it was re-importing
    assert f"replicate() was called while a worker re-imported {str(tmp_path / 'study.py')!r}" in (
        done.stderr
    )
    assert not (tmp_path / "out" / "traces.parquet").exists()


@pytest.mark.slow  # ~12 s: the same script, guarded, as a user writes it (not in the unit run)
def test_the_guarded_script_runs(tmp_path: Path) -> None:
    done = _run(_script(tmp_path, guarded=True))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "replicated"
    assert (tmp_path / "out" / "traces.parquet").is_dir()
