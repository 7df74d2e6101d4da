"""Box plots of a sweep in the style of the paper's Figs. 18-25 (Sec. 8.2): one panel per metric of
Sec. 8.1.4 (monitored %, collisions % as a bar = share of runs that collided, distance to
obstacles, path length, mission time, computation time), the groups of the varied parameter on
the x axis, one colour per strategy when the strategy is a grid key."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from common.experiments.grid import METRICS, PLOT_METRICS
from common.experiments.results import GroupValues

# Paper-like colours: Greedy red, MADP blue, MADA green; anything else from the tab10 cycle.
STRATEGY_COLOURS = {"greedy": "#d62728", "madp": "#1f77b4", "mada": "#2ca02c"}
_CYCLE = plt.get_cmap("tab10").colors


def _colour(name: str | None, i: int) -> str | tuple:
    if name is None:
        return "#7f7f7f"
    return STRATEGY_COLOURS.get(name, _CYCLE[i % len(_CYCLE)])


def sweep_figure(
    groups: Sequence[GroupValues], path: Path, *, title: str, metrics: Sequence[str] = PLOT_METRICS
) -> Path:
    """Write one PNG with a panel per metric (rows of 3) for ``groups`` (from `collect_groups`)."""
    labels = list(dict.fromkeys(g.label for g in groups))
    colours = list(dict.fromkeys(g.colour for g in groups))
    split = colours != [None]
    if not split and len(groups) and groups[0].keys == ("strategy",):
        colour_of = {g.label: _colour(g.label, i) for i, g in enumerate(groups)}
    else:
        colour_of = {}
    n_c = len(colours)
    width = 0.8 / n_c
    n_rows = -(-len(metrics) // 3)
    fig, axes = plt.subplots(n_rows, 3, figsize=(13, 3.75 * n_rows), constrained_layout=True, squeeze=False)
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    for ax, metric in zip(axes.ravel(), metrics, strict=False):
        m = METRICS[metric]
        for g in groups:
            x = labels.index(g.label) + (colours.index(g.colour) - (n_c - 1) / 2) * width
            face = _colour(g.colour, colours.index(g.colour)) if split else colour_of.get(g.label, "#7f7f7f")
            vals = g.values[metric] * m.scale
            if vals.size == 0:
                continue
            if m.rate:
                share = float(vals.mean())
                ax.bar(x, share, width=width * 0.9, color=face, edgecolor="black", linewidth=0.6)
                ax.text(x, share + 1.5, f"{share:.0f}", ha="center", va="bottom", fontsize=7)
            else:
                ax.boxplot(
                    vals, positions=[x], widths=width * 0.8, patch_artist=True, showmeans=True,
                    boxprops={"facecolor": face, "alpha": 0.75}, medianprops={"color": "black"},
                    meanprops={"marker": "^", "markerfacecolor": "white", "markeredgecolor": "black",
                               "markersize": 5},
                    flierprops={"markersize": 3},
                )
        ax.set_xticks(np.arange(len(labels)), labels, rotation=20 if len(labels) > 4 else 0)
        ax.set_xlim(-0.6, len(labels) - 0.4)
        ax.set_title(m.label)
        ax.grid(axis="y", alpha=0.3)
        if m.scale == 100.0:
            ax.set_ylim(0, 105)
    if split:
        handles = [plt.Rectangle((0, 0), 1, 1, color=_colour(c, i)) for i, c in enumerate(colours)]
        fig.legend(handles, [str(c) for c in colours], loc="outside right upper", title="strategy")
    counts = ", ".join(f"{g.label}{'/' + g.colour if g.colour else ''}: {g.n_ok}" for g in groups)
    fig.suptitle(f"{title}\nfinished runs per group: {counts}" if len(counts) < 160 else title)
    from services.output_files import save_figure_atomic

    try:
        save_figure_atomic(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path
