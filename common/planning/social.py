"""SFMM social space in the velocity map (paper Sec. 8.4.2, Fig. 28; SFMM of ref. [16] with the
asymmetric Gaussian social space of Kirby, ref. [41]).

The social space of person i at p_i moving along heading theta_i, at a cell x with offset
(a, b) = R(-theta_i)(x - p_i) (a ahead, b to the side), is

    g_i(x) = exp(-(a^2 / (2 sigma_a^2) + b^2 / (2 sigma_side^2))),
    sigma_a = sigma_head if a >= 0 else sigma_rear,

with sigma_head = max(sigma_head_m, head_per_speed_s * |v_i|) (Kirby: the space ahead grows with the
speed). A person slower than ``still_speed_mps`` gets the symmetric space sigma_side all round. The
velocity map becomes F'(x) = F(x) * (1 - A * max_i g_i(x)), A < 1: the social space slows the
wavefront near people but never blocks it (F' = 0 only where F = 0). g_i is evaluated only in the
bounding box of ``cutoff_sigmas`` sigmas around each person.

Strategies (registered in ``common.planning.strategies``):
- ``m-sfmm``: MADA's high-level planner (Sec. 7.1) on the static map + the visible obstacles (eq. (6)
  with no dynamic area) + the social space: SFMM without dynamic areas;
- ``mada-sfmm``: eq. (6) with the dynamic areas + the social space.
The people's velocities are not in the ``WorldView``: they are estimated by matching each visible
obstacle to the nearest one of the previous view (within ``match_radius_m``) and differencing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from common import state_codec as sc
from common.errors import ConfigError
from common.planning.strategies import STRATEGIES, MadaStrategy, StrategyConfig
from common.planning.velocity_map import velocity_map

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan
    from common.planning.strategies import WorldView
    from common.robot import RobotConfig

__all__ = ["MSfmmStrategy", "MadaSfmmStrategy", "SocialConfig", "VelocityEstimator", "social_speed"]


@dataclass(frozen=True)
class SocialConfig:
    amplitude: float = 0.8  # A: the largest relative speed reduction at a person, fraction in [0, 1)
    sigma_head_m: float = 1.2  # minimum sigma ahead of a moving person, metres
    head_per_speed_s: float = 2.0  # sigma ahead grows as this times the person's speed, seconds
    sigma_rear_m: float = 0.5  # sigma behind a moving person, metres
    sigma_side_m: float = 0.6  # sigma to the sides (and all round for a still person), metres
    still_speed_mps: float = 0.1  # below this speed a person is still (symmetric space), m/s
    cutoff_sigmas: float = 3.0  # the space is computed within this many sigmas of a person, dimensionless
    match_radius_m: float = 0.6  # velocity estimate: max displacement matched between views, metres

    def __post_init__(self) -> None:
        a = self.amplitude
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not (math.isfinite(a) and 0 <= a < 1):
            raise ConfigError(f"social.amplitude must be a number in [0, 1), got {a!r}")
        for name in ("sigma_head_m", "sigma_rear_m", "sigma_side_m", "cutoff_sigmas", "match_radius_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"social.{name} must be a positive number, got {v!r}")
        for name in ("head_per_speed_s", "still_speed_mps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"social.{name} must be a number >= 0, got {v!r}")


def social_space(
    *,
    grid: Any,
    people_xy: np.ndarray,
    velocities_xy: np.ndarray | None = None,
    cfg: SocialConfig = SocialConfig(),
) -> np.ndarray:
    """max_i g_i(x), float64 [H, W] in [0, 1] (0 far from everyone)."""
    h, w = grid.shape
    res = float(grid.resolution_m)
    people = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    vel = (np.zeros_like(people) if velocities_xy is None
           else np.asarray(velocities_xy, dtype=np.float64).reshape(-1, 2))
    if vel.shape != people.shape:
        raise ValueError(f"velocities {vel.shape} must match people {people.shape}")
    g = np.zeros((h, w), dtype=np.float64)
    if people.shape[0] == 0:
        return g
    speed = np.hypot(vel[:, 0], vel[:, 1])
    centres_g = grid.grid_from_world(people)  # (col, row) in cells
    yaw = float(grid.origin_yaw_rad)
    for i in range(people.shape[0]):  # loop over people (few); cells vectorised in each bbox
        moving = speed[i] >= cfg.still_speed_mps
        s_head = max(cfg.sigma_head_m, cfg.head_per_speed_s * speed[i]) if moving else cfg.sigma_side_m
        s_rear = cfg.sigma_rear_m if moving else cfg.sigma_side_m
        k = cfg.cutoff_sigmas * max(s_head, s_rear, cfg.sigma_side_m) / res
        gc, gr = centres_g[i]
        r0, r1 = max(math.floor(gr - k), 0), min(math.ceil(gr + k) + 1, h)
        c0, c1 = max(math.floor(gc - k), 0), min(math.ceil(gc + k) + 1, w)
        if r0 >= r1 or c0 >= c1:
            continue
        rr, cc = np.mgrid[r0:r1, c0:c1]
        # offsets in the grid frame (metres), rotated to the world frame by the map yaw
        gx, gy = (cc + 0.5 - gc) * res, (rr + 0.5 - gr) * res
        dx = math.cos(yaw) * gx - math.sin(yaw) * gy
        dy = math.sin(yaw) * gx + math.cos(yaw) * gy
        th = math.atan2(vel[i, 1], vel[i, 0]) if moving else 0.0
        a = math.cos(th) * dx + math.sin(th) * dy
        b = -math.sin(th) * dx + math.cos(th) * dy
        sa = np.where(a >= 0, s_head, s_rear)
        gi = np.exp(-(a * a / (2 * sa * sa) + b * b / (2 * cfg.sigma_side_m**2)))
        np.maximum(g[r0:r1, c0:c1], gi, out=g[r0:r1, c0:c1])
    return g


def social_speed(
    F: np.ndarray,
    *,
    grid: Any,
    people_xy: np.ndarray,
    velocities_xy: np.ndarray | None = None,
    cfg: SocialConfig = SocialConfig(),
) -> np.ndarray:
    """F * (1 - A * max_i g_i): the velocity map slowed by the people's social spaces (a new array)."""
    F = np.asarray(F, dtype=np.float64)
    if F.shape != tuple(grid.shape):
        raise ValueError(f"F {F.shape} must match the grid {tuple(grid.shape)}")
    g = social_space(grid=grid, people_xy=people_xy, velocities_xy=velocities_xy, cfg=cfg)
    return F * (1.0 - cfg.amplitude * g)


