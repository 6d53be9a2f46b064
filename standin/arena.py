"""The continuous 2-D arena of the robot stand-in: walls, free space, and its evenly spaced centres.

The default arena is modelled on the paper's (Dromnelle et al. 2020, section 4: "a 2.6 m x 9.5 m
arena containing obstacles", with "paths of different lengths to the goal, dead-end"). Its long
side runs along +x of the map frame (x in [0, 9.5], y in [0, 2.6]); two internal walls split the
middle of the arena into three lanes:

- the middle lane is open to the left end only and holds the goal region at its closed right end,
  so the goal is a short walk from the left end of the arena;
- the upper lane joins both ends and has a door into the middle lane, so that from the right end
  the goal is reached by a medium path (upper lane, door) or a long one (round by the left end);
- the lower lane is open to the right end only: a dead end.

Walls are axis-aligned rectangles (the outer walls too, as slabs outside the free rectangle), so
the distance from the robot's centre to the nearest wall, hence a bump, is exact and vectorised.

The stand-in's states are the paper's evenly spaced centres (section 4: "the robot incrementally
builds a topological map by adding evenly spaced centers"): :func:`even_centres` applies the
paper's rule -- a new centre wherever the robot can stand farther than the spacing d from every
centre -- to the free space visited widest-first, so that centres sit in the middle of lanes
rather than against walls.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from metanav.standin.errors import StandinError
from metanav.standin.options import DEFAULT_SPACING  # re-exported: was defined here

__all__ = [
    "DEFAULT_SPACING",
    "Arena",
    "Rect",
    "default_arena",
    "even_centres",
    "nearest_centre",
]


#: Grid step (m) of the free-space samples the centres are chosen from.
_SAMPLE_STEP = 0.02

#: Width (m) of the clearance bands in which samples count as equally wide (then go by x, y).
_CLEARANCE_BAND = 0.1

FloatArray = NDArray[np.float64]


class Rect(NamedTuple):
    """An axis-aligned rectangle [x0, x1] x [y0, y1] (m, map frame)."""

    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Arena:
    """A rectangular arena ``[0, length] x [0, width]`` with internal walls.

    ``walls`` lists every obstacle, the outer walls included; ``goal`` and ``dead_end`` are
    regions of interest (not obstacles), kept so that tasks and figures can name them.
    """

    name: str
    length: float
    width: float
    walls: tuple[Rect, ...]
    goal: Rect
    dead_end: Rect

    def __post_init__(self) -> None:
        lo = np.array([w[:2] for w in self.walls], dtype=np.float64).reshape(-1, 2)
        hi = np.array([w[2:] for w in self.walls], dtype=np.float64).reshape(-1, 2)
        object.__setattr__(self, "_lo", lo)
        object.__setattr__(self, "_hi", hi)

    def _bounds(self) -> tuple[FloatArray, FloatArray]:
        lo: FloatArray = self.__dict__["_lo"]
        hi: FloatArray = self.__dict__["_hi"]
        return lo, hi

    def clearance(self, points: FloatArray) -> FloatArray:
        """Distance (m) from each point (N, 2) to the nearest wall; 0 inside a wall."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        lo, hi = self._bounds()
        # Per axis, how far the point lies outside the rectangle's extent (0 if within it).
        gap = np.maximum(np.maximum(lo[None] - pts[:, None], pts[:, None] - hi[None]), 0.0)
        dist = np.sqrt((gap**2).sum(axis=2))
        return np.asarray(dist.min(axis=1))

    def nearest_wall_point(self, x: float, y: float) -> tuple[float, float]:
        """The point of the walls nearest to (x, y): where a robot centred there touches."""
        lo, hi = self._bounds()
        px = np.clip(x, lo[:, 0], hi[:, 0])
        py = np.clip(y, lo[:, 1], hi[:, 1])
        i = int(np.argmin((px - x) ** 2 + (py - y) ** 2))
        return float(px[i]), float(py[i])

    def free_samples(self, radius: float, step: float = _SAMPLE_STEP) -> FloatArray:
        """Grid points (N, 2) where a robot of ``radius`` stands clear of every wall."""
        xs = np.arange(step / 2, self.length, step)
        ys = np.arange(step / 2, self.width, step)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        keep = self.clearance(grid) >= radius
        return np.asarray(grid[keep])

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (for the ground truth's ``truth.json``)."""
        return {
            "name": self.name,
            "length_m": self.length,
            "width_m": self.width,
            "walls": [list(w) for w in self.walls],
            "goal": list(self.goal),
            "dead_end": list(self.dead_end),
        }


def default_arena() -> Arena:
    """The paper-like arena: 9.5 m x 2.6 m, three lanes, a goal region and a dead end."""
    length, width, t = 9.5, 2.6, 0.05  # t: thickness of the internal walls
    slab = 0.2  # outer walls lie outside the free rectangle
    outer = (
        Rect(-slab, -slab, 0.0, width + slab),
        Rect(length, -slab, length + slab, width + slab),
        Rect(0.0, -slab, length, 0.0),
        Rect(0.0, width, length, width + slab),
    )
    low, high = 0.85, 1.70  # the two lane walls (their lower faces)
    left, right = 2.5, 7.0  # where the lanes begin and end along x
    door = (4.6, 5.4)  # the door from the upper lane into the middle lane
    internal = (
        Rect(left, low, right, low + t),  # lower lane | middle lane
        Rect(left, high, door[0], high + t),  # middle lane | upper lane, left of the door
        Rect(door[1], high, right, high + t),  # ... right of the door
        Rect(right - t, low + t, right, high),  # closes the middle lane on the right
        Rect(left, 0.0, left + t, low),  # closes the lower lane on the left: the dead end
    )
    return Arena(
        name="paper-like 9.5 m x 2.6 m, three lanes",
        length=length,
        width=width,
        walls=outer + internal,
        goal=Rect(6.1, low + t, right - t, high),
        dead_end=Rect(left + t, 0.0, left + 1.2, low),
    )


def even_centres(
    arena: Arena, spacing: float, radius: float, step: float = _SAMPLE_STEP
) -> FloatArray:
    """Centres (K, 2) evenly spaced over the arena's free space, numbered along +x.

    The paper's rule (a new centre wherever the robot stands farther than ``spacing`` from every
    centre) applied to the free-space samples taken widest-first (largest clearance, in 10 cm
    bands, then x, then y): lanes get a row of centres down their middle, open areas fill in from
    their middle. Every free point ends within ``spacing`` of a centre. Deterministic.
    """
    # Cached: every recording of an arena asks for the same centres.
    return _even_centres(arena, float(spacing), float(radius), float(step)).copy()


@functools.lru_cache(maxsize=16)
def _even_centres(arena: Arena, spacing: float, radius: float, step: float) -> FloatArray:
    """:func:`even_centres`, uncached."""
    if not np.isfinite(spacing) or spacing <= 0:
        msg = f"the spacing of the centres must be a positive length in metres, not {spacing!r}"
        raise StandinError(msg)
    free = arena.free_samples(radius, step)
    if free.shape[0] == 0:
        msg = f"the arena {arena.name!r} has no room for a robot of radius {radius!r} m"
        raise StandinError(msg)
    # Widest-first, in bands of clearance so that near-ties fall to x then y.
    clear = np.round(arena.clearance(free) / _CLEARANCE_BAND)
    order = np.lexsort((free[:, 1], free[:, 0], -clear))
    free = free[order]
    chosen: list[int] = []
    # Squared distance of every sample to its nearest chosen centre, updated as centres are added:
    # each pick is O(N) in numpy, and there are only a few dozen picks.
    nearest = np.full(free.shape[0], np.inf)
    limit = spacing**2
    while True:
        candidates = np.flatnonzero(nearest > limit)
        if candidates.size == 0:
            break
        i = int(candidates[0])
        chosen.append(i)
        nearest = np.minimum(nearest, ((free - free[i]) ** 2).sum(axis=1))
    centres = free[chosen]
    # Number the states along the arena's length (then across), so state 0 is at the left end.
    order = np.lexsort((centres[:, 1], np.round(centres[:, 0], 6)))
    return np.asarray(centres[order])


def nearest_centre(centres: FloatArray, points: FloatArray) -> NDArray[np.int64]:
    """Index of the nearest centre of each point (N, 2); ties go to the lower index."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d2 = ((pts[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    return np.asarray(d2.argmin(axis=1), dtype=np.int64)
