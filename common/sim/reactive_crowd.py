"""``ReactiveCrowd``: the paper's people (``people.Crowd``: placement, regions, manoeuvres) moved by
the social forces of ``social_force`` instead of along their manoeuvres' arcs (``--crowd reactive``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon

from common.errors import ConfigError
from common.raycast import BlockedField
from common.sim.collision import discs_hit_blocked
from common.sim.config import SimConfig
from common.sim.people import Crowd, Manoeuvre
from common.sim.social_force import SocialForceConfig, sees_point, social_acceleration


class ReactiveCrowd(Crowd):
    """People steering around each other and (the attentive ones, once they see it) the robot."""

    def __init__(
        self,
        field: BlockedField,
        *,
        regions: Sequence[Polygon],
        n_people: int,
        v_mps: float,
        w_rps: float,
        start_xy: np.ndarray,
        cfg: SimConfig,
        rng: np.random.Generator,
        attentiveness: float = 1.0,
        robot_radius_m: float = 0.2,
        social: SocialForceConfig | None = None,
    ) -> None:
        if isinstance(attentiveness, bool) or not (0.0 <= float(attentiveness) <= 1.0):
            raise ConfigError(f"attentiveness must be a fraction in [0, 1], got {attentiveness!r}")
        super().__init__(field, regions=regions, n_people=n_people, v_mps=v_mps, w_rps=w_rps,
                         start_xy=start_xy, cfg=cfg, rng=rng)
        self.social = social if social is not None else SocialForceConfig()
        self.robot_radius_m = float(robot_radius_m)
        n = self.count
        # drawn for every person whatever the share: the same seed, the same people across shares
        self.attentive = rng.random(n) < float(attentiveness)
        self.vel = np.zeros((n, 2))  # velocity, m/s
        self.aware_s = np.zeros(n)  # how much longer the robot is avoided, s

    _MOVING = (*Crowd._MOVING, ("attentive", np.bool_, 1), ("vel", np.float64, 2), ("aware_s", np.float64, 1))

    @property
    def speed_cap_mps(self) -> float:
        return self.social.max_speed_factor * self.v_mps

    def step(self, rng: np.random.Generator, *, robot_xy: np.ndarray | None = None) -> None:
        """Advance every person by one ``cfg.dt_s``; ``robot_xy`` is the robot's position now."""
        n = self.count
        if n == 0:
            return
        cfg, sf = self.cfg, self.social
        dt = cfg.dt_s
        expired = np.flatnonzero(self.remaining_s <= 1e-9)
        if expired.size:
            self._draw(expired, rng)
        kind = self.kind
        yaw = self.pose[:, 2] + dt * np.select(
            [kind == Manoeuvre.TURN_LEFT, kind == Manoeuvre.TURN_RIGHT], [self.w_rps, -self.w_rps], 0.0)
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
        speed = np.where(kind == Manoeuvre.STILL, 0.0, self.v_mps)
        pos = self.pose[:, :2]
        if robot_xy is not None:
            robot = np.asarray(robot_xy, dtype=np.float64).reshape(2)
            seen = self.attentive & sees_point(self.field, pos, self.pose[:, 2], robot,
                                               range_m=sf.view_range_m, fov_rad=sf.fov_rad)
            self.aware_s = np.where(seen, sf.memory_s + dt, np.maximum(self.aware_s - dt, 0.0))
        else:
            robot = None
        avoid = self.attentive & (self.aware_s > 0.0)
        acc = social_acceleration(pos, self.vel, speed[:, None] * heading, heading, robot_xy=robot,
                                  robot_radius_m=self.robot_radius_m, avoid_robot=avoid, cfg=sf)
        vel = self.vel + dt * acc
        norm = np.hypot(vel[:, 0], vel[:, 1])
        vel = vel * np.minimum(1.0, self.speed_cap_mps / np.maximum(norm, 1e-12))[:, None]
        nxt = np.column_stack([pos + dt * vel, yaw])
        ok = ~discs_hit_blocked(self.field, nxt[:, :2], self.clear_radius_m)
        if self.regions:
            ok &= ~self._region_leaving(np.arange(n), nxt)
        stop = np.flatnonzero(~ok)
        nxt[stop, :2] = pos[stop]  # the step is not made (a turn on the spot is)
        vel[stop] = 0.0
        if stop.size:
            self._draw(stop, rng, redraw=True)
        self.pose = nxt
        self.vel = vel
        self.remaining_s = np.maximum(self.remaining_s - dt, 0.0)
