"""How the command line behaves around the commands: its help's layout, usage errors, Ctrl-C.

- Help: click's plain layout (``rich_markup_mode=None``). typer's rich help imports
  ``typer.rich_utils``, which imports rich's Markdown and markdown_it whatever the markup mode
  (some 0.17 s of a ``--help``'s 0.5 s budget), and kept the docstrings' hard line breaks inside
  a paragraph. The plain layout rewraps each paragraph to the terminal (up to 80 columns),
  breaks no word at a hyphen (``MC-EC``, ``public-code``), and lists each command with its whole
  first paragraph rather than cut at 45 characters with "...".
- Usage errors (an unknown option, a missing argument, a bad value): :func:`usage_line`, one
  line ``error: ...`` with click's text and the hint of the command's ``--help``, where typer
  printed a boxed panel.
- Ctrl-C: typer turns a KeyboardInterrupt into a silent exit 130; :class:`MetanavGroup` turns it
  into :class:`Interrupted`, which :func:`metanav.cli.main` prints as ``error: interrupted`` (and,
  where the command said so with :func:`on_interrupt`, what was kept).
"""

from __future__ import annotations

import contextlib
import inspect
import re
import signal
import textwrap
import threading
from collections.abc import Iterator, Sequence
from typing import Any

# typer vendors its own click: its classes, not the `click` package's, are the ones it uses.
from typer._click import Context
from typer._click import HelpFormatter as _ClickFormatter
from typer._click.exceptions import UsageError
from typer.core import TyperGroup, TyperOption

__all__ = ["HelpFormatter", "Interrupted", "MetanavGroup", "on_interrupt", "usage_line"]


class Interrupted(Exception):  # noqa: N818 - the user's word, printed as "error: interrupted"
    """Ctrl-C (SIGINT) stopped the command; ``kept`` says what of its work remains, if anything."""

    def __init__(self, kept: str | None = None) -> None:
        super().__init__("interrupted" if kept is None else f"interrupted; {kept}")
        self.kept = kept


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``), raised in the main thread as an interrupt: the command unwinds as on
    Ctrl-C (staging removed, workers stopped) and says ``error: terminated``, exit 143."""


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (in the main thread only: elsewhere
    Python cannot set a handler, and the default, an immediate end, stays)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def on_interrupt(kept: str) -> Iterator[None]:
    """Within the block, a Ctrl-C reports ``kept`` (what of the command's work remains)."""
    try:
        yield
    except KeyboardInterrupt as err:
        raise Interrupted(kept) from err


def _wrap(text: str, width: int, indent: str = "") -> list[str]:
    """``text`` rewrapped paragraph by paragraph (blank lines between them), no word broken."""
    wrapper = textwrap.TextWrapper(
        max(width, 10),
        initial_indent=indent,
        subsequent_indent=indent,
        break_on_hyphens=False,
        break_long_words=False,
    )
    lines: list[str] = []
    for paragraph in inspect.cleandoc(text).split("\n\n"):
        if lines:
            lines.append("")
        lines.extend(wrapper.wrap(" ".join(paragraph.split())))
    return lines


#: typer's name of a repeatable option's or a variadic argument's type: Python's, ``<list[Path]>``.
_LIST_TYPE = re.compile(r"<list\[(\w+)\]>")


class HelpFormatter(_ClickFormatter):
    """click's help layout, without breaking words at hyphens (``MC-EC``, ``public-code``), and
    a list's values named like the other values (``--fold-trials <path>``, not ``<list[Path]>``;
    each help says the option repeats, and a variadic argument's name ends in ``...``)."""

    def write_text(self, text: str) -> None:
        self.write("\n".join(_wrap(text, self.width, " " * self.current_indent)) + "\n")

    def write_dl(
        self, rows: Sequence[tuple[str, str]], col_max: int = 30, col_spacing: int = 2
    ) -> None:
        rows = [(_LIST_TYPE.sub(lambda m: f"<{m[1].lower()}>", term), text) for term, text in rows]
        first_col = min(max((len(first) for first, _ in rows), default=0), col_max) + col_spacing
        indent = " " * self.current_indent
        for first, second in rows:
            self.write(f"{indent}{first}")
            if not second:
                self.write("\n")
                continue
            if len(first) <= first_col - col_spacing:
                self.write(" " * (first_col - len(first)))
            else:
                self.write("\n" + " " * (first_col + self.current_indent))
            lines = _wrap(second, self.width - first_col - self.current_indent)
            self.write(lines[0] + "\n")
            for line in lines[1:]:
                self.write(f"{indent}{' ' * first_col}{line}\n" if line else "\n")


class _Context(Context):
    formatter_class = HelpFormatter


def _use_our_context(command: Any) -> None:
    """Give ``command`` and every command under it our help formatter."""
    command.context_class = _Context
    for sub in getattr(command, "commands", {}).values():
        _use_our_context(sub)


class MetanavGroup(TyperGroup):
    """The root group and the subgroups (``synth``, ``world``): our help, our Ctrl-C."""

    def __init__(self, **attrs: Any) -> None:
        super().__init__(**attrs)
        _use_our_context(self)

    def get_help_option(self, ctx: Context) -> TyperOption | None:
        option = super().get_help_option(ctx)
        # typer passes an absent flag's None through a pydantic adapter that it builds for the
        # purpose: 0.15-0.2 s of imports in every `metanav CMD --help`, for a False.
        if option is not None and option.default is None:
            option.default = False
        return option

    def format_commands(self, ctx: Context, formatter: _ClickFormatter) -> None:
        rows = []
        for name in self.list_commands(ctx):
            command = self.get_command(ctx, name)
            if command is not None and not command.hidden:
                summary = command.short_help or (command.help or "").split("\n\n")[0]
                rows.append((name, " ".join(summary.split())))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx: Context) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as err:
            raise Interrupted from err


def usage_line(err: UsageError, command_path: str) -> str:
    """A usage error as one line, with the hint of its command's ``--help``; ``command_path``
    (``metanav replicate``) stands in for an error raised without its command (a missing
    option value)."""
    message = " ".join(err.format_message().split()).removesuffix(".")
    ctx = err.ctx
    if ctx is None:
        return f"{message}; try '{command_path} --help'"
    if ctx.command.get_help_option(ctx) is None:
        return message
    return f"{message}; try '{ctx.command_path} {max(ctx.help_option_names, key=len)}'"
