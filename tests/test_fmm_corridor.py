"""The coarse corridor of fresh FMM fronts on big windows (`fmm.corridor.corridor_mask`, issue 4).

Known answers on a two-route map, the refusals, and on random worlds the properties that make it
safe: the corridor only removes routes (its cost is never below the whole window's), its path stays
on passable cells, and it finds the whole window's path to within a small cost.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.grid import GridMap
from common.planning.fmm import FrontCache, corridor_mask, plan_path
from common.planning.fmm import corridor as fmm_corridor
from common.planning.fmm import plan as fmm_plan


def _grid(h: int, w: int, res: float = 0.05) -> GridMap:
    free = np.ones((h, w), dtype=bool)
    return GridMap("t", free, ~free, res, (0.0, 0.0), 0.0)


def _two_routes(thick: int = 10) -> np.ndarray:
    """120 x 200 cells: a wall across the middle (``thick`` cells, as C-space walls are: the wall
    and the robot radius on both sides) with a near door (short route) and a far door."""
    F = np.full((120, 200), 2.0)
    F[56:56 + thick, :] = 0.0  # the wall between start (top) and goal (bottom)
    F[56:56 + thick, 90:110] = 2.0  # near door, straight between them
    F[56:56 + thick, 0:8] = 2.0  # far door at the left edge
    return F


def test_corridor_holds_the_short_route_and_not_the_far_door():
    F = _two_routes()
    mask = corridor_mask(F, np.array([100, 100]), np.array([20, 100]), resolution_m=0.05)
    assert mask is not None and mask.shape == F.shape
    assert mask[20:101, 100].all()  # the straight line through the near door
    assert not mask[60, 0:8].any()  # the far door is more than 10 % longer
    assert mask.sum() < 0.5 * F.size


def test_corridor_takes_the_far_door_when_the_near_one_is_shut():
    F = _two_routes()
    F[56:66, 90:110] = 0.0
    mask = corridor_mask(F, np.array([100, 100]), np.array([20, 100]), resolution_m=0.05)
    assert mask is not None
    assert mask[60, 0:8].any() and not mask[60, 90:110].any()


def test_corridor_refuses_a_start_the_coarse_front_does_not_reach():
    F = _two_routes()
    F[56:66, :] = 0.0  # no door at all
    assert corridor_mask(F, np.array([100, 100]), np.array([20, 100]), resolution_m=0.05) is None
    assert corridor_mask(F, np.array([100, 100]), np.array([500, 100]), resolution_m=0.05) is None


def test_a_wall_thinner_than_a_coarse_cell_falls_back_to_the_whole_window(monkeypatch):
    """A 2-cell wall vanishes in 4 x 4 coarse cells: the corridor runs straight through it, its fine
    front cannot reach the start, and the plan is the whole window's (the far door)."""
    F = np.zeros((400, 420))
    F[:, :] = 2.0
    F[200:202, :] = 0.0
    F[200:202, 0:8] = 2.0  # the only door, far to the left
    grid = _grid(*F.shape)
    goal_xy, start_xy = grid.points_from_cells(np.array([[300, 300], [100, 300]]))
    results = []
    real = fmm_corridor.corridor_plan
    def recording(*a, **k):
        results.append(real(*a, **k))
        return results[-1]

    monkeypatch.setattr(fmm_plan, "corridor_plan", recording)
    whole = plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy, window_margin_m=5.0)
    fast = plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy, window_margin_m=5.0, corridor=True)
    assert results and all(r is None for r in results)  # tried, and refused
    assert fast.cost_s == whole.cost_s
    assert np.array_equal(fast.points_xy, whole.points_xy)


