"""metanav: ROS exploration logs to a learned tabular simulator, and the meta-controller of
Dromnelle et al. (2020, 2022) run in it.

This package holds what every stage shares: the version, the error base, provenance and atomic
output, progress bars, the on-disk schemas, and the command line. The stages themselves live in
the top-level packages ``pipeline`` (recordings to tables), ``sim`` (what runs on the tables) and
``agents`` (the experts and the meta-controller, which depend on nothing else).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("metanav")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
