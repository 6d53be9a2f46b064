"""The transition table: the learned simulator, as counts n(s, a, s').

States are the integers ``0 .. n_states - 1`` and actions ``0 .. n_actions - 1`` (the eight
allocentric directions of the paper, 0 = +x, counter-clockwise). The table keeps counts, not
probabilities, so that nothing is lost when tables are merged, blocked or written back to the
public implementation's JSON world format; ``P(s'|s, a) = n / sum n``. A pair (s, a) never tried
has no counts and no probabilities: it is listed (:meth:`TransitionTable.untried_pairs`), not
invented.

On disk it is ``transitions.parquet`` (schema :data:`metanav.core.schemas.TRANSITIONS`), a long
table of the tried triples; its metadata keeps the sizes, the untried pairs, and the rows that
encode a reset rather than real dynamics (see SPEC, "The paper's arena files").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from metanav.core.atomic import write_parquet_atomic
from metanav.core.capacity import machine_memory
from metanav.core.errors import TableError
from metanav.core.provenance import Provenance, read_provenance, unmatched_siblings
from metanav.core.schemas import TRANSITIONS
from metanav.core.table_check import TableRows, check_table_rows

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["TABLE_FILE", "TransitionTable", "check_dense_size"]


def check_dense_size(n_states: int, n_actions: int, what: str) -> None:
    """Refuse a table whose dense counts (n_states x n_actions x n_states int64, as the
    simulator holds them) would take more than half of this machine's memory, with the figure.
    """
    need = n_states * n_actions * n_states * 8
    have = machine_memory()
    if need > have // 2:
        msg = (
            f"{what}: {n_states} states x {n_actions} actions make a dense table of "
            f"{need / 2**30:.1f} GiB, more than half of this machine's {have / 2**30:.0f} GiB; "
            "a table of that size is not something metanav can simulate here"
        )
        raise TableError(msg)


TABLE_FILE = "transitions.parquet"


@dataclass(frozen=True)
class TransitionTable:
    """Counts n(s, a, s') of shape (n_states, n_actions, n_states).

    ``reset_rows`` names states whose row encodes the paper's reset (every action leads to the
    initial states, one count each) rather than the state's real dynamics. ``extra`` carries the
    metadata a table was made with (provenance of its inputs, a world file's own fields).
    """

    counts: NDArray[np.int64]
    reset_rows: tuple[int, ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        counts = np.asarray(self.counts)
        if counts.ndim != 3 or counts.shape[0] != counts.shape[2]:
            msg = f"transition counts must have shape (S, A, S), not {counts.shape!r}"
            raise TableError(msg)
        if counts.size and counts.min() < 0:
            msg = "transition counts must be non-negative"
            raise TableError(msg)
        object.__setattr__(self, "counts", counts.astype(np.int64, copy=False))

    @property
    def n_states(self) -> int:
        return int(self.counts.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.counts.shape[1])

    @property
    def tried(self) -> NDArray[np.bool_]:
        """(S, A): whether (s, a) was ever observed."""
        return np.asarray(self.counts.sum(axis=2) > 0)

    def untried_pairs(self) -> list[tuple[int, int]]:
        """The (state, action) pairs that have no observed outcome, in order."""
        states, actions = np.nonzero(~self.tried)
        return [(int(s), int(a)) for s, a in zip(states, actions, strict=True)]

    def probabilities(self) -> NDArray[np.float64]:
        """P(s'|s, a) of shape (S, A, S); an untried pair's row is all zeros."""
        totals = self.counts.sum(axis=2, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            probs = np.where(totals > 0, self.counts / np.maximum(totals, 1), 0.0)
        return np.asarray(probs, dtype=np.float64)

    # ----------------------------------------------------------------- the long (Parquet) form

    def to_frame(self) -> pd.DataFrame:
        """The tried triples as rows of (state, action, next_state, count, probability)."""
        import pandas as pd  # here: reading a table, the simulator's start, does without it

        s, a, s2 = np.nonzero(self.counts)
        probs = self.probabilities()
        return pd.DataFrame(
            {
                "state": s.astype(np.int32),
                "action": a.astype(np.int8),
                "next_state": s2.astype(np.int32),
                "count": self.counts[s, a, s2],
                "probability": probs[s, a, s2],
            }
        )

    @classmethod
    def from_frame(
        cls,
        frame: pd.DataFrame,
        n_states: int | None = None,
        n_actions: int = 8,
        reset_rows: tuple[int, ...] = (),
        extra: Mapping[str, Any] | None = None,
    ) -> TransitionTable:
        """Build from rows of (state, action, next_state, count); repeated triples add up."""
        missing = {"state", "action", "next_state", "count"} - set(frame.columns)
        if missing:
            msg = f"a transition frame needs the columns {sorted(missing)!r}"
            raise TableError(msg)
        unusable = [c for c in ("state", "action", "next_state", "count") if frame[c].isna().any()]
        if unusable:
            msg = f"a transition frame's {unusable[0]!r} has a missing or NaN value"
            raise TableError(msg)
        s = frame["state"].to_numpy(np.int64)
        a = frame["action"].to_numpy(np.int64)
        s2 = frame["next_state"].to_numpy(np.int64)
        n = frame["count"].to_numpy(np.int64)
        highest = int(max(s.max(initial=-1), s2.max(initial=-1)))
        lowest = int(min(s.min(initial=0), s2.min(initial=0)))
        size = highest + 1 if n_states is None else n_states
        if highest >= size or lowest < 0:
            found = lowest if lowest < 0 else highest
            msg = f"state ids must lie in 0..{size - 1}, found {found!r}"
            raise TableError(msg)
        if len(a) and (a.min() < 0 or a.max() >= n_actions):
            found = int(a.min()) if a.min() < 0 else int(a.max())
            msg = f"actions must lie in 0..{n_actions - 1}, found {found!r}"
            raise TableError(msg)
        return cls._from_rows((s, a, s2, n), size, n_actions, reset_rows, extra)

    @classmethod
    def _from_rows(
        cls,
        rows: TableRows,
        n_states: int,
        n_actions: int,
        reset_rows: tuple[int, ...],
        extra: Mapping[str, Any] | None,
    ) -> TransitionTable:
        """Counts from rows of ids in range; repeated triples add up."""
        s, a, s2, n = rows
        counts = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
        np.add.at(counts, (s, a, s2), n)
        return cls(counts=counts, reset_rows=tuple(reset_rows), extra=dict(extra or {}))

    def write(self, directory: Path, provenance: Provenance) -> Path:
        """Write ``directory/transitions.parquet`` atomically; returns its path."""
        provenance.schema, provenance.schema_version = TRANSITIONS.name, TRANSITIONS.version
        provenance.summary.update(
            {
                "n_states": self.n_states,
                "n_actions": self.n_actions,
                "transitions": int(self.counts.sum()),
                "untried_pairs": self.untried_pairs(),
                "reset_rows": list(self.reset_rows),
            }
        )
        if self.extra:
            provenance.parameters.setdefault("table_extra", dict(self.extra))
        table = pa.Table.from_pandas(
            self.to_frame(), schema=TRANSITIONS.arrow, preserve_index=False
        )
        path = Path(directory) / TABLE_FILE
        write_parquet_atomic(table, path, provenance)
        return path

    @classmethod
    def read(cls, path: Path) -> TransitionTable:
        """Read a ``transitions.parquet`` file, or the one inside a directory."""
        path = Path(path)
        if path.is_dir():
            path = path / TABLE_FILE
        if not path.exists():
            msg = (
                f"no transition table at {str(path)!r}; make one with `metanav transitions` "
                "or `metanav world import`"
            )
            raise TableError(msg)
        provenance = read_provenance(path, TRANSITIONS.name, TRANSITIONS.version)
        mixed = unmatched_siblings(path, provenance)
        if mixed:
            name, recorded, actual = mixed[0]
            other = actual if actual.startswith("(") else actual[:12]  # "(another size)"
            msg = (
                f"{str(path)!r} was made with another {name} than the one beside it (sha256 "
                f"{recorded[:12]}, not {other}): the folder mixes two runs; run "
                "`metanav transitions` (or `metanav estimate`) into it again"
            )
            raise TableError(msg)
        with pq.ParquetFile(path) as file:  # not pq.read_table, which imports pyarrow.dataset
            rows = file.read()
        summary = provenance.summary
        sizes = {}
        for key in ("n_states", "n_actions"):
            value = summary.get(key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                msg = f"{str(path)!r}: its metadata gives {key} {value!r}; expected an integer >= 1"
                raise TableError(msg)
            sizes[key] = value
        n_states, n_actions = sizes["n_states"], sizes["n_actions"]
        check_dense_size(n_states, n_actions, str(path))
        return cls._from_rows(
            check_table_rows(rows, repr(str(path)), n_states, n_actions),
            n_states,
            n_actions,
            tuple(int(s) for s in summary.get("reset_rows", [])),
            provenance.parameters.get("table_extra", {}),
        )
