"""`metanav replicate` under SIGKILL and a concurrent writer: the output folder is one unit.

An earlier result (3 agents, seed 1: its figures include MC-EC's map and selection plots) is
overwritten by a run of 2 agents with seed 2, killed at several moments: when its staging
appears, just after its traces are complete, while it draws figures. After each kill the folder
must be wholly the old result or wholly the new one, no process the run started may live on,
and the next run removes (and names) what the killed one left.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from metanav.core.errors import OutputError
from metanav.core.outfolder import output_folder

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

CLI = "from metanav.cli import console; console()"
OLD = ("MF,MB,MC-EC", "1")
NEW = ("MF,MB", "2")


@pytest.fixture(scope="module")
def arena(small_arena: Callable[[int], tuple[Path, Path]]) -> tuple[Path, Path]:
    return small_arena(3)


def _command(arena: tuple[Path, Path], out: Path, agents: str, seed: str) -> list[str]:
    table, task = arena
    return [
        sys.executable, "-c", CLI, "replicate", str(table), "--task", str(task), "-o", str(out),
        "--agents", agents, "--runs", "3", "--seed", seed, "--cost", "ops", "--workers", "2",
        "--window", "20", "--hold", "20",
    ]  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}


def _which_run(out: Path) -> str:
    """``"old"`` or ``"new"``: the run every file of ``out`` comes from (fails on a mix)."""
    traces = sorted((out / "traces.parquet").glob("agent=*/part-0.parquet"))
    seeds = {int(pq.read_table(f, columns=["seed"])["seed"][0].as_py()) for f in traces}
    agents = sorted(f.parent.name.removeprefix("agent=") for f in traces)
    summary = json.loads((out / "summary.json").read_text())
    figures = {p.name for p in (out / "figures").iterdir()}
    hidden = [p.name for p in out.rglob(".*")]
    assert not hidden, f"staging debris inside the output: {hidden}"
    assert len(seeds) == 1, f"traces of several runs: seeds {seeds}"
    seed = seeds.pop()
    assert summary["parameters"]["seed"] == seed, "summary and traces of different runs"
    assert sorted(summary["agents"]) == agents
    if seed == int(OLD[1]):
        assert agents == sorted(OLD[0].split(","))
        assert {"map.png", "selection.png", "single_runs.png", "figure3.png"} <= figures
        return "old"
    assert agents == sorted(NEW[0].split(","))
    assert "figure3.png" in figures
    assert not {"map.png", "selection.png", "single_runs.png"} & figures, "old figures kept"
    return "new"


def _staging(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.*.staging"))


def _first_staging(out: Path) -> Path | None:
    found = _staging(out)
    return found[0] if found else None


def _when_staging(out: Path) -> bool:
    return _first_staging(out) is not None


def _when_traces_complete(out: Path) -> bool:
    staging = _first_staging(out)
    return staging is not None and (staging / "traces.parquet").is_dir()


def _when_drawing(out: Path) -> bool:
    staging = _first_staging(out)
    return staging is not None and any((staging / "figures").glob("*"))


@pytest.fixture(scope="module")
def old_result(arena: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("old") / "out"
    first = subprocess.run(
        _command(arena, out, *OLD), check=False, env=_env(), capture_output=True, text=True
    )
    assert first.returncode == 0, first.stderr
    assert _which_run(out) == "old"
    return out


# Each case runs `metanav replicate` twice (~10-20 s each on this 2-core machine, most of it
# starting Python and the workers): about 2 minutes in all, with the slow checks.
@pytest.mark.slow
@pytest.mark.parametrize(
    "moment",
    [_when_staging, _when_traces_complete, _when_drawing],
    ids=["staging", "traces-complete", "drawing-figures"],
)
def test_a_killed_rerun_leaves_the_old_result_or_the_new_whole(
    arena: tuple[Path, Path],
    old_result: Path,
    tmp_path: Path,
    moment: Callable[[Path], bool],
    processes: Any,  # conftest.ProcessTree
) -> None:
    out = tmp_path / "out"
    shutil.copytree(old_result, out)

    run = subprocess.Popen(_command(arena, out, *NEW), env=_env(), stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    children: set[int] = set()
    while not moment(out) and run.poll() is None and time.monotonic() < deadline:
        children |= processes.children(run.pid)
        time.sleep(0.002)
    children |= processes.children(run.pid)
    assert run.poll() is None, "the run ended before the moment to kill it"
    run.send_signal(signal.SIGKILL)
    run.wait()
    assert run.stderr is not None
    run.stderr.close()
    if moment is not _when_staging:
        assert len(children) >= 2, "the workers were not seen"

    assert _which_run(out) in ("old", "new")
    assert not processes.survivors(children), "processes of the killed run live on"

    left = _staging(out)
    again = subprocess.run(
        _command(arena, out, *NEW), check=False, env=_env(), capture_output=True, text=True
    )
    assert again.returncode == 0, again.stderr
    assert _which_run(out) == "new"
    assert _staging(out) == []
    for path in left:
        assert f"warning: removed {str(path)!r}, left by a run that was killed" in again.stderr


def test_a_second_run_into_the_same_folder_is_refused(
    arena: tuple[Path, Path], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    with output_folder(out):  # another run holds the folder
        busy = subprocess.run(
            _command(arena, out, *NEW), check=False, env=_env(), capture_output=True, text=True
        )
        with (
            pytest.raises(OutputError, match=r"is in use by another run \(pid \d+\)"),
            output_folder(out),
        ):
            pass
    assert busy.returncode == 1
    lines = busy.stderr.strip().splitlines()
    assert lines == [
        f"error: the output folder {str(out)!r} is in use by another run (pid {os.getpid()}); "
        "wait for it to finish or write elsewhere"
    ]
    assert list(out.iterdir()) == []  # the holder's empty result; the refused run wrote nothing
    assert _staging(out) == []
