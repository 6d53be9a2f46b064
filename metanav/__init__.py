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

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("metanav")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
