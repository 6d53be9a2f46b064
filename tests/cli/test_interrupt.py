"""Ctrl-C: one line ``error: interrupted`` (and what was kept, where the command says so), exit
130, and the output as a kill leaves it.

typer turned a KeyboardInterrupt into a silent exit 130. The in-process tests raise one inside
the library call of a command; the last sends SIGINT to the process group of a real
``metanav replicate`` (as a terminal's Ctrl-C does: the workers get it too, and ignore it)
while its workers run, over an earlier result that must come out whole.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import pytest

from metanav.cli import main

ROOT = Path(__file__).parents[2]
TABLE = ROOT / "data" / "real-arena" / "realistic"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"


def _ctrl_c(*args: object, **kwargs: object) -> NoReturn:
    raise KeyboardInterrupt


def _replicate(out: Path, *more: str) -> list[str]:
    return ["replicate", str(TABLE), "--task", str(TASK), "-o", str(out), "--cost", "ops",
            "--no-figures", *more]  # fmt: skip


def _staging(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.*.staging"))


def test_replicate_interrupted_says_its_folder_is_as_it_was(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import metanav.sim.replicate

    monkeypatch.setattr(metanav.sim.replicate, "replicate", _ctrl_c)
    out = tmp_path / "out"
    assert main(_replicate(out, "--runs", "1", "--workers", "1")) == 130
    assert capsys.readouterr().err == (
        f"error: interrupted; {str(out.absolute())!r} is as it was before the run\n"
    )
    assert not out.exists()
    assert _staging(out) == []


def test_sweep_interrupted_says_its_finished_points_are_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import metanav.sim.sweep

    monkeypatch.setattr(metanav.sim.sweep, "sweep", _ctrl_c)
    out = tmp_path / "sweep"
    argv = ["sweep", str(TABLE), "--task", str(TASK), "-o", str(out), "--agents", "MC-EC"]
    assert main(argv) == 130
    assert capsys.readouterr().err == (
        f"error: interrupted; the finished points are kept in {str(out / 'points')!r}: "
        "run it again to resume\n"
    )


def test_a_command_that_keeps_nothing_says_interrupted_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import metanav.sim.figures

    monkeypatch.setattr(metanav.sim.figures, "figures_from_traces", _ctrl_c)
    assert main(["figures", str(tmp_path)]) == 130
    assert capsys.readouterr() == ("", "error: interrupted\n")
    # asked for, the traceback is the interrupt's own
    with pytest.raises(KeyboardInterrupt):
        main(["--debug", "figures", str(tmp_path)])


def _contents(folder: Path) -> dict[str, str]:
    """Every file under ``folder``, hidden ones too, by its sha256."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


_CLI = [sys.executable, "-c", "from metanav.cli import console; console()"]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An earlier result (1 run, seed 0) that the interrupted run would have replaced."""
    out = tmp_path_factory.mktemp("earlier") / "out"
    done = subprocess.run(
        [*_CLI, *_replicate(out, "--runs", "1", "--steps", "1700", "--workers", "1")],
        env=_env(), capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def _workers_starting(out: Path, children: set[int]) -> bool:
    # A spawned worker's interpreter takes a second to start, and a Ctrl-C in it printed a
    # "Fatal Python error" and a traceback before the worker could ignore SIGINT: 0.1-0.4 s
    # after the workers appear hit it 6 times in 8, at once none.
    if not (_staging(out) and len(children) >= 2):
        return False
    time.sleep(0.2)
    return True


def _runs_under_way(out: Path, children: set[int]) -> bool:
    return any(p.suffix == ".arrow" for s in _staging(out) for p in s.rglob("*"))


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    "moment",
    [
        pytest.param(_workers_starting, id="workers-starting"),
        # the workers' start (numba's cached kernels) takes 5-10 s on this shared machine
        pytest.param(_runs_under_way, id="runs-under-way", marks=pytest.mark.slow),
    ],
)
@pytest.mark.parametrize(
    ("stop", "code", "word"),
    [
        pytest.param("ctrl-c", 130, "interrupted", id="ctrl-c"),
        pytest.param("kill", 143, "terminated", id="sigterm"),  # to the parent alone, as `kill`
    ],
)
def test_ctrl_c_during_a_replication_on_the_real_arena(  # noqa: PLR0917 - fixtures, cases
    earlier: Path,
    tmp_path: Path,
    moment: Callable[[Path, set[int]], bool],
    processes: Any,  # conftest.ProcessTree
    stop: str,
    code: int,
    word: str,
) -> None:
    out = tmp_path / "out"
    shutil.copytree(earlier, out)
    before = _contents(out)
    assert "summary.json" in before

    # 100 runs of 6400 actions on 2 workers: far longer than the wait for the moment
    run = subprocess.Popen(
        [*_CLI, *_replicate(out, "--runs", "100", "--seed", "7", "--workers", "2")],
        env=_env(),
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    children: set[int] = set()
    while not moment(out, children) and time.monotonic() < deadline:
        assert run.poll() is None, "the run ended before it could be interrupted"
        children |= processes.children(run.pid)
        time.sleep(0.005)
    children |= processes.children(run.pid)
    assert run.poll() is None, "the run ended before it could be interrupted"
    if stop == "ctrl-c":
        os.killpg(run.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
    else:
        run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)

    assert run.returncode == code
    # one line: no worker's traceback, no resource tracker's warning of leaked semaphores
    assert err.splitlines() == [
        f"error: {word}; {str(out.absolute())!r} is as it was before the run"
    ]
    assert _contents(out) == before
    assert _staging(out) == []
    assert not processes.survivors(children), "processes of the interrupted run live on"
