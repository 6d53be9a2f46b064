"""The ``metanav`` command: one thin command per user job, over the library functions.

Each module in ``_COMMAND_MODULES`` registers its commands on :data:`metanav.cli._app.app`.
Errors meant for the user (:class:`metanav.core.errors.MetanavError`) print as one line,
``error: ...``, with exit code 1, the library's argument names shown as the command's flags
(:mod:`metanav.cli._flags`); anything else is a bug, printed as one line too unless ``--debug``
(or ``METANAV_DEBUG=1``) asks for the traceback. click's usage errors print as one line with the
command's ``--help`` hint, exit code 2; Ctrl-C as ``error: interrupted`` (and what was kept),
exit code 130, and SIGTERM (``kill``) the same way as ``error: terminated``, exit code 143
(:mod:`metanav.cli._conduct`).

Start-up (``metanav --help`` within half a second): a command module imports at its top only
typer and light modules (option records and their defaults, the agents' names); the library work
is imported inside each command. And the command modules do not postpone their annotations
(``from __future__ import annotations``): typer reads every parameter's ``Annotated[...]``, and
evaluating them from strings compiled some 370 expressions at every start, a third of the time
``metanav --help`` took; evaluated once as the module is executed, they cost nothing extra.
``tests/cli/test_startup.py`` checks that no help imports a heavy library, and
``tests/cli/test_conduct.py`` that none imports rich's help or pydantic (typer's).
"""

from __future__ import annotations

import errno
import importlib
import os
import sys
import warnings
from typing import TextIO

from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError
from typer.exceptions import Abort

from metanav.cli._app import DEBUG, app
from metanav.cli._conduct import Interrupted, Terminated, terminate_as_interrupt, usage_line
from metanav.cli._flags import command_path, in_flags
from metanav.core.errors import MetanavError

__all__ = ["app", "console", "main"]

_COMMAND_MODULES: tuple[str, ...] = (
    "world",
    "gap",
    "ingest",
    "replicate",
    "synth",
    "synth_trials",
    "transitions",
    "sweep",
)

