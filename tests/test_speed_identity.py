"""Speed-ups must not change behaviour (issue 4): pinned missions and the exactness of the shortcuts.

- Pinned missions: the summaries and a SHA-256 of the trajectory of three short in-process missions,
  computed with the code *before* the issue-4 speed-ups (commit 3f3f551) and re-pinned where a change
  meant to move the robot (issue 16: standpoints that see their cells, eq. (5) at x_p, the
  noise threshold in m^2; then the tour over the partitions, deciding when a goal is due, the wall
  clearance saturation; issue 19: the safety layer on by default; issue 16 again: the follower's
  cosine speed law and the 0.45 m wall saturation; issue 16 once more: a standpoint sees
  from its whole stopping disc). Any other change that moves
  the robot by one bit fails here. The
  trajectory is float64 (t, x, y, yaw); another CPU or numpy build may round a transcendental
  function differently, so the bit-exact hash is checked on x86-64 (where the pins were made and
  hold, with AVX2 and with AVX-512) and, on every CPU, the trajectory is compared against a stored
  reference (every 10th step, tests/data/pinned_trajectories.json, made from the pinned runs) within
  1 cm. Rounding before hashing would not do: a value next to a rounding boundary flips with the
  last bit, and a mission amplifies a last-bit difference over its steps.
- The shortcuts taken by `common.planning.fmm` and `common.planning.high_level` give exactly
  what the long way gives, on random inputs. The one approximation, the coarse corridor of fresh
  fronts on big windows (`MissionConfig.fmm_corridor`, off by default), is checked for closeness
  against the large pin (its own tests: tests/test_fmm_corridor.py).
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from common.errors import PlanningError
from common.grid import GridMap
from common.mission.behaviour import MISSION_BEHAVIOUR
from common.mission.config import MissionConfig
from common.mission.runner import run_mission
from common.planning.fmm import corridor as fmm_corridor
from common.planning.fmm import plan as fmm_plan
from common.planning.fmm import plan_path, travel_time
from common.planning.fmm.front_cache import Front as _Front
from common.planning.fmm.front_cache import reuse_bound as _reuse_bound
from common.planning.fmm.window import exhausted as _exhausted
from common.planning.fmm.window import start_cut_off as _start_cut_off

# the mission behaviour (common/mission/behaviour.py) these pins were made for: a commit that re-pins
# on purpose gives both a new value, so that sweeps stop reusing the runs of the behaviour before
PINNED_FOR = "disc-rim"

# name -> (mission, pinned summary fields, SHA-256 of trajectory.tobytes()), from the original code
PINNED = {
    "small_seed0_60s": (
        dict(map="small", obstacles=25, seed=0, max_time_s=60.0),
        dict(monitored_ratio=0.346264, path_length_m=26.6698, steps=600, end_reason="timeout"),
        "1e323265c3a71b31c9a42f2b5811f120b5e9af020cd445f7abe47dca831b1664",
    ),
    "small_seed1_60s": (
        dict(map="small", obstacles=25, seed=1, max_time_s=60.0),
        dict(monitored_ratio=0.348288, path_length_m=25.5069, steps=600, end_reason="timeout"),
        "798be2a15a2dfe912e01a324f6777d718ea7960a05b5cee1fd040f31ae9466e3",
    ),
    "large_seed1_40s": (  # the exact planner: the corridor is the one approximation (test below)
        dict(map="large", seed=1, max_time_s=40.0),
        dict(monitored_ratio=0.20649, path_length_m=18.5355, steps=400, end_reason="timeout"),
        "0923dceb4b6cf5d96d8f9d0269117841b02b83b2a4cd53d6a8f62856971504f6",
    ),
}


REFERENCE = json.loads((Path(__file__).parent / "data" / "pinned_trajectories.json").read_text())
BIT_EXACT_HERE = platform.machine().lower() in ("x86_64", "amd64")  # where the hashes were made


def test_the_pins_are_of_this_codes_mission_behaviour():
    assert MISSION_BEHAVIOUR == PINNED_FOR, (
        "re-pinned missions need a new common.mission.behaviour.MISSION_BEHAVIOUR (and PINNED_FOR)"
    )


@pytest.mark.parametrize("name", sorted(PINNED))
def test_pinned_mission_is_bit_identical(name):
    kw, fields, digest = PINNED[name]
    result = run_mission(MissionConfig(**kw))
    traj = result.trajectory
    assert traj.shape == (fields["steps"] + 1, 4)
    ref = np.asarray(REFERENCE[name])
    sampled = traj[::10]
    assert sampled.shape == ref.shape
    assert np.abs(sampled[:, 0] - ref[:, 0]).max() < 1e-5  # the same clock
    assert np.abs(sampled[:, 1:3] - ref[:, 1:3]).max() < 0.01  # within 1 cm of the reference
    yaw = np.angle(np.exp(1j * (sampled[:, 3] - ref[:, 3])))
    assert np.abs(yaw).max() < 0.01
    got = {k: result.summary[k] for k in fields}
    assert got["steps"] == fields["steps"] and got["end_reason"] == fields["end_reason"]
    if BIT_EXACT_HERE:
        assert got == fields
        assert hashlib.sha256(traj.tobytes()).hexdigest() == digest
    else:
        assert abs(got["monitored_ratio"] - fields["monitored_ratio"]) < 0.005
        assert abs(got["path_length_m"] - fields["path_length_m"]) < 0.05


def test_corridor_mission_keeps_the_pinned_summary_and_nearly_the_trajectory(monkeypatch):
    """The coarse corridor (`fmm.corridor.corridor_mask`, `--fmm-corridor`) is the one speed-up that may move
    the robot: on the pinned `large` mission it keeps the summary and stays within 5 cm of the exact
    trajectory (the exact one is pinned above)."""
    kw, fields, _ = PINNED["large_seed1_40s"]
    exact = run_mission(MissionConfig(**kw))
    used = []
    real = fmm_corridor.corridor_plan

    def counting(*a, **k):
        out = real(*a, **k)
        used.append(out is not None)
        return out

    monkeypatch.setattr(fmm_plan, "corridor_plan", counting)
    approx = run_mission(MissionConfig(**{**kw, "fmm_corridor": True}))
    assert any(used)  # the corridor did plan in this mission
    got = {k: approx.summary[k] for k in fields}
    assert got == {k: exact.summary[k] for k in fields} == fields
    assert approx.trajectory.shape == exact.trajectory.shape
    assert float(np.abs(approx.trajectory[:, 1:3] - exact.trajectory[:, 1:3]).max()) < 0.05


# -- _reuse_bound: the minimum of T within 2 cells of a changed speed -------------------------------
def _reuse_bound_brute(front: _Front, win, F) -> float:
    """The definition, cell by cell: speeds outside their window are 0."""
    h = max(front.win[1], win[1], front.box_rc[0] + front.Td.shape[0]) + 3
    w = max(front.win[3], win[3], front.box_rc[1] + front.Td.shape[1]) + 3
    old, new = np.zeros((h, w)), np.zeros((h, w))
    old[front.win[0]:front.win[1], front.win[2]:front.win[3]] = front.F
    new[win[0]:win[1], win[2]:win[3]] = F
    T = np.full((h, w), np.inf)
    br, bc = front.box_rc
    T[br:br + front.Td.shape[0], bc:bc + front.Td.shape[1]] = front.Td
    best = math.inf
    for r, c in zip(*np.nonzero(old != new), strict=True):
        best = min(best, float(T[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3].min()))
    return best


@pytest.mark.parametrize("n_changes", [0, 1, 7, 300, 5000])
def test_reuse_bound_is_the_brute_force_minimum(n_changes):
    rng = np.random.default_rng(n_changes)
    for _ in range(25):
        a0, b0 = (int(v) for v in rng.integers(0, 15, 2))
        a1, b1 = a0 + int(rng.integers(20, 60)), b0 + int(rng.integers(20, 60))
        n0, m0 = (int(v) for v in rng.integers(0, 15, 2))
        n1, m1 = n0 + int(rng.integers(20, 60)), m0 + int(rng.integers(20, 60))
        base = rng.uniform(1.0, 2.0, (80, 80))
        f_old, f_new = base[a0:a1, b0:b1].copy(), base[n0:n1, m0:m1].copy()
        if n_changes:
            f_new.ravel()[rng.integers(0, f_new.size, n_changes)] += 1.0
        hb, wb = int(rng.integers(1, a1 - a0 + 1)), int(rng.integers(1, b1 - b0 + 1))
        br, bc = a0 + int(rng.integers(0, a1 - a0 - hb + 1)), b0 + int(rng.integers(0, b1 - b0 - wb + 1))
        td = rng.uniform(0.0, 5.0, (hb, wb))
        td[rng.random(td.shape) < 0.3] = np.inf
        front = _Front((0,), (a0, a1, b0, b1), f_old, (br, bc), td, np.isfinite(td))
        win = (n0, n1, m0, m1)
        assert _reuse_bound(front, win, f_new) == _reuse_bound_brute(front, win, f_new)


# -- _exhausted: a banded front that ran out of cells is the front without band ---------------------
def test_exhausted_band_run_equals_the_run_without_band():
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for _ in range(40):
        F = rng.uniform(0.5, 3.0, (60, 70))
        F[rng.random(F.shape) < 0.2] = 0.0
        r = int(rng.integers(4, 12))  # a closed room around the source: a band can exhaust it
        F[30 - r:31 + r, 35 - r] = F[30 - r:31 + r, 35 + r] = 0.0
        F[30 - r, 35 - r:36 + r] = F[30 + r, 35 - r:36 + r] = 0.0
        F[30, 35] = 1.0
        narrow = float(rng.uniform(0.02, 0.4))
        banded = travel_time(F, (30, 35), resolution_m=0.05, narrow=narrow)
        full = travel_time(F, (30, 35), resolution_m=0.05)
        done = _exhausted(banded, F > 0)
        seen[done] += 1
        if done:
            assert np.array_equal(np.ma.getmaskarray(banded), np.ma.getmaskarray(full))
            assert np.ma.getdata(banded).tobytes() == np.ma.getdata(full).tobytes()
        else:
            assert np.ma.getmaskarray(banded).sum() > np.ma.getmaskarray(full).sum()
    assert seen[True] and seen[False]  # both cases were exercised


# -- _start_cut_off: skipping a window only when its plan would fail --------------------------------
def _grid(h: int, w: int) -> GridMap:
    free = np.ones((h, w), dtype=bool)
    return GridMap("t", free, ~free, 0.05, (0.0, 0.0), 0.0)


def test_start_cut_off_only_when_the_window_plan_fails():
    rng = np.random.default_rng(5)
    grid = _grid(50, 50)
    outcomes = {True: 0, False: 0}
    for _ in range(60):
        F = np.full((50, 50), 2.0)
        wall = int(rng.integers(5, 45))
        F[:, wall] = 0.0  # a wall, sometimes with a door
        if rng.random() < 0.5:
            door = int(rng.integers(0, 48))
            F[door:door + 2, wall] = 2.0
        goal, start = (25, int(rng.integers(0, wall))), (int(rng.integers(0, 50)), int(rng.integers(0, 50)))
        if F[start] <= 0:
            continue
        start_xy = grid.points_from_cells(np.array([start]))[0] + rng.uniform(-0.02, 0.02, 2)
        cut = _start_cut_off(F, np.array(goal), start_xy, grid=grid, row0=0, col0=0)
        outcomes[cut] += 1
        goal_xy = grid.points_from_cells(np.array([goal]))[0]
        if cut:
            with pytest.raises(PlanningError):
                plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy)
        else:
            plan_path(F, grid=grid, goal_xy=goal_xy, start_xy=start_xy)  # does not raise
    assert outcomes[True] and outcomes[False]


# -- the high-level planner's component cache -------------------------------------------------------
def test_component_cache_matches_a_fresh_label():
    from common.planning.high_level import HighLevelPlanner

    rng = np.random.default_rng(9)
    hl = HighLevelPlanner.__new__(HighLevelPlanner)  # only _component's state is needed
    hl._comp_cache = None
    hl._near_flat = rng.integers(0, 40 * 50, 40 * 50)
    passable = rng.random((40, 50)) < 0.6
    for i in range(30):
        if i % 3:  # change a few cells, or keep the same map (the cached case)
            flip = rng.integers(0, passable.size, 5)
            passable.ravel()[flip] = ~passable.ravel()[flip]
        cells = np.argwhere(passable)
        src = tuple(int(v) for v in cells[rng.integers(0, len(cells))])
        lab, _ = ndimage.label(passable)
        ok, near_ok = hl._component(passable.copy(), src)
        assert np.array_equal(ok, (lab == lab[src]).ravel())
        assert np.array_equal(near_ok, ok[hl._near_flat])
