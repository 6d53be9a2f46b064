"""Columns between numpy and Arrow without pandas: what the simulator's short runs read and write.

pyarrow imports pandas, when it is installed, on its first conversion between numpy and Arrow
(``pa.array`` of an ndarray, ``Array.to_numpy``): ~0.4 s, as long as a short ``metanav
replicate`` takes without it. The columns metanav moves in its hot paths (a table's rows, a run's
trace, the curves a summary reads) are fixed-width numbers, booleans and short strings, which
map onto Arrow's buffers directly; these two functions build them from the buffers, with the
results of pyarrow's own conversions (tests compare the two on random columns):

- :func:`to_numpy`: a numeric or boolean column as an ndarray of its type; with nulls, NaN at
  the nulls, in float64 for integers (as ``to_numpy(zero_copy_only=False)`` gives; a boolean
  with nulls is 1.0 / 0.0 / NaN, where pyarrow gives objects). The array may share the
  column's memory: it is then read-only.
- :func:`from_numpy`: an ndarray as a column of a numeric, boolean or string Arrow type, a
  ``mask`` or, without one, a float's NaN as null (``pa.array(values, type, mask,
  from_pandas=True)``);
  a value the type cannot hold is refused, not wrapped.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

__all__ = ["from_numpy", "to_numpy"]

_FIXED: dict[pa.DataType, np.dtype[np.generic]] = {
    kind: np.dtype(dtype)
    for kind, dtype in (
        (pa.int8(), np.int8),
        (pa.int16(), np.int16),
        (pa.int32(), np.int32),
        (pa.int64(), np.int64),
        (pa.uint8(), np.uint8),
        (pa.uint16(), np.uint16),
        (pa.uint32(), np.uint32),
        (pa.uint64(), np.uint64),
        (pa.float32(), np.float32),
        (pa.float64(), np.float64),
    )
}


def _bits(buffer: pa.Buffer, offset: int, n: int) -> NDArray[np.bool_]:
    """Arrow's little-endian bitmap ``buffer`` as booleans, from bit ``offset`` for ``n`` bits."""
    packed = np.frombuffer(buffer, dtype=np.uint8)
    return np.unpackbits(packed, bitorder="little")[offset : offset + n].astype(bool)


def _chunk(array: pa.Array) -> NDArray[np.generic]:
    n, offset, kind = len(array), array.offset, array.type
    if pa.types.is_null(kind):
        return np.full(n, np.nan)
    if not (pa.types.is_boolean(kind) or kind in _FIXED):
        msg = f"no conversion to numpy here for an Arrow {kind} column"
        raise TypeError(msg)
    dtype = np.dtype(bool) if pa.types.is_boolean(kind) else _FIXED[kind]
    if n == 0:
        return np.empty(0, dtype=dtype)
    validity, data = array.buffers()[:2]
    values: NDArray[np.generic]
    if pa.types.is_boolean(kind):
        values = _bits(data, offset, n)
    else:
        values = np.frombuffer(data, dtype=dtype, count=offset + n)[offset:]
    if array.null_count:
        values = values.astype(dtype if dtype.kind == "f" else np.float64)
        values[~_bits(validity, offset, n)] = np.nan
    return values


def to_numpy(column: pa.Array | pa.ChunkedArray) -> NDArray[np.generic]:
    """``column`` (numbers or booleans) as numpy, NaN at its nulls; see the module docstring."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    if not chunks:
        return _chunk(pa.nulls(0, column.type))
    if len(chunks) == 1:
        return _chunk(chunks[0])
    return np.concatenate([_chunk(c) for c in chunks])


def from_numpy(
    values: NDArray[np.generic], kind: pa.DataType, mask: NDArray[np.bool_] | None = None
) -> pa.Array:
    """``values`` (1-D) as an Arrow array of type ``kind``, null where ``mask`` is true (and,
    for a float type, where a value is NaN); see the module docstring."""
    values = np.asarray(values)
    n = len(values)
    nulls = np.zeros(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if pa.types.is_string(kind):
        return _strings(values, nulls)
    if pa.types.is_boolean(kind):
        data = pa.py_buffer(np.packbits(values.astype(bool), bitorder="little"))
    elif kind in _FIXED:
        dtype = _FIXED[kind]
        if dtype.kind == "f" and mask is None:
            nulls = np.isnan(values.astype(np.float64))
        cast = np.ascontiguousarray(values.astype(dtype))
        if dtype.kind != "f" and not np.array_equal(cast, values):
            bad = values[cast != values][0].item()
            msg = f"the value {bad!r} does not fit an Arrow {kind} column"
            raise ValueError(msg)
        data = pa.py_buffer(cast)
    else:
        msg = f"no conversion from numpy here to an Arrow {kind} column"
        raise TypeError(msg)
    return pa.Array.from_buffers(kind, n, [_validity(nulls), data], null_count=int(nulls.sum()))


def _validity(nulls: NDArray[np.bool_]) -> pa.Buffer | None:
    return pa.py_buffer(np.packbits(~nulls, bitorder="little")) if nulls.any() else None


def _strings(values: NDArray[np.generic], nulls: NDArray[np.bool_]) -> pa.Array:
    missing = nulls | np.asarray([v is None for v in values.tolist()], dtype=bool)
    encoded = [b"" if m else str(v).encode() for v, m in zip(values.tolist(), missing, strict=True)]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    buffers = [_validity(missing), pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
    return pa.Array.from_buffers(pa.string(), len(encoded), buffers, null_count=int(missing.sum()))
