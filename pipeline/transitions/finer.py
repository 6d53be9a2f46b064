"""A finer partition of the poses: where in its state each action started.

The ``fine`` model (:mod:`metanav.pipeline.transitions.models`) steps on cells: each state of the
map is cut into :data:`~metanav.pipeline.transitions.models.CELLS` cells by k-means
(:func:`scipy.cluster.vq.kmeans2`, seeded) over the positions from which the exploration's
actions started in it, and a step's cell is the nearest of its state's cell centres to the pose
at its command (the last pose at or before it). The agents still see the state; the simulator
knows the cell, as the robot knows where it stands. A state with fewer than two actions per
cell started in it keeps one cell.

Deviation (a measured choice, not the issue's 2-4x by a spacing): the cells are cut by k-means
per state rather than by a finer map of evenly spaced centres, so that every cell lies in one
state and the agent's observation of a cell is exact. The partition is learned from positions
only (no outcome), over the whole exploration, so its k-fold score is not strictly held out in
the cells (it is in the outcomes).

Trial traces carry no poses (``trials.parquet``), so ``fine`` is scored by k-fold over the
exploration, never on held-out trials.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2

from metanav.core.poses import Poses
from metanav.pipeline.transitions.models import CELLS

__all__ = ["Partition", "partition_steps"]


class Partition(NamedTuple):
    """The cells of a map: per step its cell, per state the cell of its centre, and the cell
    centres (S, CELLS, 2; NaN for a cell a state does not have)."""

    cell: NDArray[np.int64]
    centre_cell: NDArray[np.int64]
    centres: NDArray[np.float64]


def partition_steps(
    steps: pd.DataFrame, poses: Poses, centres: NDArray[np.float64], seed: int = 0
) -> Partition:
    """Cut each state into cells over the positions its steps started from (``steps`` in any
    order; the result follows it)."""
    order = np.argsort(poses.t, kind="stable")
    t, xy = poses.t[order], poses.xy[order]
    at = np.clip(np.searchsorted(t, steps["t_start"].to_numpy(np.int64), side="right") - 1, 0,
                 len(t) - 1)  # fmt: skip
    where = xy[at]
    state = steps["state"].to_numpy(np.int64)
    n_states = len(centres)
    cell_centres = np.full((n_states, CELLS, 2), np.nan)
    cell = np.zeros(len(state), dtype=np.int64)
    centre_cell = np.zeros(n_states, dtype=np.int64)
    rng = np.random.default_rng(seed)
    for s in range(n_states):
        mine = np.flatnonzero(state == s)
        points = where[mine]
        if len(points) >= 2 * CELLS:
            found, _ = kmeans2(points, CELLS, seed=rng, minit="++")
        elif len(points):
            found = points.mean(axis=0, keepdims=True)
        else:
            found = centres[s : s + 1]
        found = found[np.isfinite(found).all(axis=1)]  # an emptied k-means cluster
        cell_centres[s, : len(found)] = found
        if len(points):
            distance = ((points[:, None, :] - found[None, :, :]) ** 2).sum(axis=2)
            cell[mine] = distance.argmin(axis=1)
        centre_cell[s] = int(((found - centres[s]) ** 2).sum(axis=1).argmin())
    return Partition(cell, centre_cell, cell_centres)
