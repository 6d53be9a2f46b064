"""Columns between numpy and Arrow by their buffers: pyarrow's own conversions, without pandas."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from metanav.core.arrow_numpy import from_numpy, to_numpy

KINDS = [pa.int8(), pa.int32(), pa.int64(), pa.uint16(), pa.float32(), pa.float64(), pa.bool_()]


def _random(kind: pa.DataType, n: int, rng: np.random.Generator) -> np.ndarray:
    if pa.types.is_boolean(kind):
        return rng.random(n) < 0.5
    if pa.types.is_floating(kind):
        return rng.normal(size=n).astype(kind.to_pandas_dtype())
    dtype = np.dtype(kind.to_pandas_dtype())
    info = np.iinfo(dtype)
    return rng.integers(max(info.min, -1000), min(info.max, 1000), n, dtype=dtype)


@pytest.mark.parametrize("kind", KINDS, ids=str)
def test_both_ways_equal_pyarrows_conversions(kind: pa.DataType) -> None:
    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(0, 70))
        values = _random(kind, n, rng)
        mask = rng.random(n) < 0.2 if trial % 2 else None
        if pa.types.is_floating(kind) and n and trial % 3 == 0:
            values[0] = np.nan  # NaN is a null, as with from_pandas=True
        ours = from_numpy(values, kind, mask)
        theirs = pa.array(values, type=kind, mask=mask, from_pandas=True)
        ours.validate(full=True)
        assert ours.type == theirs.type and ours.null_count == theirs.null_count, (kind, trial)
        assert ours.is_null().equals(theirs.is_null()), (kind, trial)
        np.testing.assert_array_equal(  # NaN where it is not a null (a mask was given)
            ours.to_numpy(zero_copy_only=False), theirs.to_numpy(zero_copy_only=False)
        )
        # back, from slices (offsets not on a byte) and from several chunks
        cut = int(rng.integers(0, n + 1))
        for column in (theirs[cut:], pa.chunked_array([theirs[:cut], theirs[cut:]], kind)):
            expected = column.to_numpy(zero_copy_only=False)
            if column.null_count and pa.types.is_boolean(kind):  # pyarrow: objects with None
                expected = np.array([np.nan if v is None else float(v) for v in expected])
            got = to_numpy(column)
            assert got.dtype == expected.dtype, (kind, trial)
            np.testing.assert_array_equal(got, expected)


def test_strings_with_nulls() -> None:
    values = np.array(["MB", "MF", None, "DQN", ""], dtype=object)
    ours = from_numpy(values, pa.string(), np.array([0, 0, 0, 0, 1], bool))
    ours.validate(full=True)
    assert ours.to_pylist() == ["MB", "MF", None, "DQN", None]
    assert from_numpy(np.array(["MB", "MF"]), pa.string()).to_pylist() == ["MB", "MF"]


def test_a_value_the_type_cannot_hold_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^the value 300 does not fit an Arrow int8 column$"):
        from_numpy(np.array([1, 300]), pa.int8())
    with pytest.raises(ValueError, match=r"the value 1\.5 does not fit"):
        from_numpy(np.array([1.5]), pa.int32())
    with pytest.raises(TypeError, match="no conversion to numpy here for an Arrow string"):
        to_numpy(pa.chunked_array([["a"]]))


def test_no_pandas_is_imported() -> None:
    code = (
        "import sys, numpy as np, pyarrow as pa\n"
        "from metanav.core.arrow_numpy import from_numpy, to_numpy\n"
        "a = from_numpy(np.arange(5.0), pa.float64(), np.arange(5) == 2)\n"
        "s = from_numpy(np.array(['MB', 'MF']), pa.string())\n"
        "print(to_numpy(a).tolist(), s.to_pylist(), 'pandas' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[0.0, 1.0, nan, 3.0, 4.0] ['MB', 'MF'] False"