for _name in _COMMAND_MODULES:
    importlib.import_module(f"metanav.cli.{_name}")


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (the console script exits with it)."""
    args = argv if argv is not None else sys.argv[1:]
    debug = os.environ.get("METANAV_DEBUG", "") not in ("", "0") or "--debug" in args
    _ARGS[:] = args  # the warnings' argument names are shown as this command's flags
    empty = _empty_path(args)
    if empty is not None:  # Path("") is the current folder: it would be written into
        sys.stderr.write(f"error: {empty} '' names no path; give the folder to write into\n")
        return 1
    try:
        with warnings.catch_warnings(), terminate_as_interrupt():
            warnings.showwarning = _show_warning
            # not standalone: click's errors and Ctrl-C come here, to be said on one line
            code = app(args=argv, prog_name="metanav", standalone_mode=False)
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    except NoArgsIsHelpError as asked:
        sys.stdout.write(f"{asked.format_message()}\n")  # `metanav synth`: the group's help
        return asked.exit_code
    except UsageError as err:
        sys.stderr.write(f"error: {usage_line(err, command_path(args))}\n")
        return err.exit_code
    except ClickException as err:
        sys.stderr.write(f"error: {' '.join(err.format_message().split())}\n")
        return err.exit_code
    except Abort:
        sys.stderr.write("error: aborted\n")
        return 1
    except MetanavError as err:
        if debug or DEBUG["enabled"]:
            raise
        sys.stderr.write(f"error: {in_flags(_one_line(err), args)}\n")
        return 1
    except (Interrupted, KeyboardInterrupt) as stop:
        return _interrupted(stop, debug)
    except (OSError, MemoryError) as err:
        if debug or DEBUG["enabled"]:
            raise
        said = _resource_error(err)
        if said is None:
            return _internal_error(err)
        sys.stderr.write(f"error: {said}\n")
        return 1
    except Exception as err:
        # Ctrl-C or SIGTERM while compiled code ran: Python raises it as the call returns, and
        # the call reports "returned a result with an exception set" (SystemError) around it
        behind = _interruption_behind(err)
        if behind is not None:
            return _interrupted(behind, debug)
        if debug or DEBUG["enabled"]:
            raise
        return _internal_error(err)
    return code if isinstance(code, int) else 0  # a --help or typer.Exit's code; else None


def _empty_path(args: list[str]) -> str | None:
    """The output flag given an empty value (``-o ""``), if any."""
    for i, arg in enumerate(args):
        if arg in ("-o", "--out") and i + 1 < len(args) and args[i + 1] == "":
            return arg
        if arg == "--out=":
            return "--out"
    return None


def _internal_error(err: BaseException) -> int:
    sys.stderr.write(
        f"error: internal error {type(err).__name__}: {_one_line(err)} "
        "(a bug in metanav; run with --debug for the traceback)\n"
    )
    return 2


#: What the machine refused (space, a limit, permissions, memory), not a bug: said in one line.
_RESOURCE_HINTS = {
    errno.ENOSPC: "the disk is full: free some space or write elsewhere",
    errno.EDQUOT: "the disk quota is used up: free some space or write elsewhere",
    errno.EFBIG: "a file grew past the file-size limit (ulimit -f): raise it or write less",
    errno.EROFS: "the file system is read-only: write elsewhere",
    errno.EACCES: "permission denied: write elsewhere, or change the folder's permissions",
    errno.EPERM: "the operation is not permitted here: write elsewhere",
    errno.EMFILE: "too many open files (ulimit -n): raise the limit",
    errno.ENOMEM: "out of memory: use fewer workers or a smaller request",
}


def _resource_error(err: OSError | MemoryError) -> str | None:
    """One line for an error of the machine's resources (with the file it concerns), or None
    for any other OSError, which is a bug."""
    if isinstance(err, MemoryError):
        return "out of memory: use fewer workers or a smaller request"
    hint = _RESOURCE_HINTS.get(err.errno or 0)
    if hint is None:
        return None
    where = f" ({err.filename!r})" if err.filename else ""
    return f"{hint}{where}"


def _interrupted(stop: BaseException, debug: bool) -> int:
    """``error: interrupted`` (130) or ``error: terminated`` (143), with what was kept."""
    if debug or DEBUG["enabled"]:
        raise stop.__cause__ or stop from None
    said = str(stop) if isinstance(stop, Interrupted) else "interrupted"
    if isinstance(stop, Terminated) or isinstance(stop.__cause__, Terminated):
        sys.stderr.write(f"error: {said.replace('interrupted', 'terminated', 1)}\n")
        return 143  # 128 + SIGTERM, as the shell reports a process that SIGTERM ended
    sys.stderr.write(f"error: {said}\n")
    return 130


def _interruption_behind(err: BaseException) -> BaseException | None:
    """The Ctrl-C or SIGTERM a SystemError of a native call carries as its cause, if any."""
    if not isinstance(err, SystemError):
        return None
    seen: BaseException | None = err.__cause__ or err.__context__
    while seen is not None:
        if isinstance(seen, (Interrupted, KeyboardInterrupt)):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


_SHOW_WARNING = warnings.showwarning
#: The running command's arguments (for :func:`_show_warning`).
_ARGS: list[str] = []


def _show_warning(  # noqa: PLR0917 - the signature of warnings.showwarning
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """Our warnings as one line, ``warning: ...``, like our errors; others as Python shows them."""
    from metanav.core.errors import MetanavWarning

    if issubclass(category, MetanavWarning):
        sys.stderr.write(f"warning: {in_flags(_one_line(message), _ARGS)}\n")
        return
    _SHOW_WARNING(message, category, filename, lineno, file, line)


def _one_line(err: BaseException | str) -> str:
    """The message on one line: a library's text quoted in it may span several."""
    return " ".join(line.strip() for line in str(err).splitlines() if line.strip())


def console() -> None:
    """The console script's entry point."""
    sys.exit(main())


if __name__ == "__main__":
    console()
