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
from common.scan import LaserScan
from common.sim.collision import BlockedField
from common.sim.config import SimConfig

_SQUARE_MARGIN_CELLS = 1.4143  # f - sqrt(2): a lower bound on the distance to any blocked square
_CROSS_EPS_CELLS = 1e-6  # a grid step ends this far inside the next cell, cells
_SNAP_DIR = 1e-5  # direction components below this are taken as 0
_SPHERE_ITERS = 40  # vectorised sphere-tracing iterations before the exact chunked traversal
_COMPACT_EVERY = 8  # iterations between removals of finished beams
_MARCH_CHUNK = 64  # cell boundaries per axis per chunk of the exact traversal


def _grid_exit_cells(ox, oy, dx: np.ndarray, dy: np.ndarray, w: int, h: int) -> np.ndarray:
    """Distance (cells) along each direction from (ox, oy) inside the box [0, w] x [0, h] to its edge."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (w - ox) / dx, np.where(dx < 0, -ox / dx, np.inf))
        ty = np.where(dy > 0, (h - oy) / dy, np.where(dy < 0, -oy / dy, np.inf))
    return np.minimum(tx, ty)


def free_runs(edt_cells: np.ndarray) -> np.ndarray:
    """int32 [4, H2 * W2]: from each cell of the padded field, the number of cells to the first
    blocked one going +x, -x, +y, -y (0 on a blocked cell). The padded ring is blocked, so every
    run ends inside the array."""
    blocked = edt_cells <= 0.0

    def forward(b: np.ndarray) -> np.ndarray:  # runs towards increasing column index
        n = b.shape[1]
        cols = np.arange(n)
        nxt = np.where(b, cols, n)
        nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]
        return nxt - cols

    def backward(b: np.ndarray) -> np.ndarray:
        cols = np.arange(b.shape[1])
        prev = np.maximum.accumulate(np.where(b, cols, -1), axis=1)
        return cols - prev

    runs = np.stack([forward(blocked), backward(blocked), forward(blocked.T).T, backward(blocked.T).T])
    return runs.reshape(4, -1).astype(np.int32)


def _inverse(d: np.ndarray) -> np.ndarray:
    """1/d, a huge positive value for d == 0 (that axis then never limits a step)."""
    zero = np.abs(d) < 1e-15
    return np.where(zero, 1e30, 1.0 / np.where(zero, 1.0, d))


class StaticCaster:
    """Exact ray casting against the blocked squares of a ``BlockedField`` (see the module doc)."""

    def __init__(self, field: BlockedField) -> None:
        self.field = field
        self.shape = field.edt_cells.shape
        self.edt_flat = field.edt_cells.ravel()
        # safe sphere step from any point of a cell; 0 on blocked cells, where the row step is <= 0,
        # so that a beam that entered a blocked cell stays there
        self.sphere_flat = np.maximum(self.edt_flat - _SQUARE_MARGIN_CELLS, 0.0)
        self.runs_flat = free_runs(field.edt_cells).ravel()

    def cast_cells(self, origin_g: np.ndarray, dirs_g: np.ndarray, t_max_cells: float) -> np.ndarray:
        """Distance (cells) along each unit direction (B, 2) in grid coordinates to the first blocked
        square, from the grid point ``origin_g`` = (gx, gy); ``inf`` when none within ``t_max_cells``.
        Exact up to ~1e-5 cells."""
        h2, w2 = self.shape
        ox, oy = float(origin_g[0]), float(origin_g[1])
        n = dirs_g.shape[0]
        out = np.full(n, np.inf)
        if not (0.0 <= ox < w2 - 2 and 0.0 <= oy < h2 - 2):
            out[:] = 0.0  # the laser is outside the map: inside "blocked"
            return out
        if self.edt_flat[(int(oy) + 1) * w2 + int(ox) + 1] <= 0.0:
            out[:] = 0.0  # the laser is inside a blocked cell
            return out
        dx = np.array(dirs_g[:, 0], dtype=np.float64)
        dy = np.array(dirs_g[:, 1], dtype=np.float64)
        # Nearly axis-parallel beams become parallel (at most 1e-5 * t cells off): a step of
        # _CROSS_EPS_CELLS must move every coordinate that changes by more than its float spacing.
        dx[np.abs(dx) < _SNAP_DIR] = 0.0
        dy[np.abs(dy) < _SNAP_DIR] = 0.0
        # Each beam in its own (major u, minor v) axes: u is the axis it moves most along.
        along_x = np.abs(dx) >= np.abs(dy)
        du = np.where(along_x, dx, dy)
        dv = np.where(along_x, dy, dx)
        ou = np.where(along_x, ox, oy) + 1.0  # padded-array coordinates
        ov = np.where(along_x, oy, ox) + 1.0
        stride_u = np.where(along_x, 1, w2)
        stride_v = np.where(along_x, w2, 1)
        sign_u = np.where(du > 0, 1, -1)
        face_u = np.where(du > 0, 0.0, 1.0)  # near face of the blocked cell at column cu + sign * k
        side_v = np.where(dv >= 0, 1.0, 0.0)  # the minor-axis boundary the beam crosses next
        run_off = np.where(along_x, np.where(du > 0, 0, 1), np.where(du > 0, 2, 3)) * (h2 * w2)
        inv_u, inv_v = 1.0 / du, _inverse(dv)
        edt, sphere, runs = self.edt_flat, self.sphere_flat, self.runs_flat
        act = np.arange(n)
        t = np.zeros(n)
        for it in range(_SPHERE_ITERS):
            u = ou + t * du
            v = ov + t * dv
            cu = u.astype(np.intp)
            cv = v.astype(np.intp)
            cell = cu * stride_u + cv * stride_v
            if it % _COMPACT_EVERY == _COMPACT_EVERY - 1:
                blocked = edt[cell] <= 0.0
                out[act[blocked]] = t[blocked]
                keep = ~blocked & (t < t_max_cells)
                act, t, u, v, cu, cv, cell = (a[keep] for a in (act, t, u, v, cu, cv, cell))
                per_beam = (ou, ov, du, dv, inv_u, inv_v, stride_u, stride_v, sign_u, face_u, side_v, run_off)
                ou, ov, du, dv, inv_u, inv_v, stride_u, stride_v, sign_u, face_u, side_v, run_off = (
                    a[keep] for a in per_beam
                )
                if act.size == 0:
                    break
            # Two safe steps, the longer is taken: the sphere bound never reaches a blocked square;
            # the row step goes to where the beam leaves its current row (minor boundary), or to the
            # face of the first blocked cell of that row if it comes first (the beam then hits it).
            # A beam inside a blocked cell gets a step of 0: it stays where it hit.
            k = runs[run_off + cell]
            t_block = (cu + sign_u * k + face_u - u) * inv_u
            t_row = (cv + side_v - v) * inv_v
            t = t + np.maximum(sphere[cell], np.minimum(t_block, t_row) + _CROSS_EPS_CELLS)
        else:
            self._finish(act, t, ou + t * du, ov + t * dv, du, dv, stride_u == 1, t_max_cells, out)
        out[out > t_max_cells] = np.inf  # a hit found by the step that crossed t_max
        return out

    def _finish(self, act, t, u, v, du, dv, along_x, t_max_cells, out) -> None:
        """Beams the loop did not finish (long grazes of diagonal walls): exact traversal."""
        h2, w2 = self.shape
        x1, y1 = np.where(along_x, u, v), np.where(along_x, v, u)  # padded coordinates now
        dx, dy = np.where(along_x, du, dv), np.where(along_x, dv, du)
        blocked = self.edt_flat[y1.astype(np.intp) * w2 + x1.astype(np.intp)] <= 0.0
        out[act[blocked]] = t[blocked]
        t_exit = t + _grid_exit_cells(x1 - 1.0, y1 - 1.0, dx, dy, w2 - 2, h2 - 2)
        t_end = np.minimum(t_exit + 0.5, t_max_cells)
        keep = ~blocked & (t < t_end)
        ox1, oy1 = x1[keep] - t[keep] * dx[keep], y1[keep] - t[keep] * dy[keep]
        _finish_exact(self.edt_flat, w2, ox1, oy1, act[keep], t[keep], t_end[keep], dx[keep], dy[keep], out)


def _finish_exact(edt, w2, ox1, oy1, act, t, t_end, dx, dy, out) -> None:
    """Exact cell traversal of the beams still running (long grazes of diagonal walls), a chunk of
    cell boundaries at a time: the crossings of both axes are merged and the cell after each one
    is checked. ``ox1, oy1``: per-beam origins in padded-array coordinates."""
    k = np.arange(_MARCH_CHUNK, dtype=np.float64)
    while act.size:
        x0 = ox1 + t * dx
        y0 = oy1 + t * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            bx = np.where((dx > 0)[:, None], np.floor(x0)[:, None] + 1.0 + k, np.floor(x0)[:, None] - k)
            by = np.where((dy > 0)[:, None], np.floor(y0)[:, None] + 1.0 + k, np.floor(y0)[:, None] - k)
            tx = np.where(np.abs(dx)[:, None] > 1e-15, t[:, None] + (bx - x0[:, None]) / dx[:, None], np.inf)
            ty = np.where(np.abs(dy)[:, None] > 1e-15, t[:, None] + (by - y0[:, None]) / dy[:, None], np.inf)
        t_chunk = np.minimum(np.minimum(tx[:, -1], ty[:, -1]), t_end)
        ts = np.sort(np.concatenate([t[:, None], tx, ty], axis=1), axis=1)
        ts = np.minimum(ts, t_chunk[:, None])
        probe = np.minimum(ts + _CROSS_EPS_CELLS, t_end[:, None])
        px = (ox1[:, None] + probe * dx[:, None]).astype(np.intp)
        py = (oy1[:, None] + probe * dy[:, None]).astype(np.intp)
        blocked = edt[py * w2 + px] <= 0.0
        any_hit = blocked.any(axis=1)
        rows = np.flatnonzero(any_hit)
        if rows.size:
            out[act[rows]] = ts[rows, np.argmax(blocked[rows], axis=1)]
        keep = ~any_hit & (t_chunk < t_end)
        act, t, t_end, dx, dy, ox1, oy1 = (a[keep] for a in (act, t_chunk, t_end, dx, dy, ox1, oy1))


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


