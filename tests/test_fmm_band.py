"""The one banded travel-time loop (`common.planning.fmm.band.grow_band`): known answers and properties.

Each caller keeps its own schedule (`BandSchedule`) and judge; the pinned missions
(tests/test_speed_identity.py) hold them to the loops they replaced bit for bit. Here: the box of a
band, the requests a judge makes, and that a banded value below the band is the whole map's value.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.planning.fmm import travel_time
from common.planning.fmm.band import BandSchedule, Widen, box_of, grow_band
from common.planning.goal_geometry import travel_time_at

RES = 0.05
EXACT = BandSchedule(reach=1.0, speed_bound=2.0, pad_cells=2, whole_share=0.5)


def test_box_of_a_band_known_answer():
    # t = 0.5 at speed bound 2.0 reaches 1 m = 20 cells, plus 2
    assert box_of((50, 60), 0.5, (200, 300), resolution_m=RES, schedule=EXACT) == (28, 73, 38, 83)
    assert box_of((5, 290), 0.5, (200, 300), resolution_m=RES, schedule=EXACT) == (0, 28, 268, 300)
    assert box_of((5, 5), 0.0, (200, 300), resolution_m=RES, schedule=EXACT) == (0, 200, 0, 300)  # no band


def test_straight_line_travel_time_from_a_centre_source_known_answer():
    """Uniform speed 1: T along a row from a centre source is the distance (0 at the source)."""
    F = np.ones((41, 41))
    T = travel_time(F, (20, 20), resolution_m=1.0, source_at="centre")
    assert T[20, 20] == 0.0
    assert abs(float(T[20, 30]) - 10.0) < 0.05 and abs(float(T[10, 20]) - 10.0) < 0.05
    edge = travel_time(F, (20, 20), resolution_m=1.0)  # the front starts at the cell's edge
    assert 0.0 < float(edge[20, 20]) < 1.0


def test_the_judge_drives_the_band_and_whole_map_runs_are_exact_on_request():
    F = np.ones((200, 200))
    seen = []

    def judge(run):
        seen.append((run.t, run.whole, run.box))
        return "done" if run.whole else Widen(2.0 * run.t, exact_on_whole=True)

    out = grow_band(F, (100, 100), resolution_m=RES, schedule=EXACT, first=Widen(0.25, exact_on_whole=True),
                    judge=judge, source_at="centre")
    assert out == "done"
    ts = [t for t, _, _ in seen]
    assert ts[:-1] == [0.25 * 2**i for i in range(len(ts) - 1)]  # doubling
    assert seen[-1][1] and seen[-1][0] == 0.0 and seen[-1][2] == (0, 200, 0, 200)  # exact on the map
    assert all(not whole for _, whole, _ in seen[:-1])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), t=st.floats(0.05, 1.0))
def test_a_banded_value_below_the_band_is_the_whole_map_value(seed, t):
    rng = np.random.default_rng(seed)
    F = rng.uniform(0.5, 2.0, (60, 70))
    F[rng.random(F.shape) < 0.15] = 0.0
    F[30, 35] = 1.0
    whole = travel_time(F, (30, 35), resolution_m=RES, source_at="centre")
    schedule = BandSchedule(reach=1.0, speed_bound=float(F.max()), pad_cells=2, whole_share=1.0)
    run = grow_band(F, (30, 35), resolution_m=RES, schedule=schedule, first=Widen(t), judge=lambda r: r,
                    source_at="centre")
    r0, r1, c0, c1 = run.box
    below = run.valid & (run.Td < t)
    ref = np.ma.getdata(whole)[r0:r1, c0:c1]
    assert below.any()
    assert np.array_equal(run.Td[below], ref[below])  # exact for every cell it reaches (bit for bit)
    # (not every cell below the band is reached: skfmm's narrow band may leave out a cell next to a
    # centre source; no caller relies on it)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_high_level_d_r_nearest_candidate_is_the_whole_map_argmin(seed):
    rng = np.random.default_rng(seed)
    F = rng.uniform(0.5, 3.0, (80, 90))
    F[rng.random(F.shape) < 0.2] = 0.0
    F[40, 45] = 1.0
    cand = rng.choice(np.flatnonzero(F.ravel() > 0), 6, replace=False)
    got = travel_time_at(F, (40, 45), cand, resolution_m=RES)
    whole = travel_time(F, (40, 45), resolution_m=RES, source_at="centre")
    ref = np.where(np.ma.getmaskarray(whole), np.inf, np.ma.getdata(whole)).ravel()[cand]
    if math.isfinite(ref.min()):
        assert got.min() == ref.min() and int(np.argmin(got)) == int(np.argmin(ref))
    else:
        assert not np.isfinite(got).any()
