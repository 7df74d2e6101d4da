"""Simulated 2-D laser: ray casting against the static map and the people (paper Sec. 8.1).

The paper's robot carries a 360 deg laser (visibility range 30 m / 10 m, Sec. 8.1.1);
Stage produced its scans, here this module does. Every beam is cast against

- the blocked cell squares of the grid (outside the grid counts as blocked, so a
  beam leaving the map stops at its edge), vectorised over beams. Each iteration
  every beam takes the longer of two *safe* steps: a sphere-tracing step of
  ``f - sqrt(2)`` cells on the Euclidean distance field of ``BlockedField`` (``f`` =
  distance from the current cell's centre to the nearest blocked centre, so no
  blocked square is reached), and a "row step" along the beam's major axis to
  where it leaves its current row (or column), or to the face of the first
  blocked cell of that row when it comes first (precomputed free runs). The hit is
  therefore exact (to ~1e-5 cells): no corner is cut and no thin wall jumped, and
  beams grazing a wall advance a whole row per step. Beams still running after
  ``_SPHERE_ITERS`` iterations finish with an exact chunked cell traversal;
- the people rectangles, by an exact slab test of each rectangle against the beams
  inside the angle it subtends (vectorised over the (beam, person) pairs).

The range of a beam is the smaller of the two; beyond ``range_max`` it is ``inf``.
"""

from __future__ import annotations

import numpy as np

from common.geometry import Pose2D, wrap_angle_rad
from common.raycast import BlockedField, StaticCaster
from common.scan import LaserScan
from common.sim.config import SimConfig


def _slab_t(ox, oy, ux, uy, hl, hw) -> np.ndarray:
    """Ray parameter of the entry into the box |x| <= hl, |y| <= hw (local frame); inf if missed."""
    tiny = 1e-12
    ux = np.where(np.abs(ux) < tiny, tiny, ux)
    uy = np.where(np.abs(uy) < tiny, tiny, uy)
    ix, iy = 1.0 / ux, 1.0 / uy
    ax = (-hl - ox) * ix
    bx = (hl - ox) * ix
    ay = (-hw - oy) * iy
    by = (hw - oy) * iy
    t_near = np.maximum(np.minimum(ax, bx), np.minimum(ay, by))
    t_far = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
    hit = (t_far >= t_near) & (t_far >= 0.0)
    return np.where(hit, np.maximum(t_near, 0.0), np.inf)


def _local(origin_xy: np.ndarray, rects: np.ndarray):
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    rx = origin_xy[0] - rects[:, 0]
    ry = origin_xy[1] - rects[:, 1]
    return c, s, c * rx + s * ry, -s * rx + c * ry, 0.5 * rects[:, 3], 0.5 * rects[:, 4]


