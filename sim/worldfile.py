"""The public implementation's JSON "world" files, imported to and exported from a table.

The paper's public implementation (DromnHell/meta-control-decision-making-agent) stores an arena
as::

    {"timecount": 607659, "actioncount": 895,
     "transitionActions": [
        {"state": 0, "transitions": [{"action": 0, "state": 1, "prob": 17}, ...]},
        ...]}

``prob`` holds a *count* (its simulator draws s' from a list holding each next state ``prob``
times), the list of states is in no particular order (the public file is in string order:
0, 1, 10, 11, ...), and a triple may appear twice — ``realisticNavWorld.json`` lists
(32, 4, 14) twice with 5 each. Because the public simulator extends its draw list with both, the
import adds them up (10), as that simulator did, and records the triple in ``extra``.

Lossless: :func:`import_world` then :func:`export_world` gives the same count for every
(s, a, s'); the file's other top-level fields (``timecount``, ``actioncount``, any others), the
order of its states and any extra keys of its state entries are kept in ``table.extra`` and come
back on export. The export writes the layout the public files use (one transition a line, tabs,
transitions by action and then by next state in string order), so a re-export of a public file
differs from it only where it listed a triple twice or out of that order.

Reset rows (SPEC, "The paper's arena files"): the public files encode the reward's reset inside
the rewarded state's row — every action of state 18 leads to states 0 and 32 with count 1 each —
so that row holds no real dynamics. :func:`detect_reset_rows` finds such rows, or the caller names
them; either way they go to ``table.reset_rows``, and the counts themselves are kept as they are.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.core.atomic import atomic_output
from metanav.core.errors import TableError
from metanav.core.table import TransitionTable, check_dense_size
from metanav.sim.errors import WorldFileError

__all__ = [
    "MAX_RESET_TARGETS",
    "detect_reset_rows",
    "export_world",
    "import_world",
]

#: A reset row sends every action to the task's initial states: "a few" of them.
MAX_RESET_TARGETS = 4

_LIST_KEY = "transitionActions"
# Keys of table.extra that the import writes; the file's own fields live under "world_fields".
_FIELDS = "world_fields"
_ORDER = "world_state_order"
_ENTRY_FIELDS = "world_entry_fields"
_MERGED = "world_duplicates_merged"
_SOURCE = "world_source"
#: Top-level fields of the public files that count something (kept, and checked on import).
_COUNT_FIELDS = ("timecount", "actioncount")


def detect_reset_rows(counts: NDArray[np.int64]) -> tuple[int, ...]:
    """States whose row is a reset encoding rather than dynamics.

    A row is one when every action was tried, every count is exactly 1, every action leads to
    the same set of next states, that set holds at most :data:`MAX_RESET_TARGETS` states and not
    the state itself (a real row with so few, so regular outcomes would have to leave the state
    to the same places whatever the direction, once each).
    """
    counts = np.asarray(counts)
    found: list[int] = []
    for state in range(counts.shape[0]):
        row = counts[state]  # (A, S)
        if not (row.sum(axis=1) > 0).all() or row.max(initial=0) != 1:
            continue
        targets = row > 0
        if not (targets == targets[0]).all():
            continue
        n_targets = int(targets[0].sum())
        if n_targets <= MAX_RESET_TARGETS and not targets[0, state]:
            found.append(state)
    return tuple(found)


def import_world(
    path: Path,
    *,
    reset_rows: Sequence[int] | None = None,
    detect_resets: bool = True,
    n_actions: int = 8,
) -> TransitionTable:
    """Read a world file into a :class:`TransitionTable` of counts.

    ``reset_rows`` names the reset-encoding rows outright; otherwise they are detected
    (:func:`detect_reset_rows`) unless ``detect_resets`` is false. States are the ids the file
    uses (0 .. highest id); actions must lie in ``0 .. n_actions - 1``.
    """
    path = Path(path)
    where = str(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        msg = f"{where!r} does not exist; give the path of a world .json file"
        raise WorldFileError(msg) from err
    except (OSError, UnicodeDecodeError) as err:
        msg = f"{where!r} cannot be read ({err}); give a readable world .json file"
        raise WorldFileError(msg) from err
    except RecursionError as err:
        msg = f"{where!r} nests its JSON too deep to be a world file; give a world .json file"
        raise WorldFileError(msg) from err
    except json.JSONDecodeError as err:
        msg = (
            f"{where!r} is not valid JSON (line {err.lineno}, column {err.colno}: {err.msg}); "
            "fix the file or give another world file"
        )
        raise WorldFileError(msg) from err
    if not isinstance(raw, dict):
        msg = f"{where!r} must hold a JSON object with {_LIST_KEY!r}, not a {type(raw).__name__}"
        raise WorldFileError(msg)
    if _LIST_KEY not in raw:
        msg = (
            f"{where!r} has no key {_LIST_KEY!r} (it has {sorted(raw)!r}); "
            "give a world file of the public implementation's format"
        )
        raise WorldFileError(msg)
    for name in _COUNT_FIELDS:
        value = raw.get(name, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            msg = f"{where!r}: {name!r} is {value!r}; it counts, so it must be an integer >= 0"
            raise WorldFileError(msg)
    entries = raw[_LIST_KEY]
    if not isinstance(entries, list):
        msg = f"{where!r}: {_LIST_KEY!r} must be a list of states, not {type(entries).__name__}"
        raise WorldFileError(msg)

    triples: list[tuple[int, int, int, int]] = []
    where_from: list[str] = []  # the key of each triple, to name it
    order: list[int] = []
    entry_fields: dict[str, dict[str, Any]] = {}
    for i, entry in enumerate(entries):
        key = f"{_LIST_KEY}[{i}]"
        if not isinstance(entry, dict):
            msg = f"{where!r}: {key} must be an object with 'state' and 'transitions'"
            raise WorldFileError(msg)
        state = _integer(entry, "state", key, where)
        if state in order:
            msg = f"{where!r}: {key} repeats state {state!r}; a state must appear once"
            raise WorldFileError(msg)
        order.append(state)
        transitions = entry.get("transitions")
        if not isinstance(transitions, list):
            msg = f"{where!r}: {key} needs a list under key 'transitions'"
            raise WorldFileError(msg)
        others = {k: v for k, v in entry.items() if k not in ("state", "transitions")}
        if others:
            entry_fields[str(state)] = others
        for j, transition in enumerate(transitions):
            tkey = f"{key}.transitions[{j}]"
            if not isinstance(transition, dict):
                msg = f"{where!r}: {tkey} must be an object with 'action', 'state' and 'prob'"
                raise WorldFileError(msg)
            action = _integer(transition, "action", tkey, where)
            if not 0 <= action < n_actions:
                msg = f"{where!r}: {tkey}.action is {action!r}; actions lie in 0..{n_actions - 1}"
                raise WorldFileError(msg)
            target = _integer(transition, "state", tkey, where)
            count = _integer(transition, "prob", tkey, where, what="a count")
            triples.append((state, action, target, count))
            where_from.append(tkey)

    if not triples:
        msg = f"{where!r} has no transitions; a world needs at least one counted transition"
        raise WorldFileError(msg)
    table_rows = np.array(triples, dtype=np.int64)
    if table_rows.min(axis=0)[[0, 2, 3]].min() < 0:
        msg = f"{where!r} has a negative state id or count; ids and counts are >= 0"
        raise WorldFileError(msg)
    listed = set(order)
    for (_, _, target, _), tkey in zip(triples, where_from, strict=True):
        if target not in listed:
            msg = (
                f"{where!r}: {tkey}.state is {target!r}, a state no entry of the file lists "
                f"(it lists {len(order)} states, {min(order)}..{max(order)}); fix the next state "
                "or add the state's entry"
            )
            raise WorldFileError(msg)
    n_states = int(max(table_rows[:, 0].max(), table_rows[:, 2].max())) + 1
    try:
        check_dense_size(n_states, n_actions, where)
    except TableError as err:
        raise WorldFileError(str(err)) from err
    counts = np.zeros((n_states, n_actions, n_states), dtype=np.int64)
    np.add.at(counts, (table_rows[:, 0], table_rows[:, 1], table_rows[:, 2]), table_rows[:, 3])

    keys = table_rows[:, :3]
    uniq, seen = np.unique(keys, axis=0, return_counts=True)
    merged = [[int(v) for v in row] for row in uniq[seen > 1]]

    if reset_rows is not None:
        resets = tuple(sorted({int(s) for s in reset_rows}))
        bad = [s for s in resets if not 0 <= s < n_states]
        if bad:
            msg = f"reset row {bad[0]!r} is not a state of {where!r} (0..{n_states - 1})"
            raise WorldFileError(msg)
    elif detect_resets:
        resets = detect_reset_rows(counts)
    else:
        resets = ()

    extra: dict[str, Any] = {
        # pairs, not a dict: provenance JSON sorts keys, and the file's own order should survive
        _FIELDS: [[k, v] for k, v in raw.items() if k != _LIST_KEY],
        _ORDER: order,
        _SOURCE: path.name,
    }
    if entry_fields:
        extra[_ENTRY_FIELDS] = entry_fields
    if merged:
        extra[_MERGED] = merged
    return TransitionTable(counts=counts, reset_rows=resets, extra=extra)


def _integer(
    obj: Mapping[str, Any], name: str, key: str, where: str, what: str = "an integer"
) -> int:
    if name not in obj:
        msg = f"{where!r}: {key} has no key {name!r}; every entry needs it"
        raise WorldFileError(msg)
    value = obj[name]
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        msg = f"{where!r}: {key}.{name} is {value!r}; it must be {what}"
        raise WorldFileError(msg)
    if not 0 <= value < _LARGEST:  # ids and counts: int64 at most (a table's columns)
        shown = repr(value) if len(str(value)) <= 30 else f"an integer of {len(str(value))} digits"
        msg = f"{where!r}: {key}.{name} is {shown}; it must be {what} from 0 to 2**62"
        raise WorldFileError(msg)
    return value


#: The largest id or count a world file may hold: int64 with room for sums.
_LARGEST = 2**62


def export_world(table: TransitionTable, path: Path) -> Path:
    """Write ``table`` as a world file of the public implementation's format, atomically.

    A table imported from a world file gets back its own fields and state order; any other
    table has states in numeric order and no ``timecount``/``actioncount`` (the public simulator
    reads only ``transitionActions``, and metanav does not invent what those fields counted).
    """
    extra = dict(table.extra)
    fields = [(str(k), v) for k, v in extra.get(_FIELDS, []) if k != _LIST_KEY]
    order = _state_order(extra.get(_ORDER), np.asarray(table.tried.any(axis=1)))
    entry_fields: Mapping[str, Mapping[str, Any]] = extra.get(_ENTRY_FIELDS, {})

    lines = ["{"]
    for name, value in fields:
        lines.append(f"\t{json.dumps(name)}:{json.dumps(value)},")
    lines.append("")
    lines.append(f'\t"{_LIST_KEY}":[')
    blocks: list[str] = []
    for state in order:
        row = table.counts[state]
        actions, targets = np.nonzero(row)
        # within an action, next states in string order, as the public files have them
        ranked = sorted(range(len(actions)), key=lambda i: (actions[i], str(targets[i])))
        actions, targets = actions[ranked], targets[ranked]
        head = [f'\t\t{{ "state":{state},']
        for name, value in entry_fields.get(str(state), {}).items():
            head.append(f"\t\t{json.dumps(name)}:{json.dumps(value)},")
        body = [
            f'\t\t\t{{ "action": {a}, "state": {s2}, "prob": {int(row[a, s2])}}}'
            for a, s2 in zip(actions.tolist(), targets.tolist(), strict=True)
        ]
        blocks.append("\n".join(head) + '\n\t\t"transitions":[\n' + ",\n".join(body) + "]\n\n\t\t}")
    lines.append(",\n".join(blocks) + "]")
    lines.append("}")
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _state_order(recorded: Iterable[Any] | None, has_row: NDArray[np.bool_]) -> list[int]:
    """Every state in numeric order; or the import's order, then any state with counts it lacked."""
    n_states = len(has_row)
    if recorded is None:
        return list(range(n_states))
    order = [int(s) for s in recorded if 0 <= int(s) < n_states]
    listed = set(order)
    return order + [s for s in range(n_states) if s not in listed and has_row[s]]
