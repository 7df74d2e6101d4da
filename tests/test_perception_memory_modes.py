"""Memory modes of the dynamic areas (Sec. 8.2.4 (i)-(iv)) through `DynamicAreaBuilder`, step by step.

Complements tests/test_perception_dynamic_areas.py (which covers: (i) returns a gone area, (ii) hides
a seen-empty area and a *new* track inside restores it, (iii) a new track at the same place gets only
its own footprint, (iv) in sight vs out of sight in one call). Here: one scenario run through all
four modes, the same track coming back elsewhere ((ii) restores, (iii) does not), an obstacle seen
elsewhere not restoring an area (ii), areas hidden in sight coming back out of sight (iv), and (i)
keeping an area unchanged through any sequence of sights.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from test_perception_support import room_grid

from common.grid import GridMap
from common.perception.dynamic_areas import MEMORY_MODES, DynamicAreaBuilder, DynamicAreaConfig
from common.perception.tracking import Track
from common.perception.visibility import VisibleRegion

GRID = room_grid(60, 120, 0.1)  # 12 m x 6 m room
SEE_ALL = VisibleRegion(slice(0, 60), slice(0, 120), GRID.free.copy(), GRID)
SEE_NONE = VisibleRegion.empty(GRID)
WALK = np.stack([np.linspace(2.0, 4.0, 20), np.full(20, 2.0)], axis=1)  # area A: x 1.7..4.3, y 1.7..2.3


def see_box(x0, x1, y0, y1, grid: GridMap = GRID) -> VisibleRegion:
    x, y = grid.cell_centres_xy()
    return VisibleRegion(slice(0, grid.shape[0]), slice(0, grid.shape[1]),
                         grid.free & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1), grid)


SEE_RIGHT = see_box(6, 12, 0, 6)  # A is out of sight


def mk(tid, traj, *, alive=True, visible=True, t0=0.0, stamps=None, rev=None) -> Track:
    traj = np.asarray(traj, dtype=float).reshape(-1, 2)
    st_ = t0 + 0.1 * np.arange(traj.shape[0]) if stamps is None else np.asarray(stamps, float)
    return Track(tid, traj, st_, traj[-1].copy(), np.zeros(2), 0.3, visible, alive, 0,
                 traj.shape[0] if rev is None else rev, float(st_[-1]))


def gone(tid=0, traj=WALK) -> Track:
    return mk(tid, traj, alive=False, visible=False)


def contains(area, x, y) -> bool:
    return bool(area.polygon.contains(shapely.Point(x, y)))


# step: (tracks, region) -> which modes show area A
SCENARIO = [
    ("person walking, in sight", lambda: [mk(0, WALK)], SEE_ALL),
    ("gone, A out of sight", lambda: [gone()], SEE_RIGHT),
    ("A seen empty", lambda: [gone()], SEE_ALL),
    ("A out of sight again", lambda: [gone()], SEE_NONE),
    ("somebody inside A again", lambda: [gone(), mk(1, [(3.0, 2.0)], t0=5.0)], SEE_ALL),
    ("out of sight, nobody visible", lambda: [gone(), mk(1, [(3.0, 2.0)], t0=5.0, visible=False)], SEE_NONE),
]
SHOWN = {  # per mode: is an area covering the old walk (x = 2.2) returned at each step?
    "keep_all": [True, True, True, True, True, True],
    "forget_empty_areas": [True, True, False, False, True, True],
    "forget_all": [True, True, False, False, False, False],
    "forget_in_sight": [False, True, False, True, False, True],
}


@pytest.mark.parametrize("mode", MEMORY_MODES)
def test_one_scenario_through_every_memory_mode(mode):
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode=mode))
    got = []
    for _label, tracks, region in SCENARIO:
        areas = b.update(tracks(), region=region)
        got.append(any(contains(a, 2.2, 2.0) for a in areas))
    assert got == SHOWN[mode]
    # the person who came back at step 5 always has an area in modes that show anything out of sight
    final = b.update(SCENARIO[-1][1](), region=SEE_NONE)
    assert any(contains(a, 3.0, 2.0) for a in final)
    if mode == "forget_all":
        (a,) = final
        assert a.track_ids == (1,) and a.polygon.area < 0.4  # the walk's points are gone for good


def test_keep_all_keeps_the_same_area_through_any_sight():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="keep_all"))
    (first,) = b.update([mk(0, WALK)], region=SEE_ALL)
    for region in (SEE_ALL, SEE_NONE, SEE_RIGHT, SEE_ALL):
        (a,) = b.update([gone()], region=region)
        assert a.track_ids == (0,) and a.polygon.equals(first.polygon)
        assert a.cells_rc.shape == first.cells_rc.shape
        assert a.n_obstacles == 0 and not a.dense  # remembered, but nobody is inside now
        assert a.in_sight is (region is SEE_ALL)
    assert b.hidden_areas == ()


def test_mode_ii_an_obstacle_elsewhere_does_not_restore_the_area():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_empty_areas"))
    b.update([mk(0, WALK)], region=SEE_ALL)
    assert b.update([gone()], region=SEE_ALL) == ()
    other = mk(1, [(9.0, 4.0)], t0=5.0)  # visible, far from A
    areas = b.update([gone(), other], region=SEE_ALL)
    assert [a.track_ids for a in areas] == [(1,)]
    assert [a.track_ids for a in b.hidden_areas] == [(0,)]


def test_mode_ii_restores_when_the_same_track_comes_back_elsewhere_but_mode_iii_does_not():
    # track 0 is seen again far from A (new points appended, later stamps): its trajectory is one area
    back_traj = np.vstack([WALK, [(9.0, 4.0), (9.2, 4.0)]])
    back_stamps = np.concatenate([0.1 * np.arange(20), [10.0, 10.1]])
    back = mk(0, back_traj, stamps=back_stamps)
    out = {}
    for mode in ("forget_empty_areas", "forget_all"):
        b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode=mode))
        b.update([mk(0, WALK)], region=SEE_ALL)
        assert b.update([gone()], region=SEE_ALL) == ()  # seen empty: hidden / forgotten
        assert b.update([gone()], region=SEE_NONE) == ()
        (out[mode],) = b.update([back], region=SEE_RIGHT)
    ii, iii = out["forget_empty_areas"], out["forget_all"]
    assert contains(ii, 2.2, 2.0) and contains(ii, 9.1, 4.0)  # (ii): the old points were kept
    assert not contains(iii, 2.2, 2.0) and contains(iii, 9.1, 4.0)  # (iii): only the new points
    assert iii.polygon.area < 0.5 < ii.polygon.area


def test_mode_ii_new_points_of_a_member_restore_the_area_out_of_sight():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_empty_areas"))
    b.update([mk(0, WALK)], region=SEE_ALL)
    assert b.update([gone()], region=SEE_ALL) == ()
    # the tracker extends track 0 (a new revision) while A is out of sight, nobody visible inside
    longer = mk(0, np.vstack([WALK, [(4.3, 2.0)]]), alive=True, visible=False)
    (a,) = b.update([longer], region=SEE_NONE)
    assert a.track_ids == (0,) and contains(a, 2.2, 2.0)


def test_mode_iv_hides_an_occupied_area_in_sight_and_brings_it_back_out_of_sight():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_in_sight"))
    walking = mk(0, WALK)
    assert b.update([walking], region=SEE_ALL) == ()  # Greedy behaviour in line of sight
    (h,) = b.hidden_areas
    assert h.in_sight and h.n_obstacles == 1 and h.dense  # built, dense, but not used for planning
    (a,) = b.update([walking], region=SEE_RIGHT)
    assert a.polygon.equals(h.polygon) and not a.in_sight  # nothing was forgotten
    # partly in sight (at most in_sight_fraction of its cells visible) counts as out of sight
    (p,) = b.update([walking], region=see_box(0, 2.5, 0, 6))
    assert p.track_ids == (0,)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from(["all", "none", "right"]), min_size=1, max_size=8))
def test_modes_order_by_what_they_remember(sights):
    """Any sequence of sights of a gone person's area: (i) always shows it; (ii) and (iii) hide it
    for good once it is seen empty (nobody comes back); (iv) hides it exactly while it is in sight."""
    regions = {"all": SEE_ALL, "none": SEE_NONE, "right": SEE_RIGHT}
    builders = {m: DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode=m)) for m in MEMORY_MODES}
    for b in builders.values():
        b.update([mk(0, WALK)], region=SEE_RIGHT)
    ever_seen_empty = False
    for s in sights:
        shown = {m: len(b.update([gone()], region=regions[s])) == 1 for m, b in builders.items()}
        ever_seen_empty |= s == "all"
        assert shown["keep_all"]
        assert shown["forget_empty_areas"] == (not ever_seen_empty)  # once hidden, stays hidden
        assert shown["forget_all"] == (not ever_seen_empty)
        assert shown["forget_in_sight"] == (s != "all")
