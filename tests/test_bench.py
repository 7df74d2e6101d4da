"""`mada bench --quick`: the JSON it writes has every required key with the right types.

Timings are never asserted (they measure the machine); only the shape of the report, and the map
resampling helper the map-size rows use (known answers on a hand-built grid).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.grid import GridMap
from services.commands.bench import resample_grid


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def test_bench_quick_writes_the_required_keys(run_mada, tmp_path):
    out = tmp_path / "bench.json"
    proc = run_mada(["bench", "--quick", "--out", out], timeout_s=300.0)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(out.read_text())
    for name in ("small", "large"):
        cyc = data["planning_cycle_ms"][name]
        assert _number(cyc["p50"]) and _number(cyc["p95"]) and cyc["p95"] >= cyc["p50"] > 0
        assert cyc["fmm_corridor"] is False
        assert _number(data["offline_s"][name]) and data["offline_s"][name] > 0
    corridor = data["planning_cycle_ms"]["large_fmm_corridor"]
    assert corridor["fmm_corridor"] is True and corridor["p95"] >= corridor["p50"] > 0
    rtf = data["realtime_factor"]
    assert _number(rtf["inprocess"]) and rtf["inprocess"] > 0
    assert _number(rtf["distributed"]) and rtf["distributed"] > 0
    walls = data["mission_wall_s"]
    assert _number(walls["distributed_over_inprocess"]) and walls["distributed_over_inprocess"] > 0
    for service in ("simulator", "perception", "planner", "follower"):
        assert _number(data["rss_mb"][service]) and data["rss_mb"][service] > 10
    rows = data["scaling"]
    assert isinstance(rows, list) and rows
    for row in rows:
        assert set(row) >= {"map", "resolution_m", "cells", "offline_s", "cycle_p50_ms", "cycle_p95_ms"}
        assert isinstance(row["map"], str) and isinstance(row["cells"], int) and row["cells"] > 0
        assert _number(row["resolution_m"]) and _number(row["offline_s"])
        assert _number(row["cycle_p50_ms"]) and _number(row["cycle_p95_ms"])
    mach = data["machine"]
    assert isinstance(mach["cpu"], str) and mach["cpu"]
    assert isinstance(mach["cores"], int) and mach["cores"] >= 1
    assert isinstance(mach["python"], str) and mach["python"].count(".") == 2
    assert isinstance(mach["cpu_latency_0us_held"], bool)
    for when in ("probe_ms_at_start", "probe_ms_at_end"):
        assert set(mach[when]) == {"python_loop", "numpy", "fmm"}
        assert all(_number(v) and v > 0 for v in mach[when].values())


def _grid(free: np.ndarray, occ: np.ndarray, res: float = 0.05) -> GridMap:
    return GridMap("t", free, occ, res, origin_xy_m=(1.0, -2.0), origin_yaw_rad=0.3)


def test_resample_coarser_is_conservative_known_answer():
    free = np.ones((4, 6), dtype=bool)
    occ = np.zeros((4, 6), dtype=bool)
    free[0, 0] = False  # unknown cell
    free[3, 5], occ[3, 5] = False, True  # wall cell
    g = resample_grid(_grid(free, occ), 0.1)
    assert g.shape == (2, 3) and g.resolution_m == pytest.approx(0.1)
    assert g.origin_xy_m == (1.0, -2.0) and g.origin_yaw_rad == pytest.approx(0.3)
    assert g.free.tolist() == [[False, True, True], [True, True, False]]
    assert g.occupied.tolist() == [[False, False, False], [False, False, True]]
    # odd sizes are padded with unknown: the last, partial block is never free
    g3 = resample_grid(_grid(np.ones((5, 5), bool), np.zeros((5, 5), bool)), 0.1)
    assert g3.shape == (3, 3) and not g3.free[2].any() and not g3.free[:, 2].any() and g3.free[:2, :2].all()


def test_resample_finer_is_nearest_neighbour_and_keeps_world_points():
    free = np.array([[True, False], [True, True]])
    occ = ~free
    src = _grid(free, occ)
    g = resample_grid(src, 0.025)
    assert g.shape == (4, 4)
    assert g.free.tolist() == [[True, True, False, False], [True, True, False, False],
                               [True, True, True, True], [True, True, True, True]]
    pts = g.points_from_cells(np.argwhere(np.ones(g.shape, bool)))
    rc = src.cells_from_points(pts)  # every fine cell centre lies in the coarse cell it copies
    assert np.array_equal(src.free[rc[:, 0], rc[:, 1]], g.free.ravel())
    with pytest.raises(ValueError):
        resample_grid(src, 0.07)


@settings(max_examples=30, deadline=None)
@given(st.integers(8, 16), st.integers(8, 16), st.integers(2, 4), st.integers(0, 2**31 - 1))
def test_resample_coarse_free_cells_cover_only_free_cells(h, w, k, seed):
    rng = np.random.default_rng(seed)
    free = rng.random((h, w)) < 0.8
    occ = ~free & (rng.random((h, w)) < 0.5)
    g = resample_grid(_grid(free, occ), 0.05 * k)
    assert not np.any(g.free & g.occupied)
    fine = np.repeat(np.repeat(g.free, k, 0), k, 1)[:h, :w]
    assert not np.any(fine & ~free)  # a free coarse cell covers free cells only
    blocked_any = np.repeat(np.repeat(g.occupied, k, 0), k, 1)[:h, :w]
    assert np.all(blocked_any[occ])  # every wall stays a wall