@pytest.mark.parametrize("seed", range(6))
def test_corridor_plan_on_random_worlds(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    h, w = 420, 420  # 176,400 cells: over the corridor threshold
    grid = _grid(h, w)
    F = rng.uniform(1.0, 6.0, (h // 20, w // 20)).repeat(20, 0).repeat(20, 1)  # slow and fast patches
    for _ in range(60):  # wall pieces
        r, c = (int(v) for v in rng.integers(0, h - 40, 2))
        if rng.random() < 0.5:
            F[r:r + 3, c:c + int(rng.integers(10, 40))] = 0.0
        else:
            F[r:r + int(rng.integers(10, 40)), c:c + 3] = 0.0
    goal_rc, start_rc = np.array([30, 30]), np.array([390, 380])
    F[goal_rc[0] - 2:goal_rc[0] + 3, goal_rc[1] - 2:goal_rc[1] + 3] = 3.0
    F[start_rc[0] - 2:start_rc[0] + 3, start_rc[1] - 2:start_rc[1] + 3] = 3.0
    goal_xy, start_xy = grid.points_from_cells(np.array([goal_rc, start_rc]))
    used = []
    real = fmm_corridor.corridor_plan
    monkeypatch.setattr(fmm_plan, "corridor_plan", lambda *a, **k: used.append(1) or real(*a, **k))

    whole = plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy, window_margin_m=5.0)
    fast = plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy, window_margin_m=5.0, corridor=True)
    assert used  # the corridor was tried
    assert fast.cost_s >= whole.cost_s - 1e-9  # it only removes routes
    assert fast.cost_s <= 1.02 * whole.cost_s
    rc = grid.cells_from_points(fast.points_xy)
    assert (F[rc[:, 0], rc[:, 1]] > 0).all()
    assert np.allclose(fast.points_xy[[0, -1]], [start_xy, goal_xy])


def _hallways() -> np.ndarray:
    """560 x 420 cells: a start room (top) and a goal room joined by a short hallway B and a long
    hallway A round the right side, and an open hall below the goal room that a front from the goal
    floods but no route uses (so that a corridor is worth its coarse fronts)."""
    F = np.zeros((560, 420))
    F[40:100, 60:150] = 2.0  # start room
    F[300:360, 60:150] = 2.0  # goal room
    F[100:300, 95:115] = 2.0  # hallway B
    F[60:80, 150:400] = 2.0  # hallway A: right, down, left
    F[60:340, 380:400] = 2.0
    F[320:340, 150:400] = 2.0
    F[360:560, :] = 2.0  # the hall
    F[340:360, 100:110] = 2.0
    return F


def _noted(used: list[bool], out):
    used.append(out is not None)
    return out


def _plans(speeds, monkeypatch):
    """plan_path with the corridor on each speed in turn (goal in the goal room, start in the start
    room), and whether each call planned a new corridor front."""
    grid = _grid(560, 420)
    goal_xy, start_xy = grid.points_from_cells(np.array([[330, 105], [70, 105]]))
    used: list[bool] = []
    real = fmm_corridor.corridor_plan
    monkeypatch.setattr(fmm_plan, "corridor_plan", lambda *a, **k: _noted(used, real(*a, **k)))
    plans = []
    fronts = FrontCache()  # one planner's: later plans may reuse its corridor front
    for F in speeds:
        n = len(used)
        p = plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy, corridor=True, fronts=fronts)
        plans.append((p, any(used[n:])))
    return grid, plans


def test_corridor_front_is_dropped_when_a_better_route_opens_outside_it(monkeypatch):
    """People leave hallway B: the speed inside the old corridor (hallway A) did not change, but the
    corridor of the speed now is hallway B, so the old front must not be reused: the second plan is
    the fresh corridor plan through B (the seventh session's corridor kept the path in A)."""
    F = _hallways()
    crowded = F.copy()
    crowded[150:250, 95:115] = 0.02  # people in the middle of hallway B, away from the rooms
    grid, [(first, new1), (second, new2)] = _plans([crowded, F], monkeypatch)
    _, [(fresh, _)] = _plans([F], monkeypatch)
    assert new1 and new2
    assert grid.cells_from_points(first.points_xy)[:, 1].max() >= 380  # through hallway A
    assert grid.cells_from_points(second.points_xy)[:, 1].max() < 150  # through hallway B
    assert second.cost_s == fresh.cost_s and np.array_equal(second.points_xy, fresh.points_xy)
    assert second.cost_s < first.cost_s


def test_corridor_front_is_reused_while_the_corridor_holds(monkeypatch):
    """The same speed again, then people in the hall no route uses: the corridor of the speed now is
    the old one, and the old front is reused (no new corridor front) with the same path."""
    F = _hallways()
    busy_hall = F.copy()
    busy_hall[450:470, 200:220] = 0.0
    _, plans = _plans([F, F.copy(), busy_hall], monkeypatch)
    assert [new for _, new in plans] == [True, False, False]
    first = plans[0][0]
    for p, _ in plans[1:]:
        assert p.cost_s == first.cost_s and np.array_equal(p.points_xy, first.points_xy)