class VelocityEstimator:
    """Velocities of the visible obstacles by nearest-neighbour matching with the previous view."""

    def __init__(self, match_radius_m: float) -> None:
        self._r = float(match_radius_m)
        self._prev_xy = np.zeros((0, 2))
        self._prev_s = -math.inf
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # (stamp, xy, velocities)

    def reset(self) -> None:
        self._prev_xy = np.zeros((0, 2))
        self._prev_s = -math.inf
        self._last = None

    def state(self) -> dict:
        last = self._last
        return {"prev_xy": self._prev_xy, "prev_s": self._prev_s,
                "last": None if last is None else [last[0], last[1], last[2]]}

    def restore(self, state: dict, where: str = "velocities") -> None:
        prev = sc.array(state, "prev_xy", where, np.float64, (None, 2))
        prev_s = sc.number(state, "prev_s", where)
        last = sc.sequence(state, "last", where, opt=True)
        if last is not None:
            if not (len(last) == 3 and type(last[0]) in (int, float)):
                raise sc.StateError(f"{where}.last: expected [stamp, xy, velocities]")
            xy = sc.array({"xy": last[1]}, "xy", f"{where}.last", np.float64, (None, 2))
            vel = sc.array({"vel": last[2]}, "vel", f"{where}.last", np.float64, xy.shape)
            last = (float(last[0]), xy, vel)
        self._prev_xy, self._prev_s, self._last = prev, prev_s, last

    def update(self, obstacles_xy: np.ndarray, stamp_s: float) -> np.ndarray:
        xy = np.asarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
        last = self._last
        if last is not None and last[0] == float(stamp_s) and np.array_equal(last[1], xy):
            return last[2].copy()  # the same view again
        vel = np.zeros_like(xy)
        dt = float(stamp_s) - self._prev_s
        if xy.shape[0] and self._prev_xy.shape[0] and math.isfinite(dt) and dt > 1e-6:
            from scipy.spatial import cKDTree

            d, j = cKDTree(self._prev_xy).query(xy, distance_upper_bound=self._r)
            ok = np.isfinite(d)
            vel[ok] = (xy[ok] - self._prev_xy[j[ok]]) / dt
        if not (math.isfinite(dt) and dt <= 1e-6):  # same stamp twice: keep the older reference
            self._prev_xy, self._prev_s = xy.copy(), float(stamp_s)
        self._last = (float(stamp_s), xy.copy(), vel.copy())
        return vel


@STRATEGIES.register("mada-sfmm")  # Sec. 8.4.2
class MadaSfmmStrategy(MadaStrategy):
    """MADA-SFMM: eq. (6) with the dynamic areas, times the social space (Sec. 8.4.2)."""

    name = "mada-sfmm"
    use_areas = True

    def __init__(
        self,
        plan: OfflinePlan,
        *,
        robot: RobotConfig,
        cfg: StrategyConfig,
        social: SocialConfig | None = None,
    ) -> None:
        super().__init__(plan, robot=robot, cfg=cfg)
        self._social = social or SocialConfig()
        self._vel = VelocityEstimator(self._social.match_radius_m)

    def state(self) -> dict:
        return super().state() | {"velocities": self._vel.state()}

    def restore(self, state: dict) -> None:
        super().restore(state)
        self._vel.restore(sc.mapping(state, "velocities", "strategy"), "strategy.velocities")

    def velocity_map(self, view: WorldView) -> np.ndarray:
        F = velocity_map(
            self._plan,
            areas=view.areas if self.use_areas else (),
            obstacles_xy=view.obstacles_xy,
            obstacle_radii_m=view.obstacle_radii_m,
            cfg=self._vm_cfg,
            speeds=self._speeds,
        )
        vel = self._vel.update(view.obstacles_xy, view.stamp_s)
        return social_speed(F, grid=self._plan.grid, people_xy=view.obstacles_xy, velocities_xy=vel,
                            cfg=self._social)


@STRATEGIES.register("m-sfmm")  # Sec. 8.4.2
class MSfmmStrategy(MadaSfmmStrategy):
    """M-SFMM: the high-level planner on the static map + visible obstacles + social space, no areas."""

    name = "m-sfmm"
    use_areas = False
