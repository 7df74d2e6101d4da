"""build_offline_plan (Sec. 6), monitor_target, partition_of, plan_to_json."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage
from test_offline_support import DOOR_ROWS, WALL_COL, grid_from_occ, rectangles_map, square_room, two_rooms

from common.errors import ConfigError, MapError, StartOccupied
from common.offline import OfflineConfig, build_offline_plan, monitor_target, partition_of, plan_to_json
from common.robot import RobotConfig


def test_plan_fields_and_cspace():
    g = two_rooms()
    robot = RobotConfig(radius_m=0.2)
    plan = build_offline_plan(g, robot=robot)
    assert set(plan.timings_s) >= {"distance", "partition", "graph", "total"}
    assert plan.timings_s["total"] >= plan.timings_s["partition"] > 0
    np.testing.assert_array_equal(
        plan.cspace_free, g.free & (plan.d_so_m >= 0.2 + OfflineConfig().clearance_margin_m)
    )
    # the 0.3 m door is narrower than the robot: its cells are not C-space
    assert not plan.cspace_free[DOOR_ROWS[0] : DOOR_ROWS[1], WALL_COL].any()
    n = plan.nearest_cspace_rc
    assert n.dtype == np.int32 and n.shape == (*g.shape, 2)
    rr, cc = np.nonzero(plan.cspace_free)
    assert np.array_equal(n[rr, cc, 0], rr) and np.array_equal(n[rr, cc, 1], cc)
    assert plan.cspace_free[n[..., 0], n[..., 1]].all()
    # nearest: no C-space cell is closer than the one returned (spot check on the wall cells)
    edt = ndimage.distance_transform_edt(~plan.cspace_free)
    r, c = np.mgrid[0 : g.shape[0], 0 : g.shape[1]]
    got = np.hypot(n[..., 0] - r, n[..., 1] - c)
    np.testing.assert_allclose(got, edt)
    assert plan.partitions.n_partitions == plan.graph.n_nodes >= 2
    assert plan.robot == robot


def test_min_clearance_default_is_robot_radius():
    g = square_room(40)
    small = build_offline_plan(g, robot=RobotConfig(radius_m=0.2))
    big = build_offline_plan(g, robot=RobotConfig(radius_m=0.2), cfg=OfflineConfig(min_clearance_m=0.7))
    assert big.partitions.n_partitions == 1 < small.partitions.n_partitions
    assert np.all(small.partitions.v_p_m >= 0.2)


def test_config_validation():
    with pytest.raises(ConfigError):
        OfflineConfig(min_clearance_m=-0.1)
    with pytest.raises(ConfigError):
        OfflineConfig(min_clearance_m=float("nan"))
    with pytest.raises(ConfigError):
        OfflineConfig(fmm_order=3)
    assert OfflineConfig().min_clearance_m is None


def test_map_too_narrow_for_the_robot():
    g = rectangles_map(10, 40, [(1, 4, 1, 39)])  # a 0.3 m corridor
    with pytest.raises(MapError):
        build_offline_plan(g, robot=RobotConfig(radius_m=0.2))
    with pytest.raises(MapError):
        build_offline_plan(square_room(20), robot=RobotConfig(), cfg=OfflineConfig(min_clearance_m=3.0))


def test_order_one_gives_the_same_structure():
    g = two_rooms()
    p1 = build_offline_plan(g, robot=RobotConfig(), cfg=OfflineConfig(fmm_order=1))
    assert np.all(p1.partitions.labels[g.free] >= 0)


def test_monitor_target_is_the_start_component():
    g = rectangles_map(30, 61, [(1, 29, 1, 29), (1, 29, 32, 60)])
    t = monitor_target(g, (1.0, 1.0))
    assert t.sum() == 28 * 28
    assert t[5, 5] and not t[5, 40] and not t[0, 0]
    t2 = monitor_target(two_rooms(), (1.0, 1.0))
    assert t2.sum() == two_rooms().free.sum()
    with pytest.raises(StartOccupied):
        monitor_target(g, (3.05, 1.0))  # wall column 29..31
    with pytest.raises(StartOccupied):
        monitor_target(g, (-1.0, 1.0))


def test_partition_of():
    g = two_rooms()
    plan = build_offline_plan(g, robot=RobotConfig())
    p = plan.partitions
    for k in range(p.n_partitions):
        assert partition_of(plan, p.points_xy[k]) == k
    # a point on the wall between the rooms, at row 5: nearest labelled cell is next to it
    wall_xy = g.points_from_cells(np.array([[5, WALL_COL]]))[0]
    k = partition_of(plan, wall_xy)
    assert k in {int(p.labels[5, WALL_COL - 1]), int(p.labels[5, WALL_COL + 1])}
    # off the map, below the lower-left corner -> the partition of cell (1, 1)
    assert partition_of(plan, (-2.0, -2.0)) == int(p.labels[1, 1])
    # far off the map (grows the search window several times)
    assert partition_of(plan, (60.0, 1.55)) == int(p.labels[15, 59])


def test_plan_to_json_round_trips():
    plan = build_offline_plan(two_rooms(), robot=RobotConfig(v_max_mps=0.4))
    doc = json.loads(json.dumps(plan_to_json(plan)))
    p = plan.partitions
    assert doc["n_partitions"] == p.n_partitions == len(doc["partitions"])
    assert doc["n_edges"] == len(plan.graph.edges) == len(doc["edges"])
    assert doc["partitions"][0]["cell_count"] == int(p.cell_counts[0])
    np.testing.assert_allclose(doc["partitions"][0]["point_xy_m"], p.points_xy[0])
    e = doc["edges"][0]
    assert e["cost_s"] == pytest.approx(e["d_ij_m"] / 0.4)
    assert {"d_min_m", "d_max_m", "v_p_m"} <= set(doc["partitions"][0])


def test_blocked_cells_never_labelled_and_free_all_labelled():
    occ = np.zeros((25, 25), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[8:12, 8:16] = True  # a table
    g = grid_from_occ(occ)
    plan = build_offline_plan(g, robot=RobotConfig())
    lab = plan.partitions.labels
    assert np.all(lab[occ] == -1) and np.all(lab[~occ] >= 0)
