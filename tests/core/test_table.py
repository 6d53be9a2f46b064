"""Reading a transition table: the sizes it claims are checked against the machine."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.table import TransitionTable


def test_a_table_too_large_for_the_machine_is_refused_with_its_size(tmp_path: Path) -> None:
    from metanav.core.errors import TableError

    table = TransitionTable(np.ones((3, 2, 3), dtype=np.int64))
    path = table.write(tmp_path, Provenance("transitions", 1))
    provenance = read_provenance(path, "transitions", 1)
    provenance.summary["n_states"] = 200_000
    rows = pq.read_table(path)
    write_parquet_atomic(rows, path, provenance)
    # 200000 x 2 x 200000 int64 counts: 596.0 GiB
    with pytest.raises(
        TableError, match=r"200000 states x 2 actions make a dense table of 596\.0 GiB"
    ):
        TransitionTable.read(path)
