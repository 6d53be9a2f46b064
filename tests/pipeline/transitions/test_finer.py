"""The finer partition: each state cut into cells where its actions started."""

from __future__ import annotations

import numpy as np
import pandas as pd

from metanav.core.poses import Poses
from metanav.pipeline.transitions.finer import partition_steps


def test_cells_are_the_clusters_of_the_start_positions() -> None:
    # state 0 is the unit square; its actions start from three corners, 4 times each
    corners = np.array([[0.05, 0.05], [0.95, 0.05], [0.05, 0.95]])
    starts = np.repeat(corners, 4, axis=0) + np.random.default_rng(0).normal(0, 0.01, (12, 2))
    t = np.arange(12, dtype=np.int64) * 10
    poses = Poses(t=t, x=starts[:, 0], y=starts[:, 1], bag=np.zeros(12, dtype=np.int32),
                  bags=("a",), frame="map")  # fmt: skip
    steps = pd.DataFrame({"t_start": t + 5, "state": np.zeros(12, dtype=np.int64)})
    centres = np.array([[0.1, 0.9]])  # nearest the third corner
    cells = partition_steps(steps, poses, centres, seed=1)
    labels = cells.cell.reshape(3, 4)
    assert all(len(set(row)) == 1 for row in labels)  # one cell per corner
    assert len(set(labels[:, 0])) == 3
    assert cells.centre_cell[0] == labels[2, 0]
    found = cells.centres[0, labels[:, 0]]
    np.testing.assert_allclose(found, corners, atol=0.02)
