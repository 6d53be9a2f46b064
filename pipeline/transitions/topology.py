"""The topological map: centres over the explored space, and the state of each pose.

The paper (Dromnelle et al. 2020, section 4): "During a preliminary environmental exploration
phase, the robot incrementally builds a topological map by adding evenly spaced centers [...]
The current state is the closest center from the robot when its previous action is completed."
:class:`IncrementalMap` is that builder: centres are added in the order the robot visited, a new
one at the first pose that is farther than ``spacing`` from every existing centre. States are
numbered in the order their centres were created. :class:`EvenMap` (the same rule over the explored
space, widest-first), :class:`KMeansMap` and :class:`GridMap` are alternatives behind the same
:class:`MapBuilder` protocol.

Default spacing, :data:`DEFAULT_SPACING` = 0.7 m: the paper's 2.6 m x 9.5 m arena got 38 states,
i.e. 0.65 m² of arena per state. Centres made by this rule are more than ``d`` apart and every
visited point lies within ``d`` of one. On the robot stand-in's 13-hour exploration of its
paper-sized arena the rule gives 39 states at d = 0.7 m (33 at 0.75 m, 45 at 0.65 m), and 40 on a
long random walk in an open 2.6 m x 9.5 m rectangle; the stand-in's own 38 centres use 0.75 m,
but they are placed widest-first over the whole free space, which packs a few more centres than
the visiting order does. It is a setting (``spacing``).

On disk the map is ``states.parquet`` (schema :data:`metanav.core.schemas.STATES`): state, x, y,
samples (poses that fell in the state), with the frame, the method and its parameters in the
metadata. A pose's state is its nearest centre, found with scipy's KD-tree.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree

from metanav.core.poses import Poses
from metanav.core.provenance import Provenance
from metanav.core.states import STATES_FILE, read_states, write_states
from metanav.pipeline.errors import MapError, MapOptionError
from metanav.pipeline.transitions.options import DEFAULT_SPACING  # the choice: see the docstring

__all__ = [
    "DEFAULT_SPACING",
    "STATES_FILE",
    "EvenMap",
    "GridMap",
    "IncrementalMap",
    "KMeansMap",
    "MapBuilder",
    "StateMap",
    "make_builder",
]

_CHUNK = 1 << 17  # rows at a time in the large array steps
METHODS = ("incremental", "even", "kmeans", "grid")
_MAX_CELLS = 10_000_000  # cells of an even map's grid (~25 bytes each while it is made)
_MAY_BE_0 = ("closing", "radius")  # of the even map's lengths


class MapBuilder(Protocol):
    """Makes the centres of a map from the pose stream (rows in visiting order)."""

    @property
    def method(self) -> str: ...

    def centres(self, xy: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def parameters(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class IncrementalMap:
    """The paper's map: a new centre at the first pose farther than ``spacing`` from all others.

    The pose stream is scanned in chunks: one vectorised distance test of a chunk against the
    current centres finds the first pose that is too far; a centre is added there and the scan
    resumes just after it. There are only tens of additions, so the work is about
    (poses x centres) array operations, not a Python loop over poses.
    """

    spacing: float = DEFAULT_SPACING
    method: str = "incremental"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            msg = f"spacing={self.spacing!r} must be a positive distance in metres"
            raise MapOptionError("spacing", msg)

    def centres(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        n = len(xy)
        if n == 0:
            return np.zeros((0, 2))
        limit = self.spacing**2
        found = [xy[0]]
        centres = xy[:1].copy()
        i, chunk = 1, 256
        while i < n:
            block = xy[i : i + chunk]
            dx = block[:, :1] - centres[None, :, 0]
            dy = block[:, 1:] - centres[None, :, 1]
            far = (dx * dx + dy * dy).min(axis=1) > limit
            hit = int(np.argmax(far))
            if not far[hit]:
                i += len(block)
                # grow the chunk while nothing is added, within ~8 MB of distances
                chunk = min(chunk * 2, max(256, (1 << 20) // len(centres)))
                continue
            found.append(block[hit])
            centres = np.asarray(found)
            i += hit + 1
            chunk = 256
        return centres

    def parameters(self) -> dict[str, Any]:
        return {"method": self.method, "spacing": self.spacing}


@dataclass(frozen=True)
class EvenMap:
    """The paper's "evenly spaced centers" (section 4) over the explored space, widest-first.

    :class:`IncrementalMap` lays centres in visiting order, so where they fall depends on the
    walk. This builder applies the same rule -- a new centre wherever a point lies farther than
    ``spacing`` from every centre -- to the explored space taken widest-first, as the stand-in
    places its centres over its free space (:func:`metanav.standin.arena.even_centres`): a row of
    centres down each lane's middle, open areas filled from their middle.

    Poses are rasterised onto ``cell`` m cells (explored if a pose fell in one), closed by a disk
    of ``closing`` m to bridge gaps between paths without growing the explored space; holes
    smaller than the robot's disk are filled (an obstacle leaves a larger one). A cell's
    clearance is its distance to the nearest unexplored cell (Euclidean distance transform) plus
    the robot's ``radius`` (its centre stays that far from the walls; 0.177 m, the paper's
    TurtleBot), so that the bands are measured from the walls as the stand-in's are. Cells are
    taken by clearance in ``band`` m bands, widest first, then by x, then y; each centre added
    is one O(cells) numpy update, for a few dozen centres. Centres are cell centres, numbered
    along +x, then y. Deterministic. Where the robot explored all around them, the stand-in's
    centres are found again to a few cm; holes and unexplored corners change the order, and so
    the centres that follow.
    """

    spacing: float = DEFAULT_SPACING
    cell: float = 0.02  #: m; a coarser cell drifts centres along a lane (a cell per centre)
    closing: float = 0.1  #: m; under half a wall's unexplored strip (2 radii + wall)
    band: float = 0.1  #: m of clearance counted as equally wide
    radius: float = 0.177  #: m, the robot's: the walls lie this far beyond the explored space
    method: str = "even"

    def __post_init__(self) -> None:
        IncrementalMap(self.spacing)  # the same check of the spacing
        for name in ("cell", "band", "closing", "radius"):
            value = getattr(self, name)
            # closing and radius may be 0: no closing, walls at the explored space's edge
            if not (np.isfinite(value) and (value > 0 or (value == 0 and name in _MAY_BE_0))):
                least = "a length >= 0" if name in _MAY_BE_0 else "a positive length"
                msg = f"{name}={value!r} must be {least} in metres (of the even map)"
                raise MapOptionError(name, msg)

    def centres(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        points, clearance = self._explored(xy)
        if len(points) == 0:
            return np.zeros((0, 2))
        # widest first; np.nonzero gave the cells by x then y, which a stable sort keeps
        order = np.argsort(-np.round((clearance + self.radius) / self.band), kind="stable")
        points = points[order]
        nearest = np.full(len(points), np.inf)  # squared distance to the nearest centre
        limit, chosen, i = self.spacing**2, [], 0
        while True:
            # nearest only shrinks: no point before the last centre can be too far again
            far = nearest[i:] > limit
            step = int(np.argmax(far))
            if not far[step]:
                break
            i += step
            chosen.append(i)
            d = points - points[i]
            np.minimum(nearest, (d * d).sum(axis=1), out=nearest)
        centres = points[chosen]
        order = np.lexsort((centres[:, 1], np.round(centres[:, 0], 6)))  # along +x, then y
        return np.asarray(centres[order], dtype=np.float64)

    def _explored(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (M, 2) of the explored cells by x then y, and their clearance (m)."""
        finite = np.isfinite(xy).all(axis=1)
        if not finite.all():
            xy = xy[finite]
        if len(xy) == 0:
            return np.zeros((0, 2)), np.zeros(0)
        disk = round(self.closing / self.cell)  # cells
        pad = disk + 2  # room for the closing and an unexplored rim for the distances
        origin = (np.floor(xy.min(axis=0) / self.cell) - pad) * self.cell
        shape = np.floor((xy.max(axis=0) - origin) / self.cell).astype(np.int64) + pad + 1
        if int(shape.prod()) > _MAX_CELLS:
            w, h = (shape * self.cell).tolist()
            msg = (
                f"the poses span {w:.0f} m x {h:.0f} m, {int(shape.prod())} cells of "
                f"{self.cell} m, more than the even map's {_MAX_CELLS}; check the poses' frame "
                "or use method='incremental'"
            )
            raise MapError(msg)
        visited = np.zeros((int(shape[0]), int(shape[1])), dtype=bool)
        for lo in range(0, len(xy), _CHUNK):
            cells = np.floor((xy[lo : lo + _CHUNK] - origin) / self.cell).astype(np.int64)
            visited[cells[:, 0], cells[:, 1]] = True
        if disk > 0:
            u, v = np.ogrid[-disk : disk + 1, -disk : disk + 1]
            visited |= ndimage.binary_closing(visited, structure=u * u + v * v <= disk * disk)
        # an obstacle leaves a hole at least the robot's disk in the explored space: smaller
        # holes are gaps between paths, not walls
        holes, _ = ndimage.label(~visited)
        fill = np.bincount(holes.ravel()) * self.cell**2 < np.pi * self.radius**2
        fill[[0, holes[0, 0]]] = False  # the explored cells, and the outside (the padded rim)
        visited |= fill[holes]
        # the distance transform measures to the centre of the nearest unexplored cell
        clearance = ndimage.distance_transform_edt(visited) * self.cell - self.cell / 2
        ix, iy = np.nonzero(visited)
        points = origin + (np.column_stack([ix, iy]) + 0.5) * self.cell
        return np.asarray(points, dtype=np.float64), np.asarray(clearance[ix, iy])

    def parameters(self) -> dict[str, Any]:
        names = ("method", "spacing", "cell", "closing", "band", "radius")
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True)
class KMeansMap:
    """``states`` centres by k-means (k-means++ start, fixed seed), numbered by first visit."""

    states: int
    seed: int = 0
    method: str = "kmeans"

    def __post_init__(self) -> None:
        if self.states < 1:
            msg = f"states={self.states!r} must be at least 1 for k-means"
            raise MapOptionError("states", msg)

    def centres(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        if len(xy) < self.states:
            msg = f"k-means needs at least {self.states} poses for {self.states} states"
            raise MapError(msg)
        rng = np.random.default_rng(self.seed)
        centroids, labels = kmeans2(xy, self.states, minit="++", rng=rng)
        used, first = np.unique(labels, return_index=True)
        order = used[np.argsort(first)]  # by first visit
        return np.asarray(centroids[order], dtype=np.float64)

    def parameters(self) -> dict[str, Any]:
        return {"method": self.method, "states": self.states, "seed": self.seed}


@dataclass(frozen=True)
class GridMap:
    """Centres of the ``spacing`` x ``spacing`` grid cells the robot visited, by first visit."""

    spacing: float = DEFAULT_SPACING
    method: str = "grid"

    def __post_init__(self) -> None:
        IncrementalMap(self.spacing)  # the same check of the spacing

    def centres(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        cells = np.floor(xy / self.spacing).astype(np.int64)
        unique, first = np.unique(cells, axis=0, return_index=True)
        order = np.argsort(first)
        return np.asarray((unique[order] + 0.5) * self.spacing, dtype=np.float64)

    def parameters(self) -> dict[str, Any]:
        return {"method": self.method, "spacing": self.spacing}


def make_builder(
    method: str = "incremental",
    spacing: float = DEFAULT_SPACING,
    states: int | None = None,
    seed: int = 0,
) -> MapBuilder:
    """The builder a command line names: ``incremental`` (the paper's), ``even``, ``kmeans`` or
    ``grid``."""
    if method == "incremental":
        return IncrementalMap(spacing)
    if method == "even":
        return EvenMap(spacing)
    if method == "grid":
        return GridMap(spacing)
    if method == "kmeans":
        if states is None:
            msg = "method='kmeans' needs states=K (the number of states to make)"
            raise MapOptionError("states", msg)
        return KMeansMap(states, seed)
    msg = f"method={method!r} must be one of {', '.join(METHODS)}"
    raise MapOptionError("method", msg)


@dataclass(frozen=True)
class StateMap:
    """The map: centres (state ``i`` at row ``i``), the frame, and how it was made."""

    centres: NDArray[np.float64]
    frame: str
    samples: NDArray[np.int64]
    parameters: dict[str, Any]

    @property
    def n_states(self) -> int:
        return len(self.centres)

    @classmethod
    def build(cls, poses: Poses, builder: MapBuilder) -> StateMap:
        """Build a map of ``poses`` (in their order) and count the poses of each state."""
        if len(poses) == 0:
            msg = f"no poses in {_name(poses)}: cannot build a map; check the ingest's pose topic"
            raise MapError(msg)
        centres = builder.centres(poses.xy)
        made = cls(centres, poses.frame, np.zeros(len(centres), np.int64), builder.parameters())
        return made.with_samples(poses)

    def assign(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.int32]:
        """The state of each point: its nearest centre (ties to the lower state)."""
        if self.n_states == 0:
            msg = "the map has no states; build it from a recording with poses"
            raise MapError(msg)
        tree = cKDTree(self.centres)
        states = np.empty(len(x), dtype=np.int32)
        for lo in range(0, len(x), _CHUNK):  # in chunks: the query's own arrays stay small
            part = np.column_stack([x[lo : lo + _CHUNK], y[lo : lo + _CHUNK]])
            states[lo : lo + _CHUNK] = tree.query(part, k=1)[1]
        return states

    def boundary_gaps(
        self, points: NDArray[np.float64], state: NDArray[np.int32], k: int = 3
    ) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """The states next to ``state`` around each point (the ``k`` nearest centres but
        ``state``), and the signed distance (m) from the point to the boundary with each (the
        bisector of the two centres; positive on ``state``'s side)."""
        k = min(k, self.n_states)
        if k < 2 or len(points) == 0:
            return np.zeros((len(points), 0), np.int32), np.zeros((len(points), 0))
        _, found = cKDTree(self.centres).query(points, k=k)
        index = np.asarray(found).reshape(len(points), k)
        # drop `state` from each row (or the farthest, where `state` is not among them)
        drop = np.where(
            (index == state[:, None]).any(axis=1), np.argmax(index == state[:, None], axis=1), k - 1
        )
        keep = np.ones_like(index, dtype=bool)
        keep[np.arange(len(points)), drop] = False
        others = index[keep].reshape(len(points), k - 1).astype(np.int32)
        own = self.centres[state][:, None, :]
        near = self.centres[others]
        d_own = ((points[:, None, :] - own) ** 2).sum(axis=2)
        d_near = ((points[:, None, :] - near) ** 2).sum(axis=2)
        gaps = (d_near - d_own) / (2 * np.linalg.norm(near - own, axis=2))
        return others, np.asarray(gaps, dtype=np.float64)

    def states_of(self, poses: Poses) -> NDArray[np.int32]:
        """The state of every pose, after checking that poses and map share a frame."""
        self.check_frame(poses)
        return self.assign(poses.x, poses.y)

    def check_frame(self, poses: Poses) -> None:
        if self.frame and poses.frame and self.frame != poses.frame:
            msg = (
                f"the map is in frame {self.frame!r} but the poses of {_name(poses)} are in "
                f"{poses.frame!r}; ingest the poses of a source in the map's frame, or build "
                "a map from these poses"
            )
            raise MapError(msg)

    def with_samples(self, poses: Poses) -> StateMap:
        """The same centres with ``samples`` counted over ``poses``."""
        states = self.states_of(poses)
        samples = np.bincount(states, minlength=self.n_states).astype(np.int64)
        return StateMap(self.centres, self.frame or poses.frame, samples, dict(self.parameters))

    def write(self, directory: Path, provenance: Provenance) -> Path:
        """Write ``directory/states.parquet`` atomically; returns its path."""
        provenance.parameters.update(self.parameters)
        provenance.summary.update({"n_states": self.n_states, "frame": self.frame})
        return write_states(Path(directory) / STATES_FILE, self.centres, self.samples, provenance)

    @classmethod
    def read(cls, path: Path) -> StateMap:
        """Read a ``states.parquet`` (or the one in a folder), checked by
        :func:`metanav.core.states.read_states` (which refuses an empty map)."""
        states = read_states(path)
        provenance = states.provenance
        frame = str(provenance.summary.get("frame", provenance.parameters.get("frame", "")))
        params = {k: v for k, v in provenance.parameters.items() if k in ("method", "spacing")}
        kept = ("states", "seed", "cell", "closing", "band", "radius")
        params.update({k: v for k, v in provenance.parameters.items() if k in kept})
        params["map"] = str(states.path)
        return cls(states.centres, frame, states.samples, params)


def _name(poses: Poses) -> str:
    """The poses named for a message: by their recordings (the file may be a hidden staging
    copy), else by their file."""
    if poses.bags:
        more = f" and {len(poses.bags) - 3} more" if len(poses.bags) > 3 else ""
        return ", ".join(repr(b) for b in poses.bags[:3]) + more
    return repr(str(poses.source)) if poses.source is not None else "the poses"
