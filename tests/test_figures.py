"""The matplotlib figures (services/viz/figures.py): what they paint and what they cost in memory.

The planner service draws the end-of-mission picture inside its own process, so the figure's peak
allocation counts against the planner's 400 MB budget on `large` (issue 4). A float64 RGB image
and matplotlib's float64 RGBA copy of it took ~140 MB there; the float32 RGBA image takes about half.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from common.grid import GridMap
from common.mission.config import MissionConfig
from common.mission.setup import prepare_mission
from services.viz import figures


def _tiny_grid() -> GridMap:
    occ = np.zeros((6, 8), dtype=bool)
    occ[0, :] = True  # a wall along the first row
    free = ~occ
    free[5, 7] = False  # one unknown cell
    return GridMap("tiny", free, occ, 0.1)


def test_base_image_is_opaque_float32_rgba_with_the_map_colours():
    grid = _tiny_grid()
    img = figures._base_image(grid)
    assert img.shape == (*grid.shape, 4) and img.dtype == np.float32
    assert np.all(img[..., 3] == 1.0)
    np.testing.assert_allclose(img[grid.occupied, :3], 0.15, rtol=1e-6)
    np.testing.assert_allclose(img[grid.free, :3], 1.0)
    unknown = ~grid.free & ~grid.occupied
    assert unknown.any()
    np.testing.assert_allclose(img[unknown, :3], 0.75)


@pytest.fixture(scope="module")
def large_setup():
    return prepare_mission(MissionConfig(map="large", obstacles=40, seed=0, max_time_s=10.0))


def test_mission_figure_on_large_stays_well_under_the_planner_budget(large_setup, tmp_path):
    setup = large_setup
    shape = setup.target.shape
    observed = np.zeros(shape, dtype=bool)
    observed[::2] = True
    discarded = np.zeros(shape, dtype=bool)
    discarded[1::4] = True
    rng = np.random.default_rng(0)
    out = tmp_path / "summary.png"
    tracemalloc.start()
    try:
        figures.mission_figure(
            setup.plan, out, target=setup.target, observed=observed, discarded=discarded,
            trajectory_xy=rng.uniform(0, 30, (1200, 2)), area_polygons=[np.array([[1, 1], [3, 1], [2, 3.0]])],
            area_dense=[True], track_points_xy=rng.uniform(0, 30, (12000, 2)), title="memory",
        )
        peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()
    assert out.stat().st_size > 10_000  # a real picture
    # 772k cells: the float32 RGBA image is 12 MB, matplotlib's resampled copies ~45 MB; the float64
    # RGB image of before peaked at ~140 MB
    assert peak_mb < 100.0, f"mission figure peaked at {peak_mb:.0f} MB"


def test_mission_figure_legend_names_every_layer_and_marks_the_collision(tmp_path, monkeypatch):
    """A full legend (unseen, given up, seen, partition boundaries, walls), the collision marked, and
    people never in the dense areas' red (issue 21)."""
    setup = prepare_mission(MissionConfig(max_time_s=5.0))
    shape = setup.target.shape
    saved = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: saved.update(fig=fig))
    figures.mission_figure(
        setup.plan, tmp_path / "summary.png", target=setup.target, observed=np.zeros(shape, bool),
        discarded=np.zeros(shape, bool), trajectory_xy=np.array([[3.0, 2.0], [4.0, 2.5]]),
        area_polygons=[np.array([[1, 1], [3, 1], [2, 3.0]])], area_dense=[True],
        track_points_xy=np.array([[2.0, 2.0]]), title="t", collision_xy=np.array([4.0, 2.5]),
    )
    labels = [t.get_text() for t in saved["fig"].axes[0].get_legend().get_texts()]
    for needle in ("not yet seen", "given up", "seen", "partition boundary", "wall", "collision",
                   "dense area", "non-dense area", "people seen", "robot path"):
        assert any(needle in label for label in labels), (needle, labels)
    assert figures.PEOPLE_RGB != figures.DENSE_RGB
    import matplotlib.pyplot as plt

    plt.close(saved["fig"])
