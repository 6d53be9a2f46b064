"""Trial traces: real-robot trials, from bags or from the public implementation's logs.

``metanav trials BAG... --map STATES.parquet -o OUT_DIR`` writes ``OUT_DIR/trials.parquet`` in
the schema of the replications' traces (:data:`metanav.core.schemas.TRACES`), one run per recording,
so that :mod:`metanav.pipeline.gap.compare` can set real runs against simulated ones (SPEC,
"Replications, figures, reality gap").

From bags. Each bag goes through the same ingest (:func:`metanav.pipeline.ingest.read.ingest`), the
exploration's map (``--map``: the states are the exploration's, never rebuilt) and the same
segmentation (:func:`metanav.pipeline.transitions.segment.segment`) as the exploration. The decision
layer's own topics give the rest of a step's row (ingest's events of kinds ``reward``, ``expert``,
``inference_ns``, ``inference_ops``):

- the winning expert (0 MF, 1 MB, 2 DQN) and its inference time (ns, and counted Bellman
  backups: ``cost_ns``, ``cost_ops``) are published while deciding,
  before the action command: an event belongs to the first command at or after it;
- the reward is published when an action completes: it belongs to the last command strictly
  before it (several in one action add up).

From the public implementation's logs (``--format logs``, or detected): a whitespace-separated
row per step — iteration, state, reward, inference time (s), winning expert, the meta-
controller's probability of the winning expert, the normalised entropies of MF and of MB (their
order in the file, as the logged rows' winners show: the expert with the lower entropy wins),
and the filtered time of the meta-controller's own decision. As SPEC notes, the reward on line N
belongs to action N − 1, so step N takes its reward (and its next state) from line N + 1, and the
last line, whose outcome was never logged, is dropped. The logs record no action: ``action`` is
null. Entropies are converted to bits (× log2 8); the probability of MB is the logged
probability where MB won and its complement where MF did.

Whatever the robot did not record stays null (``winner``, ``p_mb``, ``h_mf``, ``h_mb``,
``cost_ns``, ``cost_ops``, ``mc_ns``, ``learn_ns``, ``action``); the file's summary lists those
columns, and the report says so.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from metanav.agents.registry import agent_names
from metanav.core.events import Events, read_events
from metanav.core.poses import read_poses
from metanav.core.progress import progress_bar
from metanav.core.provenance import (
    InputFile,
    Provenance,
    describe_inputs,
    json_safe,
    read_provenance,
)
from metanav.core.schemas import POSES, TRACES
from metanav.core.traces import write_traces
from metanav.pipeline.errors import GapOptionError, TrialsError
from metanav.pipeline.ingest.read import IngestOptions, ingest
from metanav.pipeline.transitions.segment import segment
from metanav.pipeline.transitions.topology import StateMap
from metanav.sim.task import MAX_REWARD

__all__ = [
    "EXPERT_CODES",
    "TRIALS_FILE",
    "TrialsOptions",
    "TrialsResult",
    "decision_columns",
    "is_public_log",
    "read_public_log",
    "trials_from_bags",
    "trials_from_logs",
    "write_trials",
]

TRIALS_FILE = "trials.parquet"
#: Values of the expert topic (and of ingest's "expert" events).
EXPERT_CODES = {0: "MF", 1: "MB", 2: "DQN"}
_LOG_COLUMNS = 9
_BITS = math.log2(8)
_OPTIONAL = ("action", "winner", "p_mb", "h_mf", "h_mb", "cost_ns", "cost_ops", "mc_ns", "learn_ns")


@dataclass(frozen=True)
class TrialsOptions:
    """What the trials were, and how to read them."""

    agent: str = "MC-EC"  #: the agent that ran the trials (as in the replications' ``agents``)
    seed: int = 0  #: the trials' root seed, where there is one (the seed column)
    #: where the bags have no reward topic: the rewarded state, paid on each arrival in it
    reward_state: int | None = None
    reward_value: float = 1.0
    ingest: IngestOptions = field(default_factory=IngestOptions)

    def __post_init__(self) -> None:
        # the agent is matched against the replications': one the registry does not know
        # would be compared with nothing
        if self.agent not in agent_names():
            known = ", ".join(agent_names())
            msg = f"agent={self.agent!r} is not a known agent; choose from {known}"
            raise GapOptionError("agent", msg)


class TrialsResult(NamedTuple):
    """Where the traces went and what they hold."""

    path: Path
    runs: int
    steps: int
    not_recorded: list[str]


def decision_columns(
    t_start: np.ndarray, commands: np.ndarray, events: Events, bag: str
) -> dict[str, np.ndarray]:
    """Reward, winner code and inference time of each step (NaN where not recorded).

    ``t_start`` are the steps' command times, ``commands`` every command time of the bag
    (sorted; finished or not), so that an event is tied to its own command.
    """
    index = np.searchsorted(commands, t_start)
    out: dict[str, np.ndarray] = {}
    for kind in ("expert", "inference_ns", "inference_ops"):
        t, value = events.select(kind, bag)
        owner = np.searchsorted(commands, t, side="left")  # first command at or after
        last = np.full(len(commands) + 1, np.nan)
        # times are sorted: a command's last event is the one that counts
        owners, from_end = np.unique(owner[::-1], return_index=True)
        last[owners] = value[len(owner) - 1 - from_end]
        out[kind] = last[index]
    t, value = events.select("reward", bag)
    owner = np.searchsorted(commands, t, side="left") - 1  # last command strictly before
    total = np.zeros(len(commands))
    seen = np.zeros(len(commands), dtype=bool)
    valid = owner >= 0
    np.add.at(total, owner[valid], value[valid])
    seen[owner[valid]] = True
    out["reward"] = np.where(seen[index], total[index], np.nan) if len(commands) else total
    out["any_reward_events"] = np.array([len(t) > 0])
    return out


def _table(columns: dict[str, Any]) -> pa.Table:
    """A TRACES table from per-column values; a column not given is all null."""
    n = len(columns["step"])
    arrays = [
        pa.array(columns.get(f.name, [None] * n), type=f.type, from_pandas=True)
        for f in TRACES.arrow
    ]
    return pa.Table.from_arrays(arrays, schema=TRACES.arrow)


def _map_parameters(map_path: Path, state_map: StateMap) -> dict[str, Any]:
    path = Path(map_path)
    file = path / "states.parquet" if path.is_dir() else path
    return {"path": str(file), "sha256": InputFile.of(file).sha256, "n_states": state_map.n_states}


def trials_from_bags(
    bags: Sequence[Path],
    map_path: Path,
    out_dir: Path,
    options: TrialsOptions | None = None,
    progress: bool | None = None,
) -> TrialsResult:
    """Ingest, map and segment each trial bag (one run each, in the order given) into traces."""
    options = options or TrialsOptions()
    if not bags:
        msg = "no trial bag given; give one recording per trial"
        raise TrialsError(msg)
    state_map = StateMap.read(Path(map_path))
    frames, ingested, segmented, inputs = [], [], [], []
    rewards_recorded = False
    with progress_bar(progress) as bar:  # a line per few seconds off a terminal
        task = bar.add_task("trials", total=len(bags))
        for run, bag in enumerate(bags):
            # One ingest per trial: trials are separate recordings whose clocks may overlap (the
            # stand-in starts every recording at the same epoch), which one merged stream would
            # treat as out-of-order poses.
            with tempfile.TemporaryDirectory(prefix="metanav-trials-") as tmp:
                summary = ingest([Path(bag)], Path(tmp), options.ingest, progress=False)
                poses = read_poses(Path(tmp) / "poses.parquet")
                events = read_events(Path(tmp) / "events.parquet")
                # the bag, as ingest hashed it: no second pass over it
                inputs += read_provenance(
                    Path(tmp) / "poses.parquet", POSES.name, POSES.version
                ).inputs
            steps, segments = segment(poses, state_map, events)
            ingested.append(summary.to_dict())
            segmented.append(segments.as_dict())
            name = str(Path(bag))
            rows = steps  # in time order already: one bag
            if rows.empty:
                msg = (
                    f"trial {name!r} has no completed action; check its action topic "
                    f"({options.ingest.action_topic!r}) and that the robot moved"
                )
                raise TrialsError(msg)
            commands = events.select("action", poses.bags[0])[0]  # sorted by time
            t_start = rows["t_start"].to_numpy(np.int64)
            decisions = decision_columns(t_start, commands, events, poses.bags[0])
            rewards_recorded |= bool(decisions["any_reward_events"][0])
            reward = decisions["reward"]
            if options.reward_state is not None:
                arrived = rows["next_state"].to_numpy() == options.reward_state
                reward = np.where(arrived, options.reward_value, 0.0)
            expert = decisions["expert"]
            winner = [EXPERT_CODES.get(int(c)) if np.isfinite(c) else None for c in expert]
            cost = decisions["inference_ns"]
            backups = decisions["inference_ops"]
            frames.append(
                _table(
                    {
                        "run": np.full(len(rows), run),
                        "agent": [options.agent] * len(rows),
                        "seed": np.full(len(rows), options.seed),
                        "step": np.arange(len(rows)),
                        "state": rows["state"].to_numpy(),
                        "action": rows["action"].to_numpy(),
                        "next_state": rows["next_state"].to_numpy(),
                        "reward": np.nan_to_num(reward, nan=0.0),
                        "winner": winner,
                        "cost_ns": [None if not np.isfinite(c) else round(c) for c in cost],
                        "cost_ops": [None if not np.isfinite(c) else round(c) for c in backups],
                    }
                )
            )
            bar.advance(task)
    if not rewards_recorded and options.reward_state is None:
        msg = (
            f"the trials record no reward (topic {options.ingest.reward_topic!r}); give the "
            "rewarded state with reward_state=S"
        )
        raise TrialsError(msg)
    frame = pa.concat_tables(frames)
    parameters = {
        "source": "bags",
        "map": _map_parameters(Path(map_path), state_map),
        "reward": "recorded" if options.reward_state is None else "arrivals in reward_state",
        **json_safe(asdict(options)),
    }
    extra = {"segmentation": segmented, "ingest": ingested}
    return write_trials(frame, out_dir, inputs, parameters, extra)


# ------------------------------------------------------------------- the public implementation


def is_public_log(path: Path) -> bool:
    """Whether ``path`` looks like a log of the public implementation (a file of 9-field rows
    whose fifth field names an expert)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with path.open("r", encoding="utf-8") as stream:
            first = next((line for line in stream if line.strip()), "")
    except (OSError, UnicodeDecodeError):
        return False
    fields = first.split()
    return len(fields) == _LOG_COLUMNS and fields[4] in ("MF", "MB", "DQN", "None")


