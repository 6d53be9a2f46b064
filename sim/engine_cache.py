"""numba's cache of the compiled engine, keyed on every source compiled into it.

numba keys a cached function on its own file's modification time and size. The engine's kernel
(:mod:`metanav.sim.kernel`) also compiles MB's sweeps (:mod:`metanav.agents.mb`), constants of
:mod:`metanav.agents.arbiters` and the native calls of :mod:`metanav.sim.native` into its code: an
edit to one of them left the kernel's cache valid and ``metanav replicate`` running the old code
(numba does not follow a cached function's callees across files). So the kernel's functions are
cached in a folder named by the sha256 of all those sources (``metanav-engine-<digest>``, under
``NUMBA_CACHE_DIR`` where it is set, else beside the kernel in ``sim/__pycache__``): an edit to
any of them is a new folder, a cold cache, a fresh compile. Older folders are removed as a new
one is made. Where the folder cannot be written (a read-only install), numba falls back to its
own locations, keyed on the kernel's file alone, as before; such an install is never edited.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

__all__ = [
    "ENGINE_SOURCES",
    "engine_cached",
    "keyed_folder",
    "restore_cache",
    "source_digest",
    "use_keyed_cache",
]

#: The modules whose code the kernel compiles, by their files (relative to the repository).
ENGINE_SOURCES: tuple[str, ...] = (
    "sim/kernel.py",
    "agents/mb.py",
    "agents/arbiters.py",
    "sim/native.py",
)
PREFIX = "metanav-engine-"


def _root() -> Path:
    return Path(__file__).resolve().parents[1]


def source_digest(paths: Sequence[Path] | None = None) -> str:
    """sha256 over the engine's sources (their names and bytes, in order)."""
    files = [(_root() / p) for p in ENGINE_SOURCES] if paths is None else list(paths)
    digest = hashlib.sha256()
    for path in files:
        digest.update(Path(path).name.encode())
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()


def keyed_folder(base: str | None = None) -> Path:
    """The engine's cache folder for today's sources (``base``: numba's CACHE_DIR setting, by
    default ``NUMBA_CACHE_DIR`` as numba reads it; empty: beside the kernel)."""
    base = os.environ.get("NUMBA_CACHE_DIR", "") if base is None else base
    root = Path(base) if base else Path(__file__).resolve().parent / "__pycache__"
    return root / f"{PREFIX}{source_digest()[:16]}"


def engine_cached() -> bool:
    """Whether the kernel of today's sources is in the cache (else the next run compiles it,
    about 20 s). Reads files only: numba is not imported."""
    return any(keyed_folder().rglob("kernel.run_kernel-*.nbi"))


def use_keyed_cache() -> str:
    """Point numba's cache at the engine's keyed folder; returns the setting it replaced (give
    it to :func:`restore_cache` once the kernel's functions are decorated: a dispatcher takes
    its cache folder when it is made)."""
    from numba import config

    previous = str(getattr(config, "CACHE_DIR", "") or "")  # NUMBA_CACHE_DIR, as numba read it
    folder = keyed_folder(previous)
    if not folder.exists():
        for stale in folder.parent.glob(
            f"{PREFIX}*"
        ):  # an earlier version's engine: never read again
            shutil.rmtree(stale, ignore_errors=True)
    setattr(config, "CACHE_DIR", str(folder))  # noqa: B010 - numba's module has no stubs for it
    return previous


def restore_cache(previous: str) -> None:
    """numba's cache setting as it was before :func:`use_keyed_cache`."""
    from numba import config

    setattr(config, "CACHE_DIR", previous)  # noqa: B010 - as above
