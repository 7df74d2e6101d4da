"""Box plots of a sweep in the style of the paper's Figs. 18-25 (Sec. 8.2): one panel per metric of
Sec. 8.1.4 (area monitored, missions with a collision as a bar = the share of missions, closest
approach to people, path length, mission time, planning time), the groups of the varied parameter
on the x axis, one colour per strategy.

What a reader sees is in words, not in our identifiers: strategies by their paper names (MADA,
MADP, Greedy, ...), grid keys and values as phrases with units ("People's speed", "non-dense",
"O_th = 10 %"), each panel's y axis with its unit. The legend names every colour (with the number
of missions behind it) and every mark: box = quartiles, line = median, triangle = mean, circle =
outlier, and a black cross on each mission that ended in a collision, so that a short mission time
or a small path reads as "it collided" where that is why.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from common.experiments.grid import METRICS, PLOT_METRICS
from common.experiments.results import GroupValues

# One fixed colour per strategy (the paper's Greedy red, MADP blue, MADA green), distinct from each
# other and from the black collision marks; anything unknown takes the next of the spares.
STRATEGY_COLOURS = {
    "greedy": "#d62728", "madp": "#1f77b4", "mada": "#2ca02c", "cbdb": "#ff7f0e",
    "m-sfmm": "#9467bd", "mada-sfmm": "#8c564b", "dd": "#e377c2",
}
_SPARE = ("#17becf", "#bcbd22", "#7f7f7f", "#aec7e8", "#ffbb78")
NEUTRAL = "#8c8c8c"  # boxes when no strategy tells them apart

STRATEGY_NAMES = {
    "greedy": "Greedy", "madp": "MADP", "mada": "MADA", "cbdb": "CBDB", "m-sfmm": "M-SFMM",
    "mada-sfmm": "MADA-SFMM", "dd": "DD",
}
# grid keys -> axis / legend phrase
KEY_NAMES = {
    "strategy": "Strategy", "map": "Scenario", "obstacles": "People", "obstacle_speed": "People's speed",
    "o_th": "Occupancy threshold O_th", "safety_factor": "Safety distance factor",
    "memory_mode": "Memory of dynamic areas", "projection_s": "Projection of people's motion",
    "follower": "Path follower", "visibility_range_m": "Visibility range", "max_time_s": "Time limit",
    "safety_layer": "People-aware safety layer", "crowd": "People's behaviour",
    "attentiveness": "Attentive people",
}
VALUE_NAMES = {
    "non_dense": "non-dense", "dense": "dense", "slow": "slow", "fast": "fast",
    "small": "small map", "large": "large map",
    "keep_all": "keep all", "forget_empty_areas": "forget empty areas", "forget_all": "forget all",
    "forget_in_sight": "forget areas in sight", "paper": "paper", "dwa": "DWA", "reactive": "reactive",
}
# the panels: (title, y-axis label with unit)
PANELS = {
    "monitored_ratio": ("Area monitored", "free cells observed (%)"),
    "collided": ("Missions with a collision", "share of missions (%)"),
    "min_obstacle_distance_m": ("Closest approach to people", "minimum distance (m)"),
    "path_length_m": ("Path length", "distance travelled (m)"),
    "mission_time_s": ("Mission time", "simulated time (s)"),
    "planning_ms.p95": ("Planning time per replan", "95th percentile (ms)"),
    "time_personal_space_s": ("Person in personal space", "time at 0.45-1.2 m (s)"),
    "time_intimate_space_s": ("Person in intimate space", "time below 0.45 m (s)"),
    "min_ttc_s": ("Closest call", "minimum time to collision (s)"),
}


# panels where a collision explains the value (it ends the mission: less seen, a shorter path and
# time, zero distance); planning time is not one of them
COLLISION_MARKED = ("monitored_ratio", "min_obstacle_distance_m", "path_length_m", "mission_time_s")


def strategy_name(value: Any) -> str:
    return STRATEGY_NAMES.get(str(value), str(value))


def value_name(key: str, value: Any) -> str:
    """A grid value as a reader says it: MADA, non-dense, 10 %, 2 s."""
    if key == "strategy":
        return strategy_name(value)
    if key == "o_th" and isinstance(value, (int, float)):
        return f"{100 * value:g} %"
    if key == "projection_s" and isinstance(value, (int, float)):
        return "none" if value == 0 else f"{value:g} s ahead"
    if key == "safety_factor" and isinstance(value, (int, float)):
        return f"x {value:g}"
    if key.endswith("_s") and isinstance(value, (int, float)):
        return f"{value:g} s"
    if key.endswith("_m") and isinstance(value, (int, float)):
        return f"{value:g} m"
    if key == "safety_layer" and isinstance(value, bool):
        return "on" if value else "off"
    if key == "attentiveness" and isinstance(value, (int, float)):
        return f"{100 * value:g} %"
    if isinstance(value, float):
        return f"{value:g}"
    return VALUE_NAMES.get(str(value), str(value).replace("_", " "))


def key_name(key: str) -> str:
    return KEY_NAMES.get(key, key.replace("_", " ").capitalize())


def _group_text(params: Mapping[str, Any], keys: Sequence[str]) -> str:
    return "\n".join(value_name(k, params[k]) for k in keys if k in params) or "all missions"


def _palette(names: Sequence[str]) -> dict[str, str]:
    out, spare = {}, iter(_SPARE * 4)
    for name in names:
        out[name] = STRATEGY_COLOURS.get(name) or next(spare)
    return out


def sweep_figure(
    groups: Sequence[GroupValues],
    path: Path,
    *,
    title: str,
    strategy: str | None = None,
    metrics: Sequence[str] = PLOT_METRICS,
) -> Path:
    """Write one PNG with a panel per metric (rows of 3) for ``groups`` (from `collect_groups`).

    ``strategy``: the experiment's one strategy when it is not a grid key (its colour for every box).
    """
    from services.runtime.output_files import save_figure_atomic

    fig = build_sweep_figure(groups, title=title, strategy=strategy, metrics=metrics)
    try:
        save_figure_atomic(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path


def build_sweep_figure(
    groups: Sequence[GroupValues],
    *,
    title: str,
    strategy: str | None = None,
    metrics: Sequence[str] = PLOT_METRICS,
):
    """The matplotlib figure of `sweep_figure` (the caller closes it)."""
    keys = groups[0].keys if groups else ()
    in_keys = "strategy" in keys
    # the strategy of each box: its colour split, its own group value, or the experiment's one
    box_strategy = [
        g.colour if g.colour is not None else (str(g.params["strategy"]) if in_keys else strategy)
        for g in groups
    ]
    seen = list(dict.fromkeys(s for s in box_strategy if s is not None))
    palette = _palette(seen)
    labels = list(dict.fromkeys(g.label for g in groups))
    texts = {g.label: _group_text(g.params, keys) for g in groups}
    colours = list(dict.fromkeys(g.colour for g in groups))
    n_c = len(colours)
    width = 0.8 / n_c
    any_collision = False
    n_rows = -(-len(metrics) // 3)
    fig, axes = plt.subplots(n_rows, 3, figsize=(13.5, 4 * n_rows), constrained_layout=True, squeeze=False)
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    for ax, metric in zip(axes.ravel(), metrics, strict=False):
        m = METRICS[metric]
        panel_title, ylabel = PANELS.get(metric, (m.label, ""))
        for g, strat in zip(groups, box_strategy, strict=True):
            x = labels.index(g.label) + (colours.index(g.colour) - (n_c - 1) / 2) * width
            face = palette.get(strat, NEUTRAL) if strat is not None else NEUTRAL
            vals = g.values[metric] * m.scale
            if vals.size == 0:
                continue
            if m.rate:
                share = float(vals.mean())
                ax.bar(x, share, width=width * 0.9, color=face, edgecolor="black", linewidth=0.6)
                ax.text(x, share + 1.5, f"{share:.0f}", ha="center", va="bottom", fontsize=7)
                continue
            ax.boxplot(
                vals, positions=[x], widths=width * 0.8, patch_artist=True, showmeans=True,
                boxprops={"facecolor": face, "alpha": 0.75}, medianprops={"color": "black"},
                meanprops={"marker": "^", "markerfacecolor": "white", "markeredgecolor": "black",
                           "markersize": 5},
                flierprops={"markersize": 3, "markeredgecolor": "#444444"},
            )
            hit = g.collided.get(metric) if metric in COLLISION_MARKED else None
            if hit is not None and hit.any():
                any_collision = True
                # spread the crosses across the box, the same way every time (no random jitter)
                k = int(hit.sum())
                dx = np.linspace(-0.25, 0.25, k) * width if k > 1 else np.zeros(1)
                ax.scatter(x + dx, vals[hit], marker="x", s=14, linewidths=0.9, color="black", zorder=3)
        ax.set_xticks(np.arange(len(labels)), _tick_texts([texts[lab] for lab in labels]),
                      fontsize=8.5 if len(labels) <= 4 else 7.5)  # six names fit a panel at 7.5
        ax.set_xlim(-0.6, len(labels) - 0.4)
        ax.set_title(panel_title, fontsize=11)
        ax.set_ylabel(ylabel)
        if keys:
            ax.set_xlabel(" / ".join(key_name(k) for k in keys), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)  # 1.3586 m, not 0.0006 + 1.358
        if m.scale == 100.0:
            ax.set_ylim(0, 108)
    fig.legend(handles=_legend(groups, box_strategy, palette, any_collision), loc="outside right upper",
               fontsize=8.5, title="Legend", title_fontsize=9, frameon=False)
    fig.suptitle(title, fontsize=12)
    return fig


def _tick_texts(texts: Sequence[str], per_panel_chars: int = 44) -> list[str]:
    """Group names under the boxes, wrapped onto lines that fit a group's share of the panel width."""
    width = max(per_panel_chars // max(len(texts), 1), 8)
    wrap = textwrap.TextWrapper(width, break_long_words=False, break_on_hyphens=False)
    return ["\n".join(wrap.fill(line) for line in t.split("\n")) for t in texts]


def _legend(groups: Sequence[GroupValues], box_strategy: Sequence[str | None], palette: Mapping[str, str],
            any_collision: bool) -> list:
    handles: list = []
    per_box: dict[str | None, list[int]] = {}
    failed: dict[str | None, int] = {}
    for g, s in zip(groups, box_strategy, strict=True):
        per_box.setdefault(s, []).append(g.n_ok)
        failed[s] = failed.get(s, 0) + g.n_failed
    for s, counts in per_box.items():
        name = strategy_name(s) if s is not None else "all strategies"
        label = f"{name} ({_mission_counts(counts, failed[s])})"
        handles.append(Patch(facecolor=palette.get(s, NEUTRAL) if s else NEUTRAL, edgecolor="black",
                             linewidth=0.6, alpha=0.75, label=label))
    handles += [
        Patch(facecolor="white", edgecolor="black", linewidth=0.8, label="box: middle half of missions"),
        Line2D([], [], color="black", label="line: median"),
        Line2D([], [], marker="^", linestyle="", markerfacecolor="white", markeredgecolor="black",
               label="triangle: mean"),
        Line2D([], [], marker="o", linestyle="", markersize=3, markerfacecolor="none",
               markeredgecolor="#444444", label="circle: outlier (beyond 1.5 x the box)"),
    ]
    if any_collision:
        handles.append(Line2D([], [], marker="x", linestyle="", color="black",
                              label="cross: a mission that\nended in a collision"))
    return handles


def _mission_counts(per_box: Sequence[int], failed: int) -> str:
    """`20 missions` for one box; `20 missions per box, 60 in all` (or `12-20 ...`) for several."""
    low, high = min(per_box), max(per_box)
    if len(per_box) == 1:
        text = f"{high} missions"
    else:
        text = f"{low if low == high else f'{low}-{high}'} missions per box, {sum(per_box)} in all"
    return text + (f", {failed} failed" if failed else "")
