"""Dask faults end in one-line errors that say what happened and what to do (issue 12): a bad
address, a scheduler with no workers, all workers lost mid-run, the scheduler lost mid-run.
Nothing is written in any case."""

from __future__ import annotations

import importlib
import logging
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from metanav.cli import main
from metanav.sim.errors import SimError
from metanav.sim.replicate import replicate

distributed = pytest.importorskip("distributed")
replicate_module = importlib.import_module("metanav.sim.replicate")


@pytest.fixture(scope="module")
def arena(small_arena: Callable[[int], tuple[Path, Path]]) -> tuple[Path, Path]:
    return small_arena(11)


def _replicate(arena: tuple[Path, Path], out: Path, scheduler: str) -> None:
    table, task = arena
    replicate(
        table, task, out, agents="MF,MB", runs=20, cost="ops", scheduler=scheduler, progress=False
    )


def _fault_after_first_run(monkeypatch: pytest.MonkeyPatch, fault: Any) -> None:
    """Cause ``fault()`` once the first run's result is back (the others are pending)."""
    original = replicate_module._to_arrow
    done: list[bool] = []

    def after_first(*args: Any) -> Any:
        if not done:
            done.append(True)
            fault()
        return original(*args)

    monkeypatch.setattr(replicate_module, "_to_arrow", after_first)


def test_not_an_address(
    arena: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table, task = arena
    code = main(
        ["replicate", str(table), "--task", str(task), "-o", str(tmp_path / "o"), "--scheduler",
         "notaurl", "--agents", "MF", "--runs", "1"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert err.count("\n") == 1
    assert err.startswith(
        "error: --scheduler 'notaurl' is not a Dask scheduler address (missing port number"
    )
    assert err.endswith("; give one like tcp://host:8786\n")


def test_a_scheduler_without_workers(
    arena: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(
        importlib.import_module("metanav.sim.replicate_dask"), "NO_WORKERS_WAIT", "1s"
    )
    with distributed.LocalCluster(n_workers=0, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        with pytest.raises(
            SimError,
            match=rf"^the Dask scheduler '{address}' has no workers \(none joined in 1s\); "
            rf"start some with `dask worker {address}`$",
        ):
            _replicate(arena, tmp_path / "out", address)
    assert not (tmp_path / "out" / "traces.parquet").exists()


def test_all_workers_lost(
    arena: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        _fault_after_first_run(monkeypatch, lambda: cluster.scale(0))
        with pytest.raises(
            SimError,
            match=r"^the runs were cancelled: the Dask cluster lost its workers; restart the "
            r"workers and run again \(nothing was written\)$",
        ):
            _replicate(arena, tmp_path / "out", cluster.scheduler_address)
    assert not (tmp_path / "out" / "traces.parquet").exists()


@pytest.fixture
def scheduler_process() -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """A scheduler and a worker in their own processes, so the scheduler can die alone."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    python = [sys.executable, "-m"]
    scheduler = subprocess.Popen(
        [*python, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard"], stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker = subprocess.Popen(
        [*python, "distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1",
         "--no-dashboard"], stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield address, scheduler
    finally:
        for process in (worker, scheduler):
            process.kill()
            process.wait()


@pytest.mark.slow  # the client retries the lost scheduler for ~15 s before it gives up
def test_the_scheduler_lost(
    arena: tuple[Path, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    scheduler_process: tuple[str, subprocess.Popen[bytes]],
) -> None:
    address, scheduler = scheduler_process

    seen: list[int] = []

    def kill() -> None:
        seen.append(logging.getLogger("distributed").level)
        scheduler.kill()
        scheduler.wait()

    _fault_after_first_run(monkeypatch, kill)
    with pytest.raises(
        SimError,
        match=rf"^the connection to the Dask scheduler '{address}' was lost; check that the "
        r"scheduler is running and run again \(nothing was written\)$",
    ):
        _replicate(arena, tmp_path / "out", address)
    assert not (tmp_path / "out" / "traces.parquet").exists()
    # the library's own records were kept off stderr meanwhile (a 38-line traceback of the lost
    # connection came before the one-line error), and are heard again after
    assert seen == [logging.CRITICAL + 1]
    assert logging.getLogger("distributed").level != logging.CRITICAL + 1
