"""The command line's conduct: usage errors on one line, the help's layout, a light --help.

Usage errors are click's (an unknown option, a missing argument or option, a value of the wrong
kind, an unknown command, an extra argument): each must be one line ``error: ...`` on stderr,
click's text and the hint of the command's ``--help``, exit code 2. The help of every command
and group must be rewrapped to the terminal, paragraph by paragraph, with no word broken at a
hyphen and no command's summary cut short.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import typer.main
from typer.core import TyperGroup

from metanav.cli import app, main

ROOT = Path(__file__).parents[2]


def _paths(command: object, prefix: list[str]) -> Iterator[list[str]]:
    yield prefix
    if isinstance(command, TyperGroup):
        for name, sub in sorted(command.commands.items()):
            yield from _paths(sub, [*prefix, name])


HELP_PATHS = [" ".join(p) for p in _paths(typer.main.get_command(app), [])]


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (
            ["replicate", "t", "--task", "x", "-o", "o", "--run", "5"],
            "No such option: --run (Possible options: --out, --runs); "
            "try 'metanav replicate --help'",
        ),
        (["replicate"], "Missing argument 'table'; try 'metanav replicate --help'"),
        (["replicate", "t", "-o", "o"], "Missing option '--task'; try 'metanav replicate --help'"),
        (
            ["replicate", "t", "--task", "x", "-o", "o", "--runs", "many"],
            "Invalid value for '--runs': Input should be a valid integer, unable to parse "
            "string as an integer; try 'metanav replicate --help'",
        ),
        (
            ["synth", "explore", "--hours", "long"],
            "Invalid value for '--hours': Input should be a valid number, unable to parse "
            "string as a number; try 'metanav synth explore --help'",
        ),
        # raised by click's parser without its command: the hint is found from the arguments
        (
            ["replicate", "--runs"],
            "Option '--runs' requires an argument; try 'metanav replicate --help'",
        ),
        (["bogus"], "No such command 'bogus'; try 'metanav --help'"),
        (["world", "bogus"], "No such command 'bogus'; try 'metanav world --help'"),
        (
            ["figures", "out", "extra"],
            "Got unexpected extra argument(s) (extra); try 'metanav figures --help'",
        ),
    ],
    ids=[
        "unknown-option",
        "missing-argument",
        "missing-option",
        "bad-int",
        "bad-float",
        "option-without-value",
        "unknown-command",
        "unknown-subcommand",
        "extra-argument",
    ],
)
def test_a_usage_error_is_one_line_with_the_help_hint_and_exit_2(
    argv: list[str], line: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", f"error: {line}\n")


def test_a_bad_value_the_library_refuses_stays_one_line_with_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # not click's: the library checks --cost, and says so in the command's words
    argv = ["replicate", str(ROOT / "data/real-arena/realistic"), "--task",
            str(ROOT / "data/tasks/paper_real_arena.toml"), "-o", str(tmp_path / "out"),
            "--cost", "cheap", "--runs", "1", "--steps", "10"]  # fmt: skip
    assert main(argv) == 1
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.splitlines()) == 1
    assert err.startswith("error: ") and "'cheap'" in err


def test_no_arguments_to_a_group_show_its_help_with_exit_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["synth"]) == 2
    out, err = capsys.readouterr()
    assert err == ""
    assert out.startswith("Usage: metanav synth [OPTIONS] COMMAND [ARGS]...")
    assert "explore  Explore the arena" in out


def _help(path: str, columns: int, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("COLUMNS", str(columns))
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main([*path.split(), "--help"]) == 0
    return text.getvalue()


def _paragraphs(help_text: str) -> Iterator[list[str]]:
    """The description's paragraphs: the lines indented by two, between the usage line and the
    first section."""
    head = help_text.split("\n\n")
    for block in head[1:]:
        lines = block.splitlines()
        if not lines or not lines[0].startswith("  ") or lines[0].startswith("   "):
            break
        yield [line.removeprefix("  ") for line in lines]


@pytest.mark.parametrize("columns", [80, 120])
@pytest.mark.parametrize("path", HELP_PATHS, ids=[p or "metanav" for p in HELP_PATHS])
def test_every_help_is_rewrapped_to_the_terminal(
    path: str, columns: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    text = _help(path, columns, monkeypatch)
    width = 78  # click's: the terminal's columns less 2, at most 80
    assert text.startswith(f"Usage: {' '.join(['metanav', *path.split()])} ")
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= width
    # no word broken at its hyphen (MC-\nEC, public-\ncode), no summary cut short with "..."
    assert not [line for line in lines if re.search(r"[A-Za-z]-$", line)]
    assert "<list[" not in text  # typer's Python name of a list's type
    listed = text.partition("Commands:\n")[2].splitlines()
    assert not [line for line in listed if line.endswith("...")]
    # each paragraph of the description is filled: no line could have taken the next word (the
    # docstrings' hard line breaks used to show)
    paragraphs = list(_paragraphs(text))
    assert paragraphs, "no description"
    for paragraph in paragraphs:
        for line, after in itertools.pairwise(paragraph):
            assert len(line) + 1 + len(after.split()[0]) > width - 2, (line, after)


def test_a_group_lists_each_command_with_its_whole_summary(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    text = _help("", 80, monkeypatch)
    commands = text.split("Commands:\n")[1]
    # the sweep's summary is a whole paragraph of its docstring, over three lines
    assert (
        "  sweep        Sweep criteria's parameters on TABLE and TASK: every point RUNS\n"
        "               seeded runs, its reward and cost as ratios to MB only's, the\n"
        "               Pareto front and its figure. Resumable.\n"
    ) in commands
    names = [line.split()[0] for line in commands.splitlines() if not line.startswith("    ")]
    assert names == list(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


def test_a_help_keeps_agent_names_and_presets_whole(monkeypatch: pytest.MonkeyPatch) -> None:
    text = _help("replicate", 80, monkeypatch)
    assert "`public-code`" in text
    assert "[default:\n                            MF,MB,MC-EC,MC-Rnd]" in text
    # a repeatable option and a variadic argument name their values' type as the others do
    text = _help("transitions", 80, monkeypatch)
    assert "\n  bags... <path>  Recordings:" in text
    assert "\n  --fold-trials <path>      trials.parquet of" in text


# Which of the libraries a --help need not import are imported after every help, in a fresh
# interpreter (this process has imported everything). typer's rich help brought rich's
# Markdown and markdown_it (~0.17 s); its coercion of the groups' absent --help flag, pydantic
# (~0.15 s): against the help's 0.5 s budget (`python -m bench engine` times it).
_PROBE = """
import contextlib, io, json, sys
from metanav.cli import main
codes = {}
for path in json.loads(sys.argv[1]):
    with contextlib.redirect_stdout(io.StringIO()):
        codes[path] = main([*path.split(), "--help"])
print(json.dumps({"codes": codes, "modules": sorted(
    m for m in ("markdown_it", "pydantic", "rich", "typer.rich_utils") if m in sys.modules)}))
"""


def test_no_help_imports_rich_markdown_or_pydantic() -> None:
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(HELP_PATHS)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    probe = json.loads(done.stdout)
    assert set(probe["codes"].values()) == {0}
    assert len(probe["codes"]) >= 15
    assert probe["modules"] == []


def test_the_private_typer_names_the_cli_uses_are_there() -> None:
    """typer vendors click as typer._click from 0.26 on (private): pyproject pins the tested
    range, and this fails on a typer that no longer has what the CLI imports from it."""
    import importlib.metadata

    from typer import _click
    from typer._click import exceptions

    for name in ("Context", "HelpFormatter", "Command"):
        assert hasattr(_click, name), name
    for name in ("ClickException", "NoArgsIsHelpError", "UsageError"):
        assert hasattr(exceptions, name), name
    major, minor = (int(p) for p in importlib.metadata.version("typer").split(".")[:2])
    assert (0, 26) <= (major, minor) < (0, 30)
