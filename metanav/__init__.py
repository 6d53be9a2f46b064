"""metanav: ROS exploration logs to a learned tabular simulator, and the meta-controller of
Dromnelle et al. (2020, 2022) run in it.

This package holds the version, the core every layer shares (:mod:`metanav.core`: errors,
provenance and atomic output, progress, the on-disk schemas, one reader and writer per
artefact) and the command line (:mod:`metanav.cli`, on top, imported by nothing). The stages
live in the top-level packages ``pipeline`` (recordings to tables), ``sim`` (the learned
simulator), ``standin`` (the robot stand-in, which records bags) and ``agents`` (the experts and
the meta-controller, which depend on nothing else). See docs/architecture.md.
"""

from __future__ import annotations

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    # The version is looked up on first use: importlib.metadata costs ~50 ms to import, which
    # every `metanav` command would pay before it even parsed its arguments.
    if name != "__version__":
        msg = f"module 'metanav' has no attribute {name!r}"
        raise AttributeError(msg)
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("metanav")
    except PackageNotFoundError:  # running from a source tree that was never installed
        found = "0.0.0+unknown"
    globals()["__version__"] = found
    return found
