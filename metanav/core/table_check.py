"""The checks of a transition table's rows on reading: each bad row named, with its value.

:meth:`metanav.core.table.TransitionTable.read` runs :func:`check_table_frame` on the rows of a
``transitions.parquet`` before it builds the counts, so that the simulator never runs on a table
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
import pandas as pd

from metanav.core.errors import TableError

__all__ = ["PROBABILITY_TOLERANCE", "check_table_frame"]

#: How far a stored probability may lie from the counts' (written as float64 from the counts).
PROBABILITY_TOLERANCE = 1e-6

_IDS = ("state", "action", "next_state")


def _plain(value: object) -> object:
    """A numpy scalar as the Python value it holds (``0``, not ``np.int32(0)``)."""
    return value.item() if isinstance(value, np.generic) else value


def _row(frame: pd.DataFrame, i: int) -> str:
    values = ", ".join(f"{c} {_plain(frame[c].iloc[i])!r}" for c in _IDS if c in frame.columns)
    return f"row {i} ({values})"


def _integral(frame: pd.DataFrame, column: str, where: str) -> np.ndarray:
    series = frame[column]
    if pd.api.types.is_bool_dtype(series) or not pd.api.types.is_numeric_dtype(series):
        bad = next(
            (i for i, v in enumerate(series) if not isinstance(v, int | np.integer)),
            0,
        )
        msg = (
            f"{where}: {column} must hold integers, but {_row(frame, bad)} has "
            f"{_plain(series.iloc[bad])!r}; rewrite the table with integer ids and counts"
        )
        raise TableError(msg)
    values = series.to_numpy(dtype=np.float64, na_value=np.nan)
    whole = np.isfinite(values) & (values == np.round(values))
    if not whole.all():
        bad = int(np.flatnonzero(~whole)[0])
        msg = (
            f"{where}: {column} must hold whole numbers, but {_row(frame, bad)} has "
            f"{_plain(series.iloc[bad])!r}; rewrite the table with integer ids and counts"
        )
        raise TableError(msg)
    return values.astype(np.int64)


def check_table_frame(frame: pd.DataFrame, where: str, n_states: int, n_actions: int) -> None:
    """Refuse, with a one-line :class:`TableError` naming the row, a table's rows that do not
    make a table of ``n_states`` states and ``n_actions`` actions; see the module docstring."""
    missing = [c for c in (*_IDS, "count") if c not in frame.columns]
    if missing:
        msg = f"{where}: no column {missing[0]!r} (it has {list(frame.columns)!r})"
        raise TableError(msg)
    if len(frame) == 0:
        msg = f"{where} holds no transitions; a table needs at least one counted transition"
        raise TableError(msg)
    ids = {c: _integral(frame, c, where) for c in _IDS}
    for column, size in (("state", n_states), ("action", n_actions), ("next_state", n_states)):
        outside = (ids[column] < 0) | (ids[column] >= size)
        if outside.any():
            bad = int(np.flatnonzero(outside)[0])
            msg = (
                f"{where}: {_row(frame, bad)} has {column} {int(ids[column][bad])!r}, outside "
                f"0..{size - 1} (the table's {size} {column.replace('next_', '')}s)"
            )
            raise TableError(msg)
    counts = _integral(frame, "count", where)
    if (counts < 0).any():
        bad = int(np.flatnonzero(counts < 0)[0])
        msg = f"{where}: {_row(frame, bad)} has count {int(counts[bad])!r}; counts are >= 0"
        raise TableError(msg)
    keys = pd.DataFrame(ids)
    repeated = keys.duplicated(keep=False).to_numpy()
    if repeated.any():
        first, second = (int(i) for i in np.flatnonzero(repeated)[:2])
        msg = (
            f"{where}: {_row(frame, second)} repeats row {first}; a triple appears once "
            "(add the counts up into one row)"
        )
        raise TableError(msg)
    if "probability" not in frame.columns:
        return
    stored = frame["probability"]
    if not pd.api.types.is_numeric_dtype(stored) or pd.api.types.is_bool_dtype(stored):
        msg = f"{where}: probability must hold numbers, not {stored.dtype}"
        raise TableError(msg)
    probability = stored.to_numpy(dtype=np.float64, na_value=np.nan)
    totals = keys.assign(count=counts).groupby(["state", "action"])["count"].transform("sum")
    total = totals.to_numpy(dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        expected = np.where(total > 0, counts / np.maximum(total, 1), 0.0)
    wrong = ~np.isfinite(probability) | (np.abs(probability - expected) > PROBABILITY_TOLERANCE)
    if wrong.any():
        bad = int(np.flatnonzero(wrong)[0])
        msg = (
            f"{where}: {_row(frame, bad)} has probability {float(probability[bad])!r}, but its "
            f"count {int(counts[bad])} of {int(total[bad])} gives {float(expected[bad])!r}; "
            "fix the count or the probability (or drop the probability column: it is derived)"
        )
        raise TableError(msg)
