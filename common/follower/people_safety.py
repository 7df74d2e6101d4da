"""The people-aware safety layer between a follower (Sec. 7.2.3) and the robot: evade, not stop.

The paper's follower slows down near obstacles and its robot stands still while a person walks
into it (issue 19: in 11 of 13 MADA collisions the robot was below 0.15 m/s, the person's share of
the closing speed 87 %). This layer looks at the people perception tracks (positions and velocities,
the same estimates the projection of Sec. 8.3.1 uses) and, when the follower's command would let a
moving person into the robot's safety disc within ``horizon_s``, replaces it by the command that
keeps out of that person's way and is nearest to the follower's. A truncated velocity obstacle
(Fiorini & Shiller 1998) sampled over the differential-drive robot's reachable commands:

- prediction: every visible, moving track (speed >= ``min_person_speed_mps``) goes on at constant
  velocity: the simulated people walk straight 5-20 s between 1-3 s turns (Sec. 8.1.2) and the
  social-force crowd changes its velocity smoothly, so over 2-3 s constant velocity is the estimate
  the tracker's smoothed finite differences support; longer models would amplify their noise.
  Standing people are left to the follower and to the scan check below (they never walk into it);
- candidates: the target commands of an ``n_v`` x ``n_w`` lattice over [0, v_max] x [-w_max, w_max]
  and the follower's own command, each rolled out every ``step_s`` over ``horizon_s`` with the
  robot's acceleration, braking and angular-acceleration limits (so a sidestep costs the turn it
  needs), as exact arcs;
- clearance: min over the horizon and the moving people of |robot(t) - person(t)| - (R + r_person),
  r_person at least ``person_radius_m`` (the simulated 0.5 x 0.35 m person's half diagonal);
- static safety: a candidate is refused when within ``static_check_s`` it comes closer than
  ``wall_margin_m`` to a wall (D_so of the offline plan, bilinear, i.e. the C-space of the static
  map) or than ``obstacle_margin_m`` to a return of the current scan, unless it is already that
  close (then it may not get closer); after ``static_check_s`` a rollout that would touch a wall
  or a return stops there (the robot brakes at a wall: 6 cm from 0.5 m/s);
  growing by ``growth_mps`` per second ahead (a turning person leaves the straight line);
- choice: the follower's command when its clearance is >= ``margin_m`` (no threat: the layer
  changes nothing); else the admissible candidate of the best min(clearance, ``clearance_cap_m``)
  - ``w_nominal`` x (its difference to the follower's command): it gets well clear (the cap above
  the margin is the hysteresis: the follower takes over again only once it is), with the least
  change; the follower's command stays a candidate. The first step of the chosen target within
  the limits is the command; the follower itself resumes the path once its own command is safe;
- walls and returns with no person near (a collision monitor): a command that moves is still
  vetted by the static check (skipped, exactly, when no wall or return lies within what the robot
  covers in ``static_check_s``); one that fails it is replaced the same way, by the admissible
  candidate nearest to it. A path can pass a wall's corner at the C-space boundary, and any
  tracking error then touches it (`small`, 25 slow people, seed 0, 282 s).

Why not Nav2's collision monitor: its actions (stop, slowdown, limit, approach: slow down so that
the time before collision stays above a bound) only ever scale the command down; a robot stopped in
a person's way is what this layer is for. Why not ORCA: it shares the avoidance between both agents
(each takes half) and assumes holonomic agents with a linear program over velocities; the paper's
people never avoid the robot, and the robot is differential drive with acceleration limits, so the
full responsibility is taken and the candidates are rolled out with the robot's dynamics.
Stateless: the same inputs give the same command (the lockstep preview and undo stay exact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.errors import ConfigError
from common.follower.wall_distance import wall_distance_m
from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig

if TYPE_CHECKING:
    from scipy.spatial import cKDTree  # imported where a tree is built (scipy.spatial: ~0.3 s)

__all__ = ["SafetyLayer", "SafetyLayerConfig", "TrackedPeople", "predict_people"]


@dataclass(frozen=True)
class SafetyLayerConfig:
    horizon_s: float = 2.5  # people and robot are predicted this far ahead, seconds
    step_s: float = 0.1  # prediction step, seconds
    margin_m: float = 0.15  # gap kept between the robot disc and a person's disc (the safety disc), m
    person_radius_m: float = 0.3  # smallest radius a tracked person counts with, metres
    growth_mps: float = 0.1  # a predicted person's radius grows this much per second ahead (turns), m/s
    clearance_cap_m: float = 0.5  # evading, clearances up to this count (more is not better), metres
    min_person_speed_mps: float = 0.05  # slower tracks count as standing (estimate noise), m/s
    max_person_speed_mps: float = 1.5  # velocity estimates are capped at this speed, m/s
    static_check_s: float = 1.0  # candidates keep off walls and scan returns this long, seconds
    wall_margin_m: float = 0.02  # clearance to walls beyond the robot radius, metres
    obstacle_margin_m: float = 0.02  # clearance to scan returns beyond the robot radius, metres
    n_v: int = 6  # target linear velocities sampled over [0, v_max], count
    n_w: int = 15  # target angular velocities sampled over [-w_max, w_max], count
    w_turn: float = 0.5  # weight of the angular difference to the follower's command, dimensionless
    w_nominal: float = 0.1  # metres of clearance one unit of difference to the follower's command is worth

    def __post_init__(self) -> None:
        for name in ("horizon_s", "step_s", "person_radius_m", "max_person_speed_mps", "static_check_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"safety_layer.{name} must be a positive number, got {v!r}")
        for name in ("margin_m", "min_person_speed_mps", "wall_margin_m", "obstacle_margin_m", "w_turn",
                     "growth_mps", "w_nominal"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"safety_layer.{name} must be a number >= 0, got {v!r}")
        for name in ("n_v", "n_w"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 2:
                raise ConfigError(f"safety_layer.{name} must be an integer >= 2, got {v!r}")
        if not (isinstance(self.clearance_cap_m, (int, float)) and self.clearance_cap_m >= self.margin_m):
            raise ConfigError("safety_layer.clearance_cap_m must be a number >= safety_layer.margin_m")
        if self.step_s > self.horizon_s:
            raise ConfigError("safety_layer.step_s must not exceed safety_layer.horizon_s")


@dataclass(frozen=True, eq=False)
class TrackedPeople:
    """The people the robot tracks (perception's Obstacles): positions, velocities, radii."""

    positions_xy: np.ndarray  # float [N, 2], m
    velocities_xy: np.ndarray  # float [N, 2], m/s
    radii_m: np.ndarray  # float [N], m

    @classmethod
    def empty(cls) -> TrackedPeople:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))


