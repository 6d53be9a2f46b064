"""The output folder as one unit (core.outfolder), the removal of what killed writers left
(core.atomic), and progress lines off a terminal."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from metanav.core.atomic import StaleOutputWarning, staged_folder, write_json_atomic
from metanav.core.errors import OutputError
from metanav.core.outfolder import output_folder
from metanav.core.progress import LineProgress, progress_bar


def _files(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in folder.rglob("*") if p.is_file()}


def test_the_new_folder_replaces_the_old_whole(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "map.png").write_text("old map")
    (out / "summary.json").write_text("old")
    with output_folder(out) as folder:
        assert folder.staging.parent == tmp_path and folder.staging.name.startswith(".out.")
        assert _files(out) == {"figures/map.png": "old map", "summary.json": "old"}
        (folder.staging / "summary.json").write_text("new")
    assert _files(out) == {"summary.json": "new"}  # the old run's figure went with it
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock", "out"]


def test_a_failure_leaves_the_old_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "traces").write_text("old")
    with pytest.raises(RuntimeError, match="boom"), output_folder(out) as folder:
        (folder.staging / "traces").write_text("half")
        raise RuntimeError("boom")
    assert _files(out) == {"traces": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock", "out"]


def test_stale_staging_is_removed_and_named(tmp_path: Path) -> None:
    out = tmp_path / "out"
    stale = [tmp_path / ".out.abc_1234.staging", tmp_path / ".out.def_5678.staging"]  # as mkdtemp
    stale[0].mkdir()
    (stale[0] / "traces.parquet").write_text("killed")
    stale[1].write_text("")
    (tmp_path / ".other.x.staging").mkdir()  # another folder's: not ours to remove
    with output_folder(out) as folder:
        assert folder.stale == stale
    assert not any(p.exists() for p in stale)
    assert (tmp_path / ".other.x.staging").exists()


def test_a_second_writer_is_refused_and_the_lock_dies_with_its_holder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with output_folder(out), pytest.raises(OutputError, match=r"in use by another run"):  # noqa: SIM117
        with output_folder(out):
            pass
    with output_folder(out) as folder:  # released: the next run goes ahead
        (folder.staging / "x").write_text("1")
    assert _files(out) == {"x": "1"}


def test_lines_every_few_seconds_off_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = iter([0.0, 1.0, 6.0, 7.0, 12.5, 13.0])
    monkeypatch.setattr("metanav.core.progress.time.monotonic", lambda: next(clock))
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    bar = LineProgress(every=5.0)
    task = bar.add_task("4 runs", total=4)  # t = 0
    for _ in range(4):  # t = 1 (quiet), 6 (a line), 7 (quiet), 12.5 (a line, and the last)
        bar.advance(task)
    lines = err.getvalue().splitlines()
    assert [line.split(",")[0] for line in lines] == ["4 runs: 2/4 (50 %)", "4 runs: 4/4 (100 %)"]


def test_line_counts_are_integers(monkeypatch: pytest.MonkeyPatch) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    bar = LineProgress(every=0.0)
    task = bar.add_task("explore", total=2_354_300.0)
    bar.update(task, completed=402_274.0)
    assert err.getvalue().startswith("explore: 402274/2354300 (17 %), ")  # not 2.3543e+06


def test_progress_bar_off_a_terminal_is_lines_and_false_is_silent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    with progress_bar() as bar:
        assert isinstance(bar, LineProgress)
    with progress_bar(False) as bar:
        assert not isinstance(bar, LineProgress)
        assert bar.disable


def test_progress_bar_on_a_terminal_is_shown(monkeypatch: pytest.MonkeyPatch) -> None:
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    with progress_bar() as bar:
        assert not isinstance(bar, LineProgress)
        assert not bar.disable


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def test_a_killed_writers_temporary_files_go_with_the_next_write(tmp_path: Path) -> None:
    dead = _dead_pid()
    stale_file = tmp_path / f".poses.parquet.{dead}.x1.tmp"
    stale_file.write_bytes(b"")  # a ParquetStream killed before its rename
    stale_folder = tmp_path / f".transitions.{dead}.x2.tmp"
    (stale_folder / "part").mkdir(parents=True)  # a staged folder killed before its swap
    live = tmp_path / f".poses.parquet.{os.getppid()}.x3.tmp"  # a live run's: kept
    live.write_bytes(b"")
    with pytest.warns(StaleOutputWarning) as caught:
        write_json_atomic({"a": 1}, tmp_path / "poses.parquet")
        with staged_folder(tmp_path / "transitions") as made:
            (made / "t").write_text("new")
    assert [str(w.message) for w in caught] == [
        f"removed {str(stale_file)!r}, left by a run that was killed (pid {dead})",
        f"removed {str(stale_folder)!r}, left by a run that was killed (pid {dead})",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["poses.parquet", "transitions", live.name]
    )


def test_a_folder_holding_other_files_is_refused_not_deleted(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("old")
    (out / "notes.txt").write_text("mine")
    with (
        pytest.raises(
            OutputError,
            match=r"holds 'notes.txt', which this run does not make \(it makes figures, "
            r"summary.json\) and would delete with the old result; give an empty folder",
        ),
        output_folder(out, contents=("summary.json", "figures")),
    ):
        pass
    assert _files(out) == {"notes.txt": "mine", "summary.json": "old"}


def test_a_lock_file_that_is_a_link_is_refused_and_nothing_is_written_through_it(
    tmp_path: Path,
) -> None:
    """Issue 26, item 2: `.out.lock` a symlink to another file must not get our pid."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (tmp_path / ".out.lock").symlink_to(victim)
    with (
        pytest.raises(OutputError, match=r"is a symbolic link, which metanav never makes"),
        output_folder(tmp_path / "out"),
    ):
        pass
    assert victim.read_text() == "precious\n"
    assert not (tmp_path / "out").exists()
    # a hard link is refused too: it would carry our pid into the victim
    (tmp_path / ".out.lock").unlink()
    (tmp_path / ".out.lock").hardlink_to(victim)
    with (
        pytest.raises(OutputError, match=r"is a hard link, which metanav never makes"),
        output_folder(tmp_path / "out"),
    ):
        pass
    assert victim.read_text() == "precious\n"


def test_a_run_removes_only_its_own_stale_stagings_not_a_neighbours(tmp_path: Path) -> None:
    # a running `-o rep.v2` (and anything `-o '*'` would match) keeps its staging folder
    neighbour = tmp_path / ".rep.v2.abcd1234.staging"
    mine = tmp_path / ".rep.wxyz_789.staging"
    for folder in (neighbour, mine):
        folder.mkdir()
    with output_folder(tmp_path / "rep") as folder:
        assert folder.stale == [mine]
    assert neighbour.is_dir() and not mine.exists()
    with output_folder(tmp_path / "*") as folder:
        assert folder.stale == []
    assert neighbour.is_dir()
