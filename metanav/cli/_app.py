"""The typer application every command module registers on."""

# No `from __future__ import annotations` here: see metanav.cli.
import contextlib
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Annotated

import typer

from metanav.cli._conduct import MetanavGroup, on_interrupt

app = typer.Typer(
    cls=MetanavGroup,
    rich_markup_mode=None,  # click's plain help: see metanav.cli._conduct
    name="metanav",
    help=(
        "ROS exploration logs to a learned tabular simulator, and the MF/MB meta-controller of "
        "Dromnelle et al. (2020, 2022) run in it."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

#: Set by ``--debug``: errors then show their traceback.
DEBUG = {"enabled": False}


def _print_version(value: bool) -> None:
    if value:
        from metanav import __version__  # importlib.metadata: only when asked

        typer.echo(f"metanav {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="Show the full traceback of an error.")
    ] = False,
) -> None:
    DEBUG["enabled"] = debug


def say(message: str) -> None:
    """A line of the run's summary, on stderr so stdout stays for data."""
    typer.echo(message, err=True)


@contextlib.contextmanager
def swapped_folder(out: Path, contents: Collection[str]) -> Iterator[Path]:
    """A command's output folder as one unit (:func:`metanav.core.outfolder.output_folder`):
    yields the staging folder to write into; the folder is swapped in whole at the block's end,
    under its lock. Staging folders of killed runs are removed and named; a Ctrl-C inside says
    that the folder is as it was."""
    from metanav.core.outfolder import output_folder  # pyarrow-free, but not for --help

    untouched = f"{str(out)!r} is as it was before the run"
    with output_folder(out, contents=contents) as folder, on_interrupt(untouched):
        for path in folder.stale:
            say(f"warning: removed {str(path)!r}, left by a run that was killed")
        yield folder.staging