def ray_rect_ranges_m(origin_xy: np.ndarray, dirs_xy: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance (m) along each unit world direction (B, 2) from ``origin_xy`` to the nearest
    rectangle ``(x, y, yaw, length, width)`` (slab test, all [B x N] pairs); ``inf`` for no hit,
    0 from inside. The reference for ``LaserModel``'s windowed version."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    if rects.shape[0] == 0:
        return np.full(dirs_xy.shape[0], np.inf)
    c, s, ox, oy, hl, hw = _local(np.asarray(origin_xy, dtype=np.float64), rects)
    ux = dirs_xy[:, 0:1] * c[None, :] + dirs_xy[:, 1:2] * s[None, :]  # [B, N]
    uy = -dirs_xy[:, 0:1] * s[None, :] + dirs_xy[:, 1:2] * c[None, :]
    return _slab_t(ox[None, :], oy[None, :], ux, uy, hl[None, :], hw[None, :]).min(axis=1)


def beam_rect_ranges_m(
    origin_xy: np.ndarray,
    yaw_rad: float,
    rects: np.ndarray,
    *,
    angle_min_rad: float,
    increment_rad: float,
    beams: int,
) -> np.ndarray:
    """As ``ray_rect_ranges_m`` for the beams ``angle_min + k * increment`` (laser frame, laser yaw
    ``yaw_rad``), testing each rectangle only against the beams inside the angle it subtends."""
    out = np.full(beams, np.inf)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    if rects.shape[0] == 0:
        return out
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    c, s, ox, oy, hl, hw = _local(o, rects)
    # angular window of each rectangle: its four corners seen from the origin
    ac = np.arctan2(rects[:, 1] - o[1], rects[:, 0] - o[0])
    sx = np.array([1.0, 1.0, -1.0, -1.0])
    sy = np.array([1.0, -1.0, 1.0, -1.0])
    lx = sx[None, :] * hl[:, None]
    ly = sy[None, :] * hw[:, None]
    cx = rects[:, 0:1] + c[:, None] * lx - s[:, None] * ly - o[0]
    cy = rects[:, 1:2] + s[:, None] * lx + c[:, None] * ly - o[1]
    rel = np.asarray(wrap_angle_rad(np.arctan2(cy, cx) - ac[:, None]))
    u0 = np.mod(ac - yaw_rad - angle_min_rad, 2.0 * np.pi) / increment_rad  # beam units, in [0, 2 pi)
    lo = u0 + rel.min(axis=1) / increment_rad
    hi = u0 + rel.max(axis=1) / increment_rad
    inside = np.hypot(ox, oy) <= np.hypot(hl, hw) + 1e-9  # the window is not valid: try all beams
    lo = np.where(inside, 0.0, lo)
    hi = np.where(inside, beams - 1.0, hi)
    turn = 2.0 * np.pi / increment_rad  # one full turn in beam units
    # the window may wrap past 0 or a full turn: try it shifted by -1, 0 and +1 turns
    shifts = (0.0,) if np.all(inside) else (-turn, 0.0, turn)
    k_lo = np.concatenate([np.ceil(lo + sh - 1e-9) for sh in shifts]).astype(np.int64)
    k_hi = np.concatenate([np.floor(hi + sh + 1e-9) for sh in shifts]).astype(np.int64)
    who = np.tile(np.arange(rects.shape[0]), len(shifts))
    k_lo = np.maximum(k_lo, 0)
    k_hi = np.minimum(k_hi, beams - 1)
    counts = np.maximum(k_hi - k_lo + 1, 0)
    total = int(counts.sum())
    if total == 0:
        return out
    rep = np.repeat(np.arange(counts.size), counts)
    starts = np.cumsum(counts) - counts
    k = k_lo[rep] + (np.arange(total) - starts[rep])
    person = who[rep]
    a = yaw_rad + angle_min_rad + increment_rad * k
    wx, wy = np.cos(a), np.sin(a)
    cp, sp = c[person], s[person]
    t = _slab_t(ox[person], oy[person], wx * cp + wy * sp, -wx * sp + wy * cp, hl[person], hw[person])
    np.minimum.at(out, k, t)
    return out


class LaserModel:
    """A laser at the robot centre (mount = identity) sweeping ``cfg.laser_beams`` beams."""

    def __init__(self, field: BlockedField, cfg: SimConfig) -> None:
        self.field = field
        self.cfg = cfg
        self.angles_rad = cfg.laser_angle_min_rad + cfg.laser_increment_rad * np.arange(cfg.laser_beams)
        self.caster = StaticCaster(field)

    def ranges_m(self, pose: Pose2D, people: np.ndarray) -> np.ndarray:
        """float64 [B]: the true range of every beam, ``inf`` beyond ``range_max``."""
        field, cfg = self.field, self.cfg
        world_angles = self.angles_rad + pose.yaw_rad
        grid_angles = world_angles - field.grid.origin_yaw_rad
        dirs_g = np.stack([np.cos(grid_angles), np.sin(grid_angles)], axis=1)
        gx, gy = field.to_grid(np.array([[pose.x_m, pose.y_m]]))
        res = field.resolution_m
        t_max = cfg.laser_range_max_m / res
        r = self.caster.cast_cells(np.array([gx[0], gy[0]]), dirs_g, t_max) * res
        people = np.asarray(people, dtype=np.float64).reshape(-1, 5)
        if people.shape[0]:
            reach = cfg.laser_range_max_m + 0.5 * np.hypot(people[:, 3], people[:, 4])
            near = np.hypot(people[:, 0] - pose.x_m, people[:, 1] - pose.y_m) <= reach
            if near.any():
                rp = beam_rect_ranges_m(
                    pose.xy,
                    pose.yaw_rad,
                    people[near],
                    angle_min_rad=cfg.laser_angle_min_rad,
                    increment_rad=cfg.laser_increment_rad,
                    beams=cfg.laser_beams,
                )
                r = np.minimum(r, rp)
        r[r > cfg.laser_range_max_m] = np.inf
        return r

    def scan(self, pose: Pose2D, people: np.ndarray, stamp_s: float) -> LaserScan:
        cfg = self.cfg
        return LaserScan(
            stamp_s=float(stamp_s),
            angle_min_rad=cfg.laser_angle_min_rad,
            angle_increment_rad=cfg.laser_increment_rad,
            ranges_m=self.ranges_m(pose, people).astype(np.float32),
            range_min_m=cfg.laser_range_min_m,
            range_max_m=cfg.laser_range_max_m,
        )


