"""The library's messages in the command line's words: ``infer_by='x'`` becomes ``--infer-by 'x'``.

The library names an argument as Python does, ``name=`` (``infer_by='x' must be one of ...``,
``pass salvage=True``; :class:`metanav.core.errors.OptionError` also carries the name as
``argument``), and knows nothing of flags. A command's parameters are named after the library
arguments they feed, so the command that ran says how its user spells each: its parameter
``infer_by`` is ``--infer-by``, ``band`` is ``--boundary-band``, ``map_path`` is ``--map``, and a
boolean ``salvage=True`` is ``--salvage``. :data:`RENAMED` adds, per command, the library
arguments that have another name than the command's parameter. A name the command has no flag
for keeps its Python spelling.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import typer.main
from typer import _click as click
from typer.core import TyperGroup, TyperOption

from metanav.cli._app import app

__all__ = ["RENAMED", "Flag", "command_path", "flags_of", "in_flags"]

#: Per command (``synth explore``): library argument -> the command's flag, where they differ.
RENAMED: Mapping[str, Mapping[str, str]] = {
    "synth explore": {"output": "--out"},  # synth_explore(output, ...): the bag
    "sweep": {"out_dir": "--out"},  # sweep(table_dir, task_path, out_dir, ...)
}


class Flag(NamedTuple):
    """How a command's user spells an argument."""

    name: str  #: the long flag: --out rather than -o
    switch: bool = False  #: a boolean flag, which takes no value (--salvage)
    off: str | None = None  #: the switch's "off" flag, where it has one (--no-summary)


def _command_of(argv: Sequence[str]) -> tuple[click.Command, list[str]]:
    """The command that ``argv`` runs, and its names after ``metanav`` (``synth explore``)."""
    command: click.Command = typer.main.get_command(app)
    names: list[str] = []
    for token in argv:
        if not isinstance(command, TyperGroup):
            break
        if token.startswith("-"):
            continue
        sub = command.commands.get(token)
        if sub is None:
            break
        command, names = sub, [*names, token]
    return command, names


def command_path(argv: Sequence[str]) -> str:
    """``metanav synth explore``: how the command that ``argv`` runs is called."""
    return " ".join(["metanav", *_command_of(argv)[1]])


def flags_of(argv: Sequence[str]) -> dict[str, Flag]:
    """The flags of the command that ``argv`` runs, by the Python name of what each feeds.

    Before a command's name (``transitions``, ``synth explore``) only the groups' options may
    come (``--debug``), and none of them takes a value.
    """
    command, names = _command_of(argv)
    flags: dict[str, Flag] = {}
    for param in command.params:
        if isinstance(param, TyperOption) and param.name is not None:
            off = max(param.secondary_opts, key=len) if param.secondary_opts else None
            flags[param.name] = Flag(max(param.opts, key=len), param.is_flag, off)
    for argument, flag in RENAMED.get(" ".join(names), {}).items():
        flags[argument] = Flag(flag)
    return flags


def in_flags(message: str, argv: Sequence[str]) -> str:
    """``message`` with each ``name=`` of an argument that the command run by ``argv`` has a flag
    for written as the flag: ``--infer-by 'x'`` for ``infer_by='x'``, ``--salvage`` for
    ``salvage=True``."""
    flags = flags_of(argv)
    if not flags:
        return message
    names = "|".join(re.escape(n) for n in sorted(flags, key=len, reverse=True))
    # a name, not the end of a longer one (n_states=) or of a path ('/runs/seed=1')
    pattern = re.compile(rf"(?<![\w./-])({names})=(True\b|False\b)?")

    def spelled(match: re.Match[str]) -> str:
        flag, value = flags[match[1]], match[2]
        if flag.switch and value == "True":
            return flag.name
        if flag.switch and value == "False" and flag.off is not None:
            return flag.off
        return f"{flag.name} {value or ''}"

    return pattern.sub(spelled, message)
