"""Obstacle list and trajectories: Alg. 3 lines 2-3 (Sec. 7.2.1).

``update_positions(x_vo)`` of Alg. 3 is a light nearest-neighbour tracker (the paper
avoids heavy people trackers on purpose, Sec. 7.2):

* prediction: each alive track is predicted at constant velocity for at most
  ``max_predict_s`` since it was last seen;
* association: all (track, detection) pairs within ``gate_m`` of the prediction are
  sorted by distance (stable: ties by track then detection order) and taken greedily;
* unmatched detections start new tracks (ids increase from 0, never reused);
* an unmatched track whose last position lies in the current visible region is
  *missed* (the robot looks at the spot and the person is not there); after
  ``max_missed`` consecutive misses it is no longer alive. A track out of view stays
  alive at its last position (the robot cannot know it moved);
* velocity: finite difference between consecutive matches, exponentially smoothed
  (``velocity_smoothing`` = weight of the newest estimate), capped at ``max_speed_mps``;
* trajectories chi_do (line 3) keep every position, subsampled so consecutive stored
  points are at least ``min_step_m`` apart, at most ``max_trajectory`` points (oldest
  dropped). Dead tracks keep their trajectory: the dynamic areas are built from it.

Snapshots (``Track``) are immutable; their arrays are read-only views that later updates
never overwrite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common import state_codec as sc
from common.cells import nonzero_rc
from common.errors import ConfigError
from common.perception.detection import Detections
from common.perception.visibility import CastRegion, VisibleRegion

__all__ = ["Track", "Tracker", "TrackerConfig"]


@dataclass(frozen=True)
class TrackerConfig:
    gate_m: float = 0.8  # max distance from a track's prediction to its detection
    max_missed: int = 3  # consecutive in-sight misses before a track dies
    min_step_m: float = 0.05  # trajectory subsampling: min distance between stored points
    max_trajectory: int = 3000  # points kept per trajectory (oldest dropped)
    velocity_smoothing: float = 0.5  # weight in (0, 1] of the newest velocity estimate
    max_speed_mps: float = 3.0  # velocity estimates are capped at this speed
    max_predict_s: float = 0.5  # constant-velocity prediction horizon for gating, seconds
    radius_smoothing: float = 0.2  # weight in (0, 1] of the newest radius estimate

    def __post_init__(self) -> None:
        for name in ("gate_m", "max_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"tracker.{name} must be a positive number, got {v!r}")
        for name in ("min_step_m", "max_predict_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"tracker.{name} must be a non-negative number, got {v!r}")
        for name in ("velocity_smoothing", "radius_smoothing"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v <= 1):
                raise ConfigError(f"tracker.{name} must be in (0, 1], got {v!r}")
        if not (isinstance(self.max_missed, int) and self.max_missed >= 1):
            raise ConfigError(f"tracker.max_missed must be an integer >= 1, got {self.max_missed!r}")
        if not (isinstance(self.max_trajectory, int) and self.max_trajectory >= 2):
            raise ConfigError(f"tracker.max_trajectory must be an integer >= 2, got {self.max_trajectory!r}")


@dataclass(frozen=True, eq=False)
class Track:
    """One obstacle's state and trajectory chi_do_i (immutable snapshot)."""

    track_id: int
    trajectory_xy: np.ndarray  # float [T, 2] stored positions, oldest first (T >= 1)
    stamps_s: np.ndarray  # float [T] time of each stored position
    position_xy: np.ndarray  # float [2] last estimated position
    velocity_xy: np.ndarray  # float [2] estimated velocity, m/s
    radius_m: float  # estimated footprint radius
    visible: bool  # detected in the latest update
    alive: bool  # still believed to be where last seen (or seen)
    missed: int = 0  # consecutive in-sight misses
    revision: int = 0  # changes whenever trajectory_xy changes
    last_seen_s: float = 0.0  # time of the latest detection

    @property
    def speed_mps(self) -> float:
        return float(math.hypot(self.velocity_xy[0], self.velocity_xy[1]))


