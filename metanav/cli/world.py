"""``metanav world import|export``: the public implementation's JSON world files."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

from metanav.cli._app import app, say
from metanav.cli._conduct import MetanavGroup

world = typer.Typer(
    cls=MetanavGroup,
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
    from metanav.sim.errors import WorldFileError
    from metanav.sim.worldfile import import_world

    made_here = [
        n for n in ("states.parquet", "steps.parquet", "model.parquet") if (out / n).exists()
    ]
    if made_here:  # a recording's folder: its map and steps would stay beside another table
        msg = (
            f"{str(out)!r} holds {made_here[0]!r} of `metanav transitions`, which the imported "
            "table would not belong with; import into a folder of its own"
        )
        raise WorldFileError(msg)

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
    from metanav.sim.worldfile import export_world

    table = TransitionTable.read(table_dir)
    path = export_world(table, out)
    say(f"world: {path} ({table.n_states} states, {int(table.counts.sum())} transitions)")


@world.command("tile")
def tile_command(  # noqa: PLR0917 - typer reads the parameters
    table_dir: Annotated[
        Path,
        typer.Argument(help="The table to tile: a folder, transitions.parquet or world .json."),
    ],
    task: Annotated[
        Path,
        typer.Option(
            "--task", help="The task to lay on the copies (e.g. data/tasks/paper_real_arena.toml)."
        ),
    ],
    copies: Annotated[
        int, typer.Option("--copies", help="How many copies of the table, in a row west to east.")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "-o", "--out", help="Folder for transitions.parquet, task.toml and swapK/ tables."
        ),
    ],
    goal_copy: Annotated[
        int | None,
        typer.Option(
            "--goal-copy", help="The copy the task's changes go to (default: 1; 0 with one copy)."
        ),
    ] = None,
    east: Annotated[
        int | None,
        typer.Option("--east", help="Border state whose +x bumps lead east (default: picked)."),
    ] = None,
    west: Annotated[
        int | None,
        typer.Option("--west", help="Border state whose -x bumps lead west (default: picked)."),
    ] = None,
    corridor_count: Annotated[
        int, typer.Option("--corridor-count", help="Counts moved from each bump to a corridor.")
    ] = 4,
) -> None:
    """Lay N copies of a table in a row, joined by corridors, with its task.

    The start and the first reward are in copy 0, the task's changes (a moved
    reward, a block) in the goal copy; tables the task swaps in are tiled alike.
    A corridor moves a few of a border state's wall bumps to the next copy, so
    each state keeps the table's statistics. Design: docs/scaling.md. A big
    world is big: 100 copies of 38 states hold ~1 GB of counts.
    """
    from metanav.core.outfolder import folder_lock
    from metanav.sim.task import load_task, read_any_table  # here: keeps `metanav --help` fast
    from metanav.sim.tiling import tile_world, write_tiled

    table = read_any_table(table_dir)
    task_spec = load_task(task)
    with folder_lock(out.absolute()):  # from the start: a second tile into it is refused at once
        tiled = tile_world(
            table,
            task_spec,
            copies,
            goal_copy=goal_copy,
            east=east,
            west=west,
            corridor_count=corridor_count,
        )
        inputs = [table_dir, task, *(c.table for c in task_spec.changes if c.table is not None)]
        path = write_tiled(tiled, out, inputs=inputs, locked=True)
    say(f"task: {path}")
    corridor = tiled.corridor
    say(
        f"{tiled.copies} copies x {tiled.states_per_copy} states = {tiled.table.n_states} states; "
        f"corridors {corridor.east} -> {corridor.west} ({corridor.moved} counts each way); "
        f"changes in copy {tiled.goal_copy}"
    )
    far = ", ".join(f"{s}: {d}" for s, d in tiled.distances.items())
    say(f"fewest actions from the initial states to each goal: {far}")
