"""Matplotlib figures: the mission picture (like the paper's Fig. 4 / Fig. 29) and the offline
partition with its graph (like Figs. 8-9)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch
from matplotlib.patches import Polygon as MplPolygon

from common.grid import GridMap
from common.offline.plan import OfflinePlan

# colours of the mission figure: people (purple) never share the dense areas' red
UNSEEN_RGB = (0.55, 0.85, 0.55)
DISCARDED_RGB = (0.9, 0.78, 0.4)
BOUNDARY_RGB = (0.78, 0.78, 0.78)
PEOPLE_RGB = (0.5, 0.15, 0.75)
DENSE_RGB = (0.85, 0.05, 0.05)
NON_DENSE_RGB = (1.0, 0.6, 0.0)
COLLISION_RGB = (1.0, 0.85, 0.0)


def _extent(grid: GridMap) -> tuple[float, float, float, float]:
    w, h = grid.size_m
    ox, oy = grid.origin_xy_m
    return (ox, ox + w, oy, oy + h)


def _base_image(grid: GridMap) -> np.ndarray:
    """float32 RGBA [H, W, 4], opaque: unknown grey, free white, occupied dark.

    float32 RGBA because that is what matplotlib resamples: it turns RGB or uint8 images into a
    float64 (or float32) RGBA copy first. On `large` (772k cells) a float64 RGB image took the end of
    a mission's figure to ~140 MB over the planner's steady state, past its 400 MB budget (issue 4).
    Colours go in with ``img[mask, :3] = colour``.
    """
    img = np.full((*grid.shape, 4), 0.75, dtype=np.float32)
    img[..., 3] = 1.0
    img[grid.free, :3] = 1.0
    img[grid.occupied, :3] = 0.15
    return img


def _partition_colours(labels: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(7)
    n = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
    palette = rng.uniform(0.55, 0.95, size=(max(n, 1), 3)).astype(np.float32)
    out = np.zeros((*labels.shape, 3), dtype=np.float32)
    ok = labels >= 0
    out[ok] = palette[labels[ok]]
    return out


def _boundaries(labels: np.ndarray) -> np.ndarray:
    b = np.zeros(labels.shape, dtype=bool)
    b[:-1] |= labels[:-1] != labels[1:]
    b[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    return b & (labels >= 0)


def offline_figure(plan: OfflinePlan, path: Path, *, title: str = "") -> None:
    grid, parts = plan.grid, plan.partitions
    img = _base_image(grid)
    colours = _partition_colours(parts.labels)
    ok = parts.labels >= 0
    img[ok, :3] = colours[ok]
    img[_boundaries(parts.labels), :3] = (0.35, 0.35, 0.35)
    fig, ax = _figure(grid)
    ax.imshow(img, origin="lower", extent=_extent(grid), interpolation="nearest")
    pts = parts.points_xy
    for i, j in plan.graph.edges:
        ax.plot([pts[i, 0], pts[j, 0]], [pts[i, 1], pts[j, 1]], color=(0.1, 0.3, 0.8), lw=0.8)
    ax.scatter(pts[:, 0], pts[:, 1], s=9, color=(0.1, 0.3, 0.8), zorder=3)
    ax.set_title(title or f"{grid.name}: {len(pts)} partitions, {len(plan.graph.edges)} edges")
    _save(fig, path)


def mission_figure(
    plan: OfflinePlan,
    path: Path,
    *,
    target: np.ndarray,
    observed: np.ndarray,
    discarded: np.ndarray,
    trajectory_xy: np.ndarray,
    area_polygons: list[np.ndarray],
    area_dense: list[bool],
    track_points_xy: np.ndarray,
    title: str,
    collision_xy: np.ndarray | None = None,
) -> None:
    """The mission at a glance; ``collision_xy`` marks where the robot hit a person."""
    grid = plan.grid
    img = _base_image(grid)
    unseen = target & ~observed
    img[unseen, :3] = UNSEEN_RGB  # unseen: green, as in the paper's figures
    img[unseen & discarded, :3] = DISCARDED_RGB  # given up by the planner (see summary.json)
    del unseen
    img[_boundaries(plan.partitions.labels), :3] = BOUNDARY_RGB
    fig, ax = _figure(grid)
    ax.imshow(img, origin="lower", extent=_extent(grid), interpolation="nearest")
    if len(track_points_xy):
        ax.scatter(
            track_points_xy[:, 0],
            track_points_xy[:, 1],
            s=1.5,
            color=PEOPLE_RGB,
            alpha=0.5,
            label="people seen (their tracks)",
        )
    for poly, dense in zip(area_polygons, area_dense, strict=True):
        colour = DENSE_RGB if dense else NON_DENSE_RGB
        ax.add_patch(MplPolygon(poly, closed=True, fill=False, ec=colour, lw=1.4))
    if len(trajectory_xy):
        ax.plot(trajectory_xy[:, 0], trajectory_xy[:, 1], color=(0.1, 0.2, 0.85), lw=1.3, label="robot path")
        ax.plot(*trajectory_xy[0], marker="s", color=(0.1, 0.2, 0.85), ms=7, label="start")
        ax.plot(*trajectory_xy[-1], marker="o", color=(0.1, 0.2, 0.85), ms=6, mfc="white", label="end")
    if collision_xy is not None:
        hit = np.asarray(collision_xy, dtype=np.float64).reshape(2)
        ax.plot(*hit, marker="X", color=COLLISION_RGB, ms=13, mec="black", mew=0.8, ls="none", zorder=5,
                label="collision with a person")
    ax.plot([], [], color=DENSE_RGB, label="dense area (crowded: avoided or waited for)")
    ax.plot([], [], color=NON_DENSE_RGB, label="non-dense area (people, passable)")
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        Patch(facecolor=UNSEEN_RGB, edgecolor="none", label="not yet seen"),
        Patch(facecolor=DISCARDED_RGB, edgecolor="none", label="given up (could not be seen)"),
        Patch(facecolor="white", edgecolor="0.6", label="seen"),
        plt.Line2D([], [], color=BOUNDARY_RGB, lw=2, label="partition boundary"),
        Patch(facecolor=(0.15, 0.15, 0.15), label="wall / obstacle"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.9)
    ax.set_title(title, fontsize=9)
    _save(fig, path)


def _figure(grid: GridMap):
    w, h = grid.size_m
    scale = 9.0 / max(w, h)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale) + 0.5, max(3.0, h * scale) + 0.6), dpi=130)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return fig, ax


def _save(fig, path: Path) -> None:
    from services.runtime.output_files import save_figure_atomic

    fig.tight_layout()
    try:
        save_figure_atomic(fig, path)  # whole or absent (services/runtime/output_files.py)
    finally:
        plt.close(fig)