class _State:
    """Mutable per-track record; trajectory buffers grow by reallocation (views stay valid)."""

    __slots__ = (
        "alive", "buf_t", "buf_xy", "id", "last_seen", "missed", "n", "n_meas", "pos", "rad", "rev", "snap",
        "vel", "visible",
    )

    def __init__(self, tid: int, xy: np.ndarray, radius: float, stamp: float) -> None:
        self.id = tid
        self.buf_xy = np.empty((16, 2))
        self.buf_t = np.empty(16)
        self.buf_xy[0] = xy
        self.buf_t[0] = stamp
        self.n = 1
        self.pos = np.array(xy, dtype=np.float64)
        self.vel = np.zeros(2)
        self.rad = float(radius)
        self.last_seen = stamp
        self.n_meas = 1
        self.missed = 0
        self.alive = True
        self.visible = True
        self.rev = 0
        self.snap: Track | None = None

    def append(self, xy: np.ndarray, stamp: float, max_len: int) -> None:
        if self.n >= max_len:
            keep = max_len - 1
            nb = np.empty_like(self.buf_xy)
            nt = np.empty_like(self.buf_t)
            nb[:keep] = self.buf_xy[self.n - keep : self.n]
            nt[:keep] = self.buf_t[self.n - keep : self.n]
            self.buf_xy, self.buf_t, self.n = nb, nt, keep
        elif self.n >= self.buf_xy.shape[0]:
            cap = min(2 * self.buf_xy.shape[0], max(max_len, 16))
            nb = np.empty((cap, 2))
            nt = np.empty(cap)
            nb[: self.n] = self.buf_xy[: self.n]
            nt[: self.n] = self.buf_t[: self.n]
            self.buf_xy, self.buf_t = nb, nt
        self.buf_xy[self.n] = xy
        self.buf_t[self.n] = stamp
        self.n += 1
        self.rev += 1

    def snapshot(self) -> Track:
        if self.snap is not None and not self.alive and not self.snap.alive:
            return self.snap  # dead tracks never change again
        traj = self.buf_xy[: self.n].view()
        traj.setflags(write=False)
        st = self.buf_t[: self.n].view()
        st.setflags(write=False)
        pos = self.pos.copy()
        vel = self.vel.copy()
        pos.setflags(write=False)
        vel.setflags(write=False)
        self.snap = Track(
            self.id, traj, st, pos, vel, self.rad, self.visible, self.alive, self.missed, self.rev,
            self.last_seen,
        )
        return self.snap