def predict_people(positions_xy: np.ndarray, velocities_xy: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Constant-velocity prediction: float [T, N, 2], the people at each of ``times_s``."""
    p = np.asarray(positions_xy, dtype=np.float64).reshape(-1, 2)
    v = np.asarray(velocities_xy, dtype=np.float64).reshape(-1, 2)
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    return p[None, :, :] + t[:, None, None] * v[None, :, :]


class SafetyLayer:
    """Filters a follower's (v, w) against the predicted people (module docstring)."""

    def __init__(self, grid: GridMap, d_so_m: np.ndarray, robot: RobotConfig,
                 cfg: SafetyLayerConfig | None = None) -> None:
        self._grid = grid
        self._d_so = np.asarray(d_so_m, dtype=np.float64)
        self._robot = robot
        self._cfg = cfg if cfg is not None else SafetyLayerConfig()
        c = self._cfg
        self._n_steps = max(1, round(c.horizon_s / c.step_s))
        self._n_static = min(self._n_steps, max(1, round(c.static_check_s / c.step_s)))
        self._times = c.step_s * np.arange(1, self._n_steps + 1)
        vt, wt = np.meshgrid(np.linspace(0.0, robot.v_max_mps, c.n_v),
                             np.linspace(-robot.w_max_rps, robot.w_max_rps, c.n_w), indexing="ij")
        self._lattice = np.stack([vt.ravel(), wt.ravel()], axis=1)
        self.last_evading = False  # whether the last command was changed (for logging and tests)
        self.last_clearance_m = math.inf  # predicted clearance of the follower's last command

    @property
    def config(self) -> SafetyLayerConfig:
        return self._cfg

    def moving(self, people: TrackedPeople) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The moving people: positions [M, 2], velocities [M, 2] (capped), radii [M]."""
        c = self._cfg
        p = np.asarray(people.positions_xy, dtype=np.float64).reshape(-1, 2)
        v = np.asarray(people.velocities_xy, dtype=np.float64).reshape(-1, 2)
        r = np.asarray(people.radii_m, dtype=np.float64).reshape(-1)
        speed = np.hypot(v[:, 0], v[:, 1])
        keep = np.isfinite(speed) & (speed >= c.min_person_speed_mps) & np.isfinite(p).all(axis=1)
        p, v, r, speed = p[keep], v[keep], r[keep], speed[keep]
        scale = np.minimum(1.0, c.max_person_speed_mps / np.maximum(speed, 1e-12))
        r = np.maximum(np.where(np.isfinite(r), r, 0.0), c.person_radius_m)
        return p, v * scale[:, None], r

    def near(self, pose: Pose2D, people: tuple[np.ndarray, np.ndarray, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The people who could come within ``margin_m`` of the robot within the horizon at all
        (both at full speed towards each other): the others cannot matter."""
        p, v, r = people
        d = np.hypot(p[:, 0] - pose.x_m, p[:, 1] - pose.y_m) - self._robot.radius_m - r
        reach = (self._robot.v_max_mps + np.hypot(v[:, 0], v[:, 1])) * self._cfg.horizon_s
        keep = d - reach < self._cfg.margin_m
        return p[keep], v[keep], r[keep]

    def rollout(self, pose: Pose2D, velocity: tuple[float, float], targets: np.ndarray,
                tree: cKDTree | None, *, static_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Robot positions [C, T, 2] under each target (v, w) with the limits, and which candidates
        pass the static check (bool [C]). After ``static_check_s`` a rollout stops where it would
        touch a wall or a scan return. ``static_only``: the first ``static_check_s`` only (T shorter)."""
        c, rb = self._cfg, self._robot
        n = targets.shape[0]
        n_steps = self._n_static if static_only else self._n_steps
        x = np.full(n, pose.x_m)
        y = np.full(n, pose.y_m)
        th = np.full(n, pose.yaw_rad)
        v = np.full(n, float(velocity[0]))
        w = np.full(n, float(velocity[1]))
        dt = c.step_s
        R = rb.radius_m
        here = np.array([[pose.x_m, pose.y_m]])
        wall_now = float(wall_distance_m(self._grid, self._d_so, here)[0]) - R
        wall_floor = min(c.wall_margin_m, wall_now) - 1e-9
        obs_now = math.inf if tree is None else float(tree.query(here)[0][0]) - R
        obs_floor = min(c.obstacle_margin_m, obs_now) - 1e-9
        out = np.zeros((n, n_steps, 2))
        for k in range(n_steps):  # the dynamics: cheap, sequential in time
            v = np.clip(targets[:, 0], v - rb.brake_mps2 * dt, v + rb.accel_mps2 * dt)
            v = np.clip(v, 0.0, rb.v_max_mps)
            w = np.clip(targets[:, 1], w - rb.alpha_rps2 * dt, w + rb.alpha_rps2 * dt)
            w = np.clip(w, -rb.w_max_rps, rb.w_max_rps)
            th1 = th + w * dt
            small = np.abs(w) < 1e-9
            w_safe = np.where(small, 1.0, w)
            x = np.where(small, x + v * dt * np.cos(th), x + v / w_safe * (np.sin(th1) - np.sin(th)))
            y = np.where(small, y + v * dt * np.sin(th), y - v / w_safe * (np.cos(th1) - np.cos(th)))
            th = th1
            out[:, k, 0], out[:, k, 1] = x, y
        flat = out.reshape(-1, 2)  # the static checks: one batch
        bad = wall_distance_m(self._grid, self._d_so, flat) - R < wall_floor
        if tree is not None:
            bad |= tree.query(flat)[0] - R < obs_floor
        bad = bad.reshape(n, n_steps)
        ok = ~bad[:, : self._n_static].any(axis=1)
        hit = bad.any(axis=1)
        if hit.any():  # the robot stops where it would touch: the rest of the rollout stays there
            first = np.argmax(bad, axis=1)
            steps = np.arange(n_steps)[None, :]
            keep = np.concatenate([here.repeat(n, axis=0)[:, None, :], out], axis=1)  # [n, T + 1, 2]
            last_good = keep[np.arange(n), first]  # the position before the first bad step
            stay = hit[:, None] & (steps >= first[:, None])
            out = np.where(stay[..., None], last_good[:, None, :], out)
        return out, ok

    def _far_from_statics(self, pose: Pose2D, obs: np.ndarray) -> bool:
        """No wall and no scan return within what the robot can cover in ``static_check_s`` (plus
        the margins): the static check of any command passes (exact: v <= v_max)."""
        c, R = self._cfg, self._robot.radius_m
        reach = self._robot.v_max_mps * c.static_check_s
        here = np.array([[pose.x_m, pose.y_m]])
        if float(wall_distance_m(self._grid, self._d_so, here)[0]) - R <= reach + c.wall_margin_m:
            return False
        if obs.shape[0] == 0:
            return True
        near = float(np.min(np.hypot(obs[:, 0] - pose.x_m, obs[:, 1] - pose.y_m))) - R
        return near > reach + c.obstacle_margin_m

    def clearance_m(
        self, robot_xy: np.ndarray, people: tuple[np.ndarray, np.ndarray, np.ndarray]
    ) -> np.ndarray:
        """Min over the horizon and the people of the predicted gap (C,) of rollouts [C, T, 2]."""
        p, v, r = people
        if p.shape[0] == 0:
            return np.full(robot_xy.shape[0], np.inf)
        pred = predict_people(p, v, self._times)  # [T, M, 2]
        d = np.hypot(*(robot_xy[:, :, None, :] - pred[None, :, :, :]).transpose(3, 0, 1, 2))  # [C, T, M]
        grow = self._cfg.growth_mps * self._times  # [T]: the prediction's uncertainty
        gap = d - (self._robot.radius_m + r)[None, None, :] - grow[None, :, None]
        return gap.min(axis=(1, 2))

    def filter(
        self,
        *,
        pose: Pose2D,
        velocity: tuple[float, float],
        command: tuple[float, float],
        people: TrackedPeople,
        obstacle_points_xy: np.ndarray,
        dt_s: float,
    ) -> tuple[float, float]:
        """The follower's ``command`` when it is safe, else the evasive command (module docstring)."""
        c, rb = self._cfg, self._robot
        self.last_evading = False
        self.last_clearance_m = math.inf
        moving = self.near(pose, self.moving(people))
        obs = np.asarray(obstacle_points_xy, dtype=np.float64).reshape(-1, 2)
        if moving[0].shape[0] == 0 and (float(command[0]) <= 0.0 or self._far_from_statics(pose, obs)):
            return command  # no person near, and braking or turning, or no wall or return in reach
        from scipy.spatial import cKDTree

        tree = cKDTree(obs) if obs.shape[0] else None
        nominal = np.array([[float(command[0]), float(command[1])]])
        if moving[0].shape[0] == 0 and self.rollout(pose, velocity, nominal, tree, static_only=True)[1][0]:
            return command  # no person near and the command keeps off walls and returns
        pts0, ok0 = self.rollout(pose, velocity, nominal, tree)
        clear0 = float(self.clearance_m(pts0, moving)[0])
        self.last_clearance_m = clear0
        if clear0 >= c.margin_m and ok0[0]:
            return command
        # a person threatens, or the follower's own command would touch a wall or a return (it can,
        # from where an evasion left the robot off its path): the best command that is clear of both
        targets = np.concatenate([nominal, self._lattice])
        pts, ok = self.rollout(pose, velocity, targets, tree)
        if not ok.any():
            ok[0] = True  # nothing is clear: the follower's own command is the fallback
        clear = self.clearance_m(pts, moving)
        cost = (np.abs(targets[:, 0] - nominal[0, 0]) / rb.v_max_mps
                + c.w_turn * np.abs(targets[:, 1] - nominal[0, 1]) / rb.w_max_rps)
        score = np.minimum(clear, c.clearance_cap_m) - c.w_nominal * cost
        k = int(np.argmax(np.where(ok, score, -np.inf)))
        if k == 0:
            return command
        self.last_evading = True
        v_r, w_r = float(velocity[0]), float(velocity[1])
        v = min(max(targets[k, 0], v_r - rb.brake_mps2 * dt_s), v_r + rb.accel_mps2 * dt_s)
        w = min(max(targets[k, 1], w_r - rb.alpha_rps2 * dt_s), w_r + rb.alpha_rps2 * dt_s)
        return max(0.0, min(v, rb.v_max_mps)), max(-rb.w_max_rps, min(w, rb.w_max_rps))
