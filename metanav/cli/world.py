"""``metanav world import|export``: the public implementation's JSON world files."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

from metanav.cli._app import app, say

world = typer.Typer(
    help="Import and export the paper's public implementation's JSON world files.",
    no_args_is_help=True,
)
app.add_typer(world, name="world")


@world.command("import")
def import_command(
    world_file: Annotated[
        Path, typer.Argument(help="A world .json file (e.g. realisticNavWorld.json).")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder to write transitions.parquet into.")
    ],
    reset_row: Annotated[
        list[int] | None,
        typer.Option(
            "--reset-row",
            help="A state whose row encodes the reward's reset (repeatable); replaces detection.",
        ),
    ] = None,
    no_reset_detection: Annotated[
        bool,
        typer.Option("--no-reset-detection", help="Do not look for reset-encoding rows."),
    ] = False,
) -> None:
    """Turn a world file into OUT/transitions.parquet (counts kept exactly)."""
    # Imported here, as in every command: pyarrow and pandas are not needed to build the help.
    from metanav.core.provenance import Provenance, describe_inputs
    from metanav.core.schemas import TRANSITIONS
    from sim.worldfile import import_world

    table = import_world(
        world_file,
        reset_rows=reset_row or None,
        detect_resets=not no_reset_detection,
    )
    how = "named" if reset_row else ("off" if no_reset_detection else "detected")
    provenance = Provenance(
        TRANSITIONS.name,
        TRANSITIONS.version,
        inputs=describe_inputs([world_file]),
        parameters={"source": "world import", "reset_rows": how},
    )
    path = table.write(out, provenance)
    say(f"transitions: {path}")
    say(
        f"{table.n_states} states, {table.n_actions} actions, "
        f"{int(table.counts.sum())} transitions counted, "
        f"{len(table.untried_pairs())} pairs never tried"
    )
    rows = ", ".join(str(s) for s in table.reset_rows) or "none"
    say(f"reset-encoding rows ({how}): {rows}")
    merged = table.extra.get("world_duplicates_merged", [])
    if merged:
        say(f"triples listed twice and added up, as the public simulator does: {merged}")


@world.command("export")
def export_command(
    table_dir: Annotated[
        Path, typer.Argument(help="A transitions.parquet file, or the folder holding one.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="The world .json file to write.")],
) -> None:
    """Write a transition table as a world file of the public implementation's format."""
    from metanav.core.table import TransitionTable
    from sim.worldfile import export_world

    table = TransitionTable.read(table_dir)
    path = export_world(table, out)
    say(f"world: {path} ({table.n_states} states, {int(table.counts.sum())} transitions)")
