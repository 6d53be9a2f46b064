"""metanav.core.atomic: staged outputs appear whole, replace the old one, and leave nothing on
failure."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from metanav.core.atomic import staged_folder, staged_output, staged_outputs
from metanav.core.errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_staged_folder_replaces_the_old_one_whole(tmp_path: Path) -> None:
    target = tmp_path / "traces.parquet"
    (target / "agent=MF").mkdir(parents=True)
    (target / "agent=MF" / "part-0.parquet").write_text("old")
    with staged_folder(target) as made:
        assert made.is_dir() and not any(made.iterdir()) and made.parent != tmp_path
        assert (target / "agent=MF" / "part-0.parquet").read_text() == "old"  # not yet
        (made / "agent=MB").mkdir()
        (made / "agent=MB" / "part-0.parquet").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["agent=MB"]
    assert target.stat().st_mode & 0o777 == 0o777 & ~_umask()  # not mkdtemp's 0700
    assert [p.name for p in tmp_path.iterdir()] == ["traces.parquet"]


def test_a_failed_staged_folder_keeps_the_old_one(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(RuntimeError, match="boom"), staged_folder(target) as made:
        (made / "half.txt").write_text("half")
        raise RuntimeError("boom")
    assert [p.name for p in target.iterdir()] == ["old.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


@pytest.mark.parametrize("old", ["file", "folder", "none"])
@pytest.mark.parametrize("new", ["file", "folder"])
def test_a_staged_output_takes_the_place_of_a_file_or_a_folder(
    tmp_path: Path, old: str, new: str
) -> None:
    target = tmp_path / "x.bag"
    if old == "file":
        target.write_text("old")
    elif old == "folder":
        target.mkdir()
        (target / "metadata.yaml").write_text("old")
    with staged_output(target) as made:
        assert not made.exists() and made.name == "x.bag"
        (made.parent / "scratch").write_text("the writer's own")  # goes with the staging
        if new == "file":
            made.write_text("new")
        else:
            made.mkdir()
            (made / "metadata.yaml").write_text("new")
    written = target if new == "file" else target / "metadata.yaml"
    assert written.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bag"]


def test_a_staged_output_that_made_nothing_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "x.bag").write_text("old")
    message = r"nothing was written for '.*x\.bag'"
    with pytest.raises(OutputError, match=message), staged_output(tmp_path / "x.bag"):
        pass
    assert (tmp_path / "x.bag").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bag"]


def test_staged_outputs_move_in_together_and_keep_the_rest(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "kept.txt").write_text("kept")
    (folder / "a.parquet").write_text("old")
    (folder / "b.truth").mkdir()
    (folder / "b.truth" / "old.json").write_text("old")
    with staged_outputs(folder) as staging:
        (staging / "a.parquet").write_text("new")
        (staging / "b.truth").mkdir()
        (staging / "b.truth" / "truth.json").write_text("new")
        assert (folder / "a.parquet").read_text() == "old"  # not yet
    assert sorted(p.name for p in folder.iterdir()) == ["a.parquet", "b.truth", "kept.txt"]
    assert (folder / "a.parquet").read_text() == "new"
    assert [p.name for p in (folder / "b.truth").iterdir()] == ["truth.json"]


def test_failed_staged_outputs_leave_the_folder_as_it_was(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "a.parquet").write_text("old")
    with pytest.raises(RuntimeError), staged_outputs(folder) as staging:
        (staging / "a.parquet").write_text("new")
        raise RuntimeError("boom")
    assert [p.name for p in folder.iterdir()] == ["a.parquet"]
    assert (folder / "a.parquet").read_text() == "old"
    made = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError), staged_outputs(made):
        raise RuntimeError("boom")
    assert not made.exists()  # the folder it made goes too, left empty


def test_an_output_folder_that_cannot_be_made_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    message = r"cannot create the output folder '.*file'"
    with pytest.raises(OutputError, match=message), staged_folder(tmp_path / "file" / "x"):
        pass
