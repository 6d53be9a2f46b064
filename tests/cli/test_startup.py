"""The command line starts light: building it, and every ``--help``, imports no heavy library.

``metanav --help`` used to take 1.5 s because the command modules imported pandas, pyarrow,
scipy and numpy at the top to fill in their option defaults. The check runs in a fresh
interpreter (this test process has imported everything already) and reads ``sys.modules``: it
fails whoever adds such an import again, on any machine, however loaded (no timing is asserted;
``python -m bench engine`` measures the time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

#: Imported by no help: seconds between them (torch 1.9 s, numba 0.6, pandas 0.5, pyarrow 0.3,
#: scipy 0.2, numpy 0.15 on a quiet machine), against the help's 0.5 s budget.
HEAVY = (
    "gymnasium",
    "matplotlib",
    "mcap",
    "numba",
    "numpy",
    "pandas",
    "pyarrow",
    "rosbags",
    "scipy",
    "torch",
)

# Builds the app, asks every command (and group) for its help, and reports which heavy
# libraries are then imported, and each help's exit code.
_PROBE = """
import contextlib, io, json, sys
import typer.main
from typer.core import TyperGroup
from metanav.cli import app, main

heavy = json.loads(sys.argv[1])
after_build = sorted(m for m in heavy if m in sys.modules)

def paths(command, prefix):
    yield prefix
    if isinstance(command, TyperGroup):
        for name, sub in sorted(command.commands.items()):
            yield from paths(sub, [*prefix, name])

codes = {}
for path in paths(typer.main.get_command(app), []):
    with contextlib.redirect_stdout(io.StringIO()):
        codes[" ".join(path)] = main([*path, "--help"])
print(json.dumps({
    "after_build": after_build,
    "after_help": sorted(m for m in heavy if m in sys.modules),
    "codes": codes,
}))
"""


def _probe() -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(HEAVY)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    result: dict[str, object] = json.loads(done.stdout)
    return result


def test_building_the_cli_and_every_help_imports_no_heavy_library() -> None:
    probe = _probe()
    assert probe["after_build"] == [], "import these inside the command functions"
    assert probe["after_help"] == [], "a --help imported these: move them into the command"
    codes = probe["codes"]
    assert isinstance(codes, dict)
    # every command was asked, and answered its help
    assert {"", "replicate", "transitions", "synth", "synth explore", "world import"} <= set(codes)
    assert len(codes) >= 15
    assert set(codes.values()) == {0}
