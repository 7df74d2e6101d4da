"""Social metrics of the truth side (common/mission/social_metrics.py): known answers."""

from __future__ import annotations

import math

import numpy as np

from common.mission.social_metrics import (
    INTIMATE_M,
    PERSONAL_M,
    collision_report,
    edge_distances_m,
    space_of,
    time_to_collision_s,
)


def test_hunavsim_spaces():
    d = edge_distances_m(np.array([0.0, 0.0]), 0.2, np.array([[0.5, 0.0], [0.0, 1.0], [3.0, 4.0]]))
    np.testing.assert_allclose(d, [0.3, 0.8, 4.8])
    assert [space_of(x) for x in d] == ["intimate", "personal", None]
    assert space_of(INTIMATE_M) == "personal" and space_of(PERSONAL_M) is None  # HuNavSim's bands


def test_time_to_collision_known_answers():
    robot, v0 = np.array([0.0, 0.0]), np.array([0.0, 0.0])
    # head-on at 1 m/s from 3 m, radii 0.2 + 0.3: contact after 2.5 s
    t = time_to_collision_s(robot, v0, 0.2, np.array([[3.0, 0.0]]), np.array([[-1.0, 0.0]]), 0.3)
    assert math.isclose(t[0], 2.5)
    # moving apart, passing wide, overlapping and closing in
    t = time_to_collision_s(robot, v0, 0.2, np.array([[3.0, 0.0], [3.0, 1.0], [0.4, 0.0]]),
                            np.array([[1.0, 0.0], [-1.0, 0.0], [-0.1, 0.0]]), 0.3)
    assert t[0] == math.inf and t[1] == math.inf and t[2] == 0.0
    # the robot's own velocity counts: it drives at a standing person
    t = time_to_collision_s(robot, np.array([0.5, 0.0]), 0.2, np.array([[2.0, 0.0]]), np.zeros((1, 2)), 0.3)
    assert math.isclose(t[0], 3.0)


def test_collision_report_who_moved():
    rep = collision_report(np.array([0.0, 0.0]), np.array([0.05, 0.0]), np.array([0.4, 0.0]),
                           np.array([-0.15, 0.0]))
    assert rep["collision_robot_speed_mps"] == 0.05 and rep["collision_person_speed_mps"] == 0.15
    assert rep["collision_person_share"] == 0.75 and rep["collision_mover"] == "person"
    rep = collision_report(np.array([0.0, 0.0]), np.array([0.5, 0.0]), np.array([0.4, 0.0]),
                           np.array([0.0, 0.1]))  # the person crosses, the robot drives in
    assert rep["collision_person_share"] == 0.0 and rep["collision_mover"] == "robot"
    rep = collision_report(np.array([0.0, 0.0]), np.zeros(2), np.array([0.4, 0.0]), np.zeros(2))
    assert rep["collision_person_share"] is None and rep["collision_mover"] is None