def read_public_log(path: Path, run: int = 0, agent: str = "MC-EC", seed: int = 0) -> pa.Table:
    """One log of the public implementation as the traces of one run (see the module doc)."""
    path = Path(path)
    try:
        raw = pd.read_csv(path, sep=r"\s+", header=None, dtype=str, engine="python")
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        msg = f"{str(path)!r} is not a log of the public implementation ({err}); give its .dat logs"
        raise TrialsError(msg) from err
    if raw.shape[1] != _LOG_COLUMNS:
        msg = (
            f"{str(path)!r} has rows of {raw.shape[1]} fields, not the {_LOG_COLUMNS} of the "
            "public implementation's logs (iteration state reward time expert p h_MF h_MB mc_time)"
        )
        raise TrialsError(msg)
    if len(raw) < 2:
        msg = f"{str(path)!r} has {len(raw)} row; a step needs the next row's reward and state"
        raise TrialsError(msg)
    numbers = raw.drop(columns=[4]).apply(pd.to_numeric, errors="coerce")
    bad = numbers[[0, 1, 2, 3]].isna().any(axis=1).to_numpy()
    if bad.any():
        line = int(np.flatnonzero(bad)[0]) + 1
        row = " ".join(str(v) for v in raw.iloc[line - 1])
        msg = f"{str(path)!r} line {line}: {row!r} is not a log row"
        raise TrialsError(msg)
    # a state is a map's index: an integer from 0 (not 26.5, read as 26; not 1e20 or -1)
    # a state is a map's index: an integer from 0 (not 26.5, read as 26; not 1e20 or -1); a
    # reward as a task's (finite, within +-MAX_REWARD: 1e308 made inf totals); a time in seconds
    # within a day; P(expert) a probability where given (nan: not recorded)
    states, rewards = numbers[1].to_numpy(np.float64), numbers[2].to_numpy(np.float64)
    seconds, p = numbers[3].to_numpy(np.float64), numbers[5].to_numpy(np.float64)
    checks = (
        (~((states >= 0) & (states < 2**31) & (states == np.floor(states))),
         "a state must be an integer from 0"),
        (~(np.abs(rewards) <= MAX_REWARD), f"a reward must be a number within +-{MAX_REWARD:g}"),
        (~((seconds >= 0) & (seconds < 86400)), "a time must be seconds from 0 to a day"),
        (~np.isnan(p) & ~((p >= 0) & (p <= 1)), "the expert's probability must lie in 0..1"),
    )  # fmt: skip
    for wrong, what in checks:
        if wrong.any():
            line = int(np.flatnonzero(wrong)[0]) + 1
            row = " ".join(str(v) for v in raw.iloc[line - 1])
            raise TrialsError(f"{str(path)!r} line {line}: {row!r}: {what}")
    winner = raw[4].where(raw[4].isin(["MF", "MB", "DQN"]))
    p = numbers[5].to_numpy(np.float64)
    p_mb = np.where(winner == "MB", p, np.where(winner == "MF", 1 - p, np.nan))
    n = len(raw) - 1  # the last row's outcome was never logged
    state = numbers[1].to_numpy(np.int64)
    cost = numbers[3].to_numpy(np.float64)[:n] * 1e9
    return _table(
        {
            "run": np.full(n, run),
            "agent": [agent] * n,
            "seed": np.full(n, seed),
            "step": np.arange(n),
            "state": state[:n],
            "next_state": state[1:],
            "reward": numbers[2].to_numpy(np.float64)[1:],
            "winner": winner.to_numpy()[:n],
            "p_mb": _nullable(p_mb[:n]),
            "h_mf": _nullable(numbers[6].to_numpy(np.float64)[:n] * _BITS),
            "h_mb": _nullable(numbers[7].to_numpy(np.float64)[:n] * _BITS),
            "cost_ns": [round(c) if np.isfinite(c) else None for c in cost],
        }
    )


