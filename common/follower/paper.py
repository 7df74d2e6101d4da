"""The paper's reactive path follower (Sec. 7.2.3, Alg. 4 destination selection, Alg. 5 velocities,
Fig. 15).

Alg. 4: from the path point nearest the robot (searched only forward of the last one, so progress is
monotonic), walk forward while d_{r-pi}(x) <= d_{pi-so}(x) and d_{r-pi}(x) <= d_{pi-do}(x) - 2R; the last
such point is x_dest (at least ``min_lookahead_m`` of path ahead when the path allows). d_{pi-so} is
D_so at the path cells (``plan.d_so_m``); d_{pi-do}(x) is the distance from x to the nearest obstacle
point of the scan (returns on free space; none -> inf). The clearance ratio
d_dest-o = min(d_so, d_do)(x_dest) / max_pi max(d_so, d_do) (lines 1, 5), both distances capped at
``clearance_saturation_m`` (inf = the paper's formula), clipped to [0, 1].

Alg. 5: dtheta = wrap(atan2(x_dest - x_r) - theta_r); w = g * w_max * dtheta (|w| <= w_max; the
paper's gain g = ``turn_gain`` = 1), limited to w_r +- alpha*dt (line 3, both ways);
v = v_max * d_dest-o * h if |dtheta| < pi/2 else 0, with the paper's h = 1 - |w*|/w_max
(``speed_law = "alg5"``) or, the default ``"cosine"``, h = cos(dtheta), the share of the speed
that closes on x_dest, while the turn fits the turn rate (|w*| < w_max) and 0 while it saturates
(turn first: driving on at a large heading error sweeps an arc that Alg. 4's clear segment does not
cover). At a 0.5 rad heading error the paper's h is 0.5, the cosine 0.88 (docs/paper-notes.md).
v* = min(v, v_r + accel*dt) and >= v_r - brake*dt, within [0, v_max]. Line 8 (``max(v_max, v_r + dv)``
when dtheta == 0) is a typo for min and a measure-zero case: line 5 is used for every dtheta (so
d_dest-o always applies). Within ``goal_tolerance_m`` of the path's last point the robot brakes to 0
within the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.errors import ConfigError
from common.follower.base import FOLLOWERS
from common.geometry import Pose2D, wrap_angle_rad
from common.robot import RobotConfig

_CHUNK = 128  # path points tested per vectorised block of the Alg. 4 walk
SPEED_LAWS = ("cosine", "alg5")  # how the heading error slows v (PaperFollowerConfig.speed_law)


@dataclass(frozen=True)
class PaperFollowerConfig:
    min_lookahead_m: float = 0.3  # x_dest is at least this far along the path (when the path allows), m
    goal_tolerance_m: float = 0.25  # within this distance of the last path point: stop, m
    safety_radii: float = 2.0  # safety distance to dynamic obstacles in robot radii (Alg. 4: 2R)
    search_window_m: float = 2.0  # the nearest path point is searched this far ahead of the last one, m
    clearance_saturation_m: float = 1.0  # clearances above this count as full speed (inf = paper), m
    wall_saturation_m: float | None = 0.45  # wall clearance (d_so) read as full speed; None = the above, m
    # v's heading factor: "cosine" = cos(dtheta) once the turn fits, "alg5" = 1 - |w*|/w_max (line 5)
    speed_law: str = field(default="cosine", metadata={"choices": SPEED_LAWS})
    turn_gain: float = 1.0  # w = turn_gain * w_max * dtheta before the limits (Alg. 5 line 2: 1)

    def __post_init__(self) -> None:
        for name in ("min_lookahead_m", "goal_tolerance_m", "safety_radii"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"follower {name} must be a number >= 0, got {value!r}")
        if self.speed_law not in SPEED_LAWS:
            laws = ", ".join(SPEED_LAWS)
            raise ConfigError(f"follower speed_law must be one of {laws}, got {self.speed_law!r}")
        for name in ("search_window_m", "clearance_saturation_m", "wall_saturation_m", "turn_gain"):
            value = getattr(self, name)
            if value is None and name == "wall_saturation_m":
                continue
            if not (isinstance(value, (int, float)) and not math.isnan(value) and value > 0):
                raise ConfigError(f"follower {name} must be a positive number, got {value!r}")


class PaperFollower:
    """Alg. 4 + Alg. 5. ``plan`` needs ``grid`` and ``d_so_m`` (an ``OfflinePlan``)."""

    def __init__(
        self, plan: Any, robot: RobotConfig, cfg: PaperFollowerConfig = PaperFollowerConfig()
    ) -> None:
        self._grid = plan.grid
        # d_so scaled so that a wall ``wall_saturation_m`` away reads as ``clearance_saturation_m``:
        # full speed at that wall clearance, while people still slow the robot from the saturation
        wall = cfg.clearance_saturation_m if cfg.wall_saturation_m is None else cfg.wall_saturation_m
        # (with no saturation, the paper's formula, walls and people are alike: nothing to scale)
        same = wall == cfg.clearance_saturation_m or not math.isfinite(cfg.clearance_saturation_m)
        scale = 1.0 if same else cfg.clearance_saturation_m / wall
        self._d_so = np.asarray(plan.d_so_m, dtype=np.float64)
        self._d_so_speed = self._d_so * scale if scale != 1.0 else self._d_so
        self._robot = robot
        self._cfg = cfg
        self.last_destination_xy: np.ndarray | None = None  # x_dest of the last command (for logging)
        self.last_clearance: float = 0.0  # d_dest-o of the last command
        self.reset()

    @property
    def progress_index(self) -> int:
        """Index of the path point nearest the robot at the last command (monotonic along a path)."""
        return self._idx

    def reset(self) -> None:
        self._path: np.ndarray | None = None
        self._path_dso = np.zeros(0)
        self._path_dso_speed = self._path_dso
        self._arc_m = np.zeros(0)
        self._idx = 0

    def state(self) -> dict:
        return {"path": self._path, "path_dso": self._path_dso, "path_dso_speed": self._path_dso_speed,
                "arc_m": self._arc_m, "idx": self._idx,
                "last_destination_xy": self.last_destination_xy, "last_clearance": self.last_clearance}

    def restore(self, state: dict) -> None:
        self._path, self._path_dso, self._arc_m = state["path"], state["path_dso"], state["arc_m"]
        self._path_dso_speed = state["path_dso_speed"]
        self._idx = int(state["idx"])
        self.last_destination_xy, self.last_clearance = state["last_destination_xy"], state["last_clearance"]

    # -- Alg. 4 -----------------------------------------------------------------------------------
    def _set_path(self, path: np.ndarray) -> None:
        self._path = path.copy()
        h, w = self._grid.shape
        rc = self._grid.cells_from_points(path)
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
        dso = np.zeros(path.shape[0])
        dso[inside] = self._d_so[rc[inside, 0], rc[inside, 1]]
        self._path_dso = dso
        self._path_dso_speed = dso
        if self._d_so_speed is not self._d_so:
            self._path_dso_speed = np.zeros(path.shape[0])
            self._path_dso_speed[inside] = self._d_so_speed[rc[inside, 0], rc[inside, 1]]
        self._arc_m = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        self._idx = 0

    def destination(self, robot_xy: np.ndarray, obstacle_points_xy: np.ndarray) -> tuple[int, float]:
        """Alg. 4 on the current path: (index of x_dest, d_dest-o in [0, 1])."""
        path, dso, arc = self._path, self._path_dso, self._arc_m
        assert path is not None
        n = path.shape[0]
        cfg = self._cfg
        # nearest point, forward of the last one only, within the search window
        stop = int(np.searchsorted(arc, arc[self._idx] + cfg.search_window_m, side="right"))
        window = path[self._idx:max(stop, self._idx + 1)]
        i0 = self._idx + int(np.argmin(np.hypot(*(window - robot_xy).T)))
        self._idx = i0
        obs = np.asarray(obstacle_points_xy, dtype=np.float64).reshape(-1, 2)
        from scipy.spatial import cKDTree  # here, not at import: scipy.spatial costs ~0.3 s to load

        tree = cKDTree(obs) if obs.shape[0] else None

        def d_do(idx: slice) -> np.ndarray:
            if tree is None:
                return np.full(path[idx].shape[0], np.inf)
            return tree.query(path[idx])[0]

        safety = cfg.safety_radii * self._robot.radius_m
        j = i0 - 1  # last index that satisfied the loop condition
        start = i0
        while start < n:
            sl = slice(start, min(start + _CHUNK, n))
            d_r = np.hypot(*(path[sl] - robot_xy).T)
            # the robot is a disc of radius R: the segment robot -> x is clear when d_r <= d_so(x) - R
            ok = (d_r <= dso[sl] - self._robot.radius_m) & (d_r <= d_do(sl) - safety)
            if ok.all():
                j = sl.stop - 1
                start = sl.stop
                continue
            j = start + int(np.argmin(ok)) - 1
            break
        j_min = int(np.searchsorted(arc, arc[i0] + cfg.min_lookahead_m, side="left"))
        j = min(max(j, j_min, i0), n - 1)
        # clearance ratio, lines 1 and 5 (distances capped at the saturation)
        sat = cfg.clearance_saturation_m
        dso_v = self._path_dso_speed  # d_so for the speed (scaled by wall_saturation_m)
        d_max = min(float(dso_v.max()), sat)
        if d_max < sat and tree is not None:
            d_do_all = tree.query(path)[0]
            d_max = min(max(d_max, float(d_do_all.max())), sat)
        d_dest = min(float(dso_v[j]), float(d_do(slice(j, j + 1))[0]), sat)
        ratio = 0.0 if d_max <= 0 else float(np.clip(d_dest / d_max, 0.0, 1.0))
        return j, ratio

    # -- Alg. 5 -----------------------------------------------------------------------------------
    def _limits(self, v_r: float, w_r: float, dt_s: float) -> tuple[float, float, float, float]:
        rb = self._robot
        return (v_r - rb.brake_mps2 * dt_s, v_r + rb.accel_mps2 * dt_s,
                w_r - rb.alpha_rps2 * dt_s, w_r + rb.alpha_rps2 * dt_s)

    def _stop(self, v_r: float, w_r: float, dt_s: float) -> tuple[float, float]:
        v_lo, v_hi, w_lo, w_hi = self._limits(v_r, w_r, dt_s)
        rb = self._robot
        v = min(max(0.0, v_lo), v_hi, rb.v_max_mps)
        w = min(max(0.0, w_lo), w_hi)
        return max(v, 0.0), max(-rb.w_max_rps, min(w, rb.w_max_rps))

    def command(
        self,
        *,
        pose: Pose2D,
        velocity: tuple[float, float],
        path_xy: np.ndarray,
        obstacle_points_xy: np.ndarray,
        dt_s: float,
    ) -> tuple[float, float]:
        """(v*, w*) of Alg. 5 towards x_dest of Alg. 4; braking to 0 at the end of the path."""
        v_r, w_r = float(velocity[0]), float(velocity[1])
        path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        if path.shape[0] == 0:
            self.last_destination_xy = None
            return self._stop(v_r, w_r, dt_s)
        if self._path is None or self._path.shape != path.shape or not np.array_equal(self._path, path):
            self._set_path(path)
        robot_xy = np.array([pose.x_m, pose.y_m])
        if math.hypot(*(path[-1] - robot_xy)) <= self._cfg.goal_tolerance_m:
            self.last_destination_xy = path[-1].copy()
            self.last_clearance = 0.0
            return self._stop(v_r, w_r, dt_s)
        j, ratio = self.destination(robot_xy, obstacle_points_xy)
        dest = path[j]
        self.last_destination_xy = dest.copy()
        self.last_clearance = ratio
        rb = self._robot
        v_lo, v_hi, w_lo, w_hi = self._limits(v_r, w_r, dt_s)
        dtheta = float(wrap_angle_rad(math.atan2(dest[1] - pose.y_m, dest[0] - pose.x_m) - pose.yaw_rad))
        cfg = self._cfg
        w = max(-rb.w_max_rps, min(cfg.turn_gain * rb.w_max_rps * dtheta, rb.w_max_rps))
        w_star = max(-rb.w_max_rps, min(max(w, w_lo), w_hi, rb.w_max_rps))
        if abs(dtheta) >= math.pi / 2:
            v = 0.0
        elif cfg.speed_law == "cosine":  # the speed component towards x_dest, once the turn fits
            v = rb.v_max_mps * ratio * math.cos(dtheta) if abs(w_star) < rb.w_max_rps else 0.0
        else:  # Alg. 5 line 5
            v = rb.v_max_mps * ratio * (1.0 - abs(w_star) / rb.w_max_rps)
        v_star = min(max(v, v_lo), v_hi)
        v_star = max(0.0, min(v_star, rb.v_max_mps))
        return v_star, w_star


@FOLLOWERS.register("paper")
def make_paper_follower(
    plan: Any, robot: RobotConfig, cfg: PaperFollowerConfig | None = None
) -> PaperFollower:
    """Alg. 4-5 with ``cfg`` (None: the defaults)."""
    return PaperFollower(plan, robot, cfg if cfg is not None else PaperFollowerConfig())
