"""Summary statistics of a replication: what the paper's figure 3 and its text report, as numbers.

Everything here is computed from the traces alone (``traces.parquet``, schema
:data:`metanav.core.schemas.TRACES`), arranged per agent as arrays of shape (runs, steps)
(:class:`metanav.sim.curves.AgentCurves`), so that a summary can be recomputed from any
replication's output.

Per agent (Dromnelle et al. 2020, section 4.1 and figure 3):

* cumulative reward at each change and at the end: the sum of the rewards of steps
  ``0 .. at - 1`` (the first ``at`` actions) and of all steps; mean, sample standard deviation
  (ddof = 1) and the 95 % confidence interval of the mean, ``mean ± t(0.975, n - 1) · sd / √n``;
* cumulative inference cost at the end, in seconds (``cost_ns``) and in Bellman backups
  (``cost_ops``), with the meta-controller's own overhead (``mc_ns``) beside it, and the mean
  cost of one inference of each expert;
* each agent's final reward and costs as a ratio of MB-only's (ratio of the means);
* two-sided Mann–Whitney U tests (:func:`scipy.stats.mannwhitneyu`) on final reward: MC-EC against
  MB-only (the paper's "not significantly different"), and MC-EC against MC-Rnd and MF-only
  against MB-only where those agents were run.

Phase timing of expert selection, for each meta-controller agent (names starting ``MC``, but
not MC-Rnd, whose coin flip has no phases), in
each segment of the run (from the start or a change to the next change or the end):

``first_reward``
    per run, the first step of the segment whose reward is > 0; reported as the median and the
    mean over the runs that found one, and how many runs found none.
``mb_leads``, ``mf_takes_over``
    the phases of :func:`metanav.sim.phases.phase_timing`, the rule the reality-gap report uses too:
    the first step from which the *smoothed MB share* (the across-run mean of ``winner == "MB"``, a
    centred moving average of ``window`` steps inside the segment) stays above ``threshold``
    (0.5) for ``hold`` steps (default 100; or to the segment's end), then the first later step
    from which it stays below ``threshold`` as long.
``mb_share``
    the smoothed MB share's mean before the median first reward, while MB leads, and after MF
    takes over.

Steps are absolute (counted from 0 at the start of the run); ``since_start`` gives them relative
to the segment's start. A phase that never happens is ``None``. The paper's account (section
4.1): MF while exploring before the first reward, MB leading once the reward is found, MF taking
over "towards the 800th action", and the same again after the change at 1600.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from metanav.core.atomic import atomic_output, write_json_atomic
from metanav.core.provenance import InputFile, Provenance, json_safe
from metanav.core.traces import TRACES_DIR, read_traces_provenance
from metanav.sim.curves import AgentCurves, RunChunks, WholeCurves, agent_chunks, traces_agents
from metanav.sim.errors import SimError
from metanav.sim.moments import StepMoments
from metanav.sim.phases import HOLD, THRESHOLD, WINDOW, phase_timing, rule_text, smoothed_share

__all__ = [
    "PAPER_FIGURES",
    "arbitrates",
    "ops_unit",
    "summarize",
    "summary_from_traces",
    "summary_markdown",
    "write_summary",
]

#: What the paper reports (section 4.1), quoted as printed. 1750 s over 6400 actions is about
#: 0.27 s per inference, not the ~1e-2 s the same paragraph gives: both are quoted, neither is
#: reconciled (SPEC, "Details that pin the semantics").
PAPER_FIGURES: dict[str, Any] = {
    "mb_only_cost_s_at_6400": 1750.0,
    "mc_ec_cost_s_at_6400": 500.0,
    "mb_inference_s": 1e-2,
    "mf_inference_s": 1e-5,
    "mc_overhead_s": 1e-5,
    "mb_cost_per_action_implied_s": 1750.0 / 6400,
    "mf_takeover_step": 800,
    "change_step": 1600,
}

_REFERENCE = "MB"
#: Runs of one agent read at once by :func:`summary_from_traces` (~0.5 MB each at 6400 steps).
RUNS_PER_CHUNK = 10
_RANK_TESTS = (("MC-EC", "MB"), ("MC-EC", "MC-Rnd"), ("MF", "MB"))


def arbitrates(agent: str) -> bool:
    """Whether ``agent``'s meta-controller chooses between experts (the MC-* agents), so that
    its own time is an arbitration overhead. A single-expert agent (MF, MB, the DQNs) has none:
    the compiled engine does not time its pass-through MC; the Python loop, which runs the
    DQN, does, but that is the loop's bookkeeping, not an arbitration."""
    return agent.startswith("MC")