class Tracker:
    """Nearest-neighbour tracker producing chi_do (see module doc)."""

    def __init__(self, cfg: TrackerConfig | None = None) -> None:
        self.cfg = cfg or TrackerConfig()
        self._tracks: list[_State] = []
        self._next_id = 0
        self._stamp: float | None = None

    # -- snapshots: every track's record as plain data -------------------------------------------
    def state(self) -> dict:
        return {"next_id": self._next_id, "stamp": self._stamp, "tracks": [
            {"id": s.id, "xy": s.buf_xy[: s.n].copy(), "t": s.buf_t[: s.n].copy(),
             "cap": int(s.buf_xy.shape[0]),
             "pos": s.pos.copy(), "vel": s.vel.copy(), "rad": s.rad, "last_seen": s.last_seen,
             "n_meas": s.n_meas, "missed": s.missed, "alive": s.alive, "visible": s.visible, "rev": s.rev}
            for s in self._tracks]}

    def restore(self, state: dict, where: str = "tracker") -> None:
        """Back to a `state` of a tracker of the same config."""
        next_id = sc.integer(state, "next_id", where)
        stamp = sc.opt_number(state, "stamp", where)
        tracks = []
        for i, t in enumerate(sc.sequence(state, "tracks", where)):
            w = f"{where}.tracks[{i}]"
            xy = sc.array(t, "xy", w, np.float64, (None, 2))
            st = sc.array(t, "t", w, np.float64, (xy.shape[0],))
            cap = sc.integer(t, "cap", w)
            if not (1 <= xy.shape[0] <= cap <= max(self.cfg.max_trajectory, 16)):
                raise sc.StateError(f"{w}: {xy.shape[0]} points in a buffer of {cap}")
            s = _State(sc.integer(t, "id", w), xy[0], sc.number(t, "rad", w), float(st[0]))
            s.buf_xy, s.buf_t = np.empty((cap, 2)), np.empty(cap)
            s.buf_xy[: xy.shape[0]], s.buf_t[: xy.shape[0]] = xy, st
            s.n = int(xy.shape[0])
            s.pos = sc.array(t, "pos", w, np.float64, (2,)).copy()
            s.vel = sc.array(t, "vel", w, np.float64, (2,)).copy()
            s.last_seen = sc.number(t, "last_seen", w)
            s.n_meas, s.missed, s.rev = (sc.integer(t, k, w) for k in ("n_meas", "missed", "rev"))
            s.alive, s.visible = sc.boolean(t, "alive", w), sc.boolean(t, "visible", w)
            tracks.append(s)
        self._tracks, self._next_id, self._stamp = tracks, next_id, stamp

    @property
    def tracks(self) -> tuple[Track, ...]:
        return tuple(s.snapshot() for s in self._tracks)

    def update(
        self, detections: Detections, *, stamp_s: float, region: VisibleRegion | CastRegion
    ) -> tuple[Track, ...]:
        """Associate this scan's detections; return every track (alive and dead), by id."""
        cfg = self.cfg
        stamp = float(stamp_s)
        if self._stamp is not None and stamp < self._stamp:
            raise ValueError(f"tracker stamps must not decrease ({stamp} after {self._stamp})")
        self._stamp = stamp
        det = np.asarray(detections.centroids_xy, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(detections.radii_m, dtype=np.float64).reshape(-1)
        alive = [s for s in self._tracks if s.alive]
        for s in self._tracks:
            s.visible = False

        matched_det = np.zeros(det.shape[0], dtype=bool)
        matched_trk = np.zeros(len(alive), dtype=bool)
        if alive and det.shape[0]:
            dt = np.array([min(stamp - s.last_seen, cfg.max_predict_s) for s in alive])
            pred = np.array([s.pos for s in alive]) + np.array([s.vel for s in alive]) * dt[:, None]
            dist = np.hypot(pred[:, None, 0] - det[None, :, 0], pred[:, None, 1] - det[None, :, 1])
            ti, di = nonzero_rc(dist <= cfg.gate_m)
            order = np.argsort(dist[ti, di], kind="stable")
            for t, d in zip(ti[order].tolist(), di[order].tolist(), strict=True):
                if matched_trk[t] or matched_det[d]:
                    continue
                matched_trk[t] = matched_det[d] = True
                self._correct(alive[t], det[d], float(radii[d]), stamp)

        if alive and not matched_trk.all():
            lost = [s for s, m in zip(alive, matched_trk, strict=True) if not m]
            seen = None if region.is_empty else region.contains_xy(np.array([s.pos for s in lost]))
            for i, s in enumerate(lost):
                if seen is not None and seen[i]:
                    s.missed += 1
                    if s.missed >= cfg.max_missed:
                        s.alive = False
                        s.vel = np.zeros(2)

        for d in np.flatnonzero(~matched_det).tolist():
            self._tracks.append(_State(self._next_id, det[d], float(radii[d]), stamp))
            self._next_id += 1
        return self.tracks

    def forget(self, track_ids) -> int:
        """Drop dead tracks for good (e.g. once their points were forgotten); return how many."""
        ids = {int(t) for t in track_ids}
        before = len(self._tracks)
        self._tracks = [s for s in self._tracks if s.alive or s.id not in ids]
        return before - len(self._tracks)

    def _correct(self, s: _State, xy: np.ndarray, radius: float, stamp: float) -> None:
        cfg = self.cfg
        dt = stamp - s.last_seen
        if dt > 1e-9:
            v = (xy - s.pos) / dt
            sp = math.hypot(v[0], v[1])
            if sp > cfg.max_speed_mps:
                v = v * (cfg.max_speed_mps / sp)
            a = 1.0 if s.n_meas == 1 else cfg.velocity_smoothing
            s.vel = (1.0 - a) * s.vel + a * v
            s.n_meas += 1
        s.pos = np.array(xy, dtype=np.float64)
        s.rad = (1.0 - cfg.radius_smoothing) * s.rad + cfg.radius_smoothing * radius
        s.last_seen = stamp
        s.missed = 0
        s.visible = True
        last = s.buf_xy[s.n - 1]
        if math.hypot(xy[0] - last[0], xy[1] - last[1]) >= cfg.min_step_m:
            s.append(xy, stamp, cfg.max_trajectory)
