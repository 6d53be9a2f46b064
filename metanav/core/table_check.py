"""The checks of a transition table's rows on reading: each bad row named, with its value.

:meth:`metanav.core.table.TransitionTable.read` runs :func:`check_table_rows` on the rows of a
``transitions.parquet`` (as Arrow columns: pandas, ~0.4 s to import, is not needed to read a
table) before it builds the counts, so that the simulator never runs on a table
that does not mean what it says. A table is refused, naming the first bad row (0-based, in file
order) and its value, when:

- it has no rows (a world with no transition: every agent would stand still);
- a ``state``, ``action`` or ``next_state`` is not an integer (a string, a float, a null) or lies
  outside ``0..n_states - 1`` (``0..n_actions - 1`` for actions);
- a ``count`` is not a finite integer >= 0;
- a triple (state, action, next_state) appears twice (counts would be summed silently);
- a ``probability``, where the column is there, is not finite, or differs from what the counts
  give, ``count / (sum of the counts of its (state, action))``, by more than
  :data:`PROBABILITY_TOLERANCE`. Without the column the probabilities are derived from the counts.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from metanav.core.arrow_numpy import to_numpy
from metanav.core.errors import TableError

__all__ = ["PROBABILITY_TOLERANCE", "TableRows", "check_table_rows"]

#: How far a stored probability may lie from the counts' (written as float64 from the counts).
PROBABILITY_TOLERANCE = 1e-6

_IDS = ("state", "action", "next_state")

#: A checked table's rows: state, action, next_state and count, as int64 arrays in file order.
TableRows = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]


def _plain(value: object) -> object:
    """A numpy scalar as the Python value it holds (``0``, not ``np.int32(0)``)."""
    return value.item() if isinstance(value, np.generic) else value


def _numeric(kind: pa.DataType) -> bool:
    return bool(pa.types.is_integer(kind) or pa.types.is_floating(kind))


def _values(rows: pa.Table, column: str) -> np.ndarray:
    """A column as numpy: numbers (a null as NaN), anything else as Python objects."""
    data = rows.column(column)
    if _numeric(data.type):
        return to_numpy(data)
    return np.asarray(data.to_pylist(), dtype=object)


def _row(rows: pa.Table, columns: dict[str, np.ndarray], i: int) -> str:
    values = ", ".join(f"{c} {_plain(columns[c][i])!r}" for c in _IDS if c in rows.column_names)
    return f"row {i} ({values})"


def _integral(
    rows: pa.Table, columns: dict[str, np.ndarray], column: str, where: str
) -> NDArray[np.int64]:
    values = columns[column]
    if not _numeric(rows.column(column).type):
        bad = next(
            (
                i
                for i, v in enumerate(values)
                if isinstance(v, bool) or not isinstance(v, int | np.integer)
            ),
            0,
        )
        msg = (
            f"{where}: {column} must hold integers, but {_row(rows, columns, bad)} has "
            f"{_plain(values[bad])!r}; rewrite the table with integer ids and counts"
        )
        raise TableError(msg)
    numbers = values.astype(np.float64)
    whole = np.isfinite(numbers) & (numbers == np.round(numbers))
    if not whole.all():
        bad = int(np.flatnonzero(~whole)[0])
        msg = (
            f"{where}: {column} must hold whole numbers, but {_row(rows, columns, bad)} has "
            f"{_plain(values[bad])!r}; rewrite the table with integer ids and counts"
        )
        raise TableError(msg)
    return numbers.astype(np.int64) if values.dtype.kind == "f" else values.astype(np.int64)


def _first_repeat(keys: NDArray[np.int64]) -> tuple[int, int] | None:
    """(earlier, later) rows of the first row, in file order, whose key an earlier row has."""
    order = np.argsort(keys, kind="stable")
    ranked = keys[order]
    again = np.flatnonzero(ranked[1:] == ranked[:-1]) + 1
    if not again.size:
        return None
    later = int(order[again].min())
    return int(np.flatnonzero(keys == keys[later])[0]), later


def check_table_rows(rows: pa.Table, where: str, n_states: int, n_actions: int) -> TableRows:
    """Refuse, with a one-line :class:`TableError` naming the row, a table's rows that do not
    make a table of ``n_states`` states and ``n_actions`` actions (see the module docstring);
    return them as int64 arrays."""
    missing = [c for c in (*_IDS, "count") if c not in rows.column_names]
    if missing:
        msg = f"{where}: no column {missing[0]!r} (it has {rows.column_names!r})"
        raise TableError(msg)
    if rows.num_rows == 0:
        msg = f"{where} holds no transitions; a table needs at least one counted transition"
        raise TableError(msg)
    columns = {c: _values(rows, c) for c in (*_IDS, "count")}
    ids = {c: _integral(rows, columns, c, where) for c in _IDS}
    for column, size in (("state", n_states), ("action", n_actions), ("next_state", n_states)):
        outside = (ids[column] < 0) | (ids[column] >= size)
        if outside.any():
            bad = int(np.flatnonzero(outside)[0])
            msg = (
                f"{where}: {_row(rows, columns, bad)} has {column} {int(ids[column][bad])!r}, "
                f"outside 0..{size - 1} (the table's {size} {column.replace('next_', '')}s)"
            )
            raise TableError(msg)
    counts = _integral(rows, columns, "count", where)
    if (counts < 0).any():
        bad = int(np.flatnonzero(counts < 0)[0])
        msg = f"{where}: {_row(rows, columns, bad)} has count {int(counts[bad])!r}; counts are >= 0"
        raise TableError(msg)
    state, action, next_state = ids["state"], ids["action"], ids["next_state"]
    pair = state * n_actions + action
    repeat = _first_repeat(pair * n_states + next_state)
    if repeat is not None:
        first, second = repeat
        msg = (
            f"{where}: {_row(rows, columns, second)} repeats row {first}; a triple appears once "
            "(add the counts up into one row)"
        )
        raise TableError(msg)
    found = (state, action, next_state, counts)
    if "probability" not in rows.column_names:
        return found
    stored = rows.column("probability")
    if not _numeric(stored.type):
        msg = f"{where}: probability must hold numbers, not {stored.type}"
        raise TableError(msg)
    probability = to_numpy(stored).astype(np.float64)
    total = np.bincount(pair, weights=counts, minlength=n_states * n_actions)[pair]
    with np.errstate(invalid="ignore", divide="ignore"):
        expected = np.where(total > 0, counts / np.maximum(total, 1), 0.0)
    wrong = ~np.isfinite(probability) | (np.abs(probability - expected) > PROBABILITY_TOLERANCE)
    if wrong.any():
        bad = int(np.flatnonzero(wrong)[0])
        msg = (
            f"{where}: {_row(rows, columns, bad)} has probability {float(probability[bad])!r}, "
            f"but its count {int(counts[bad])} of {int(total[bad])} gives "
            f"{float(expected[bad])!r}; fix the count or the probability (or drop the "
            "probability column: it is derived)"
        )
        raise TableError(msg)
    return found
