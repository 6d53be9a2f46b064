"""An output folder as one unit: built beside its place, swapped in whole, one run at a time.

A command that makes several outputs that belong together (``metanav replicate``: traces,
summary and figures) builds them all in a hidden staging folder beside the target,
``.NAME.*.staging``, with :func:`output_folder`, which then swaps the staging folder and the
target in one step (``renameat2(RENAME_EXCHANGE)`` on Linux) and deletes the old result only
after. After a kill at any moment the visible folder is wholly the old result or wholly the new
one; nothing of one run is mixed with the other's.

- A lock, ``.NAME.lock`` beside the target (``flock``; the kernel drops it when its holder dies,
  so a killed run does not leave it stuck), refuses a second run into the same folder at once.
- Staging folders left by killed runs (and an old result a kill caught before its deletion)
  are removed by the next run, which holds the lock and so knows they are nobody's; their paths
  are given back (:attr:`OutputFolder.stale`) for the caller to name.

Where the exchange is not available (another OS, a file system without it), the old folder is
renamed aside first and the new one renamed in: a kill between the two renames leaves the
target missing and the old result in a ``.NAME.*.staging`` folder, which the next run removes.
The lock file stays beside the folder (deleting it would race with a run opening it); it is
empty and hidden.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path

from metanav.core.errors import OutputError

__all__ = ["OutputFolder", "check_replaceable", "folder_lock", "output_folder"]

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


@dataclass
class OutputFolder:
    """Where a run builds its outputs (``staging``) and what it found to clean up (``stale``)."""

    target: Path
    staging: Path
    stale: list[Path] = field(default_factory=list)


def _lock_path(target: Path) -> Path:
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def folder_lock(target: Path) -> Iterator[None]:
    """Hold ``.NAME.lock`` beside ``target`` for the block, or fail at once (an OutputError
    naming the holder's pid) if another process holds it; the kernel drops it with its holder."""
    lock = _lock_path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        # never through a link: the lock is written (our pid), and must not land elsewhere
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as err:
        if err.errno == errno.ELOOP:
            msg = (
                f"the lock file {str(lock)!r} is a symbolic link, which metanav never makes: "
                "remove it (nothing was written through it)"
            )
            raise OutputError(msg) from err
        msg = f"cannot write in the output folder {str(target.parent)!r}: {err.strerror}"
        raise OutputError(msg) from err
    found = os.fstat(fd)
    if not stat.S_ISREG(found.st_mode) or found.st_nlink != 1:
        os.close(fd)
        what = "not a regular file" if not stat.S_ISREG(found.st_mode) else "a hard link"
        msg = f"the lock file {str(lock)!r} is {what}, which metanav never makes: remove it"
        raise OutputError(msg)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            msg = (
                f"the output folder {str(target)!r} is in use by another run (pid {holder}); "
                "wait for it to finish or write elsewhere"
            )
            raise OutputError(msg) from err
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _exchange(staging: Path, target: Path) -> bool:
    """Swap ``staging`` and ``target`` in one step; False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    done = renameat2(
        _AT_FDCWD, os.fsencode(staging), _AT_FDCWD, os.fsencode(target), _RENAME_EXCHANGE
    )
    if done == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    msg = f"cannot swap the new output into {str(target)!r}: {os.strerror(code)}"
    raise OutputError(msg)


def _swap_in(staging: Path, target: Path) -> None:
    """Put ``staging`` at ``target``; the old target ends up at ``staging``'s name (deleted by
    the caller)."""
    if not (target.exists() or target.is_symlink()):
        staging.rename(target)
        return
    if _exchange(staging, target):
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
    aside.rmdir()
    try:
        target.rename(aside)
        staging.rename(target)
    except OSError as err:
        msg = f"cannot move the new output into place at {str(target)!r}: {err.strerror}"
        raise OutputError(msg) from err
    aside.rename(staging)


def _stale_stagings(target: Path) -> list[Path]:
    """The staging folders of ``target``'s earlier runs: ``.NAME.XXXXXXXX.staging`` exactly, as
    :func:`tempfile.mkdtemp` names them (8 characters of its alphabet), so that neither a
    neighbour's (``.NAME.v2.XXXXXXXX.staging``) nor a name that reads as a pattern (``-o '*'``)
    matches another run's."""
    made = re.compile(rf"\.{re.escape(target.name)}\.[a-z0-9_]{{8}}\.staging")
    return sorted(p for p in target.parent.iterdir() if made.fullmatch(p.name))


def check_replaceable(target: Path, contents: Collection[str] | None) -> None:
    """Refuse to replace a folder that holds anything but ``contents`` (an earlier result):
    swapping out ``-o .`` or a folder of the user's files would delete them."""
    if contents is None or not target.exists():
        return
    if not target.is_dir():
        msg = f"the output {str(target)!r} is a file, not a folder; give a folder to write into"
        raise OutputError(msg)
    foreign = sorted(
        p.name for p in target.iterdir() if not any(fnmatchcase(p.name, c) for c in contents)
    )
    if foreign:
        msg = (
            f"the output folder {str(target)!r} holds {foreign[0]!r}, which this run does not "
            f"make (it makes {', '.join(sorted(c for c in contents if not c.startswith('.')))}) "
            "and would delete with the old "
            "result; give an empty folder or an earlier result of the same command"
        )
        raise OutputError(msg)


def _link_tree(source: Path, into: Path) -> None:
    """``source`` (a file or a folder) recreated at ``into`` with hard links to its files (a copy
    where the file system has none): the same bytes, nothing rewritten."""
    if source.is_dir() and not source.is_symlink():
        into.mkdir()
        for entry in sorted(source.iterdir()):
            _link_tree(entry, into / entry.name)
        return
    try:
        os.link(source, into, follow_symlinks=False)
    except OSError as err:
        if err.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP):
            raise
        shutil.copy2(source, into, follow_symlinks=False)


@contextlib.contextmanager
def output_folder(
    target: Path,
    *,
    contents: Collection[str] | None = None,
    keep: Collection[str] = (),
    locked: bool = False,
) -> Iterator[OutputFolder]:
    """Yield an empty staging folder beside ``target``; on success it becomes ``target`` whole.

    Refuses at once (:class:`OutputError`) while another run holds ``target``, and, given the
    names of what a result holds (``contents``, shell patterns allowed: ``trial_*``), a
    ``target`` that holds anything else. On failure the staging folder goes and ``target`` is
    as it was. See the module docstring.

    ``keep``: entries of ``target`` that the new result carries over as they are (a sweep's
    finished points), hard-linked into the staging folder before the block runs. ``locked``:
    the caller holds ``target``'s lock (:func:`folder_lock`) already.
    """
    target = Path(target).absolute()
    check_replaceable(target, contents)
    with contextlib.nullcontext() if locked else folder_lock(target):
        check_replaceable(target, contents)  # again, now that no other run can change it
        stale = _stale_stagings(target)
        for path in stale:
            _remove(path)
        try:
            staging = Path(
                tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent)
            )
            staging.chmod(0o777 & ~_umask())
        except OSError as err:
            msg = f"cannot write in the output folder {str(target.parent)!r}: {err.strerror}"
            raise OutputError(msg) from err
        try:
            for name in keep:
                if (target / name).exists():
                    _link_tree(target / name, staging / name)
            yield OutputFolder(target, staging, stale)
            _swap_in(staging, target)
        finally:
            _remove(staging)  # the failed run's staging, or the old result after the swap


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
