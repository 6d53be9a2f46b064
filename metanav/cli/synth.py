"""``metanav synth explore``: record the robot stand-in's exploration as a ROS bag."""

# No `from __future__ import annotations` here: see metanav.cli.
from pathlib import Path
from typing import Annotated

import typer

from metanav.cli._app import app, say
from metanav.cli._conduct import MetanavGroup
from metanav.standin.options import FORMATS, ExploreConfig

synth = typer.Typer(
    cls=MetanavGroup,
    help="The robot stand-in: a continuous arena and a TurtleBot-like robot that record real bags.",
    no_args_is_help=True,
)
app.add_typer(synth, name="synth")

_DEFAULTS = ExploreConfig()
_DEFAULT_OUTPUT = {"ros1": "explore.bag", "mcap": "explore.mcap"}


@synth.command("explore")
def explore_command(  # noqa: PLR0917 - typer reads the parameters
    out: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--out",
            help="The bag: X.bag (ros1), a folder X (ros2-*) or X.mcap (mcap); the ground truth "
            "goes to X.truth/ beside it. Default: explore.bag, explore or explore.mcap.",
        ),
    ] = None,
    hours: Annotated[
        float, typer.Option(help="Duration of the exploration, hours (fractions allowed).")
    ] = _DEFAULTS.hours,
    seed: Annotated[
        int, typer.Option(help="Root seed: the same seed gives the same bag, byte for byte.")
    ] = _DEFAULTS.seed,
    fmt: Annotated[
        str,
        typer.Option("--format", help=f"Bag format: {', '.join(FORMATS)}."),
    ] = _DEFAULTS.fmt,
    compression: Annotated[
        str,
        typer.Option(
            help="ros1: none, bz2 or lz4 chunks; ros2-mcap and mcap: none or zstd; "
            "ros2-sqlite3: none."
        ),
    ] = _DEFAULTS.compression,
    spacing: Annotated[
        float,
        typer.Option(help="Spacing of the stand-in's centres, m (0.75: 38 states)."),
    ] = _DEFAULTS.spacing,
    rate: Annotated[
        float, typer.Option(help="Odometry and control rate, Hz (20-200).")
    ] = _DEFAULTS.rate,
    robot_map: Annotated[
        str,
        typer.Option(
            help="The robot's own map (its /decision/state labels): even lays the centres "
            "widest-first over the arena before the run; incremental builds them as it "
            "explores, a new one wherever it is farther than --spacing from all, as the "
            "paper's robot did."
        ),
    ] = _DEFAULTS.robot_map,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an existing bag and its ground truth.")
    ] = False,
) -> None:
    """Explore the arena with random actions and record it as a ROS bag, with ground truth."""
    # Here, not at the top: the stand-in imports scipy, pyarrow and rosbags, which the help does
    # not need.
    from metanav.standin.explore import synth_explore

    config = ExploreConfig(
        hours=hours,
        seed=seed,
        spacing=spacing,
        rate=rate,
        fmt=fmt,
        compression=compression,
        robot_map=robot_map,
    )
    bag = out if out is not None else Path(_DEFAULT_OUTPUT.get(fmt, "explore"))
    result = synth_explore(bag, config, force=force)
    size = _size(result.bag)
    say(
        f"recorded {result.duration_s / 3600:.2f} h of exploration: {result.actions} actions "
        f"({result.bumps} bumps), {result.counts['odom']} odometry messages at {rate:g} Hz"
    )
    say(
        f"wrote {result.bag} ({fmt}, compression {compression}, {size / 1e6:.1f} MB) in "
        f"{result.simulate_s + result.write_s:.1f} s; ground truth in {result.truth}"
    )


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size
