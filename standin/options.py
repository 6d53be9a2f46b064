"""What ``metanav synth explore`` records (:class:`ExploreConfig`) and the bag formats it writes
(:data:`FORMATS`), in a module the command line can read to build its help without importing
the recorder (rosbags, pyarrow), the exploration (scipy) or numpy. Re-exported by
:mod:`metanav.standin.explore` and :mod:`metanav.standin.recorder`, where they are used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from metanav.core.capacity import free_space
from metanav.standin.errors import StandinOptionError

__all__ = [
    "BAG_BYTES_PER_STEP",
    "DEFAULT_SPACING",
    "FORMATS",
    "MAX_HOURS",
    "RATE_RANGE",
    "ROBOT_MAPS",
    "ExploreConfig",
    "check_bag_disk",
    "check_format",
    "parse_pair",
]

#: The spacing d (m) that gives the default arena (:mod:`metanav.standin.arena`) 38 centres, as the
#: paper's arena has states.
DEFAULT_SPACING = 0.75

#: The bag formats, and the compressions each takes (the first is the default).
FORMATS: Mapping[str, tuple[str, ...]] = {
    "ros1": ("none", "bz2", "lz4"),  # chunk compression
    "ros2-sqlite3": ("none",),
    "ros2-mcap": ("none", "zstd"),  # mcap chunk compression
    "mcap": ("none", "zstd"),
}

#: Longest recording accepted (h): a 13-hour ROS 1 bag is already about a gigabyte.
MAX_HOURS = 48.0
#: Odometry rates accepted (Hz): a TurtleBot 2 publishes at 20-50 Hz.
RATE_RANGE = (20.0, 200.0)
#: How the robot's own map is made: laid over the free space before the run, or grown during it.
ROBOT_MAPS = ("even", "incremental")


def check_format(fmt: str, compression: str) -> None:
    """Refuse an unknown format, or a compression the format does not take."""
    if fmt not in FORMATS:
        msg = f"fmt={fmt!r} must be one of {', '.join(FORMATS)}"
        raise StandinOptionError("fmt", msg)
    if compression not in FORMATS[fmt]:
        msg = (
            f"compression={compression!r} does not go with fmt={fmt!r}; "
            f"choose one of {', '.join(FORMATS[fmt])}"
        )
        raise StandinOptionError("compression", msg)


@dataclass(frozen=True)
class ExploreConfig:
    """What ``metanav synth explore`` records; the defaults are the paper's exploration."""

    hours: float = 13.0
    """Duration of the exploration (h): the paper's 13 hours."""
    seed: int = 0
    """Root seed of the physics, the policy and the odometry noise."""
    spacing: float = DEFAULT_SPACING
    """Spacing of the stand-in's centres (m): 38 states in the default arena."""
    rate: float = 20.0
    """Odometry and control rate (Hz)."""
    fmt: str = "ros1"
    """Bag format: ros1, ros2-sqlite3, ros2-mcap or mcap."""
    compression: str = "none"
    """Compression: none, bz2 or lz4 for ros1; none or zstd for the mcap formats."""
    robot_map: str = "even"
    """The robot's own map: "even" (laid before the run) or "incremental" (built as it goes)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.hours, int | float) and 0 < self.hours <= MAX_HOURS):
            msg = f"hours={self.hours!r} must be more than 0 and at most {MAX_HOURS:g}"
            raise StandinOptionError("hours", msg)
        if not (isinstance(self.seed, int) and self.seed >= 0):
            msg = f"seed={self.seed!r} must be a non-negative integer"
            raise StandinOptionError("seed", msg)
        if not (math.isfinite(self.spacing) and 0.2 <= self.spacing <= 5.0):
            msg = f"spacing={self.spacing!r} must be between 0.2 and 5 m"
            raise StandinOptionError("spacing", msg)
        lo, hi = RATE_RANGE
        if not (math.isfinite(self.rate) and lo <= self.rate <= hi):
            msg = f"rate={self.rate!r} must be between {lo:g} and {hi:g} Hz"
            raise StandinOptionError("rate", msg)
        check_format(self.fmt, self.compression)
        if self.robot_map not in ROBOT_MAPS:
            msg = f"robot_map={self.robot_map!r} must be one of {', '.join(ROBOT_MAPS)}"
            raise StandinOptionError("robot_map", msg)


def parse_pair(text: str | None) -> tuple[int, int] | None:
    """``"20,21"`` -> (20, 21)."""
    if text is None:
        return None
    parts = text.replace("-", ",").split(",")
    try:
        a, b = (int(p) for p in parts)
    except ValueError as err:
        msg = f"block={text!r} must be two states S1,S2"
        raise StandinOptionError("block", msg) from err
    return a, b


#: A trial bag's bytes per action, measured 2026-12-22: ~50 MB for 300 actions uncompressed
#: (ROS 1), 1.4 GB for 40 x 1600 actions in lz4 (``make gap``); bounds for the estimate.
BAG_BYTES_PER_STEP = {"none": 170_000, "compressed": 25_000}


def check_bag_disk(out_dir: Path, trials: int, steps: int, compression: str) -> None:
    """Refuse trials whose bags cannot fit on the disk, before the first one runs."""
    per_step = BAG_BYTES_PER_STEP["none" if compression == "none" else "compressed"]
    need = float(trials) * steps * per_step
    where, free = free_space(out_dir)
    if need > free:
        msg = (
            f"trials={trials!r} of {steps} actions make about {need / 1e9:.3g} GB of bags, and "
            f"{str(where)!r} has {free / 1e9:.3g} GB free; give fewer trials or steps, compress "
            "them, or write elsewhere"
        )
        raise StandinOptionError("trials", msg)
