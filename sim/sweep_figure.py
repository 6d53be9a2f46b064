"""The figure of a sweep: reward ratio against cost ratio to MB only, per agent, with the front.

Marked: the Pareto front (a line through its points), the paper's claim (0.95 of MB-only's
reward at 1/3 of its cost), each agent's default (the preset's own values) and MB only at
(1, 1). Error bars are the points' 95 % bootstrap intervals. matplotlib is imported when drawing.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from metanav.core.atomic import atomic_output

__all__ = ["pareto_figure"]

_CLAIM = (1.0 / 3.0, 0.95)


def pareto_figure(table: pa.Table, path: Path, *, cost: str) -> Path:
    """Draw ``table`` (:func:`metanav.sim.sweep.sweep`'s rows) into ``path`` (PNG), atomically."""
    import matplotlib as mpl

    mpl.use("Agg")
    import matplotlib.pyplot as plt

    rows = table.to_pylist()
    figure, ax = plt.subplots(figsize=(7.0, 5.0))
    agents = sorted({r["agent"] for r in rows if not r["is_reference"]})
    colours = plt.get_cmap("tab10")
    for i, agent in enumerate(agents):
        mine = [r for r in rows if r["agent"] == agent]
        x = [r["cost_ratio"] for r in mine]
        y = [r["reward_ratio"] for r in mine]
        xerr = [[r["cost_ratio"] - r["cost_ratio_low"] for r in mine],
                [r["cost_ratio_high"] - r["cost_ratio"] for r in mine]]  # fmt: skip
        yerr = [[r["reward_ratio"] - r["reward_ratio_low"] for r in mine],
                [r["reward_ratio_high"] - r["reward_ratio"] for r in mine]]  # fmt: skip
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt="o", ms=4, alpha=0.6, color=colours(i),
                    elinewidth=0.6, label=agent)  # fmt: skip
        for r in mine:
            if r["is_default"]:
                ax.plot(r["cost_ratio"], r["reward_ratio"], marker="D", ms=10, mfc="none",
                        mec=colours(i), mew=2)  # fmt: skip
    front = sorted((r["cost_ratio"], r["reward_ratio"]) for r in rows if r["on_front"])
    if front:
        ax.plot(*zip(*front, strict=True), "k--", lw=1, label="Pareto front")
    ax.plot(*_CLAIM, marker="*", ms=16, color="gold", mec="k", ls="none",
            label="paper's claim (0.95 at 1/3)")  # fmt: skip
    ax.plot(1.0, 1.0, marker="s", ms=8, color="grey", ls="none", label="MB only")
    ax.plot([], [], marker="D", mfc="none", mec="k", ls="none", label="an agent's default")
    unit = "backups" if cost == "ops" else "inference seconds"
    ax.set_xlabel(f"cost ratio to MB only ({unit})")
    ax.set_ylabel("reward ratio to MB only")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    with atomic_output(Path(path)) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    plt.close(figure)
    return Path(path)
