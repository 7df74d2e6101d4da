"""The open tour over the partitions left (common.planning.tour): known answers and invariants."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.planning.tour import _construct, open_tour, tour_length


def _euclid(points: np.ndarray) -> np.ndarray:
    return np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))


def _brute_force(cost: np.ndarray) -> float:
    k = cost.shape[0] - 1
    return min(tour_length(cost, np.asarray(p)) for p in itertools.permutations(range(1, k + 1)))


def test_stops_on_a_line_are_visited_in_order_from_the_near_end():
    # start at 0; stops at 1..6 m in shuffled order: the tour walks out along the line
    xs = np.array([0.0, 4.0, 1.0, 6.0, 2.0, 5.0, 3.0])
    pts = np.stack([xs, np.zeros_like(xs)], axis=1)
    order = open_tour(_euclid(pts))
    assert xs[order].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_the_side_that_makes_the_shorter_whole_tour_goes_first():
    # the robot stands between two rooms: the left room's near corner is 1.0 m away, the right
    # room's door 0.9 m; the left room spans 4 m, the right room 0.5 m. The tour
    # goes right first; the tour does so only when it is shorter overall: here right first
    # (0.9 + 0.5 + 2.4 + 4) = 7.8 < left first (1 + 4 + 5.9 + 0.5) = 11.4
    pts = np.array([[0.0, 0.0], [0.9, 0.0], [1.4, 0.0], [-1.0, 0.0], [-3.0, 0.0], [-5.0, 0.0]])
    order = open_tour(_euclid(pts))
    assert order.tolist() == [1, 2, 3, 4, 5]
    # with the right room 6 m further out, left first (17.4) beats right first (19.8)
    pts[1:3, 0] += 6.0
    order = open_tour(_euclid(pts))
    assert order.tolist() == [3, 4, 5, 1, 2]


def test_the_tour_avoids_the_nearest_neighbour_trap():
    # nearest neighbour from the start goes to the middle stop then zig-zags; the optimum does not
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [-1.1, 0.0], [2.5, 0.0], [-2.6, 0.0], [4.0, 0.0]])
    cost = _euclid(pts)
    greedy = _construct(cost, None)
    order = open_tour(cost)
    assert tour_length(cost, order) < tour_length(cost, greedy) - 1.0
    assert abs(tour_length(cost, order) - _brute_force(cost)) < 1e-9


def test_a_bounded_call_goes_on_improving_from_its_own_result():
    rng = np.random.default_rng(7)
    cost = _euclid(rng.uniform(0.0, 30.0, (121, 2)))
    one = open_tour(cost, max_moves=2)
    more = open_tour(cost, one, max_moves=2)
    full = open_tour(cost, max_moves=10_000)
    assert tour_length(cost, more) < tour_length(cost, one) < tour_length(cost, _construct(cost, None))
    again = full
    for _ in range(3):
        again = open_tour(cost, again, max_moves=10_000)
    assert np.array_equal(again, full)  # a tour no move improves is a fixed point


@settings(max_examples=60, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=1, max_size=7),
    warm=st.lists(st.integers(0, 8), max_size=8),
)
def test_tours_are_permutations_no_longer_than_their_start_and_near_the_optimum(pts, warm):
    p = np.asarray(pts, dtype=float)
    cost = _euclid(p)
    k = cost.shape[0] - 1
    order = open_tour(cost, np.asarray(warm, dtype=np.int64))
    assert sorted(order.tolist()) == list(range(1, k + 1))
    start = _construct(cost, np.asarray(warm, dtype=np.int64))
    assert tour_length(cost, order) <= tour_length(cost, start) + 1e-9
    if k <= 6:  # 2-opt + Or-opt is a heuristic; on small sets it stays within 25 % of the optimum
        assert tour_length(cost, order) <= 1.25 * _brute_force(cost) + 1e-9
    # deterministic: the same input gives the same tour
    assert np.array_equal(order, open_tour(cost, np.asarray(warm, dtype=np.int64)))


def test_asymmetric_costs_are_honoured():
    # from the start, 1 then 2 costs 1 + 1; 2 then 1 costs 1 + 10 (the way back is uphill)
    cost = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 10.0, 0.0]])
    assert open_tour(cost).tolist() == [1, 2]
    cost = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 10.0], [1.0, 1.0, 0.0]])
    assert open_tour(cost).tolist() == [2, 1]


def test_no_stops_and_bad_costs():
    assert open_tour(np.zeros((1, 1))).size == 0
    cost = np.ones((3, 3))
    cost[0, 2] = np.inf
    try:
        open_tour(cost)
    except ValueError as e:
        assert "finite" in str(e)
    else:
        raise AssertionError("an infinite cost was accepted")