def _nullable(values: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in values]


def trials_from_logs(
    logs: Sequence[Path],
    out_dir: Path,
    options: TrialsOptions | None = None,
    map_path: Path | None = None,
) -> TrialsResult:
    """The public implementation's logs (one run each, in the order given) as trial traces."""
    options = options or TrialsOptions()
    if not logs:
        msg = "no log given; give one log file per run"
        raise TrialsError(msg)
    frames = [
        read_public_log(Path(log), run, options.agent, options.seed) for run, log in enumerate(logs)
    ]
    frame = pa.concat_tables(frames)
    parameters: dict[str, Any] = {
        "source": "public-implementation logs",
        **json_safe(asdict(options)),
    }
    if map_path is not None:
        state_map = StateMap.read(Path(map_path))
        highest = max(pc.max(frame["state"]).as_py(), pc.max(frame["next_state"]).as_py())
        if highest >= state_map.n_states:
            msg = (
                f"the logs visit state {highest!r}, the map {str(map_path)!r} has "
                f"{state_map.n_states} states: another map; give the map the runs used"
            )
            raise TrialsError(msg)
        parameters["map"] = _map_parameters(Path(map_path), state_map)
    return write_trials(frame, out_dir, describe_inputs([Path(p) for p in logs]), parameters, {})


def write_trials(
    frame: pa.Table,
    out_dir: Path,
    inputs: list[InputFile],
    parameters: dict[str, Any],
    summary: dict[str, Any],
) -> TrialsResult:
    """Write ``out_dir/trials.parquet`` (TRACES schema) atomically; the summary lists the
    columns that nothing recorded."""
    not_recorded = [c for c in _OPTIONAL if frame[c].null_count == frame.num_rows]
    runs, steps = len(pc.unique(frame["run"])), frame.num_rows
    provenance = Provenance(
        TRACES.name,
        TRACES.version,
        inputs=inputs,
        parameters=parameters,
        summary={**summary, "runs": runs, "steps": steps, "not_recorded": not_recorded},
    )
    path = write_traces(frame, Path(out_dir) / TRIALS_FILE, provenance)
    return TrialsResult(path, runs, steps, not_recorded)
