"""Lazy package front doors: a package lists its exports; each is imported on first use.

``import metanav.sim`` must stay cheap: the command line imports every command module to build its
help, and a package that imported all of its submodules up front (the robot stand-in pulls in
scipy.signal, the figures matplotlib, the agents numba) made every command pay seconds and a few
hundred MB before doing anything. Type checkers see the real imports under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``; ``exports`` maps a name to its submodule.

    A submodule of the package is reached as usual (``metanav.sim.replicate`` is the module even
    though ``sim`` also exports a function ``replicate`` from it): module attributes are only looked
    up here when the import system has not already set them.
    """

    def getattr_(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            msg = f"module {package!r} has no attribute {name!r}"
            raise AttributeError(msg)
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def dir_() -> list[str]:
        return sorted(exports)

    return getattr_, dir_
