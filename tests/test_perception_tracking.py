"""Alg. 3 lines 2-3: obstacle list update and trajectories chi_do."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_perception_support import room_grid

from common.errors import ConfigError
from common.perception.detection import Detections
from common.perception.tracking import Tracker, TrackerConfig
from common.perception.visibility import VisibleRegion

GRID = room_grid(40, 60, 0.1)
SEE_ALL = VisibleRegion(slice(0, 40), slice(0, 60), GRID.free.copy(), GRID)
SEE_NONE = VisibleRegion.empty(GRID)


def dets(*xy, radius=0.3, stamp=0.0) -> Detections:
    c = np.asarray(xy, dtype=float).reshape(-1, 2)
    return Detections(c, np.full(c.shape[0], radius), c.copy(), np.arange(c.shape[0]), stamp)


def test_follows_a_moving_blob_with_one_id_and_estimates_its_speed():
    tr = Tracker(TrackerConfig())
    for k in range(30):
        t = 0.1 * k
        tracks = tr.update(dets((1.0 + 0.5 * t, 2.0 + 0.2 * t)), stamp_s=t, region=SEE_ALL)
    assert len(tracks) == 1
    trk = tracks[0]
    assert trk.track_id == 0 and trk.alive and trk.visible
    np.testing.assert_allclose(trk.velocity_xy, [0.5, 0.2], atol=1e-6)
    np.testing.assert_allclose(trk.position_xy, [1.0 + 0.5 * 2.9, 2.0 + 0.2 * 2.9])
    assert trk.trajectory_xy.shape == (30, 2)  # 5.4 cm steps >= min_step_m
    np.testing.assert_allclose(trk.stamps_s, 0.1 * np.arange(30))


def test_gating_uses_the_prediction_and_a_far_jump_starts_a_new_track():
    tr = Tracker(TrackerConfig(gate_m=0.3))
    # 2 m/s: 0.2 m per step; the prediction keeps the gate small
    for k in range(5):
        tracks = tr.update(dets((1.0 + 0.2 * k, 2.0)), stamp_s=0.1 * k, region=SEE_ALL)
    assert [t.track_id for t in tracks] == [0]
    tracks = tr.update(dets((4.5, 2.0)), stamp_s=0.5, region=SEE_NONE)
    assert [t.track_id for t in tracks] == [0, 1]
    assert not tracks[0].visible and tracks[0].alive and tracks[1].visible


def test_greedy_association_is_by_distance():
    tr = Tracker()
    tr.update(dets((1.0, 1.0), (2.0, 1.0)), stamp_s=0.0, region=SEE_ALL)
    # both detections lie within the gate of track 0; the nearer pairs win
    tracks = tr.update(dets((1.9, 1.0), (1.3, 1.0)), stamp_s=0.1, region=SEE_ALL)
    pos = {t.track_id: tuple(t.position_xy) for t in tracks}
    assert pos == {0: (1.3, 1.0), 1: (1.9, 1.0)}


def test_vanished_in_sight_dies_after_max_missed_but_out_of_view_survives():
    cfg = TrackerConfig(max_missed=3)
    tr = Tracker(cfg)
    tr.update(dets((2.0, 2.0)), stamp_s=0.0, region=SEE_ALL)
    for k in range(1, 3):
        (t,) = tr.update(dets(), stamp_s=0.1 * k, region=SEE_ALL)
        assert t.alive and t.missed == k
    (t,) = tr.update(dets(), stamp_s=0.3, region=SEE_ALL)
    assert not t.alive and t.trajectory_xy.shape[0] == 1  # the dead track keeps its point
    # out of view: never dies
    tr2 = Tracker(cfg)
    tr2.update(dets((2.0, 2.0)), stamp_s=0.0, region=SEE_ALL)
    for k in range(1, 20):
        (t,) = tr2.update(dets(), stamp_s=0.1 * k, region=SEE_NONE)
    assert t.alive and not t.visible and t.missed == 0
    np.testing.assert_allclose(t.position_xy, [2.0, 2.0])
    # a dead track is never matched again: a detection at the same spot is a new track
    tracks = tr.update(dets((2.0, 2.0)), stamp_s=0.4, region=SEE_ALL)
    assert [(x.track_id, x.alive) for x in tracks] == [(0, False), (1, True)]


def test_subsampling_and_trajectory_cap_keep_snapshots_intact():
    tr = Tracker(TrackerConfig(min_step_m=0.05, max_trajectory=5))
    for k in range(10):  # jitter below min_step: no new point
        (t,) = tr.update(dets((1.0 + 0.001 * (k % 2), 1.0)), stamp_s=0.1 * k, region=SEE_ALL)
    assert t.trajectory_xy.shape[0] == 1
    first = t
    snaps = []
    for k in range(1, 9):
        (t,) = tr.update(dets((1.0 + 0.1 * k, 1.0)), stamp_s=1.0 + 0.1 * k, region=SEE_ALL)
        snaps.append(t)
    assert t.trajectory_xy.shape[0] == 5
    np.testing.assert_allclose(t.trajectory_xy[:, 0], [1.4, 1.5, 1.6, 1.7, 1.8])
    assert first.trajectory_xy.shape[0] == 1 and first.trajectory_xy[0, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(snaps[2].trajectory_xy[:, 0], [1.0, 1.1, 1.2, 1.3])
    assert len({s.revision for s in snaps}) == len(snaps)
    with pytest.raises(ValueError):
        t.trajectory_xy[0, 0] = 0.0


def test_speed_is_capped_and_config_is_validated():
    tr = Tracker(TrackerConfig(gate_m=5.0, max_speed_mps=1.0))
    tr.update(dets((1.0, 1.0)), stamp_s=0.0, region=SEE_ALL)
    (t,) = tr.update(dets((3.0, 1.0)), stamp_s=0.1, region=SEE_ALL)
    assert t.speed_mps == pytest.approx(1.0)
    with pytest.raises(ValueError):
        tr.update(dets(), stamp_s=0.05, region=SEE_ALL)
    for bad in (dict(gate_m=0), dict(max_missed=0), dict(velocity_smoothing=0.0), dict(max_trajectory=1)):
        with pytest.raises(ConfigError):
            TrackerConfig(**bad)


def test_forget_drops_dead_tracks_only():
    tr = Tracker(TrackerConfig(max_missed=1))
    tr.update(dets((1.0, 1.0), (4.0, 3.0)), stamp_s=0.0, region=SEE_ALL)
    tr.update(dets((1.0, 1.0)), stamp_s=0.1, region=SEE_ALL)  # track 1 missed in sight -> dead
    assert tr.forget([0, 1]) == 1
    assert [t.track_id for t in tr.tracks] == [0]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.tuples(st.floats(0.2, 5.8), st.floats(0.2, 3.8)), max_size=4), min_size=1,
                max_size=12))
def test_ids_unique_and_trajectories_subsampled(frames):
    cfg = TrackerConfig()
    tr = Tracker(cfg)
    for k, pts in enumerate(frames):
        tracks = tr.update(dets(*pts) if pts else dets(), stamp_s=0.1 * k, region=SEE_ALL)
        ids = [t.track_id for t in tracks]
        assert len(set(ids)) == len(ids) and ids == sorted(ids)
        assert sum(t.visible for t in tracks) == len(pts)
        for t in tracks:
            steps = np.hypot(*np.diff(t.trajectory_xy, axis=0).T)
            assert (steps >= cfg.min_step_m - 1e-12).all()
            assert (np.diff(t.stamps_s) > 0).all()
            assert t.visible <= t.alive