def ops_unit(agent: str) -> str:
    """What ``agent``'s ``cost_ops`` counts: the DQN's multiply-accumulates of its forward pass
    (metanav.agents.dqn), every other agent's Bellman backups (MF's table read counting one)."""
    return "multiply-accumulates" if agent.startswith("DQN") else "backups"


# ------------------------------------------------------------------------------ statistics


def _stat(values: NDArray[np.float64]) -> dict[str, Any] | None:
    """Mean, median, sd (ddof 1), 95 % t-interval of the mean, n; ``None`` if every value is
    NaN."""
    values = values[~np.isnan(values)]
    n = len(values)
    if n == 0:
        return None
    mean = float(values.mean())
    # the median beside the mean: a few preempted inferences under --cost wall move the mean of
    # the inference times, not their median
    median = float(np.median(values))
    if n < 2:
        return {"mean": mean, "median": median, "sd": math.nan, "ci95": [math.nan, math.nan],
                "n": n}  # fmt: skip
    from scipy import stats  # here, not at the top: its import is ~1 s of a short run's start

    sd = float(values.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return {"mean": mean, "median": median, "sd": sd, "ci95": [mean - half, mean + half], "n": n}


def _rank_test(
    a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[float, float] | tuple[None, None]:
    """Two-sided Mann-Whitney U and its p-value; (None, None) under 2 runs on either side, where
    the test can say nothing (one run against one always gives p = 1)."""
    if min(len(a), len(b)) < 2:
        return None, None
    from scipy import stats

    test = stats.mannwhitneyu(a, b, alternative="two-sided")
    return float(test.statistic), float(test.pvalue)


def _total(values: NDArray[np.float64], upto: int | None = None) -> NDArray[np.float64]:
    """Per-run sums of the first ``upto`` steps; NaN for a run whose column is all null."""
    part = values[:, :upto]
    allnan = np.isnan(part).all(axis=1)
    return np.where(allnan, np.nan, np.nansum(part, axis=1))


def _ratio(value: dict[str, Any] | None, reference: dict[str, Any] | None) -> float | None:
    if value is None or reference is None or reference["mean"] == 0:
        return None
    return float(value["mean"] / reference["mean"])


class _AgentReduction:
    """One agent's part of the summary, reduced a chunk of runs at a time.

    What the summary needs of an agent's (runs, steps) curves is either per run (totals, first
    rewards: one value per run), per step over runs (the MB share, a
    :class:`metanav.sim.moments.StepMoments`), or a sum over all steps (each expert's inference
    cost), so only one chunk's curves are held at once. The
    figures are those of the whole curves at once, bit for bit: per-run values are the same rows
    in the same (run) order; the summed "MB won" values are 0 or 1 and the summed costs whole
    nanoseconds, whose float sums are exact (below 2**53) in any order.
    """

    def __init__(self, changes: Sequence[int], bounds: Sequence[int]) -> None:
        self.changes, self.bounds = list(changes), list(bounds)
        self.n_runs = self.n_steps = 0
        self.per_run: dict[str, list[NDArray[np.float64]]] = {}
        self.others: set[str] = set()
        self.cost_sums: dict[str, list[float]] = {"MB": [0.0, 0], "other": [0.0, 0], "MC": [0.0, 0]}
        segments = len(bounds) - 1
        self.mb_won = StepMoments()  # per step over runs: how many recorded a winner, MB's wins
        self.firsts: list[list[NDArray[np.int64]]] = [[] for _ in range(segments)]
        self.without = [0] * segments

    def _per_run(self, key: str, values: NDArray[np.float64]) -> None:
        self.per_run.setdefault(key, []).append(values)

    def add(self, c: AgentCurves) -> None:
        """Take in the runs of ``c`` (later chunks hold later runs)."""
        self.n_runs += c.n_runs
        self.n_steps = c.n_steps
        self._per_run("reward", _total(c.reward))
        for i, at in enumerate(self.changes):
            self._per_run(f"reward@{i}", _total(c.reward, at))
            self._per_run(f"cost_s@{i}", _total(c.cost_ns, at) / 1e9)
            self._per_run(f"cost_ops@{i}", _total(c.cost_ops, at))
        self._per_run("cost_s", _total(c.cost_ns) / 1e9)
        self._per_run("cost_ops", _total(c.cost_ops))
        self._per_run("mc_s", _total(c.mc_ns) / 1e9)
        self._per_run("learn_s", _total(c.learn_ns) / 1e9)
        if (c.winner_mb == 0.0).any():  # else other_expert is the default, not a winner seen
            self.others.update(c.other_expert.split("/"))
        for key, values in (
            ("MB", c.cost_ns[c.winner_mb == 1.0]),
            ("other", c.cost_ns[c.winner_mb == 0.0]),
            ("MC", c.mc_ns),
        ):
            measured = values[~np.isnan(values)]
            self.cost_sums[key][0] += float(measured.sum())
            self.cost_sums[key][1] += len(measured)
        self.mb_won.add(c.winner_mb)
        for k, (start, end) in enumerate(itertools.pairwise(self.bounds)):
            paid = c.reward[:, start:end] > 0
            found = paid.any(axis=1)
            self.firsts[k].append(paid.argmax(axis=1)[found] + start)
            self.without[k] += int((~found).sum())

    def values(self, key: str) -> NDArray[np.float64]:
        """A per-run value of every run taken in, in run order."""
        return np.concatenate(self.per_run[key])

    def entry(self) -> dict[str, Any]:
        """The agent's entry of ``summary["agents"]`` (without ``ratio_to_MB``)."""
        n = range(len(self.changes))
        return {
            "runs": self.n_runs,
            "steps": self.n_steps,
            "reward": {
                "at_change": [_stat(self.values(f"reward@{i}")) for i in n],
                "end": _stat(self.values("reward")),
            },
            "cost_s": {
                "at_change": [_stat(self.values(f"cost_s@{i}")) for i in n],
                "end": _stat(self.values("cost_s")),
            },
            "cost_ops": {
                "at_change": [_stat(self.values(f"cost_ops@{i}")) for i in n],
                "end": _stat(self.values("cost_ops")),
            },
            "mc_s": {"end": _stat(self.values("mc_s"))},
            "learn_s": {"end": _stat(self.values("learn_s"))},
            "per_inference": self._per_inference(),
        }

    def _per_inference(self) -> dict[str, float | None]:
        """Mean measured cost of one inference of each expert (s) and of one arbitration (s)."""
        other = "/".join(sorted(self.others)) or "MF"
        out: dict[str, float | None] = {}
        for name, key in (("MB", "MB"), (other, "other"), ("MC", "MC")):
            total, count = self.cost_sums[key]
            out[f"{name}_s"] = float(total / count / 1e9) if count else None
        return out

    def phases(self, window: int, threshold: float, hold: int) -> list[dict[str, Any]]:
        """The phase timing of each segment (see the module docstring)."""
        segments = []
        # metanav.sim.phases.mb_share of all runs (0 where no run recorded a winner); a 1-D share is
        # its own mb_share, so the phase functions get it as one "run"
        share_of_runs = np.nan_to_num(self.mb_won.mean(), nan=0.0)
        for k, (start, end) in enumerate(itertools.pairwise(self.bounds)):
            mb_share = share_of_runs[start:end]
            share = smoothed_share(mb_share, window)
            firsts = np.concatenate(self.firsts[k])
            median_first = float(np.median(firsts)) if len(firsts) else None
            mb_leads, mf_takes = phase_timing(
                mb_share, start, window=window, threshold=threshold, hold=hold
            )
            length = end - start
            first_at = length if median_first is None else int(median_first) - start
            segments.append(
                {
                    "start": start,
                    "end": end,
                    "first_reward": {
                        "median": median_first,
                        "mean": float(firsts.mean()) if len(firsts) else None,
                        "runs_without": self.without[k],
                        "since_start_median": None
                        if median_first is None
                        else median_first - start,
                    },
                    "mb_leads": mb_leads,
                    "mb_leads_since_start": None if mb_leads is None else mb_leads - start,
                    "mf_takes_over": mf_takes,
                    "mf_takes_over_since_start": None if mf_takes is None else mf_takes - start,
                    "mb_share": {
                        "before_first_reward": _mean_between(share, 0, first_at),
                        "mb_leading": None
                        if mb_leads is None
                        else _mean_between(
                            share,
                            mb_leads - start,
                            length if mf_takes is None else mf_takes - start,
                        ),
                        "after_mf_takes_over": None
                        if mf_takes is None
                        else _mean_between(share, mf_takes - start, length),
                    },
                }
            )
        return segments


def _mean_between(share: NDArray[np.float64], lo: int, hi: int) -> float | None:
    return float(np.mean(share[lo:hi])) if hi > lo else None


def summarize(
    curves: Mapping[str, AgentCurves],
    changes: Sequence[int] = (),
    *,
    window: int = WINDOW,
    threshold: float = THRESHOLD,
    hold: int = HOLD,
    parameters: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The summary of a replication (see the module docstring for every definition)."""
    whole = {name: WholeCurves(c) for name, c in curves.items()}
    return _summarize_runs(
        whole, changes, window=window, threshold=threshold, hold=hold, parameters=parameters
    )


def _summarize_runs(
    runs: Mapping[str, RunChunks],
    changes: Sequence[int],
    *,
    window: int,
    threshold: float,
    hold: int,
    parameters: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """:func:`summarize` of each agent's curves read a chunk of runs at a time."""
    if not runs:
        msg = "no traces to summarise; run `metanav replicate` first"
        raise SimError(msg)
    n_steps = max(r.n_steps for r in runs.values())
    changes = sorted({int(at) for at in changes if 0 < int(at) < n_steps})  # one per step
    bounds = [0, *changes, n_steps]
    agents: dict[str, dict[str, Any]] = {}
    finals: dict[str, NDArray[np.float64]] = {}
    phases: dict[str, list[dict[str, Any]]] = {}
    for name, chunks in runs.items():
        reduction = _AgentReduction(changes, bounds)
        for chunk in chunks:
            reduction.add(chunk)
        agents[name] = entry = reduction.entry()
        entry["ops_unit"], entry["arbitrates"] = ops_unit(name), arbitrates(name)
        if not entry["arbitrates"]:  # no arbitration: no overhead, whatever the loop timed
            entry["mc_s"] = {"end": None}
            entry["per_inference"]["MC_s"] = None
        finals[name] = reduction.values("reward")
        if name.startswith("MC") and name != "MC-Rnd":  # a coin flip has no phases
            phases[name] = reduction.phases(window, threshold, hold)
    reference = agents.get(_REFERENCE)
    for entry in agents.values():
        entry["ratio_to_MB"] = {
            key: (_ratio(entry[key]["end"], reference[key]["end"]) if reference else None)
            for key in ("reward", "cost_s", "cost_ops")
        }
    tests = []
    for a, b in _RANK_TESTS:
        if a in finals and b in finals:
            u, p = _rank_test(finals[a], finals[b])
            tests.append(
                {
                    "a": a,
                    "b": b,
                    "on": "final cumulative reward",
                    "alternative": "two-sided",
                    "U": u,
                    "p": p,
                    "median_a": float(np.median(finals[a])),
                    "median_b": float(np.median(finals[b])),
                    "n_a": len(finals[a]),
                    "n_b": len(finals[b]),
                }
            )
    return json_safe(
        {
            "steps": n_steps,
            "changes": changes,
            "agents": agents,
            "rank_tests": tests,
            "phases": {
                "window": window,
                "threshold": threshold,
                "hold": hold,
                "by_agent": phases,
            },
            "paper": PAPER_FIGURES,
            "parameters": dict(parameters or {}),
        }
    )


# ------------------------------------------------------------------------------ the report


def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 10 ** -(digits - 1)):
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}"


def _fmt_stat(stat: dict[str, Any] | None) -> str:
    if stat is None:
        return "–"
    lo, hi = stat["ci95"]
    median = f" (median {_fmt(stat['median'])})" if "median" in stat else ""
    return f"{_fmt(stat['mean'])} ± {_fmt(stat['sd'])} [{_fmt(lo)}, {_fmt(hi)}]{median}"


def _cost_line(cost: object) -> str:
    """What the inference cost of these figures is, and whether they repeat."""
    if cost == "ops":
        return (
            "Inference cost counted in operations (`--cost ops`: MB's Bellman backups): the "
            "same command gives the same figures on any machine."
        )
    if cost == "wall":
        return (
            "Inference cost measured in wall time (`--cost wall`): a loaded machine lengthens "
            "some inferences, and MC-EC's criterion reads them, so these figures move with the "
            "machine's load; `--cost ops` counts backups instead and repeats exactly."
        )
    return "Inference cost: not recorded."


def summary_markdown(summary: Mapping[str, Any], title: str = "Replication summary") -> str:
    """A readable summary.md: the tables of the paper's claims, with the paper's own figures."""
    params = summary.get("parameters", {})
    changes = summary["changes"]
    lines = [f"# {title}", ""]
    if params:
        shown = ", ".join(
            f"{k} = {params[k]}"
            for k in (
                "table",
                "task",
                "preset",
                "cost",
                "runs",
                "steps",
                "seed",
                "workers",
                "wall_seconds",
                "cpu_seconds_runs",
            )
            if k in params
        )
        lines += [shown, ""]
    lines += [
        f"{summary['steps']} actions per run; change(s) at {changes or 'none'}. Values are "
        "mean ± sd [95 % CI of the mean] (median) over runs.",
        "",
        _cost_line(params.get("cost")),
        "",
        "## Cumulative reward and inference cost",
        "",
        "| agent | runs | reward at change | reward at end | inference cost (s) | "
        "counted ops | MC overhead (s) | learning (s) | reward / MB | cost (s) / MB | ops / MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, entry in summary["agents"].items():
        at_change = " · ".join(_fmt_stat(s) for s in entry["reward"]["at_change"]) or "–"
        ratio = entry["ratio_to_MB"]
        lines.append(
            f"| {name} | {entry['runs']} | {at_change} | {_fmt_stat(entry['reward']['end'])} | "
            f"{_fmt_stat(entry['cost_s']['end'])} | {_fmt_stat(entry['cost_ops']['end'])} | "
            f"{_fmt_stat(entry['mc_s']['end'])} | "
            f"{_fmt_stat(entry.get('learn_s', {}).get('end'))} | {_fmt(ratio['reward'])} | "
            f"{_fmt(ratio['cost_s'])} | {_fmt(ratio['cost_ops'])} |"
        )
    units: dict[str, list[str]] = {}
    for name in summary["agents"]:
        units.setdefault(ops_unit(name), []).append(name)
    macs = units.get("multiply-accumulates")
    lines += [
        "",
        "Counted ops: Bellman backups (MF's table read counts one)"
        + (
            f"; for {', '.join(macs)}, multiply-accumulates of the forward pass, so that their "
            "ops / MB sets those against MB's backups"
            if macs
            else ""
        )
        + ". MC overhead: the meta-controller's own time, for the agents that arbitrate.",
        "",
        "Mean cost of one inference (s): "
        + "; ".join(
            f"{name}: "
            + ", ".join(
                f"{k.removesuffix('_s')} {_fmt(v)}"
                for k, v in e["per_inference"].items()
                if k != "MC_s" or arbitrates(name)
            )
            for name, e in summary["agents"].items()
        )
        + ".",
        "",
        "## Rank tests on final cumulative reward (two-sided Mann–Whitney U)",
        "",
        "| a | b | median a | median b | U | p |",
        "|---|---|---|---|---|---|",
    ]
    for t in summary["rank_tests"]:
        lines.append(
            f"| {t['a']} | {t['b']} | {_fmt(t['median_a'])} | {_fmt(t['median_b'])} | "
            f"{_fmt(t['U'], 6)} | {_fmt(t['p'])} |"
        )
    phases = summary["phases"]
    lines += [
        "",
        "## Phases of expert selection",
        "",
        rule_text(phases["window"], phases["threshold"], phases.get("hold", 1))
        + "; first reward = median over runs (runs that found none in brackets). Steps are "
        "absolute.",
        "",
        "| agent | segment | first reward | MB leads | MF takes over | MB share before "
        "reward / MB leading / after takeover |",
        "|---|---|---|---|---|---|",
    ]
    for name, segments in phases["by_agent"].items():
        for seg in segments:
            first = seg["first_reward"]
            share = seg["mb_share"]
            lines.append(
                f"| {name} | {seg['start']}–{seg['end']} | {_fmt(first['median'], 4)} "
                f"({first['runs_without']}) | {_fmt(seg['mb_leads'], 4)} | "
                f"{_fmt(seg['mf_takes_over'], 4)} | "
                f"{_fmt(share['before_first_reward'], 2)} / {_fmt(share['mb_leading'], 2)} / "
                f"{_fmt(share['after_mf_takes_over'], 2)} |"
            )
    paper = summary["paper"]
    lines += [
        "",
        "## The paper's own figures (quoted, not reconciled)",
        "",
        "- MB-only cumulative inference cost at action 6400: "
        f"{paper['mb_only_cost_s_at_6400']:g} s; MC-EC: {paper['mc_ec_cost_s_at_6400']:g} s (ratio "
        f"{paper['mc_ec_cost_s_at_6400'] / paper['mb_only_cost_s_at_6400']:.2f}).",
        f"- Per inference: MB ~{paper['mb_inference_s']:g} s, MF and the MC ~"
        f"{paper['mf_inference_s']:g} s.",
        f"- These disagree: {paper['mb_only_cost_s_at_6400']:g} s over 6400 actions is "
        f"{paper['mb_cost_per_action_implied_s']:.3f} s per inference, not "
        f"~{paper['mb_inference_s']:g} s. Both are quoted as printed.",
        f"- MF takes over towards action {paper['mf_takeover_step']}; the reward moves at action "
        f"{paper['change_step']} and the three phases repeat.",
        "",
    ]
    return "\n".join(lines)


#: ``summary.json``'s provenance: its schema name and version (1: the first with provenance).
SUMMARY_SCHEMA = "summary"
SUMMARY_VERSION = 1


def write_summary(summary: Mapping[str, Any], out_dir: Path, title: str | None = None) -> None:
    """Write ``summary.json`` and ``summary.md`` into ``out_dir``, atomically."""
    out_dir = Path(out_dir)
    write_json_atomic(dict(summary), out_dir / "summary.json")
    with atomic_output(out_dir / "summary.md") as tmp:
        tmp.write_text(summary_markdown(summary, title or "Replication summary"))


def summary_from_traces(out_dir: Path, *, window: int = WINDOW, hold: int = HOLD) -> dict[str, Any]:
    """Summarise ``out_dir/traces.parquet`` into ``out_dir/summary.json`` and ``summary.md``."""

    out_dir = Path(out_dir)
    traces = out_dir / TRACES_DIR
    provenance = read_traces_provenance(traces)
    parameters = dict(provenance.parameters)
    parameters["wall_seconds"] = provenance.summary.get("wall_seconds")
    parameters["cpu_seconds_runs"] = provenance.summary.get("cpu_seconds_runs")
    # Each agent a few runs at a time (its partition's row groups), so memory does not grow with
    # the number of runs; traces in another layout (a single file) are read whole, per agent.
    runs: dict[str, RunChunks] = {
        name: agent_chunks(traces, name, RUNS_PER_CHUNK) for name in traces_agents(traces)
    }
    summary = _summarize_runs(
        runs,
        parameters.get("change_steps", []),
        window=window,
        threshold=THRESHOLD,
        hold=hold,
        parameters=parameters,
    )
    # The provenance of the Parquet files, in the JSON: the table and task with their sha256, the
    # traces themselves (named inside the folder: it may be built elsewhere and moved in), the
    # summary's own parameters and metanav's version.
    traces_file = dataclasses.replace(InputFile.of(traces), path=TRACES_DIR)
    summary["provenance"] = json.loads(
        Provenance(
            SUMMARY_SCHEMA,
            SUMMARY_VERSION,
            inputs=[*provenance.inputs, traces_file],
            parameters={"window": window, "hold": hold, "traces": dict(provenance.parameters)},
        ).to_json()
    )
    title = f"Replication summary: {Path(str(parameters.get('table', ''))).name}"
    write_summary(summary, out_dir, title)
    return summary
