"""The paper's figure 3 from a replication's traces (matplotlib, Agg backend: no display needed).

Dromnelle et al. (2020), figure 3: A, mean cumulative reward ± sd per agent; B, mean cumulative
inference cost; C, mean probability of selecting each expert under MC-EC; D, the selection
probabilities of two single runs. Each panel marks the scheduled change(s). :func:`draw_figures`
writes them together (``figure3.png``) and one by one (``reward.png``, ``cost.png``,
``selection.png``, ``single_runs.png``; ``cost_backups.png``, the cost in counted Bellman
backups, beside the measured one), and, where the table directory has a ``states.parquet``
with the states' coordinates, ``map.png``: each state coloured by the share of MC-EC's decisions
taken there by MB, before and after the change (the paper mentions "geographical patterns of
coordination" without showing them).

Colours follow the paper: MF red, MB blue, MC-EC purple, MC-Rnd green.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl

mpl.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from metanav.core.atomic import atomic_output
from metanav.core.states import STATES_FILE, read_states
from metanav.core.table import TransitionTable
from metanav.core.traces import TRACES_DIR, read_traces_provenance, read_traces_table
from metanav.sim.curves import AgentCurves, agent_chunks, curve_chunks, traces_agents
from metanav.sim.figure_curves import FigureCurves, StateVisits, figure_curves
from metanav.sim.phases import moving_average
from metanav.sim.task import read_any_table

__all__ = [
    "COLOURS",
    "draw_figures",
    "figures_from_traces",
    "layout_from_directions",
    "plot_cost",
    "plot_reward",
    "plot_selection",
]


COLOURS: dict[str, str] = {
    "MF": "#d62728",
    "MB": "#1f77b4",
    "MC-EC": "#9467bd",
    "MC-E": "#ff7f0e",
    "MC-Rnd": "#2ca02c",
    "DQN": "#8c564b",
}
_LABELS = {
    "MF": "MF only",
    "MB": "MB only",
    "MC-EC": "MC-EC (entropy + cost)",
    "MC-E": "MC-E (entropy)",
    "MC-Rnd": "MC-Rnd (random)",
    "DQN": "DQN",
}
_ARBITER = "MC-EC"
#: What the panels take of an agent: its runs whole, or as reduced chunk by chunk.
Curves = AgentCurves | FigureCurves
_VISIT_COLUMNS = ["step", "state", "winner"]
#: Runs of one agent read at once by :func:`figures_from_traces` (~0.5 MB each at 6400 steps).
RUNS_PER_CHUNK = 10


def _runs(n: int) -> str:
    return "1 run" if n == 1 else f"{n} runs"


def _reduced(c: Curves) -> FigureCurves:
    return c if isinstance(c, FigureCurves) else FigureCurves.of(c)


def _mark_changes(ax: Axes, changes: Sequence[int], label: bool = True) -> None:
    for i, at in enumerate(changes):
        ax.axvline(
            at,
            color="0.35",
            linestyle="--",
            linewidth=1,
            zorder=0,
            label=f"change (action {at})" if label and i == 0 else None,
        )


def _steps(n: int) -> NDArray[np.int64]:
    return np.arange(1, n + 1)  # cumulative values after the n-th action


def plot_reward(ax: Axes, curves: Mapping[str, Curves], changes: Sequence[int]) -> None:
    """Panel A: mean cumulative reward ± sd per agent."""
    for name, c in curves.items():
        f = _reduced(c)
        mean, sd = f.reward.mean(), f.reward.sd(ddof=1 if f.n_runs > 1 else 0)
        x = _steps(f.n_steps)
        colour = COLOURS.get(name)
        ax.plot(x, mean, color=colour, label=f"{_LABELS.get(name, name)}", linewidth=1.6)
        ax.fill_between(x, mean - sd, mean + sd, color=colour, alpha=0.15, linewidth=0)
    _mark_changes(ax, changes)
    runs = _runs_text(curves)
    ax.set_title(f"A. Cumulative reward (mean ± sd, {runs})")
    ax.set_xlabel("action")
    ax.set_ylabel("cumulative reward")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)


def _cost_unit(curves: Mapping[str, Curves]) -> str:
    measured = any(_reduced(c).cost_measured for c in curves.values())
    return "s" if measured else "backups"


def plot_cost(
    ax: Axes, curves: Mapping[str, Curves], changes: Sequence[int], unit: str | None = None
) -> None:
    """Panel B: mean cumulative inference cost per agent, and the MC's own overhead (dotted).

    ``unit``: "s" (measured time) or "backups" (counted); by default seconds where measured.
    """
    reduced = {name: _reduced(c) for name, c in curves.items()}
    unit = unit or _cost_unit(reduced)
    for name, f in reduced.items():
        cost = f.cost_s if unit == "s" else f.cost_ops
        colour = COLOURS.get(name)
        x = _steps(f.n_steps)
        ax.plot(
            x,
            cost.mean(),
            color=colour,
            label=_LABELS.get(name, name),
            linewidth=1.6,
        )
        if unit == "s" and name.startswith("MC") and f.mc_measured:
            overhead = f.mc_s.mean()
            ax.plot(
                x,
                overhead,
                color=colour,
                linestyle=":",
                linewidth=1.2,
                label=f"{name}: arbitration overhead",
            )
    _mark_changes(ax, changes)
    what = "time of the inference, s" if unit == "s" else "Bellman backups, counted"
    ax.set_title(f"B. Cumulative inference cost (mean, {_runs_text(curves)})")
    ax.set_xlabel("action")
    ax.set_ylabel(f"cumulative inference cost ({what})")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)


def _smooth(values: NDArray[np.float64], window: int, bounds: Sequence[int]) -> Any:
    """Centred moving average, within each segment between changes (none crosses a change)."""
    out = np.empty_like(values, dtype=np.float64)
    for lo, hi in itertools.pairwise(bounds):
        out[..., lo:hi] = moving_average(values[..., lo:hi], window)
    return out


def plot_selection(
    ax: Axes,
    c: Curves,
    changes: Sequence[int],
    window: int = 50,
    phases: Sequence[Mapping[str, Any]] = (),
) -> None:
    """Panel C: mean probability of selecting each expert under the arbiter, with the phases."""
    f = _reduced(c)
    p_mb, what = f.selection()
    bounds = [0, *changes, f.n_steps]
    mean = _smooth(p_mb, window, bounds)
    x = _steps(f.n_steps)
    ax.plot(x, mean, color=COLOURS["MB"], label="MB expert", linewidth=1.6)
    ax.plot(x, 1 - mean, color=COLOURS["MF"], label="MF expert", linewidth=1.6)
    _mark_changes(ax, changes)
    for segment in phases:
        for key, text in (("mb_leads", "MB leads"), ("mf_takes_over", "MF takes over")):
            step = segment.get(key)
            if step is not None:
                ax.axvline(step, color="0.6", linestyle=":", linewidth=1)
                ax.text(
                    step,
                    0.98,
                    f" {text}",
                    rotation=90,
                    fontsize=7,
                    va="top",
                    ha="right",
                    color="0.3",
                    transform=ax.get_xaxis_transform(),
                )
    ax.axhline(0.5, color="0.8", linewidth=0.8, zorder=0)
    ax.set_ylim(0, 1)
    ax.set_title(f"C. {f.agent}: P(select expert), mean of {_runs(f.n_runs)}")
    ax.set_xlabel("action")
    ax.set_ylabel(f"P(select expert) ({what},\n{window}-action moving average)")
    ax.legend(loc="center right", fontsize=8)
    ax.grid(alpha=0.3)


def plot_single_runs(
    axes: Sequence[Axes], c: Curves, changes: Sequence[int], window: int = 50
) -> None:
    """Panel D: P(select MB) in the first two runs, with the actions that were rewarded."""
    f = _reduced(c)
    _, what = f.selection()
    p_mb, first = f.first_runs_selection(), f.first_runs
    bounds = [0, *changes, f.n_steps]
    x = _steps(f.n_steps)
    for i, ax in enumerate(axes):
        if i >= first.n_runs:
            ax.set_axis_off()
            continue
        run = _smooth(p_mb[i], window, bounds)
        ax.plot(x, run, color=COLOURS["MB"], linewidth=1.2, label="MB expert")
        ax.plot(x, 1 - run, color=COLOURS["MF"], linewidth=1.2, label="MF expert")
        rewarded = np.flatnonzero(np.nan_to_num(first.reward[i]) > 0) + 1
        # Only where there are some: matplotlib gives an empty line the extent of the figure's
        # corner (0, 0), which the layout then tries to fit ("axes sizes collapsed to zero").
        if len(rewarded):
            ax.plot(
                rewarded,
                np.full(len(rewarded), 1.04),
                "|",
                color="0.2",
                markersize=5,
                clip_on=False,
                label="rewarded action",
            )
        _mark_changes(ax, changes, label=False)
        ax.set_ylim(0, 1)
        ax.set_ylabel(f"run {int(first.runs[i])}\nP(select)", fontsize=9)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_title(f"D. {f.agent}: two single runs ({what}, {window}-action average)", pad=12)
            ax.legend(loc="center right", fontsize=7)
    # the lowest panel drawn carries the x axis (a single run leaves the other one off)
    lowest = axes[max(0, min(len(axes), first.n_runs) - 1)]
    lowest.tick_params(labelbottom=True)
    lowest.set_xlabel("action")


def plot_map(
    axes: Sequence[Axes],
    states: pd.DataFrame,
    *,
    visits: pd.DataFrame | StateVisits,
    changes: Sequence[int],
    n_steps: int,
    marks: Mapping[int, str],
    unit: str = "m",
) -> Any:
    """Per state, the share of the arbiter's decisions taken by MB, one panel per segment.

    ``visits``: the decisions counted per segment and state, or a frame of them (columns step,
    state, mb: 1.0 where MB took the decision).
    """
    bounds = [0, *changes, n_steps]
    if not isinstance(visits, StateVisits):
        visits = _count_visits(visits, bounds, states)
    image = None
    ids = states["state"].to_numpy().astype(np.int64)
    for k, (ax, (lo, hi)) in enumerate(zip(axes, itertools.pairwise(bounds), strict=True)):
        decisions, share = visits.share(k, ids)
        joined = states.set_index("state").assign(
            size=np.where(decisions > 0, decisions, np.nan), mean=share
        )
        seen = joined["size"].notna()
        ax.scatter(
            joined.loc[~seen, "x"],
            joined.loc[~seen, "y"],
            s=30,
            facecolors="none",
            edgecolors="0.6",
            label="not visited",
        )
        sizes = 20 + 180 * np.sqrt(joined.loc[seen, "size"] / max(1, joined["size"].max()))
        image = ax.scatter(
            joined.loc[seen, "x"],
            joined.loc[seen, "y"],
            c=joined.loc[seen, "mean"],
            s=sizes,
            cmap="coolwarm_r",
            vmin=0,
            vmax=1,
            edgecolors="k",
            linewidths=0.5,
        )
        for state, text in marks.items():
            if state in joined.index:
                ax.annotate(
                    text,
                    (joined.loc[state, "x"], joined.loc[state, "y"]),
                    fontsize=8,
                    xytext=(6, 6),
                    textcoords="offset points",
                )
        ax.set_aspect("equal")
        ax.set_title(f"actions {lo}–{hi - 1}")
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
        ax.grid(alpha=0.3)
    return image


def layout_from_directions(table: TransitionTable) -> pd.DataFrame:
    """States laid out from the table alone, for a map where no coordinates were recorded.

    Actions are allocentric directions (action a points at a · 45°, 0 = +x, counter-clockwise)
    and the paper's centres are evenly spaced, so each observed move s -> s' (s' ≠ s) under a
    says p(s') − p(s) ≈ (cos 45°a, sin 45°a) in units of the spacing. The positions solve that
    in least squares, each (s, a, s') weighted by √count, state 0 anchored at the origin; rows
    that encode a reset (``table.reset_rows``) are left out. An inferred layout, not a survey:
    figures that use it say so.
    """
    counts = np.array(table.counts)
    counts[list(table.reset_rows)] = 0
    s, a, s2 = np.nonzero(counts)
    moved = s != s2
    s, a, s2 = s[moved], a[moved], s2[moved]
    weight = np.sqrt(counts[s, a, s2])[:, None]
    n = table.n_states
    system = np.zeros((len(s) + 1, n))
    system[np.arange(len(s)), s2] = 1.0
    system[np.arange(len(s)), s] -= 1.0
    system[len(s), 0] = 1.0  # the anchor
    angle = a * (np.pi / 4)
    target = np.zeros((len(s) + 1, 2))
    target[: len(s)] = np.column_stack([np.cos(angle), np.sin(angle)])
    weights = np.vstack([weight, [[10.0]]])
    solution, *_ = np.linalg.lstsq(system * weights, target * weights, rcond=None)
    return pd.DataFrame({"state": np.arange(n), "x": solution[:, 0], "y": solution[:, 1]})


def _count_visits(visits: pd.DataFrame, bounds: Sequence[int], states: pd.DataFrame) -> StateVisits:
    counted = StateVisits(bounds, int(states["state"].max()) + 1 if len(states) else 0)
    counted.add(
        visits["step"].to_numpy(), visits["state"].to_numpy(), visits["mb"].to_numpy(np.float64)
    )
    return counted


def _runs_text(curves: Mapping[str, Curves]) -> str:
    counts = sorted({c.n_runs for c in curves.values()})
    return f"n = {_runs(counts[0])} per agent" if len(counts) == 1 else f"n = {counts} runs"


def _save(fig: Figure, path: Path) -> Path:
    # The constrained layout already keeps every artist inside the figure: no tight bounding box
    # (a second pass over every text of the figure). The fastest zlib level: lossless, ~15 %
    # larger files, a third of the encoding's time.
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


def draw_figures(
    curves: Mapping[str, Curves],
    out_dir: Path,
    *,
    changes: Sequence[int] = (),
    summary: Mapping[str, Any] | None = None,
    states: pd.DataFrame | None = None,
    visits: pd.DataFrame | StateVisits | None = None,
    marks: Mapping[int, str] | None = None,
    title: str = "",
    window: int = 50,
    map_unit: str = "m",
) -> list[Path]:
    """Write the figures into ``out_dir``; returns their paths.

    ``curves``: each agent's runs, whole or reduced
    (:func:`metanav.sim.figure_curves.figure_curves`). ``visits`` (a
    :class:`metanav.sim.figure_curves.StateVisits` with the same changes, or a frame with columns
    step, state, mb: 1.0 when MB won) and ``states`` (state, x, y, in ``map_unit``) make the map;
    ``summary`` (from :func:`metanav.sim.summary.summarize`) adds the phase marks to panel C.
    """
    out_dir = Path(out_dir)
    changes = list(changes)
    curves = {name: _reduced(c) for name, c in curves.items()}
    arbiter = curves.get(_ARBITER) or next(
        (c for n, c in curves.items() if n.startswith("MC")), None
    )
    phases = []
    if summary is not None and arbiter is not None:
        phases = summary.get("phases", {}).get("by_agent", {}).get(arbiter.agent, [])
    written = []

    fig = plt.figure(figsize=(15, 10), layout="constrained")
    grid = fig.add_gridspec(2, 2)
    plot_reward(fig.add_subplot(grid[0, 0]), curves, changes)
    plot_cost(fig.add_subplot(grid[0, 1]), curves, changes)
    if arbiter is not None:
        plot_selection(fig.add_subplot(grid[1, 0]), arbiter, changes, window, phases)
        inner = grid[1, 1].subgridspec(2, 1, hspace=0.08)
        top = fig.add_subplot(inner[0])
        bottom = fig.add_subplot(inner[1], sharex=top)
        top.tick_params(labelbottom=False)
        plot_single_runs([top, bottom], arbiter, changes, window)
    if title:
        fig.suptitle(title, fontsize=13)
    written.append(_save(fig, out_dir / "figure3.png"))

    for name, draw in (("reward", plot_reward), ("cost", plot_cost)):
        fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
        draw(ax, curves, changes)
        written.append(_save(fig, out_dir / f"{name}.png"))
    if _cost_unit(curves) == "s":  # the counted backups too: they do not depend on the load
        fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
        plot_cost(ax, curves, changes, unit="backups")
        written.append(_save(fig, out_dir / "cost_backups.png"))
    if arbiter is not None:
        fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
        plot_selection(ax, arbiter, changes, window, phases)
        written.append(_save(fig, out_dir / "selection.png"))
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True, layout="constrained")
        plot_single_runs(list(axes), arbiter, changes, window)
        written.append(_save(fig, out_dir / "single_runs.png"))

    if arbiter is not None and states is not None and visits is not None and len(states):
        n_steps = arbiter.n_steps
        panels = len(changes) + 1
        width = float(np.ptp(states["x"])) or 1.0
        height = float(np.ptp(states["y"])) or 1.0
        wide = width > 1.5 * height  # a long arena: one panel above the other
        size = 9.0 / width if wide else 5.0 / max(width, height)  # inches per unit
        panel = (max(2.0, width * size), max(2.0, height * size))
        fig, map_axes = plt.subplots(
            panels if wide else 1,
            1 if wide else panels,
            figsize=(panel[0] + 1.8, panel[1] * panels + 1.2)
            if wide
            else (panel[0] * panels + 1.8, panel[1] + 1.2),
            layout="constrained",
            squeeze=False,
        )
        axes = list(map_axes.ravel())
        image = plot_map(
            axes,
            states,
            visits=visits,
            changes=changes,
            n_steps=n_steps,
            marks=marks or {},
            unit=map_unit,
        )
        if image is not None:
            bar = fig.colorbar(image, ax=axes, shrink=0.8)
            bar.set_label("share of decisions by MB\n(0 = all MF, 1 = all MB)")
        inferred = (
            "" if map_unit != "state spacings" else "\nlayout inferred from the action directions"
        )
        fig.suptitle(
            f"{arbiter.agent}: which expert leads in each state "
            f"(size: visits, {_runs(arbiter.n_runs)}){inferred}"
        )
        written.append(_save(fig, out_dir / "map.png"))
    return written


def figures_from_traces(out_dir: Path, *, window: int = 50) -> list[Path]:
    """Redraw ``out_dir/figures/`` from ``out_dir/traces.parquet`` (and its provenance).

    The change steps, the task's states and the table directory (for ``states.parquet``) come
    from the traces' provenance; the phase marks from ``out_dir/summary.json`` when present.
    """

    out_dir = Path(out_dir)
    traces = out_dir / TRACES_DIR
    parameters = read_traces_provenance(traces).parameters
    # Each agent a chunk of runs at a time, so that memory does not grow with the number of runs.
    curves = {
        name: figure_curves(agent_chunks(traces, name, RUNS_PER_CHUNK))
        for name in traces_agents(traces)
    }
    changes = sorted({int(at) for at in parameters.get("change_steps", [])})
    summary = None
    if (out_dir / "summary.json").exists():
        summary = json.loads((out_dir / "summary.json").read_text())
    states = visits = None
    table = Path(str(parameters.get("table", "")))
    arbiter = _ARBITER if _ARBITER in curves else None
    map_unit = "m"
    if arbiter and table.is_dir() and (table / STATES_FILE).exists():
        x, y = read_states(table).centres.T
        states = pd.DataFrame({"state": np.arange(len(x), dtype=np.int32), "x": x, "y": y})
    elif arbiter and table.exists():
        # No recorded coordinates (a world file's import): lay the states out from the moves.
        states = layout_from_directions(read_any_table(table))
        map_unit = "state spacings"
    if arbiter and states is not None:
        visits = StateVisits([0, *changes, curves[arbiter].n_steps], int(states["state"].max()) + 1)
        chunks = curve_chunks(traces, arbiter, RUNS_PER_CHUNK)
        for table in (
            chunks.tables(_VISIT_COLUMNS)
            if chunks is not None
            else [read_traces_table(traces, agents=[arbiter], columns=_VISIT_COLUMNS)]
        ):
            visits.add_table(table)
    task = parameters.get("task_contents", {})
    marks = {int(s): f"start {s}" for s in task.get("initial_states", [])}
    if "reward_state" in task:
        marks[int(task["reward_state"])] = f"goal {task['reward_state']}"
    for change in task.get("changes", []):
        if change.get("kind") == "move_reward":
            marks[int(change["move_reward"])] = f"goal {change['move_reward']} from {change['at']}"
    title = (
        f"{Path(str(parameters.get('table', ''))).name}: preset {parameters.get('preset')}, "
        f"cost {parameters.get('cost')}, {parameters.get('runs')} runs × "
        f"{parameters.get('steps')} actions, seed {parameters.get('seed')}"
    )
    return draw_figures(
        curves,
        out_dir / "figures",
        changes=changes,
        summary=summary,
        states=states,
        visits=visits,
        marks=marks,
        title=title,
        window=window,
        map_unit=map_unit,
    )
