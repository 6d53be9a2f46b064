"""The reality-gap report on disk: report.md, its PNG figures, and metrics.json.

Every figure's title and every table's caption says how many real and simulated runs and how
many steps it rests on. metrics.json holds the same numbers as the report, with the provenance
(inputs with their sha256, every option, the seeds, the metanav version).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from metanav.core.atomic import atomic_output, write_json_atomic
from metanav.core.provenance import json_safe
from metanav.pipeline.gap.heldout import heldout_figure, heldout_lines
from metanav.pipeline.gap.predict import (
    model_headline,
    models_figure,
    prediction_lines,
    warning_lines,
)
from metanav.sim.phases import smoothed_share

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from metanav.pipeline.gap.compare import GapResult

__all__ = ["FIGURES", "entry_sentences", "report_markdown", "write_report"]

FIGURES = (
    "reward.png", "cost.png", "cost_wall.png", "selection.png", "dynamics.png", "visitation.png",
    "models.png", "models_reward.png",
)  # fmt: skip
_LISTED = 20  # entries of a list shown in the report (metrics.json has them all)


def _mark_change(ax: Axes, change: int | None) -> None:
    if change:
        ax.axvline(change, color="0.3", linestyle=":", linewidth=1, label=f"change ({change})")


def _curve_figure(result: GapResult, key: str, ylabel: str, path: Path) -> None:
    bands = result.bands[key]
    metrics = result.metrics["performance"][key]
    steps = np.arange(1, len(bands["real_mean"]) + 1)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.fill_between(
        steps, bands["runs_low"], bands["runs_high"], color="tab:blue", alpha=0.12,
        label="95 % of single simulated runs",
    )  # fmt: skip
    ax.fill_between(
        bands["grid"] + 1, bands["mean_low"], bands["mean_high"], color="tab:blue", alpha=0.3,
        label=f"95 % band of the mean of {metrics['real_runs']} simulated runs",
    )  # fmt: skip
    ax.plot(steps, bands["sim_mean"], color="tab:blue", linestyle="--", label="simulated mean")
    for run in bands["real_runs"]:
        ax.plot(steps, run, color="tab:red", alpha=0.2, linewidth=0.6)
    ax.plot(steps, bands["real_mean"], color="tab:red", linewidth=2, label="real mean")
    _mark_change(ax, result.change)
    ax.set_xlabel("action")
    ax.set_ylabel(ylabel)
    ax.set_title(
        f"{result.metrics['agent']}: {ylabel}\n{metrics['real_runs']} real runs vs "
        f"{metrics['sim_runs']} simulated, {metrics['steps']} steps"
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _selection_figure(result: GapResult, path: Path) -> None:
    selection = result.metrics["selection"]
    window = result.options.window
    fig, ax = plt.subplots(figsize=(8, 4))
    for runs, color, label in (
        (result.sim, "tab:blue", "simulated"),
        (result.real, "tab:red", "real"),
    ):
        # The curve the phase rule reads: smoothed within each segment, none across the change.
        winner_mb = runs.matrix("winner_mb")
        segments = [(s["from"], s["to"]) for s in selection["segments"]]
        share = np.concatenate([smoothed_share(winner_mb[:, a:b], window) for a, b in segments])
        ax.plot(np.arange(runs.steps), share, color=color,
                label=f"{label} ({runs.n_runs} runs)")  # fmt: skip
    for segment in selection["segments"]:
        for who, color in (("sim", "tab:blue"), ("real", "tab:red")):
            step = segment[who]["mf_takes_over"]
            if step is not None:
                ax.axvline(step, color=color, alpha=0.5, linestyle="--", linewidth=1)
    ax.axhline(0.5, color="0.6", linewidth=0.8)
    _mark_change(ax, result.change)
    ax.set_ylim(0, 1)
    ax.set_xlabel("action")
    ax.set_ylabel(f"P(MB selected), {window}-step mean")
    ax.set_title(
        f"{result.metrics['agent']}: expert selection (dashed: MF takes over)\n"
        f"{result.real.n_runs} real runs vs {result.sim.n_runs} simulated, "
        f"{result.real.steps} steps"
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _dynamics_figure(result: GapResult, path: Path) -> None:
    assert result.dynamics is not None
    pairs = result.dynamics.pairs
    dyn = result.metrics["dynamics"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    tested = pairs[pairs["tested"]]
    colours = np.where(tested["flagged"], "tab:red", "tab:gray")
    left.scatter(tested["n_trial"], tested["js"], c=colours, s=14)
    left.set_xscale("log")
    left.set_xlabel("times the pair was tried in the trials")
    left.set_ylabel("Jensen–Shannon distance to the exploration")
    left.set_title(f"{dyn['pairs_tested']} pairs tested, {dyn['pairs_flagged']} flagged (red)")
    top = pairs.head(result.options.top)
    labels = [f"{int(s)},{int(a)}" for s, a in zip(top["state"], top["action"], strict=True)]
    right.barh(labels[::-1], top["js"][::-1],
               color=np.where(top["flagged"][::-1], "tab:red", "tab:gray"))  # fmt: skip
    right.set_xlabel("Jensen–Shannon distance")
    right.set_ylabel("(state, action)")
    right.set_title(f"the {len(top)} most divergent pairs")
    fig.suptitle(
        f"Dynamics: trials ({result.real.n_runs} runs, {dyn['steps_used']} steps) against the "
        f"exploration table (FDR {result.options.dynamics.fdr})"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _visitation_figure(result: GapResult, path: Path) -> None:
    vis = result.visitation
    states = np.arange(len(vis.real))
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.bar(states - 0.2, vis.sim, width=0.4, color="tab:blue", label="simulated")
    ax.bar(states + 0.2, vis.real, width=0.4, color="tab:red", label="real")
    ax.set_xlabel("state")
    ax.set_ylabel("share of steps")
    ax.set_title(
        f"State occupancy: {result.real.n_runs} real runs vs {result.sim.n_runs} simulated, "
        f"{result.real.steps} steps each (TV {vis.tv:.3f}, JS {vis.js:.3f}, "
        f"permutation p {vis.p:.3g})"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _percent(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.1f} %"


def _curve_section(name: str, metrics: dict[str, Any], figure: str) -> list[str]:
    if metrics.get("recorded") is False:
        return [f"## {name}", "", f"Not compared: {metrics['note']}.", ""]
    lines = [
        f"## {name}",
        "",
        f"![{name}]({figure})",
        "",
        f"Quantity: {metrics['quantity']}.",
        "",
        f"{metrics['real_runs']} real runs against {metrics['sim_runs']} simulated, "
        f"{metrics['steps']} steps. Real mean inside the band of single simulated runs at "
        f"{metrics['fraction_inside_band_of_runs']:.1%} of the steps, inside the 95 % band of the "
        f"mean of {metrics['real_runs']} simulated runs at "
        f"{metrics['fraction_inside_band_of_mean']:.1%} (of {metrics['band_of_mean_grid_points']}"
        " evenly spaced steps).",
        "",
        "| at | step | real mean | simulated mean | real − sim [95 % CI] | Mann–Whitney U | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, point in metrics["points"].items():
        d = point["difference"]
        lines.append(
            f"| {label} | {point['step']} | {_fmt(point['real_mean'])} | "
            f"{_fmt(point['sim_mean'])} | {_fmt(d['estimate'])} [{_fmt(d['low'])}, "
            f"{_fmt(d['high'])}] | {_fmt(point['mann_whitney_u'])} | "
            f"{_fmt(point['mann_whitney_p'])} |"
        )
    return [*lines, ""]


def report_markdown(result: GapResult) -> str:
    """The readable report; every number is also in metrics.json."""
    m = result.metrics
    dyn, vis, sel = m["dynamics"], m["visitation"], m["selection"]
    reward_end = m["performance"]["reward"]["points"]["end"]
    lines = [
        f"# Reality gap: {m['agent']}",
        "",
        f"{m['real_runs']} real runs against {m['sim_runs']} simulated runs, compared over the "
        f"first {m['steps_compared']} steps"
        + (f" (change at step {m['change']})." if m["change"] else " (no change)."),
        "",
        "Headline:",
        "",
    ]
    lines += warning_lines(m)
    for gone in m["not_compared"]:
        lines.append(f"- **not compared: {gone['section']}** — {gone['reason']};")
    lines += [
        f"- final cumulative reward, real − simulated: {_fmt(reward_end['difference']['estimate'])}"
        f" [{_fmt(reward_end['difference']['low'])}, {_fmt(reward_end['difference']['high'])}]"
        f" (Mann–Whitney p {_fmt(reward_end['mann_whitney_p'])});",
    ]
    lines += model_headline(m)
    if dyn["recorded"]:
        lines.append(
            f"- dynamics: {dyn['pairs_flagged']} of {dyn['pairs_tested']} tested (state, action) "
            f"pairs differ from the exploration at FDR {result.options.dynamics.fdr}"
            f" ({_percent(dyn['flagged_rate'])}); mean JS distance {_fmt(dyn['mean_js'])};"
        )
    lines.append(
        f"- state occupancy: TV {_fmt(vis['tv'])}, permutation p {_fmt(vis['permutation_p'])};"
    )
    for sentence in entry_sentences(result, most=2):
        lines.append(f"- where the table is wrong: {sentence};")
    if sel.get("recorded"):
        for seg in sel["segments"]:
            lines.append(
                f"- MF takes over (steps {seg['from']}–{seg['to']}): real "
                f"{_fmt(seg['real']['mf_takes_over'])}, simulated "
                f"{_fmt(seg['sim']['mf_takes_over'])}, delay {_fmt(seg['takeover_delay'])} "
                f"[{_fmt(seg['takeover_delay_ci'][0])}, {_fmt(seg['takeover_delay_ci'][1])}]"
                f" (paper: about {sel['paper_delay']});"
            )
    if m["not_recorded"]:
        lines.append(
            f"- not recorded in the trials (null): {', '.join(m['not_recorded'])}; the report "
            "leaves out what needs them."
        )
    lines.append("")
    lines += _curve_section("Cumulative reward", m["performance"]["reward"], "reward.png")
    lines += _curve_section("Cumulative inference cost", m["performance"]["cost"], "cost.png")
    if m["performance"].get("cost_wall", {}).get("recorded") is not False:
        lines += _curve_section(
            "Cumulative inference time (machine-dependent)", m["performance"]["cost_wall"],
            "cost_wall.png",
        )  # fmt: skip
    lines += prediction_lines(m["prediction"])
    lines += heldout_lines(m["heldout"])
    lines += ["## Expert selection", ""]
    if not sel.get("recorded"):
        lines += [f"Not compared: {sel['note']}.", ""]
    else:
        lines += [
            "![selection](selection.png)",
            "",
            f"{sel['real_runs']} real runs against {sel['sim_runs']} simulated, {sel['steps']} "
            f"steps. Rule: {sel['rule']}.",
            "",
            "| segment | MB leads (real / sim) | MF takes over (real / sim) | delay [95 % CI] "
            "| mean P(MB) real / sim |",
            "|---|---|---|---|---|",
        ]
        for seg in sel["segments"]:
            lo, hi = seg["takeover_delay_ci"]
            lines.append(
                f"| {seg['from']}–{seg['to']} | {_fmt(seg['real']['mb_leads'])} / "
                f"{_fmt(seg['sim']['mb_leads'])} | {_fmt(seg['real']['mf_takes_over'])} / "
                f"{_fmt(seg['sim']['mf_takes_over'])} | {_fmt(seg['takeover_delay'])} "
                f"[{_fmt(lo)}, {_fmt(hi)}] | {_fmt(seg['real_p_mb_mean'])} / "
                f"{_fmt(seg['sim_p_mb_mean'])} |"
            )
        lines.append("")
    lines += _dynamics_section(result)
    lines += [
        "## State occupancy",
        "",
        "![visitation](visitation.png)",
        "",
        f"{vis['real_runs']} real runs against {vis['sim_runs']} simulated, {vis['steps']} steps "
        f"each: TV {_fmt(vis['tv'])}, JS {_fmt(vis['js'])}; permutation test of the run labels "
        f"({vis['resamples']} resamples) p = {_fmt(vis['permutation_p'])}.",
        "",
    ]
    return "\n".join(lines)


def _dynamics_section(result: GapResult) -> list[str]:
    m, dyn = result.metrics, result.metrics["dynamics"]
    if result.dynamics is None:
        return ["## Dynamics", "", f"Not compared: {dyn['note']}.", ""]
    opts = result.options.dynamics
    left_out = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in dyn["steps_left_out"].items())
    lines = [
        "## Dynamics",
        "",
        "![dynamics](dynamics.png)",
        "",
        f"{dyn['steps_used']} of {dyn['trial_steps']} trial steps ({m['real_runs']} runs) against "
        f"the exploration table (left out: {left_out}). {dyn['pairs_seen']} (state, action) pairs "
        f"seen, {dyn['pairs_compared']} also tried in exploration, {dyn['pairs_tested']} tried "
        f"at least {opts.min_count} times and tested: Monte Carlo {opts.method} test of the "
        f"{'G' if opts.statistic == 'g' else 'chi-square'} statistic, "
        f"{dyn['resamples_per_pair']} resamples "
        f"per pair (seed {opts.seed}), Benjamini–Hochberg at FDR {opts.fdr}. "
        f"Flagged: {dyn['pairs_flagged']}.",
        "",
        f"The {min(result.options.top, len(result.dynamics.pairs))} most divergent pairs:",
        "",
        "| state | action | n trials | n exploration | TV | JS | p | q | flagged | novel s' |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result.dynamics.pairs.head(result.options.top).to_dict("records"):
        p, q = float(row["p"]), float(row["q"])
        lines.append(
            f"| {row['state']} | {row['action']} | {row['n_trial']} | {row['n_explored']} | "
            f"{row['tv']:.3f} | {row['js']:.3f} | {_fmt(None if np.isnan(p) else p)} | "
            f"{_fmt(None if np.isnan(q) else q)} | {'yes' if row['flagged'] else ''} | "
            f"{row['novel'] or ''} |"
        )
    lines.append("")
    flagged = result.dynamics.pairs[result.dynamics.pairs["flagged"]]
    short = flagged[flagged["explore_more"] > 0]
    if len(short):
        asks = ", ".join(
            f"({r['state']}, {r['action']}) {r['explore_more']} more (has {r['n_explored']})"
            for r in short.to_dict("records")
        )
        lines += [
            "What to do next: explore these flagged pairs until their table rows are known to "
            "within half the divergence seen (then a divergence that stays is the robot's, not "
            f"the exploration's noise): {asks} tries.",
            "",
        ]
    elif len(flagged):
        lines += [
            f"What to do next: the {len(flagged)} flagged pairs' rows are already known to "
            "within half the divergence seen: more exploration of them would not remove it; "
            "the table's states miss what the robot's outcomes depend on (see the entry side "
            "below).",
            "",
        ]
    novel = result.dynamics.novel.sort_values("count", ascending=False, kind="stable")
    if len(novel):
        shown = novel.head(_LISTED)
        listed = ", ".join(
            f"({r.state}, {r.action}) → {r.next_state} ×{r.count}" for r in shown.itertuples()
        )
        more = (
            f" and {len(novel) - _LISTED} more (all in metrics.json)"
            if len(novel) > _LISTED
            else ""
        )
        lines += [
            f"Next states never seen in exploration ({len(novel)} (s, a, s') in "
            f"{int(novel['count'].sum())} trial steps), most frequent first: {listed}{more}.",
            "",
        ]
    if len(result.dynamics.unexplored):
        listed = ", ".join(
            f"({r.state}, {r.action}) ×{r.n_trial}"
            for r in result.dynamics.unexplored.head(_LISTED).itertuples()
        )
        lines += [f"Pairs tried in the trials, never in exploration (not tested): {listed}.", ""]
    return lines + _entry_section(result)


def _side(state: int) -> str:
    return "a reset" if state < 0 else str(state)


def entry_sentences(result: GapResult, most: int = 3) -> list[str]:
    """Where the simulator is wrong: the flagged pairs whose divergence is the side they are
    entered from (re-weighting the exploration to the trials' sides at least halves it). Only
    flagged ones: on two samples of one process a small TV can halve by chance."""
    if result.entry is None or result.entry.empty or result.dynamics is None:
        return []
    pairs = result.dynamics.pairs
    flagged = pairs.loc[pairs["flagged"], ["state", "action"]]
    effects = result.entry.merge(flagged, on=["state", "action"]).dropna(subset=["tv_entry"])
    located = effects[effects["tv_entry"] <= effects["tv_pooled"] / 2]
    located = located.sort_values("n_trial", ascending=False).head(most)
    return [
        f"({r['state']}, {r['action']}) depends on where the robot enters state {r['state']}: "
        f"the trials entered it from {_side(r['trial_side'])} at {r['trial_side_share']:.0%} of "
        f"their {r['n_trial']} tries, the exploration at {r['explored_side_share']:.0%} of its "
        f"{r['n_explored']}; the table's average is TV {r['tv_pooled']:.2f} from the trials, "
        f"the exploration's outcomes from the trials' sides TV {r['tv_entry']:.2f}"
        for r in located.to_dict("records")
    ]


def _entry_section(result: GapResult) -> list[str]:
    entry = result.metrics["entry"]
    lines = ["### Where the table is wrong: the side a state is entered from", ""]
    if not entry["recorded"]:
        return [*lines, f"Not compared: {entry['note']}.", ""]
    lines += [
        "A state is a region; the table averages an action's outcomes over where in it the "
        "exploration stood. For the most divergent tested pairs, the trials' outcomes against "
        "the exploration's pooled (the table) and against the exploration's re-weighted to the "
        "side the trials entered the state from (the last state before it; a reset: from "
        "nowhere). A flagged divergence that vanishes once re-weighted is the abstraction's: the "
        "state would need the entry side (the exploration's rows from one side are small "
        "samples: read the TV as a distance, not a test). Over these pairs, the trial-weighted "
        f"TV falls from {_fmt(entry['weighted_tv_pooled'])} to {_fmt(entry['weighted_tv_entry'])}.",
        "",
        "| state | action | n trials | TV to the table | TV, same entry side | trials' side "
        "(share) | exploration's share from it | tries whose side the exploration saw |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in entry["pairs"]:
        tv_entry = None if np.isnan(r["tv_entry"]) else float(r["tv_entry"])
        lines.append(
            f"| {r['state']} | {r['action']} | {r['n_trial']} | {r['tv_pooled']:.3f} | "
            f"{_fmt(tv_entry)} | {_side(r['trial_side'])} ({r['trial_side_share']:.0%}) | "
            f"{r['explored_side_share']:.0%} | {r['covered']:.0%} |"
        )
    sentences = entry_sentences(result)
    if sentences:
        lines += ["", *(f"- {s}." for s in sentences)]
    return [*lines, ""]


def write_report(result: GapResult, out_dir: Path) -> dict[str, Path]:
    """Write report.md, the figures and metrics.json into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def figure(name: str, draw: Any, *args: Any) -> None:
        with atomic_output(out_dir / name) as tmp:
            draw(*args, tmp)
        written[name] = out_dir / name

    figure("reward.png", _curve_figure, result, "reward", "cumulative reward")
    performance = result.metrics["performance"]
    for key in ("cost", "cost_wall"):
        if key in result.bands:
            figure(f"{key}.png", _curve_figure, result, key, performance[key]["quantity"])
    if result.metrics["prediction"].get("recorded"):
        figure("models.png", models_figure, result.metrics["prediction"])
    if result.metrics["heldout"].get("recorded"):
        real_curve = result.bands["reward"]["real_mean"]
        figure(
            "models_reward.png", heldout_figure, result.metrics["heldout"], result.bands,
            real_curve,
        )  # fmt: skip
    if result.metrics["selection"].get("recorded"):
        figure("selection.png", _selection_figure, result)
    if result.dynamics is not None:
        figure("dynamics.png", _dynamics_figure, result)
    figure("visitation.png", _visitation_figure, result)
    with atomic_output(out_dir / "report.md") as tmp:
        tmp.write_text(report_markdown(result) + "\n")
    written["report.md"] = out_dir / "report.md"
    provenance = result.provenance
    payload = {
        "provenance": json_safe(
            {
                "schema": provenance.schema,
                "schema_version": provenance.schema_version,
                "metanav_version": provenance.metanav_version,
                "created": provenance.created,
                "inputs": [vars(i) for i in provenance.inputs],
                "parameters": provenance.parameters,
            }
        ),
        "figures": sorted(n for n in written if n.endswith(".png")),
        **json_safe(result.metrics),
    }
    write_json_atomic(payload, out_dir / "metrics.json")
    written["metrics.json"] = out_dir / "metrics.json"
    return written
