"""Reading a table's rows without pandas: the repeats named in file order, the import kept out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from metanav.core.errors import TableError
from metanav.core.provenance import Provenance
from metanav.core.table import TransitionTable
from metanav.core.table_check import check_table_rows


def test_the_first_repeated_row_in_file_order_is_named() -> None:
    # rows 0 and 2 are one triple, rows 1 and 3 another: row 2 is the first repeat (of row 0)
    rows = pa.table(
        {
            "state": [0, 1, 0, 1],
            "action": [0, 0, 0, 0],
            "next_state": [1, 0, 1, 0],
            "count": [1, 2, 3, 4],
        }
    )
    with pytest.raises(
        TableError, match=r"^t: row 2 \(state 0, action 0, next_state 1\) repeats row 0;"
    ):
        check_table_rows(rows, "t", 2, 8)


def test_rows_come_back_as_int64_in_file_order() -> None:
    rows = pa.table(
        {
            "state": pa.array([1, 0], pa.int32()),
            "action": pa.array([3, 7], pa.int8()),
            "next_state": [0, 1],
            "count": [2.0, 5.0],  # whole floats are counts
            "probability": [1.0, 1.0],
        }
    )
    found = check_table_rows(rows, "t", 2, 8)
    assert [a.tolist() for a in found] == [[1, 0], [3, 7], [0, 1], [2, 5]]
    assert all(a.dtype == "int64" for a in found)


def test_reading_a_table_imports_no_pandas(tmp_path: Path) -> None:
    table = np.zeros((3, 8, 3), dtype=np.int64)
    table[0, 1, 2], table[2, 0, 0] = 4, 1
    TransitionTable(table).write(tmp_path, Provenance("transitions", 1))
    code = (
        "import sys; from metanav.core.table import TransitionTable\n"
        f"t = TransitionTable.read({str(tmp_path)!r})\n"
        "print(int(t.counts[0, 1, 2]), int(t.counts.sum()), 'pandas' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["4", "5", "False"]
