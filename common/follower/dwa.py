"""Dynamic Window Approach follower (Fox, Burgard & Thrun 1997), the comparator "DWA" of the paper's
Sec. 8.3.2 (dd / fd in Fig. 26) and the follower of Sec. 8.4.1-8.4.2 (Figs. 27, 28).

Per control period:
- dynamic window: v in [v_r - brake dt, v_r + accel dt] n [0, v_max], w in [w_r - alpha dt, w_r + alpha dt]
  n [-w_max, w_max], sampled on an ``n_v`` x ``n_w`` lattice (the window's edges included);
- each (v, w) is simulated as an exact circular arc over ``horizon_s`` in ``step_s`` steps;
- an arc is inadmissible when one of its points comes within ``R + obstacle_margin_m`` of a scan
  obstacle point (returns on free space) or within ``R + wall_margin_m`` of a wall (D_so of
  ``plan.d_so_m``, interpolated bilinearly between cell centres: the cell-centre value alone is off
  by up to half a cell diagonal; outside the map counts as a wall). The two bounds are kept apart:
  if a person already stands inside the margin, arcs that do not make that worse are admitted (to
  back out), but never at the walls' expense; at the walls an arc may go ``wall_creep_m`` deeper into
  the margin than the robot already is (sliding along a wall, through a door), never past half of it;
- score = w_heading * heading + w_progress * progress + w_clearance * clearance + w_speed * v / v_max
  + w_free * free, with the carrot = the path point ``lookahead_m`` of arc length ahead of the nearest
  one (monotonic progress): heading = 1 - |angle from the arc's end pose to the carrot| / pi;
  progress = (carrot distance now - at the arc's end) / (v_max horizon), the carrot kept in line of
  sight (the farthest such path point whose straight segment clears the walls by ``R +
  carrot_margin_m``: a carrot behind a corner pulls the robot into it); clearance = the end pose's
  distance to the obstacle points (not walls: the FMM path keeps off them and must pass
  narrow doors), capped at ``clearance_cap_m`` / cap; free = Fox's "dist":
  the free length (from obstacle points) of the ray from the robot along the arc's end heading, up to
  ``free_length_m``, / that length (it rewards turning, even in place, away from people, so that one
  on the path is bypassed rather than waited for; ties break towards the lowest w, i.e. right);
- no admissible sample, an empty path or the robot within ``goal_tolerance_m`` of the path end:
  brake (v and w towards 0 within the acceleration limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from common.errors import ConfigError
from common.follower.base import FOLLOWERS
from common.follower.wall_distance import wall_distance_m
from common.geometry import Pose2D, wrap_angle_rad
from common.robot import RobotConfig

if TYPE_CHECKING:
    from scipy.spatial import cKDTree  # imported where a tree is built (scipy.spatial: ~0.3 s)

__all__ = ["DwaConfig", "DwaFollower"]


@dataclass(frozen=True)
class DwaConfig:
    n_v: int = 11  # linear velocity samples across the window, count
    n_w: int = 21  # angular velocity samples across the window, count
    horizon_s: float = 1.5  # arc simulation horizon, seconds
    step_s: float = 0.1  # arc simulation step, seconds
    lookahead_m: float = 1.0  # carrot distance along the path ahead of the nearest point, metres
    obstacle_margin_m: float = 0.05  # extra clearance to obstacle points beyond the robot radius, metres
    wall_margin_m: float = 0.02  # clearance to walls beyond the robot radius, metres (see ``command``)
    wall_creep_m: float = 0.002  # per command, how much deeper into that margin an arc may go, metres
    carrot_margin_m: float = 0.06  # the straight line to the carrot keeps this beyond the radius, metres
    clearance_cap_m: float = 0.8  # clearances above this score as full, metres
    w_heading: float = 0.5  # weight of the heading term, dimensionless
    w_progress: float = 1.0  # weight of the progress-to-carrot term, dimensionless
    w_clearance: float = 1.0  # weight of the end-pose clearance term, dimensionless
    w_speed: float = 0.2  # weight of the speed term, dimensionless
    w_free: float = 1.0  # weight of the free-ray term (Fox's "dist"), dimensionless
    free_length_m: float = 1.5  # the free ray from the robot along the arc's end heading, checked up to, m
    goal_tolerance_m: float = 0.25  # within this distance of the path's last point: stop, metres
    search_window_m: float = 2.0  # the nearest path point is searched this far ahead of the last, metres

    def __post_init__(self) -> None:
        for name in ("n_v", "n_w"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 2:
                raise ConfigError(f"dwa.{name} must be an integer >= 2, got {v!r}")
        positive = ("horizon_s", "step_s", "lookahead_m", "clearance_cap_m", "search_window_m",
                    "free_length_m")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"dwa.{name} must be a positive number, got {v!r}")
        non_negative = ("obstacle_margin_m", "wall_margin_m", "wall_creep_m", "carrot_margin_m",
                        "w_heading", "w_progress", "w_clearance",
                        "w_speed", "w_free", "goal_tolerance_m")
        for name in non_negative:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"dwa.{name} must be a number >= 0, got {v!r}")
        if self.step_s > self.horizon_s:
            raise ConfigError(f"dwa.step_s ({self.step_s}) must not exceed dwa.horizon_s ({self.horizon_s})")


@FOLLOWERS.register("dwa")  # Dynamic Window Approach (Sec. 8.3.2, 8.4)
class DwaFollower:
    """DWA on the FMM path. ``plan`` needs ``grid`` and ``d_so_m`` (an ``OfflinePlan``)."""

    def __init__(self, plan: Any, robot: RobotConfig, cfg: DwaConfig | None = None) -> None:
        self._grid = plan.grid
        self._d_so = np.asarray(plan.d_so_m, dtype=np.float64)
        self._robot = robot
        self._cfg = cfg if cfg is not None else DwaConfig()
        n = max(1, round(self._cfg.horizon_s / self._cfg.step_s))
        self._t = self._cfg.step_s * np.arange(1, n + 1)  # (S,) arc sample times
        self.last_carrot_xy: np.ndarray | None = None  # for logging
        self.last_admissible: int = 0  # admissible samples at the last command
        self.reset()

    def reset(self) -> None:
        self._path: np.ndarray | None = None
        self._arc = np.zeros(0)
        self._idx = 0

    def state(self) -> dict:
        return {"path": self._path, "arc": self._arc, "idx": self._idx, "last_carrot_xy": self.last_carrot_xy,
                "last_admissible": self.last_admissible}

    def restore(self, state: dict) -> None:
        self._path, self._arc, self._idx = state["path"], state["arc"], int(state["idx"])
        self.last_carrot_xy, self.last_admissible = state["last_carrot_xy"], int(state["last_admissible"])

    # -- pieces (public for tests) -----------------------------------------------------------
    def window(self, v_r: float, w_r: float, dt_s: float) -> tuple[float, float, float, float]:
        """(v_lo, v_hi, w_lo, w_hi) of the dynamic window intersected with the robot's limits."""
        rb = self._robot
        v_lo = min(max(v_r - rb.brake_mps2 * dt_s, 0.0), rb.v_max_mps)
        v_hi = max(min(v_r + rb.accel_mps2 * dt_s, rb.v_max_mps), v_lo)
        w_lo = min(max(w_r - rb.alpha_rps2 * dt_s, -rb.w_max_rps), rb.w_max_rps)
        w_hi = max(min(w_r + rb.alpha_rps2 * dt_s, rb.w_max_rps), w_lo)
        return v_lo, v_hi, w_lo, w_hi

    def arcs(self, pose: Pose2D, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc points (N, S, 2) and end headings (N,) of the samples (v[i], w[i]) from ``pose``."""
        t = self._t[None, :]
        v = v[:, None]
        w = w[:, None]
        th0 = pose.yaw_rad
        th = th0 + w * t
        small = np.abs(w) < 1e-6
        w_safe = np.where(small, 1.0, w)
        dx = np.where(small, v * t * math.cos(th0), v / w_safe * (np.sin(th) - math.sin(th0)))
        dy = np.where(small, v * t * math.sin(th0), -v / w_safe * (np.cos(th) - math.cos(th0)))
        pts = np.stack([pose.x_m + dx, pose.y_m + dy], axis=-1)
        return pts, th[:, -1]

    def wall_distance_m(self, points_xy: np.ndarray) -> np.ndarray:
        """D_so (N,) at world points, bilinear between cell centres; outside the map = -1 (a wall)
        (`common.follower.wall_distance`)."""
        return wall_distance_m(self._grid, self._d_so, points_xy)

    def clearances(self, points_xy: np.ndarray, tree: cKDTree | None) -> tuple[np.ndarray, np.ndarray]:
        """Signed clearances (...,) of points to walls and to obstacle points; < 0 = too close.

        Walls: ``D_so - R - wall_margin_m`` (D_so bilinear, ``wall_distance_m``); obstacle points:
        ``d - (R + obstacle_margin_m)`` (+inf without points).
        """
        shape = points_xy.shape[:-1]
        flat = points_xy.reshape(-1, 2)
        R = self._robot.radius_m
        walls = self.wall_distance_m(flat) - R - self._cfg.wall_margin_m
        if tree is None:
            people = np.full(flat.shape[0], np.inf)
        else:
            people = tree.query(flat)[0] - (R + self._cfg.obstacle_margin_m)
        return walls.reshape(shape), people.reshape(shape)

    def clearance(self, points_xy: np.ndarray, tree: cKDTree | None) -> np.ndarray:
        """Signed clearance (...,): the smaller of the wall and the obstacle-point clearances."""
        walls, people = self.clearances(points_xy, tree)
        return np.minimum(walls, people)

    def free_ray(
        self, origin_xy: np.ndarray, th: np.ndarray, tree: cKDTree | None, ok: np.ndarray
    ) -> np.ndarray:
        """Free length (N,) of the ray from ``origin_xy`` along each heading ``th``, up to free_length_m.

        Fox's "dist" (free distance along the motion), taken from the robot along the heading the
        command leaves it in: it rewards turning (even in place) away from people, independent of v.
        Only obstacle points count (walls would trap the robot in corridors when it must turn round).
        """
        cfg = self._cfg
        n = 15
        s = np.linspace(0.0, cfg.free_length_m, n + 1)[1:]
        out = np.zeros(th.shape[0])
        if tree is None:
            out[:] = cfg.free_length_m
            return out
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return out
        d = np.stack([np.cos(th[idx]), np.sin(th[idx])], axis=1)
        ray = origin_xy[None, None, :] + s[None, :, None] * d[:, None, :]
        d_ob = tree.query(ray.reshape(-1, 2))[0].reshape(ray.shape[:2])
        bad = d_ob < self._robot.radius_m + cfg.obstacle_margin_m  # (n_ok, n): people only, as clearance
        first = np.where(bad.any(axis=1), np.argmax(bad, axis=1), n)
        out[idx] = np.concatenate([[0.0], s])[first]
        return out

    def carrot(self, robot_xy: np.ndarray) -> np.ndarray:
        path, arc = self._path, self._arc
        assert path is not None
        stop = int(np.searchsorted(arc, arc[self._idx] + self._cfg.search_window_m, side="right"))
        win = path[self._idx : max(stop, self._idx + 1)]
        self._idx += int(np.argmin(np.hypot(*(win - robot_xy).T)))
        j = min(int(np.searchsorted(arc, arc[self._idx] + self._cfg.lookahead_m, side="left")),
                path.shape[0] - 1)
        return path[self._visible_ahead(robot_xy, path, self._idx, j)]

    def _visible_ahead(self, robot_xy: np.ndarray, path: np.ndarray, i: int, j: int) -> int:
        """The farthest of the path points i..j that the robot disc can reach in a straight line.

        A carrot behind a corner pulls the robot into the corner, where no arc is admissible
        (a DWA local minimum): the carrot is kept in line of sight, as a pure-pursuit follower does.
        """
        if j <= i:
            return j
        cand = path[i : j + 1]  # (K, 2)
        u = np.linspace(0.0, 1.0, 12)[None, :, None]
        seg = robot_xy[None, None, :] + u * (cand[:, None, :] - robot_xy[None, None, :])  # (K, 12, 2)
        d = self.wall_distance_m(seg.reshape(-1, 2)).reshape(seg.shape[:2])
        # the disc and ``carrot_margin_m`` fit along the segment (or, squeezed already, it gets no
        # tighter than where the robot is): a carrot the arcs cannot reach is a trap too
        need = min(self._robot.radius_m + self._cfg.carrot_margin_m, float(d[0, 0])) - 1e-6
        clear = (d >= need).all(axis=1)
        clear[0] = True  # the nearest point: the robot is on it (or must go back to it anyway)
        return i + int(np.flatnonzero(clear)[-1])

    # -- Follower protocol ---------------------------------------------------------------------
    def _brake(self, v_r: float, w_r: float, dt_s: float) -> tuple[float, float]:
        v_lo, _, w_lo, w_hi = self.window(v_r, w_r, dt_s)
        return v_lo, min(max(0.0, w_lo), w_hi)

    def command(
        self,
        *,
        pose: Pose2D,
        velocity: tuple[float, float],
        path_xy: np.ndarray,
        obstacle_points_xy: np.ndarray,
        dt_s: float,
    ) -> tuple[float, float]:
        """The best admissible (v, w) of the dynamic window towards the carrot; brake if none."""
        v_r, w_r = float(velocity[0]), float(velocity[1])
        path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        self.last_admissible = 0
        if path.shape[0] == 0:
            self.last_carrot_xy = None
            return self._brake(v_r, w_r, dt_s)
        if self._path is None or self._path.shape != path.shape or not np.array_equal(self._path, path):
            self._path = path.copy()
            self._arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
            self._idx = 0
        robot_xy = np.array([pose.x_m, pose.y_m])
        if math.hypot(*(path[-1] - robot_xy)) <= self._cfg.goal_tolerance_m:
            self.last_carrot_xy = path[-1].copy()
            return self._brake(v_r, w_r, dt_s)
        goal = self.carrot(robot_xy)
        self.last_carrot_xy = goal.copy()
        cfg, rb = self._cfg, self._robot
        v_lo, v_hi, w_lo, w_hi = self.window(v_r, w_r, dt_s)
        vv, ww = np.meshgrid(np.linspace(v_lo, v_hi, cfg.n_v), np.linspace(w_lo, w_hi, cfg.n_w),
                             indexing="ij")
        vv, ww = vv.ravel(), ww.ravel()
        pts, th_end = self.arcs(pose, vv, ww)
        obs = np.asarray(obstacle_points_xy, dtype=np.float64).reshape(-1, 2)
        from scipy.spatial import cKDTree

        tree = cKDTree(obs) if obs.shape[0] else None
        walls, people = self.clearances(pts, tree)  # (N, S) each
        wall_min, people_min = walls.min(axis=1), people.min(axis=1)
        w0, p0 = (float(c[0]) for c in self.clearances(robot_xy[None], tree))
        # each bound on its own, never traded against the other. People: inside the margin already
        # (a person stepped in), admit the arcs that do not make it worse. Walls: an arc may go
        # ``wall_creep_m`` deeper into the margin than the robot is (to slide along a wall or
        # through a door instead of freezing at the margin's edge), but never past half of it
        half = 0.5 * cfg.wall_margin_m
        wall_floor = max(min(0.0, w0) - cfg.wall_creep_m, -half) if w0 >= -half else w0 - 1e-9
        ok = (wall_min >= wall_floor) & (people_min >= min(0.0, p0) - 1e-9)
        self.last_admissible = int(np.count_nonzero(ok))
        if not ok.any():
            return self._brake(v_r, w_r, dt_s)
        end = pts[:, -1, :]
        bearing = np.arctan2(goal[1] - end[:, 1], goal[0] - end[:, 0])
        heading = 1.0 - np.abs(wrap_angle_rad(bearing - th_end)) / math.pi
        at_goal = np.hypot(*(goal - end).T) < 1e-6
        heading = np.where(at_goal, 1.0, heading)
        if tree is None:
            clear_m = np.ones(vv.shape[0])
        else:  # people only: the FMM path already keeps away from walls, and must pass narrow doors
            d_end = tree.query(end)[0] - cfg.obstacle_margin_m
            clear_m = np.clip(d_end, 0.0, cfg.clearance_cap_m) / cfg.clearance_cap_m
        d0 = math.hypot(goal[0] - robot_xy[0], goal[1] - robot_xy[1])
        progress = (d0 - np.hypot(*(goal - end).T)) / (rb.v_max_mps * self._t[-1])
        free = self.free_ray(robot_xy, th_end, tree, ok) / cfg.free_length_m
        score = (cfg.w_heading * heading + cfg.w_progress * progress + cfg.w_clearance * clear_m
                 + cfg.w_speed * vv / rb.v_max_mps + cfg.w_free * free)
        score = np.where(ok, score, -np.inf)
        k = int(np.argmax(score))
        return float(vv[k]), float(ww[k])
